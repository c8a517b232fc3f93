"""The benchmark suite's pieces that tests check: derived gait, condition bound, grid, targets.

* :func:`derived_crouch_cycle`: the ``crouch`` gait shape, synthetic (gravity-dominated).
* :func:`derived_slow_cycle`: the ``slow_stance`` gait shape (:data:`controllers.suite.
  DERIVED_GAITS`), derived from the bundled cycle, not measured (``docs/suite.md``).
* :func:`condition_bound`: the certified stability bound of a condition's episodes
  (:func:`controllers.stability.stability_bound` on each episode's wearer, in the simulator's
  loop, 20 % margin; the smallest).
* :func:`constant_grid`: the per-joint constant scales ``const:a/b`` tried on a condition, every
  value at most the bound (the oracle baseline "best constant scale").
* :func:`target_checks`: issue 16's targets for one controller against PD and computed torque.
  Its smoothness part, :func:`pd_like_smoothness`, is also ``tools.bench_floor``'s MPC target.
* :func:`check_split`: the split is a partition and its held-out wearers lie outside the
  training ranges.
* :func:`person_summary`, :func:`person_table`: the cuffed wearer's figures of a result and the
  report's table of them (human joints, encoders, cuff forces).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from controllers.suite import (
    DERIVED_GAITS,
    SPLITS,
    TRAINING_BODY_MASS,
    TRAINING_HEIGHT,
    Condition,
    condition,
    condition_names,
)
from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError

#: Stance share of the bundled cycle (heel strike at its first row), as assumed: about 60 % at a
#: normal speed (Perry and Burnfield, Gait Analysis, 2nd ed., 2010).
BUNDLED_STANCE = 0.60
#: Stance share of the derived slow-walk shape (stance grows as walking slows).
SLOW_STANCE = 0.65
#: Stride of the derived shape [s] (0.86 m/s by exo_pin.gait.walks.speed_of).
SLOW_STRIDE = 1.3
#: Samples of the derived cycle (a closing row is added).
SLOW_ROWS = 260
#: Scales tried per joint (then only those at most the bound, and the bound itself).
GRID_VALUES = (0.5, 1.0, 1.25, 1.5, 2.0, 3.0)
#: Model-error margin of the condition's bound.
BOUND_MARGIN = 0.2


def derived_slow_cycle() -> tuple[np.ndarray, np.ndarray]:
    """The ``slow_stance`` cycle: time [s] (``SLOW_ROWS + 1``) and (hip, knee) angles [rad].

    The bundled cycle (:func:`exo_pin.gait.leader.leader_motion`, ``"gait"``) is read at the
    warped phase ``p(u) = u + c sin(2 pi u)``, ``c`` chosen so ``p(SLOW_STANCE) =
    BUNDLED_STANCE`` (a smooth, monotone warp: stance lasts 65 % of the cycle instead of 60 %),
    then each joint's excursion about its cycle mean is scaled by ``1 + k (v - 1.2 m/s)`` with
    the walks' slopes ``k`` (:data:`exo_pin.gait.walks.RANGE_SLOPE`) at the stride's speed
    ``v`` (:func:`exo_pin.gait.walks.speed_of`). The last row closes the loop.
    """
    from exo_pin.gait.leader import leader_motion
    from exo_pin.gait.walks import RANGE_SLOPE, REFERENCE_SPEED, speed_of

    c = (BUNDLED_STANCE - SLOW_STANCE) / math.sin(2.0 * math.pi * SLOW_STANCE)
    u = np.arange(SLOW_ROWS) / SLOW_ROWS
    phase = u + c * np.sin(2.0 * np.pi * u)
    base = leader_motion("gait", 1.0, None)
    angles = np.asarray(base(phase, 0), dtype=np.float64)
    mean = angles.mean(axis=0)
    speed = float(speed_of(SLOW_STRIDE))
    gain = 1.0 + np.asarray(RANGE_SLOPE) * (speed - REFERENCE_SPEED)
    angles = mean + (angles - mean) * gain
    time = np.arange(SLOW_ROWS + 1) * (SLOW_STRIDE / SLOW_ROWS)
    return time, np.vstack([angles, angles[:1]])


#: The crouch-like cycle: mean and amplitude of hip and knee flexion [deg], knee phase lag [rad].
CROUCH_HIP = (40.5, 23.5)
CROUCH_KNEE = (54.5, 17.5)
CROUCH_KNEE_LAG = 1.0
#: Its stride [s] and samples (a closing row is added).
CROUCH_STRIDE = 1.3
CROUCH_ROWS = 260


def derived_crouch_cycle() -> tuple[np.ndarray, np.ndarray]:
    """The ``crouch`` cycle: time [s] (``CROUCH_ROWS + 1``) and (hip, knee) angles [rad].

    **Synthetic, not measured**: ``hip = 40.5 + 23.5 cos(2 pi u)`` and ``knee = 54.5 + 17.5
    cos(2 pi u - 1)`` deg, ``u = t / 1.3 s``: a leg that never straightens (hip 17-64 deg, knee
    37-72 deg: the crouch-like ranges of issue 17), so gravity, not the swing's inertia,
    dominates the torque it needs. The last row closes the loop.
    """
    u = np.arange(CROUCH_ROWS + 1) / CROUCH_ROWS
    hip = CROUCH_HIP[0] + CROUCH_HIP[1] * np.cos(2.0 * np.pi * u)
    knee = CROUCH_KNEE[0] + CROUCH_KNEE[1] * np.cos(2.0 * np.pi * u - CROUCH_KNEE_LAG)
    return u * CROUCH_STRIDE, np.radians(np.column_stack([hip, knee]))


def _csv_text(time: np.ndarray, angles: np.ndarray) -> str:
    rows = ["time_s,hip_rad,knee_rad"]
    rows += [f"{t:.6f},{h:.9f},{k:.9f}" for t, (h, k) in zip(time, angles, strict=True)]
    return "\n".join(rows) + "\n"


def derived_slow_csv_text() -> str:
    """:func:`derived_slow_cycle` as a leader CSV (``time_s,hip_rad,knee_rad``)."""
    return _csv_text(*derived_slow_cycle())


def derived_crouch_csv_text() -> str:
    """:func:`derived_crouch_cycle` as a leader CSV (``time_s,hip_rad,knee_rad``)."""
    return _csv_text(*derived_crouch_cycle())


def write_derived_gaits() -> list[str]:
    """(Re)write the committed derived-gait CSVs; returns their paths."""
    from exo_pin.io import atomic_write_text

    written = []
    for name, text in (("slow_stance", derived_slow_csv_text), ("crouch", derived_crouch_csv_text)):
        path = DERIVED_GAITS[name]
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text())
        written.append(str(path))
    return written


def condition_bound(cond: Condition, seeds: list[int]) -> dict[str, Any]:
    """The certified bound of ``cond`` on the episodes ``seeds``: the smallest over their wearers
    of :func:`controllers.stability.stability_bound` in the simulator's loop (no delay, measured
    velocity, the paper's gains), with a 20 % margin for model error, each wearer's model as a
    device would have it after identification (the episode's leg; with cuffs the exoskeleton's
    chain, which the actuators drive). The grid that uses it knows the condition: an oracle
    baseline.

    Returns:
        ``per_joint`` and ``common`` (the smallest over the episodes), ``per_episode_common``,
        ``margin``, ``loop``.
    """
    from controllers.stability import LoopModel, driven_chain, stability_bound
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    env = ExoLeaderFollowerEnv(cond.env_config(0.1))
    loop = LoopModel.simulator(dt=env.config.control_dt)
    bounds = []
    for seed in seeds:
        env.reset(seed=seed)
        bounds.append(stability_bound(driven_chain(env), loop, BOUND_MARGIN))
    per_joint = np.min([b.per_joint for b in bounds], axis=0)
    return {
        "per_joint": dict(zip(JOINTS, (float(v) for v in per_joint), strict=True)),
        "common": float(min(b.common for b in bounds)),
        "per_episode_common": [round(b.common, 4) for b in bounds],
        "margin": BOUND_MARGIN,
        "loop": "simulator",
    }


def grid_values(bound: float) -> tuple[float, ...]:
    """Per-joint scales tried: :data:`GRID_VALUES` at most ``bound``, and ``bound`` (2 decimals,
    rounded down) when it is not already there."""
    if not (math.isfinite(bound) and bound > 0.0):
        raise ParameterError(f"bound={bound!r} must be a finite scale > 0")
    top = math.floor(bound * 100.0) / 100.0
    values = [v for v in GRID_VALUES if v <= top]
    if not values or top - values[-1] > 0.05:
        values.append(top)
    return tuple(values)


def constant_grid(bound: tuple[float, float]) -> list[str]:
    """``const:a/b`` specifications over the per-joint grid (:func:`grid_values`)."""
    hips, knees = grid_values(bound[0]), grid_values(bound[1])
    return [f"const:{a:g}/{b:g}" for a in hips for b in knees]


def _joint(metric: dict[str, Any] | None, j: str) -> float:
    return float("nan") if metric is None else float(metric[j])


def pd_like_smoothness(row: dict[str, Any], pd: dict[str, Any]) -> tuple[bool, bool]:
    """Issue 16's smoothness targets of ``row`` against PD's, on every joint: sign-flip rate
    ``<= 1.5 PD + 0.01`` and HF fraction ``<= 2 PD`` (a missing figure fails).

    Returns:
        ``(flip_rate_met, hf_fraction_met)``.
    """
    flips = all(
        _joint(row["torque_sign_flip_rate"], j)
        <= 1.5 * _joint(pd["torque_sign_flip_rate"], j) + 0.01
        for j in JOINTS
    )
    hf = all(
        _joint(row["torque_hf_fraction"], j) <= 2.0 * _joint(pd["torque_hf_fraction"], j)
        for j in JOINTS
    )
    return flips, hf


def _rmse_rule(
    row: dict[str, Any], pd: dict[str, Any], ct: dict[str, Any], of_pd: float, of_ct: float
) -> tuple[str, bool]:
    """The summed-RMSE target of ``row``: ``<= of_pd`` PD's where ct reaches that, else
    ``<= of_ct`` ct's (the rule's name, and whether the row meets it; a failed row does not)."""
    pd_sum, ct_sum = pd.get("rmse_sum_deg"), ct.get("rmse_sum_deg")
    row_sum = row.get("rmse_sum_deg") if row.get("rmse_deg") is not None else None
    if ct_sum is not None and pd_sum is not None and ct_sum <= of_pd * pd_sum:
        return f"sum <= {of_pd:g} PD", row_sum is not None and row_sum <= of_pd * pd_sum
    met = row_sum is not None and ct_sum is not None and row_sum <= of_ct * ct_sum
    return f"sum <= {of_ct:g} ct", met


def _smoothness_checks(row: dict[str, Any], pd: dict[str, Any]) -> dict[str, bool]:
    """Issue 16's torque rules of ``row`` against PD's: sign flips, HF fraction, no chatter."""
    flips, hf = pd_like_smoothness(row, pd)
    return {
        "flip_rate": bool(flips),
        "hf_fraction": bool(hf),
        "no_chatter": row.get("chatter_events") == 0,
    }


def target_checks(row: dict[str, Any], pd: dict[str, Any], ct: dict[str, Any]) -> dict[str, Any]:
    """Issue 16's per-condition targets of one controller's ``row`` against PD's and ct's.

    Each row is a controller's summary (``rmse_deg``, ``rmse_sum_deg``, ``torque_sign_flip_rate``,
    ``torque_hf_fraction``, ``chatter_events``, ``rom_violations``). A failed episode (``rmse_deg``
    ``None``) fails every RMSE check.

    Returns:
        ``{check: bool}`` and ``"all"``; ``"rmse_rule"`` names the RMSE target applied.
    """
    ok = row.get("rmse_deg") is not None
    not_worse = ok and all(row["rmse_deg"][j] <= pd["rmse_deg"][j] for j in JOINTS)
    rule, rmse = _rmse_rule(row, pd, ct, 0.7, 1.2)
    checks = {
        "no_joint_worse_than_pd": bool(not_worse),
        **_smoothness_checks(row, pd),
        "no_rom_exit": row["rom_violations"] == 0,
        "rmse_sum": bool(rmse),
    }
    return {**checks, "all": all(checks.values()), "rmse_rule": rule}


def model_aware_checks(
    row: dict[str, Any], pd: dict[str, Any], ct: dict[str, Any]
) -> dict[str, Any]:
    """Issue 17's per-condition targets of a model-aware controller's ``row`` (rows as
    :func:`target_checks` takes them): summed RMSE ``<= 0.5`` PD's where computed torque with
    the true model reaches that, else ``<= 1.1`` ct's; PD-like smoothness (issue 16's sign-flip
    and HF rules, :func:`pd_like_smoothness`) and no chatter. A failed episode fails.

    Returns:
        ``{check: bool}``, ``"all"`` and ``"rmse_rule"`` (the RMSE target applied).
    """
    rule, rmse = _rmse_rule(row, pd, ct, 0.5, 1.1)
    checks = {"rmse_sum": bool(rmse), **_smoothness_checks(row, pd)}
    return {**checks, "all": all(checks.values()), "rmse_rule": rule}


def check_split(splits: dict[str, tuple[str, ...]] = SPLITS) -> None:
    """Refuse a split that is not a partition of the registered suite conditions it names, or
    whose held-out wearers lie inside the training ranges (:data:`TRAINING_BODY_MASS`,
    :data:`TRAINING_HEIGHT`), or whose held-out gaits are in the training part.

    Raises:
        ParameterError: naming the offending condition.
    """
    seen: dict[str, str] = {}
    for part, names in splits.items():
        for name in names:
            condition(name)  # registered
            if name in seen:
                raise ParameterError(f"condition {name!r} is in both {seen[name]!r} and {part!r}")
            seen[name] = part
    train = [condition(n) for n in splits.get("train", ())]
    for name in splits.get("heldout_wearers", ()):
        c = condition(name)
        if c.body_mass is None or _in_training_ranges(c.body_mass, c.height):
            raise ParameterError(
                f"held-out wearer {name!r} ({c.body_mass} kg, {c.height} m) is not outside the "
                f"training ranges {TRAINING_BODY_MASS} kg x {TRAINING_HEIGHT} m"
            )
    for c in train:
        if c.body_mass is not None and not _in_training_ranges(c.body_mass, c.height):
            raise ParameterError(
                f"training condition {c.name!r} ({c.body_mass} kg, {c.height} m) lies outside "
                f"the training ranges {TRAINING_BODY_MASS} kg x {TRAINING_HEIGHT} m"
            )
    train_gaits = {_gait_of(c) for c in train}
    for name in splits.get("heldout_gaits", ()):
        if _gait_of(condition(name)) in train_gaits:
            raise ParameterError(f"held-out gait {name!r} is a training gait shape")


def _in_training_ranges(mass: float | None, height: float | None) -> bool:
    """Whether a fixed wearer's body mass [kg] and height [m] both lie in the training ranges
    (``False`` for a condition that draws its wearers, ``None``)."""
    if mass is None or height is None:
        return False
    return (
        TRAINING_BODY_MASS[0] <= mass <= TRAINING_BODY_MASS[1]
        and TRAINING_HEIGHT[0] <= height <= TRAINING_HEIGHT[1]
    )


def _gait_of(cond: Condition) -> str:
    """The gait shape of a condition (a walk is the bundled cycle time-warped: ``"gait"``)."""
    return "gait" if cond.reference.startswith("walk:") else cond.reference


def suite_names() -> tuple[str, ...]:
    """Every condition of the split, in split order."""
    return tuple(n for names in SPLITS.values() for n in names if n in condition_names())


def rounded(d: dict[str, float] | None, digits: int = 4) -> dict[str, float] | None:
    """``d``'s values rounded to ``digits`` (``None`` stays ``None``): the suite's figures."""
    return None if d is None else {k: round(float(v), digits) for k, v in d.items()}


def person_summary(res: dict[str, Any]) -> dict[str, Any]:
    """The cuffed wearer's figures of one evaluation result (``controllers.interaction``): what
    ``rmse_deg`` is measured on, the exoskeleton encoders' RMSE beside it and the cuffs' force
    RMS and peak; ``{}`` for the rigid wearer (or a run that produced no cuff figures)."""
    if "rmse_basis" not in res or res.get("interaction_force_rms_n") is None:
        return {}
    return {
        "rmse_basis": res["rmse_basis"],
        "exo_encoders_rmse_deg": rounded(res["exo_encoders"]["rmse_deg"], 4),
        "interaction_force_rms_n": rounded(res["interaction_force_rms_n"], 2),
        "interaction_force_peak_n": rounded(res["interaction_force_peak_n"], 2),
    }


def person_table(
    report: dict[str, Any], splits: dict[str, tuple[str, ...]], columns: Sequence[str]
) -> list[str]:
    """Markdown rows for the suite's cuffed conditions: per controller (in ``columns`` order) the
    human joints' summed RMSE and its ratio to PD's, the encoders' summed RMSE, and the cuff force
    RMS (thigh / shank) with the sum's ratio to PD's; ``[]`` when no condition has cuffs.

    Args:
        report: ``{"conditions": {name: {"controllers": {key: row}}}}``, each row with
            ``rmse_sum_deg``, ``rmse_vs_pd`` and :func:`person_summary`'s entries.
        splits: The suite's split (conditions in report order).
        columns: The controllers, in report order.
    """
    lines: list[str] = []
    for names in splits.values():
        for n in names:
            c = report["conditions"].get(n)
            if c is None or "interaction_force_rms_n" not in c["controllers"]["pd"]:
                continue
            rows = c["controllers"]
            pd_force = sum(rows["pd"]["interaction_force_rms_n"].values())
            if not lines:
                lines += [
                    "| condition | controller | human joints sum [deg] (x PD) | encoders sum "
                    "[deg] | cuff force RMS thigh / shank [N] (sum x PD) |",
                    "|---|---|---|---|---|",
                ]
            for k in columns:
                row = rows.get(k)
                if row is None or "interaction_force_rms_n" not in row:
                    continue
                force = row["interaction_force_rms_n"]
                exo = row["exo_encoders_rmse_deg"]
                human = row["rmse_sum_deg"]
                human_s = "failed" if human is None else f"{human:.2f} ({row['rmse_vs_pd']:.2f})"
                lines.append(
                    f"| {n} | {k} | {human_s} | {exo['hip'] + exo['knee']:.2f} | "
                    f"{force['thigh']:.1f} / {force['shank']:.1f} "
                    f"({sum(force.values()) / pd_force:.2f}) |"
                )
    return [*lines, ""] if lines else []
