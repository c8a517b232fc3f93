"""Evaluate controllers on the same subjects, references and seeds; the ``exo evaluate`` engine.

Every controller runs in one loop (:func:`run_episode`): ``env.reset(seed)``,
``controller.reset(env)``, then ``env.step(controller(obs, info))`` until the episode ends. An
episode's subject, reference noise and disturbances depend only on its env seed, so controllers
evaluated with the same seeds meet exactly the same episodes.

Seed ranges (disjoint, so evaluation subjects are never seen in training):

| use | env seeds |
|---|---|
| training, run seed ``s`` (< 1000), episode ``n`` | ``s * 10**6 + n`` |
| validation during training, episode ``i`` | ``10**9 + i`` |
| evaluation (``exo evaluate --seed s``), episode ``i`` | ``2 * 10**9 + s * 10**4 + i`` |

Metrics (:func:`metrics_from_rollouts`) are pooled over all control steps of all episodes of a
controller and are recomputable from its rollouts alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.interaction import CUFF_SIGNALS, person_metrics
from controllers.registry import make_controller
from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION, JOINTS
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.model.leg import JOINT_NAMES
from exo_pin.record.rollout import Rollout
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.scenarios import DEFAULT_SCENARIO, get_scenario
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig

#: Joint keys of the metrics.
TRAIN_SEED_STRIDE = 1_000_000
VALIDATION_SEED_BASE = 1_000_000_000
EVALUATION_SEED_BASE = 2_000_000_000
EVALUATION_SEED_STRIDE = 10_000


def training_seed(run_seed: int, episode: int) -> int:
    """Env seed of training episode ``episode`` of the run seeded ``run_seed``."""
    if not 0 <= run_seed < 1000 or not 0 <= episode < TRAIN_SEED_STRIDE:
        raise ParameterError(
            f"run_seed={run_seed!r} must be in [0, 1000) and episode={episode!r} in "
            f"[0, {TRAIN_SEED_STRIDE}) (training seeds stay below the validation range)"
        )
    return run_seed * TRAIN_SEED_STRIDE + episode


def validation_seed(episode: int) -> int:
    """Env seed of validation episode ``episode`` (used during training)."""
    return VALIDATION_SEED_BASE + int(episode)


def evaluation_seed(seed: int, episode: int) -> int:
    """Env seed of evaluation episode ``episode`` for ``exo evaluate --seed seed``."""
    if seed < 0 or not 0 <= episode < EVALUATION_SEED_STRIDE:
        raise ParameterError(
            f"seed={seed!r} must be >= 0 and episode={episode!r} in [0, {EVALUATION_SEED_STRIDE})"
        )
    return EVALUATION_SEED_BASE + seed * EVALUATION_SEED_STRIDE + episode


# --- running --------------------------------------------------------------------------------------
def run_episode(
    env: ExoLeaderFollowerEnv,
    controller: Controller,
    seed: int,
    subject: Any = None,
) -> Rollout:
    """One episode of ``controller`` on ``env`` from ``env.reset(seed=seed)``, recorded.

    Row ``k`` of the rollout is control step ``k``: the true state at its start (``q``, ``v``,
    ``a``), the desired sample ``q_des[k]``, the torques of the step and its reward.
    """
    options = {"subject": subject} if subject is not None else None
    obs, info = env.reset(seed=seed, options=options)
    controller.reset(env)
    n = env.config.max_episode_steps
    keys2 = ("q_des", "v_des", "q", "v", "a", "tau_cmd", "tau_applied", "tau_human", "tau_dist")
    rec = {k: np.zeros((n, 2)) for k in keys2}
    scale = np.full((n, 2), np.nan)
    reward = np.zeros(n)
    clip = np.zeros((n, 2), dtype=bool)
    rom = np.zeros(n, dtype=bool)
    steps = n
    ended_early = False
    extras = {key: np.zeros((n, *np.shape(info[key]))) for key in CUFF_SIGNALS if key in info}
    residual = np.full((n, 2), np.nan)  # the residual adapter's added torque [N m]
    for k in range(n):
        rec["q_des"][k], rec["v_des"][k] = info["q_des"], info["v_des"]
        rec["q"][k], rec["v"][k], rec["a"][k] = info["q"], info["v"], info["a"]
        torque = controller(obs, info)
        if controller.last_scale is not None:
            scale[k] = controller.last_scale
        added = getattr(controller, "last_residual", None)
        if added is not None:
            residual[k] = added
        obs, r, terminated, truncated, info = env.step(torque)
        for key in ("tau_cmd", "tau_applied", "tau_human", "tau_dist"):
            rec[key][k] = info[key]
        reward[k], clip[k], rom[k] = r, info["velocity_clip"], info["rom_exit"]
        for key, arr in extras.items():
            arr[k] = info[key]
        if terminated or truncated:
            steps = k + 1
            ended_early = bool(terminated)
            break
    s = slice(0, steps)
    guard = getattr(controller, "guard_events", None)  # controllers.guard.GuardedController
    extra_meta = {} if guard is None else {"guard_events": guard}
    rollout = Rollout(
        time=np.arange(steps) * env.config.control_dt,
        **{k: v[s] for k, v in rec.items()},
        scale=scale[s],
        reward=reward[s],
        velocity_clip=clip[s],
        rom_exit=rom[s],
        meta={
            "controller": controller.name,
            "subject": env.episode.model.parameters.name,
            "control_dt": env.config.control_dt,
            "seed": int(seed),
            "planned_steps": int(n),
            "terminated": ended_early,
            "subject_parameters": {
                k: v for k, v in env.episode.model.parameters.as_dict().items() if k != "name"
            },
            **extra_meta,
        },
    )
    rollout.extras.update({key: arr[s] for key, arr in extras.items()})
    if np.isfinite(residual[s]).any():
        rollout.extras["residual"] = residual[s]
    return rollout


def _pair(values: np.ndarray) -> dict[str, float]:
    return {j: float(values[i]) for i, j in enumerate(JOINTS)}


#: Why an episode that ended before its last step failed (the env's only termination).
ROM_EXIT_REASON = "left the range of motion"


def episode_failure(rollout: Rollout, index: int) -> dict[str, Any] | None:
    """How episode ``index`` failed, or ``None`` when it ran to its planned end.

    An episode fails when the environment terminated it (it left the range of motion) or it holds
    fewer steps than planned (``meta["planned_steps"]``, written by :func:`run_episode`).

    Returns:
        ``{"episode", "seed", "step", "time_s", "reason"}``: ``step`` is the number of control
        steps run, the last being the one in which the episode ended, and ``time_s`` the time at
        its end [s] (``step * control_dt``).
    """
    planned = rollout.meta.get("planned_steps")
    short = planned is not None and len(rollout) < int(planned)
    if not (rollout.meta.get("terminated") or rollout.rom_exit.any() or short):
        return None
    dt = _dt(rollout)
    reason = ROM_EXIT_REASON if rollout.rom_exit.any() else "ended before its planned steps"
    return {
        "episode": index,
        "seed": rollout.meta.get("seed"),
        "step": len(rollout),
        "time_s": round(len(rollout) * dt, 6),
        "reason": reason,
    }


#: Metrics pooled over the steps of the completed episodes.
_POOLED = ("rmse_deg", "max_abs_err_deg", "torque_rms_nm", "saturation_fraction")


def _pooled(rollouts: Sequence[Rollout]) -> dict[str, Any]:
    if not rollouts:
        return {key: None for key in _POOLED}
    err = np.concatenate([r.error for r in rollouts])
    tau = np.concatenate([r.tau_applied for r in rollouts])
    cmd = np.concatenate([r.tau_cmd for r in rollouts])
    return {
        "rmse_deg": _pair(np.degrees(np.sqrt(np.mean(err**2, axis=0)))),
        "max_abs_err_deg": _pair(np.degrees(np.max(np.abs(err), axis=0))),
        "torque_rms_nm": _pair(np.sqrt(np.mean(tau**2, axis=0))),
        "saturation_fraction": _pair(np.mean(tau != cmd, axis=0)),
    }


#: Smoothness metrics pooled over the completed episodes (:mod:`controllers.smoothness`).
SMOOTHNESS_KEYS = (
    "torque_sign_flip_rate",
    "torque_rate_rms_nm_s",
    "torque_hf_fraction",
    "chatter_events",
    "peak_interaction_power_w",
)


def _dt(rollout: Rollout) -> float:
    return float(rollout.meta.get("control_dt", rollout.time[1] - rollout.time[0]))


def smoothness_of(rollouts: Sequence[Rollout]) -> dict[str, Any]:
    """The smoothness metrics of :data:`SMOOTHNESS_KEYS` pooled over ``rollouts`` (each
    ``{"hip", "knee"}``; ``None`` when no rollout holds two steps)."""
    from controllers.smoothness import pooled_smoothness_metrics

    usable = [r for r in rollouts if len(r) >= 2]
    pooled: dict[str, Any] = dict.fromkeys(SMOOTHNESS_KEYS)
    if usable:
        dt = _dt(usable[0])
        pooled = pooled_smoothness_metrics(
            [r.tau_applied for r in usable], [r.v for r in usable], dt=dt
        )
    return pooled


def episode_smoothness(rollouts: Sequence[Rollout]) -> list[dict[str, Any] | None]:
    """:func:`controllers.smoothness.smoothness_metrics` of each episode (``None`` if < 2 steps)."""
    from controllers.smoothness import smoothness_metrics

    return [
        smoothness_metrics(r.tau_applied, r.v, dt=_dt(r)) if len(r) >= 2 else None for r in rollouts
    ]


def metrics_from_rollouts(rollouts: Sequence[Rollout]) -> dict[str, Any]:
    """Tracking and effort metrics of one controller's episodes (pooled over all steps).

    An episode that ended early (:func:`episode_failure`) is a failure: the controller's
    ``status`` is ``"failed"``, its ``rmse_deg`` (the ranking figure) is ``None``, and the
    pooled metrics cover the completed episodes only; the failed episodes are listed, never
    averaged in.

    Returns:
        ``status`` (``"ok"`` or ``"failed"``), ``failed_episodes`` (list of
        :func:`episode_failure` records), ``completed_episodes``; ``rmse_deg`` (``None`` when
        failed), ``rmse_completed_deg`` (the completed episodes' RMSE, never a ranking figure),
        ``max_abs_err_deg``, ``torque_rms_nm``, ``saturation_fraction`` (steps whose command
        exceeded the torque limit, i.e. ``tau_applied != tau_cmd``), each ``{"hip", "knee"}`` over
        the completed episodes (``None`` when none completed); ``rom_violations`` (episodes ended
        by leaving the range of motion), ``velocity_clips`` (joint-steps with the velocity limit
        hit), ``episodes``, ``steps``, ``return_mean`` (mean episode return, all episodes),
        ``episode_rmse_deg`` (per episode, ``None`` for a failed one); the torque smoothness
        metrics of :data:`SMOOTHNESS_KEYS` pooled over the completed episodes
        (:func:`controllers.smoothness.pooled_smoothness_metrics`), ``episode_smoothness`` (per
        episode, failed ones included), and ``guard_events`` (per episode, only for a guarded
        controller, :mod:`controllers.guard`).
    """
    if not rollouts:
        raise ParameterError("rollouts is empty; expected at least one episode")
    failures = [episode_failure(r, i) for i, r in enumerate(rollouts)]
    failed = [f for f in failures if f is not None]
    completed = [r for r, f in zip(rollouts, failures, strict=True) if f is None]
    pooled = _pooled(completed)
    person = person_metrics(rollouts, completed, failed)  # {} for the rigid wearer
    guard = [r.meta["guard_events"] for r in rollouts if "guard_events" in r.meta]
    extra = {"guard_events": guard} if guard else {}
    return {
        "status": "failed" if failed else "ok",
        "failed_episodes": failed,
        "completed_episodes": len(completed),
        **pooled,
        "rmse_deg": None if failed else pooled["rmse_deg"],
        "rmse_completed_deg": pooled["rmse_deg"],
        "rom_violations": int(sum(bool(r.rom_exit.any()) for r in rollouts)),
        "velocity_clips": int(sum(int(r.velocity_clip.sum()) for r in rollouts)),
        "episodes": len(rollouts),
        "steps": int(sum(len(r) for r in rollouts)),
        "return_mean": float(np.mean([r.reward.sum() for r in rollouts])),
        "episode_rmse_deg": [
            None if f is not None else _pair(r.rmse_deg())
            for r, f in zip(rollouts, failures, strict=True)
        ],
        **person,
        **smoothness_of(completed),
        "episode_smoothness": episode_smoothness(rollouts),
        **extra,
    }


def walk_metrics(rollout: Rollout, reference: Any, joints: str = "human") -> dict[str, Any]:
    """Gait metrics (:func:`exo_pin.gait.metrics.gait_metrics`) of a rollout on a walk.

    With the cuffed wearer they follow the person (``joints="human"``, the default) or the
    exoskeleton's encoders (``"exo"``); for the rigid wearer both are the one leg's.
    """
    from exo_pin.gait.leader import leader_motion
    from exo_pin.gait.metrics import gait_metrics

    template = leader_motion("gait", 1.0, 6)(np.arange(512) / 512.0)
    q = rollout.extras.get("q_human", rollout.q) if joints == "human" else rollout.q
    metrics = gait_metrics(
        rollout.time, q, rollout.q_des, reference.walk, template,
        phase_log=reference.phase_log,
    )  # fmt: skip
    held = int(np.count_nonzero(reference.imu_held))  # IMU samples repeated over gaps
    return {**metrics, "ground_truth": reference.walk.truth, "leader_samples_held": held}


def pool_walk_metrics(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Pool per-episode gait metrics: phase errors over all events, others averaged."""
    n = sum(e["phase_error_pct"]["events"] for e in episodes)
    sq = sum(e["phase_error_pct"]["rms"] ** 2 * e["phase_error_pct"]["events"] for e in episodes
             if e["phase_error_pct"]["events"])  # fmt: skip
    maxes = [e["phase_error_pct"]["max"] for e in episodes if e["phase_error_pct"]["events"]]
    return {
        "phase_error_pct": {
            "rms": float(np.sqrt(sq / n)) if n else float("nan"),
            "max": float(max(maxes)) if maxes else float("nan"),
            "events": int(n),
        },
        "symmetry_error_deg": {
            j: float(np.nanmean([e["symmetry_error_deg"][j] for e in episodes])) for j in JOINTS
        },
        "rmse_by_phase_deg": {
            j: np.nanmean([e["rmse_by_phase_deg"][j] for e in episodes], axis=0).tolist()
            for j in JOINTS
        },
        "stop_detection_strides": [x for e in episodes for x in e["stop_detection_strides"]],
        "ground_truth": episodes[0].get("ground_truth", ""),
        "leader_samples_held": int(sum(e.get("leader_samples_held", 0) for e in episodes)),
        "episodes": episodes,
    }


def evaluate_controller(
    controller: Controller,
    config: EnvConfig,
    seeds: Sequence[int],
    subject: Any = None,
) -> dict[str, Any]:
    """Metrics (:func:`metrics_from_rollouts`), ``"rollouts"``, the subjects' ``"models"`` and
    the episodes' ``"references"``; on walks also ``"walking"`` (:func:`pool_walk_metrics`)."""
    env = ExoLeaderFollowerEnv(config)
    rollouts, models, walking, references = [], [], [], []
    walking_exo = []
    for s in seeds:
        rollouts.append(run_episode(env, controller, s, subject))
        models.append(env.episode.model)
        ref = env.episode.reference
        references.append(ref)
        if ref.walk is not None:
            walking.append(walk_metrics(rollouts[-1], ref))
            if "q_human" in rollouts[-1].extras:
                walking_exo.append(walk_metrics(rollouts[-1], ref, joints="exo"))
    extra = {"walking": pool_walk_metrics(walking)} if walking else {}
    if walking_exo:
        extra["walking_exo_encoders"] = pool_walk_metrics(walking_exo)
    return {
        **metrics_from_rollouts(rollouts),
        **extra,
        "rollouts": rollouts,
        "models": models,
        "references": references,
    }


def validation_metrics(
    controller: Controller, config: EnvConfig, episodes: int
) -> dict[str, float]:
    """Tracking on the first ``episodes`` validation episodes (:func:`validation_seed`).

    Returns ``rmse_hip_deg``, ``rmse_knee_deg``, ``rmse_sum_deg`` [deg], ``return_mean`` and
    ``rom_violations``: what the trainers record for model selection and learning curves. The
    RMSE here is pooled over every recorded step, a terminated episode's steps included (a
    learning curve needs a number at every validation); it is not a ranking figure when
    ``rom_violations > 0``, and the trainers never select such a validation as their best.
    """
    seeds = [validation_seed(i) for i in range(episodes)]
    result = evaluate_controller(controller, config, seeds)
    err = np.concatenate([r.error for r in result["rollouts"]])
    hip, knee = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    return {
        "rmse_hip_deg": float(hip),
        "rmse_knee_deg": float(knee),
        "rmse_sum_deg": float(hip + knee),
        "return_mean": result["return_mean"],
        "rom_violations": result["rom_violations"],
    }


def evaluation_config(
    reference: str = "gait",
    *,
    subject_file: str | Path | None = None,
    clean: bool = False,
    human: HumanConfig | None = None,
    disturbance: DisturbanceConfig | None = None,
    episode_duration: float = EPISODE_DURATION,
    cycle_duration: float = CYCLE_DURATION,
    subjects: SubjectDistribution | None = None,
    feasibility: str | None = None,
    delay: str = "fixed",
    columns: tuple[str, str] = ("hip_flexion_r", "knee_angle_r"),
    knee_sign: float = 1.0,
    side: str = "L",
    encoder_bits: int | None = None,
    wearer_scenario: str = DEFAULT_SCENARIO,
    cuffs: CuffConfig | None = None,
    cuff_sensor: bool = False,
) -> EnvConfig:
    """The env configuration of an evaluation (default scenario unless ``clean``).

    With ``subject_file`` every episode uses that subject (parameters file or URDF); otherwise
    subjects are drawn from ``subjects`` (default :class:`SubjectDistribution`).
    ``feasibility`` is the reference's feasibility map (:class:`ReferenceConfig`); default
    ``"fit"`` for ``"eq8"`` (the paper's hip lies wholly outside the range of motion, only a
    whole-range rescale makes it feasible) and ``"affine"`` otherwise. ``wearer_scenario`` names
    the wearer (:mod:`exo_pin.sim.scenarios`); one other than ``"oracle"`` sets it whole, so it
    is refused together with ``clean`` or ``human``. ``encoder_bits`` (default ``None``: exact
    angles) quantises the measured angles to ``2**encoder_bits`` counts a turn.
    """
    scenario = get_scenario(wearer_scenario)
    base = EnvConfig.clean() if clean else EnvConfig()
    if wearer_scenario != DEFAULT_SCENARIO:
        if clean or human is not None:
            what = "clean=True" if clean else "a human configuration"
            raise ParameterError(
                f"wearer scenario {wearer_scenario!r} sets the wearer; it cannot be combined "
                f"with {what} (--clean / --residual)"
            )
        base = scenario.apply(base)
    if feasibility is None:
        feasibility = "fit" if str(reference) == "eq8" else "affine"
    changes: dict[str, Any] = {
        "reference": ReferenceConfig(
            source=str(reference),
            cycle_duration=cycle_duration,
            feasibility=feasibility,
            delay=delay,
            columns=columns,
            knee_sign=knee_sign,
            side=side,
        ),
        "episode_duration": episode_duration,
    }
    if encoder_bits is not None:
        if isinstance(encoder_bits, bool) or not isinstance(encoder_bits, int) or encoder_bits < 1:
            raise ParameterError(f"encoder_bits={encoder_bits!r} must be an integer >= 1")
        changes["encoder_resolution"] = 2**encoder_bits
    if cuffs is not None:  # the cuffed wearer (docs/cuffs.md); None keeps the rigid one
        changes["cuffs"] = cuffs
        changes["cuff_sensor"] = cuff_sensor
    if human is not None:
        changes["human"] = human
    if disturbance is not None:
        changes["disturbance"] = disturbance
    if subject_file is not None:
        path = Path(subject_file)
        if not path.is_file():
            raise ParameterError(f"subject file {str(path)!r} does not exist")
        changes["subject"] = path
        changes["subjects"] = None
    else:
        changes["subjects"] = subjects if subjects is not None else SubjectDistribution()
    return replace(base, **changes)


def evaluate(
    controller_specs: Sequence[str | Controller],
    *,
    reference: str = "gait",
    subject_file: str | Path | None = None,
    n_subjects: int = 5,
    seed: int = 0,
    clean: bool = False,
    human: HumanConfig | None = None,
    disturbance: DisturbanceConfig | None = None,
    episode_duration: float = EPISODE_DURATION,
    cycle_duration: float = CYCLE_DURATION,
    feasibility: str | None = None,
    delay: str = "fixed",
    columns: tuple[str, str] = ("hip_flexion_r", "knee_angle_r"),
    knee_sign: float = 1.0,
    side: str = "L",
    latency: float = 0.0,
    encoder_bits: int | None = None,
    wearer_scenario: str = DEFAULT_SCENARIO,
    cuffs: CuffConfig | None = None,
    cuff_sensor: bool = False,
) -> dict[str, Any]:
    """Run every controller on the same ``n_subjects`` episodes (same seeds, same subjects).

    Returns:
        ``{"config": {...}, "seeds": [...], "status": "ok" | "failed", "failed_controllers":
        [names], "controllers": {name: metrics}, "rollouts": {name: [Rollout, ...]}, "models":
        [ExoLegModel per episode], "references": [ReferenceTrajectory per episode]}``; metrics
        as :func:`metrics_from_rollouts` (plus ``"walking"`` on walks and recordings).
        ``status`` is ``"failed"`` when any controller has an episode that ended early.
        ``latency`` [s] (rounded up to control steps; default 0) feeds every controller the
        measured state that much late (:class:`controllers.delayed.Delayed`, a device's bus
        latency); ``encoder_bits`` as :func:`evaluation_config`.
    """
    if isinstance(n_subjects, bool) or not isinstance(n_subjects, int) or n_subjects < 1:
        raise ParameterError(f"n_subjects={n_subjects!r} must be an integer >= 1")
    controllers = [make_controller(c) if isinstance(c, str) else c for c in controller_specs]
    if not controllers:
        raise ParameterError("no controllers given; expected e.g. ['pd', 'ct', 'td3']")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise ParameterError(f"controller names {names} are not unique")
    config = evaluation_config(
        reference,
        subject_file=subject_file,
        clean=clean,
        human=human,
        disturbance=disturbance,
        episode_duration=episode_duration,
        cycle_duration=cycle_duration,
        feasibility=feasibility,
        delay=delay,
        columns=columns,
        knee_sign=knee_sign,
        side=side,
        encoder_bits=encoder_bits,
        wearer_scenario=wearer_scenario,
        cuffs=cuffs,
        cuff_sensor=cuff_sensor,
    )
    if latency != 0.0:
        controllers = with_latency(controllers, latency, config.control_dt)
    seeds = [evaluation_seed(seed, i) for i in range(n_subjects)]
    results: dict[str, Any] = {}
    rollouts: dict[str, list[Rollout]] = {}
    models: list[Any] = []
    references: list[Any] = []
    for controller in controllers:
        res = evaluate_controller(controller, config, seeds)
        rollouts[controller.name] = res.pop("rollouts")
        models = res.pop("models")
        references = res.pop("references")
        results[controller.name] = res
    first = next(iter(rollouts.values()))
    failed = [name for name, m in results.items() if m["status"] == "failed"]
    return {
        "config": {
            "reference": str(reference),
            "cycle_duration_s": cycle_duration,
            "feasibility": config.reference.feasibility,
            "delay": delay,
            "episode_duration_s": episode_duration,
            "subject_file": None if subject_file is None else str(subject_file),
            "subjects": [r.meta["subject"] for r in first],
            "scenario": "clean" if clean else "default",
            "human": _describe(config.human),
            "wearer_scenario": wearer_scenario,
            "person": None if config.person is None else _plain(asdict(config.person)),
            "disturbance": _describe(config.disturbance),
            **(
                {}
                if cuffs is None
                else {"wearer": "cuffs", "cuffs": _describe(cuffs), "cuff_sensor": cuff_sensor}
            ),  # fmt: skip
            "seed": seed,
            "joints": list(JOINT_NAMES),
            **({"latency_s": latency} if latency != 0.0 else {}),
            **({"encoder_bits": encoder_bits} if encoder_bits is not None else {}),
        },
        "seeds": seeds,
        "status": "failed" if failed else "ok",
        "failed_controllers": failed,
        "controllers": results,
        "rollouts": rollouts,
        "models": models,
        "references": references,
    }


def with_latency(
    controllers: Sequence[Controller], latency: float, control_dt: float
) -> list[Controller]:
    """Each controller fed the measured state ``latency`` [s] late (rounded up to steps)."""
    from controllers.delayed import Delayed

    if not (math.isfinite(latency) and latency >= 0.0):
        raise ParameterError(f"latency={latency!r} s must be finite and >= 0")
    steps = math.ceil(latency / control_dt - 1e-9)
    return [Delayed(c, steps) for c in controllers]


def _plain(value: Any) -> Any:
    """Nested dicts and tuples as JSON-ready values (an infinite threshold as ``"inf"``)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _describe(obj: Any) -> dict[str, Any]:
    from dataclasses import asdict

    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(obj).items()}
