"""Record rollouts to a Rerun ``.rrd`` file (read them back with :mod:`exo_pin.record.rerun_read`).

Every signal of a :class:`~exo_pin.record.rollout.Rollout` goes onto one simulation-time timeline
(:data:`TIMELINE`) with columnar ``rr.send_columns`` calls; signals plotted together share an
entity with one scalar column each (named series, :data:`PAIR_SERIES`, :data:`TORQUE_SERIES`),
which keeps the cost of a recording low. Several controllers sit side by side, each under
``/controllers/<name>``::

    /controllers/<name>/<joint>/angle             [q_des, q] [rad]     (<joint> is hip or knee)
    /controllers/<name>/<joint>/angle/rom_exit    markers at q where the range of motion was left
    /controllers/<name>/<joint>/velocity          [v_des, v] [rad/s]
    /controllers/<name>/<joint>/velocity/clip     markers at v where the velocity limit was hit
    /controllers/<name>/<joint>/torque            [tau_cmd, tau_applied, tau_human, tau_dist] [N m]
    /controllers/<name>/<joint>/torque/limited    markers at tau_applied where it is not tau_cmd
    /controllers/<name>/<joint>/scale             adapter scale a (finite samples only)
    /controllers/<name>/error                     q_des - q, [hip, knee] [rad]
    /controllers/<name>/reward                    reward
    /controllers/<name>/events                    text log: ROM exits, velocity-clip onsets
    /controllers/<name>/meta                      the rollout's meta (static JSON)
    /controllers/<name>/leg/...                   the leg at q, one entity per link
    /controllers/<name>/leg_desired/...           a translucent leg at q_des

The 3D leg (URDF geometry, link poses as ``Transform3D`` columns: :mod:`exo_pin.record.rerun_leg`)
is posed at :data:`LEG_RATE` (100 Hz: plenty for the eye, a fifth of the cost); successive
controllers' legs stand :data:`LEG_SPACING` apart along x, each in its controller's colour.
Times are stored as integer nanoseconds ``round(time * 1e9)`` (:func:`time_ns`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.io import atomic_write_bytes
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.record.rerun_leg import RerunLeg
from exo_pin.record.rollout import Rollout

#: The one timeline every series lives on (simulation time).
TIMELINE = "sim_time"
#: Root of every controller's entities.
ROOT = "/controllers"
#: Joint names used in entity paths, joint order (hip, knee).
#: Application id written into recordings.
APPLICATION_ID = "exo_pin"
#: Forward (x) spacing between the legs of successive controllers [m].
LEG_SPACING = 1.2
#: Default rate at which the 3D leg is posed [Hz] (plots keep every sample).
LEG_RATE = 100.0
#: Scalars component name, as read back from a recording.
SCALARS = "Scalars:scalars"
#: Columns of the ``angle`` and ``velocity`` entities.
PAIR_SERIES = ("desired", "actual")
#: Columns of the ``torque`` entities (``tau_cmd``, ``tau_applied``, ``tau_human``, ``tau_dist``).
TORQUE_SERIES = ("command", "applied", "human", "disturbance")

_PALETTE_HEX = "1f77b4ff7f0e2ca02cd627289467bd8c564be377c27f7f7fbcbd2217becf"  # matplotlib's tab10
_PALETTE = tuple(
    tuple(int(_PALETTE_HEX[k + i : k + i + 2], 16) for i in (0, 2, 4))
    for k in range(0, len(_PALETTE_HEX), 6)
)
_EVENT = (220, 20, 20)
_Marker = Literal["Cross", "Diamond", "Circle"]
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_TORQUE_KEYS = ("tau_cmd", "tau_applied", "tau_human", "tau_dist")


def time_ns(rollout: Rollout) -> np.ndarray:
    """The rollout's times as the integer nanoseconds stored on :data:`TIMELINE`."""
    return np.round(rollout.time * 1e9).astype(np.int64)


def _names(rollouts: Mapping[str, Rollout] | Sequence[Rollout]) -> dict[str, Rollout]:
    if isinstance(rollouts, Rollout):
        rollouts = [rollouts]
    if isinstance(rollouts, Mapping):
        named = dict(rollouts)
        for name in named:
            if not isinstance(name, str) or not _NAME_RE.match(name):
                raise ParameterError(
                    f"controller name {name!r} must be letters, digits, '_', '-' or '.' "
                    "(it becomes an entity path part)"
                )
    else:
        named = {}
        for i, rollout in enumerate(rollouts):
            meta = rollout.meta if isinstance(rollout, Rollout) else {}
            label = str(meta.get("controller", ""))
            base = re.sub(r"[^A-Za-z0-9_.\-]+", "_", label).strip("_") or f"rollout_{i}"
            name, k = base, 2
            while name in named:
                name, k = f"{base}_{k}", k + 1
            named[name] = rollout
    if not named:
        raise ParameterError("rollouts is empty; expected at least one Rollout")
    for name, rollout in named.items():
        if not isinstance(rollout, Rollout):
            kind = type(rollout).__name__
            raise ParameterError(f"rollouts[{name!r}] is a {kind}; expected Rollout")
        if len(rollout) == 0:
            raise ParameterError(f"rollout {name!r} has no steps; nothing to record")
    return named


def _legs(
    named: dict[str, Rollout],
    model: ExoLegModel | Mapping[str, ExoLegModel] | Sequence[ExoLegModel] | None,
    urdf_text: str | None,
) -> dict[str, RerunLeg]:
    """One :class:`RerunLeg` per controller name (shared when the model is)."""
    if model is not None and urdf_text is not None:
        raise ParameterError("give model= or urdf_text=, not both")
    if model is None:
        model = load_model(urdf_text) if urdf_text is not None else load_model()
    if isinstance(model, Mapping):
        missing = [n for n in named if n not in model]
        if missing:
            raise ParameterError(f"model has no leg for {missing}; keys: {sorted(model)}")
        models = [model[n] for n in named]
    elif isinstance(model, Sequence):
        if len(model) != len(named):
            raise ParameterError(f"model has {len(model)} legs for {len(named)} rollouts")
        models = list(model)
    else:
        models = [model] * len(named)
    built: dict[int, RerunLeg] = {}
    for m in models:
        if not isinstance(m, ExoLegModel):
            raise ParameterError(f"model is a {type(m).__name__}; expected ExoLegModel")
        if id(m) not in built:
            built[id(m)] = RerunLeg(m)
    return {n: built[id(m)] for n, m in zip(named, models, strict=True)}


def leg_steps(rollout: Rollout, leg_rate: float | None = None) -> np.ndarray:
    """Indices of the samples at which the 3D leg is posed (see :func:`log_rollouts`)."""
    n = len(rollout)
    if leg_rate is None or n < 2:
        return np.arange(n)
    dt = float(np.median(np.diff(rollout.time)))
    stride = max(1, int(round(1.0 / (leg_rate * dt)))) if dt > 0 else 1
    steps = np.arange(0, n, stride)
    return steps if steps[-1] == n - 1 else np.append(steps, n - 1)


def build_blueprint(names: Sequence[str]) -> rrb.Blueprint:
    """The default layout: the 3D leg and events on the left, time series on the right.

    Args:
        names: Controller names, as under ``/controllers``.
    """

    def series(title: str, suffix: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=title, origin=ROOT, contents=[f"{ROOT}/{n}/{suffix}" for n in names]
        )

    angles = [series(f"{j.capitalize()} angle [rad]", f"{j}/angle/**") for j in JOINTS]
    torques = [series(f"{j.capitalize()} torque [N m]", f"{j}/torque/**") for j in JOINTS]
    velocities = [series(f"{j.capitalize()} velocity [rad/s]", f"{j}/velocity/**") for j in JOINTS]
    error = rrb.TimeSeriesView(
        name="Tracking error q_des - q [rad]",
        origin=ROOT,
        contents=[f"{ROOT}/{n}/error" for n in names],
    )
    centre = [0.5 * LEG_SPACING * (len(names) - 1), 0.0, -0.45]
    leg = rrb.Spatial3DView(
        name="Leg (side view; translucent: desired)",
        origin=ROOT,
        contents=[f"{ROOT}/{n}/{part}/**" for n in names for part in ("leg", "leg_desired")],
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            look_target=centre,
            eye_up=[0.0, 0.0, 1.0],
            position=[centre[0], -1.6 - 0.6 * LEG_SPACING * len(names), -0.3],
        ),
    )
    events = rrb.TextLogView(
        name="Limit events", origin=ROOT, contents=[f"{ROOT}/{n}/events" for n in names]
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(leg, events, row_shares=[3, 1]),
            rrb.Vertical(
                rrb.Horizontal(*angles),
                rrb.Horizontal(*torques),
                rrb.Tabs(
                    error,
                    *velocities,
                    series("Reward", "reward"),
                    series("Adapter scale a", "*/scale"),
                ),
            ),
            column_shares=[1, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
    )


def _rgba(color: tuple[int, ...]) -> int:
    """``(r, g, b[, a])`` 0-255 packed as Rerun's 0xRRGGBBAA (much cheaper to log than tuples)."""
    r, g, b, a = (*color, 255)[:4]
    return (r << 24) | (g << 16) | (b << 8) | a


def _style(
    rec: rr.RecordingStream,
    path: str,
    labels: list[str],
    colors: list[tuple[int, ...]],
    widths: list[float],
) -> None:
    packed = np.array([_rgba(c) for c in colors], dtype=np.uint32)
    lines = rr.SeriesLines(colors=packed, widths=widths, names=labels)
    rec.log(path, lines, static=True)


def _scalars(rec: rr.RecordingStream, path: str, index: rr.TimeColumn, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=[index], columns=rr.Scalars.columns(scalars=values))


def _markers(
    rec: rr.RecordingStream,
    path: str,
    label: str,
    ns: np.ndarray,
    values: np.ndarray,
    mask: np.ndarray,
    marker: _Marker,
) -> None:
    if not mask.any():
        return
    points = rr.SeriesPoints(colors=_rgba(_EVENT), markers=marker, marker_sizes=4.0, names=label)
    rec.log(path, points, static=True)
    index = rr.TimeColumn(TIMELINE, duration=ns[mask].astype("timedelta64[ns]"))
    _scalars(rec, path, index, values[mask])


def _log_events(rec: rr.RecordingStream, path: str, rollout: Rollout, ns: np.ndarray) -> None:
    rows: list[tuple[int, str]] = []
    for k in np.flatnonzero(rollout.rom_exit):
        q = rollout.q[k]
        rows.append((int(k), f"range of motion left: q = ({q[0]:.4f}, {q[1]:.4f}) rad"))
    clip = rollout.velocity_clip
    onsets = clip & ~np.vstack([np.zeros((1, 2), dtype=bool), clip[:-1]])
    for k, j in zip(*np.nonzero(onsets), strict=True):
        rows.append((int(k), f"{JOINTS[j]} velocity clipped: v = {rollout.v[k, j]:.4f} rad/s"))
    if not rows:
        return
    rows.sort()
    steps = np.array([k for k, _ in rows])
    index = rr.TimeColumn(TIMELINE, duration=ns[steps].astype("timedelta64[ns]"))
    rec.send_columns(
        path,
        indexes=[index],
        columns=rr.TextLog.columns(text=[text for _, text in rows], level=["WARN"] * len(rows)),
    )


def log_rollouts(
    rec: rr.RecordingStream,
    rollouts: Mapping[str, Rollout] | Sequence[Rollout],
    *,
    model: ExoLegModel | Mapping[str, ExoLegModel] | Sequence[ExoLegModel] | None = None,
    urdf_text: str | None = None,
    desired_leg: bool = True,
    leg_rate: float | None = LEG_RATE,
) -> list[str]:
    """Log rollouts into an open recording stream (a file, a spawned viewer, ...).

    Args:
        rec: The stream to log into.
        rollouts: Rollouts by controller name, or a sequence (named from ``meta["controller"]``,
            made unique with ``_2``, ``_3``...).
        model: The leg drawn in 3D: one model for all, or one per rollout (a mapping by name, or
            a sequence in the rollouts' order, e.g. each evaluation episode's subject); default:
            built from ``urdf_text``, else the default URDF.
        urdf_text: URDF of the leg (only when ``model`` is not given).
        desired_leg: Also draw a translucent leg at ``q_des``.
        leg_rate: Rate at which the 3D leg is posed [Hz]: every ``round(1 / (leg_rate dt))``-th
            sample and the last one; ``None`` poses it at every sample. The plots always get
            every sample.

    Returns:
        The controller names used under ``/controllers``.
    """
    if leg_rate is not None and not (isinstance(leg_rate, int | float) and leg_rate > 0):
        raise ParameterError(f"leg_rate={leg_rate!r} must be > 0 Hz or None (every sample)")
    named = _names(rollouts)
    kins = _legs(named, model, urdf_text)
    rec.log(ROOT, rr.ViewCoordinates.FLU, static=True)
    for i, (name, ro) in enumerate(named.items()):
        base = f"{ROOT}/{name}"
        color = _PALETTE[i % len(_PALETTE)]
        faint = (*color, 140)
        ns = time_ns(ro)
        index = rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))
        meta = json.dumps(ro.meta, indent=2, sort_keys=True, default=str)
        rec.log(f"{base}/meta", rr.TextDocument(meta, media_type="text/plain"), static=True)
        limited = ~np.isclose(ro.tau_applied, ro.tau_cmd, rtol=0.0, atol=1e-9)
        for j, joint in enumerate(JOINTS):
            jp = f"{base}/{joint}"
            for signal, desired, actual in (
                ("angle", ro.q_des, ro.q),
                ("velocity", ro.v_des, ro.v),
            ):
                labels = [f"{name} {s}" for s in PAIR_SERIES]
                _style(rec, f"{jp}/{signal}", labels, [faint, color], [1.5, 2.5])
                _scalars(rec, f"{jp}/{signal}", index, np.stack([desired[:, j], actual[:, j]], 1))
            shades = [tuple(int(c + (255 - c) * 0.22 * k) for c in color) for k in range(4)]
            _style(
                rec,
                f"{jp}/torque",
                [f"{name} {s}" for s in TORQUE_SERIES],
                shades,
                [2.0, 2.0, 1.2, 1.2],
            )
            torques = np.stack([getattr(ro, key)[:, j] for key in _TORQUE_KEYS], axis=1)
            _scalars(rec, f"{jp}/torque", index, torques)
            finite = np.isfinite(ro.scale[:, j])
            if finite.any():
                _style(rec, f"{jp}/scale", [f"{name} {joint} a"], [color], [2.0])
                sub = rr.TimeColumn(TIMELINE, duration=ns[finite].astype("timedelta64[ns]"))
                _scalars(rec, f"{jp}/scale", sub, ro.scale[finite, j])
            events: tuple[tuple[str, str, np.ndarray, np.ndarray, _Marker], ...] = (
                ("angle/rom_exit", "ROM exit", ro.q, ro.rom_exit, "Cross"),
                ("velocity/clip", "velocity clip", ro.v, ro.velocity_clip[:, j], "Diamond"),
                ("torque/limited", "torque limited", ro.tau_applied, limited[:, j], "Circle"),
            )
            for suffix, label, values, mask, marker in events:
                _markers(rec, f"{jp}/{suffix}", f"{name} {label}", ns, values[:, j], mask, marker)
        light = tuple(int(c + (255 - c) * 0.45) for c in color)
        _style(rec, f"{base}/error", [f"{name} {j}" for j in JOINTS], [color, light], [2.0, 2.0])
        _scalars(rec, f"{base}/error", index, ro.error)
        _style(rec, f"{base}/reward", [f"{name} reward"], [color], [2.0])
        _scalars(rec, f"{base}/reward", index, ro.reward)
        _log_events(rec, f"{base}/events", ro, ns)
        offset = [LEG_SPACING * i, 0.0, 0.0]
        legs = (("leg", ro.q, color), ("leg_desired", ro.q_des, (200, 200, 200, 90)))
        kin = kins[name]
        steps = leg_steps(ro, leg_rate)
        leg_index = rr.TimeColumn(TIMELINE, duration=ns[steps].astype("timedelta64[ns]"))
        for part, q, tint in legs[: 2 if desired_leg else 1]:
            kin.log_geometry(rec, f"{base}/{part}", tint, rr.Transform3D(translation=offset))
            kin.send(rec, f"{base}/{part}", leg_index, q[steps])
    return list(named)


def record_rollouts(
    rollouts: Mapping[str, Rollout] | Sequence[Rollout],
    path: str | Path,
    *,
    model: ExoLegModel | Mapping[str, ExoLegModel] | Sequence[ExoLegModel] | None = None,
    urdf_text: str | None = None,
    desired_leg: bool = True,
    leg_rate: float | None = LEG_RATE,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
) -> Path:
    """Write rollouts to one ``.rrd`` file, with the default blueprint (:func:`build_blueprint`).

    The recording is built in memory, then written to a unique temporary file beside ``path`` and
    renamed (:func:`exo_pin.io.atomic_write_bytes`), so a failure, a full disk or a kill leaves
    no partial recording (and the previous file, if any). See
    :func:`log_rollouts` for the arguments and the module docstring for the entity layout.

    Returns:
        The path written.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise CheckpointError(
            f"cannot write {str(path)!r}: directory {str(path.parent)!r} does not exist"
        )
    names = _names(rollouts)
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    try:
        # the recording is built in memory and written in one atomic step (exo_pin.io): a full
        # disk or a kill never leaves a partial .rrd, and no Rerun file-writer thread can fail
        memory = rec.memory_recording()
        rec.send_blueprint(build_blueprint(list(names)), make_active=False, make_default=True)
        log_rollouts(
            rec, names, model=model, urdf_text=urdf_text, desired_leg=desired_leg, leg_rate=leg_rate
        )
        rec.flush()
        data = memory.drain_as_bytes()
    finally:
        rec.disconnect()
    atomic_write_bytes(path, data)
    return path
