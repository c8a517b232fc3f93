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
    /controllers/<name>/<joint>/residual          the residual adapter's added torque r [N m]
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import rerun as rr

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.io import atomic_write_bytes
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.record.rerun_layout import (
    APPLICATION_ID,
    LEG_RATE,
    LEG_SPACING,
    PAIR_SERIES,
    ROOT,
    TIMELINE,
    TORQUE_SERIES,
    build_blueprint,
)
from exo_pin.record.rerun_leg import RerunLeg
from exo_pin.record.rollout import Rollout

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


@dataclass(frozen=True)
class _Subtree:
    """One controller's entity subtree while it is logged.

    Attributes:
        rec: The stream.
        base: ``/controllers/<name>``.
        name: The controller's name (prefix of the series' labels).
        rollout: Its rollout.
        color: Its colour ``(r, g, b)``.
        ns: The rollout's times [ns] (:func:`time_ns`).
        index: The full time column of ``ns``.
    """

    rec: rr.RecordingStream
    base: str
    name: str
    rollout: Rollout
    color: tuple[int, ...]
    ns: np.ndarray
    index: rr.TimeColumn

    def times(self, steps: np.ndarray) -> rr.TimeColumn:
        """The time column of the samples ``steps`` (indices or a mask)."""
        return rr.TimeColumn(TIMELINE, duration=self.ns[steps].astype("timedelta64[ns]"))


def _log_meta(tree: _Subtree) -> None:
    """``<base>/meta``: the rollout's meta as a static JSON text document."""
    meta = json.dumps(tree.rollout.meta, indent=2, sort_keys=True, default=str)
    tree.rec.log(f"{tree.base}/meta", rr.TextDocument(meta, media_type="text/plain"), static=True)


def _log_angle_velocity(tree: _Subtree, j: int) -> None:
    """``<joint>/angle`` and ``<joint>/velocity``: desired and actual, one column each."""
    ro, color = tree.rollout, tree.color
    faint = (*color, 140)
    path = f"{tree.base}/{JOINTS[j]}"
    for signal, desired, actual in (("angle", ro.q_des, ro.q), ("velocity", ro.v_des, ro.v)):
        labels = [f"{tree.name} {s}" for s in PAIR_SERIES]
        _style(tree.rec, f"{path}/{signal}", labels, [faint, color], [1.5, 2.5])
        values = np.stack([desired[:, j], actual[:, j]], 1)
        _scalars(tree.rec, f"{path}/{signal}", tree.index, values)


def _log_torque(tree: _Subtree, j: int) -> None:
    """``<joint>/torque``: command, applied, wearer and disturbance torques."""
    path = f"{tree.base}/{JOINTS[j]}/torque"
    shades = [tuple(int(c + (255 - c) * 0.22 * k) for c in tree.color) for k in range(4)]
    labels = [f"{tree.name} {s}" for s in TORQUE_SERIES]
    _style(tree.rec, path, labels, shades, [2.0, 2.0, 1.2, 1.2])
    torques = np.stack([getattr(tree.rollout, key)[:, j] for key in _TORQUE_KEYS], axis=1)
    _scalars(tree.rec, path, tree.index, torques)


def _log_finite(tree: _Subtree, j: int, entity: str, symbol: str, values: np.ndarray) -> None:
    """``<joint>/<entity>``: joint ``j``'s column of ``values`` at its finite samples (no series
    when none is finite)."""
    column = np.asarray(values, dtype=np.float64)[:, j]
    finite = np.isfinite(column)
    if not finite.any():
        return
    path = f"{tree.base}/{JOINTS[j]}/{entity}"
    _style(tree.rec, path, [f"{tree.name} {JOINTS[j]} {symbol}"], [tree.color], [2.0])
    _scalars(tree.rec, path, tree.times(finite), column[finite])


def _log_scale(tree: _Subtree, j: int) -> None:
    """``<joint>/scale``: the adapter scale (none for a plain controller) and ``<joint>/residual``:
    the residual adapter's added torque (a rollout's ``residual`` extra,
    ``controllers.adapter.AdapterConfig.residual``; none for others), at their finite samples."""
    _log_finite(tree, j, "scale", "a", tree.rollout.scale)
    residual = tree.rollout.extras.get("residual")
    if residual is not None:
        _log_finite(tree, j, "residual", "r", residual)


def _log_limit_markers(tree: _Subtree, j: int, limited: np.ndarray) -> None:
    """``angle/rom_exit``, ``velocity/clip``, ``torque/limited``: markers where a limit acted."""
    ro = tree.rollout
    events: tuple[tuple[str, str, np.ndarray, np.ndarray, _Marker], ...] = (
        ("angle/rom_exit", "ROM exit", ro.q, ro.rom_exit, "Cross"),
        ("velocity/clip", "velocity clip", ro.v, ro.velocity_clip[:, j], "Diamond"),
        ("torque/limited", "torque limited", ro.tau_applied, limited[:, j], "Circle"),
    )
    path = f"{tree.base}/{JOINTS[j]}"
    for suffix, label, values, mask, marker in events:
        _markers(
            tree.rec,
            f"{path}/{suffix}",
            f"{tree.name} {label}",
            tree.ns,
            values[:, j],
            mask,
            marker,
        )


def _log_joints(tree: _Subtree) -> None:
    """``<base>/<joint>/...`` for hip and knee (see the module docstring)."""
    ro = tree.rollout
    limited = ~np.isclose(ro.tau_applied, ro.tau_cmd, rtol=0.0, atol=1e-9)
    for j in range(len(JOINTS)):
        _log_angle_velocity(tree, j)
        _log_torque(tree, j)
        _log_scale(tree, j)
        _log_limit_markers(tree, j, limited)


def _log_tracking(tree: _Subtree) -> None:
    """``<base>/error`` (hip, knee) and ``<base>/reward``."""
    rec, base, name, color = tree.rec, tree.base, tree.name, tree.color
    light = tuple(int(c + (255 - c) * 0.45) for c in color)
    _style(rec, f"{base}/error", [f"{name} {j}" for j in JOINTS], [color, light], [2.0, 2.0])
    _scalars(rec, f"{base}/error", tree.index, tree.rollout.error)
    _style(rec, f"{base}/reward", [f"{name} reward"], [color], [2.0])
    _scalars(rec, f"{base}/reward", tree.index, tree.rollout.reward)


def _log_legs(
    tree: _Subtree, kin: RerunLeg, offset: list[float], desired_leg: bool, leg_rate: float | None
) -> None:
    """``<base>/leg/...`` at ``q`` and ``<base>/leg_desired/...`` at ``q_des``, posed at
    ``leg_rate``."""
    ro = tree.rollout
    legs = (("leg", ro.q, tree.color), ("leg_desired", ro.q_des, (200, 200, 200, 90)))
    steps = leg_steps(ro, leg_rate)
    leg_index = tree.times(steps)
    for part, q, tint in legs[: 2 if desired_leg else 1]:
        path = f"{tree.base}/{part}"
        kin.log_geometry(tree.rec, path, tint, rr.Transform3D(translation=offset))
        kin.send(tree.rec, path, leg_index, q[steps])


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
        ns = time_ns(ro)
        index = rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))
        color = _PALETTE[i % len(_PALETTE)]
        tree = _Subtree(rec, f"{ROOT}/{name}", name, ro, color, ns, index)
        _log_meta(tree)
        _log_joints(tree)
        _log_tracking(tree)
        _log_events(rec, f"{tree.base}/events", ro, ns)
        _log_legs(tree, kins[name], [LEG_SPACING * i, 0.0, 0.0], desired_leg, leg_rate)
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
    extra: Callable[[rr.RecordingStream], object] | None = None,
    gait_views: Sequence[str] = (),
    smoothness_views: bool = False,
) -> Path:
    """Write rollouts to one ``.rrd`` file, with the default blueprint (:func:`build_blueprint`).

    The recording is built in memory, then written to a unique temporary file beside ``path`` and
    renamed (:func:`exo_pin.io.atomic_write_bytes`), so a failure, a full disk or a kill leaves
    no partial recording (and the previous file, if any). See :func:`log_rollouts` for the
    arguments and the module docstring for the entity layout. ``extra`` (if given) logs more
    into the same stream before it is closed; ``gait_views`` (episode names under ``/gait``) adds
    the gait tabs to the blueprint (:func:`build_blueprint`), ``smoothness_views`` the torque
    smoothness tabs (:mod:`exo_pin.record.rerun_smoothness`).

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
        blueprint = build_blueprint(list(names), gait=gait_views, smoothness=smoothness_views)
        rec.send_blueprint(blueprint, make_active=False, make_default=True)
        log_rollouts(
            rec, names, model=model, urdf_text=urdf_text, desired_leg=desired_leg, leg_rate=leg_rate
        )
        if extra is not None:
            extra(rec)
        rec.flush()
        data = memory.drain_as_bytes()
    finally:
        rec.disconnect()
    atomic_write_bytes(path, data)
    return path
