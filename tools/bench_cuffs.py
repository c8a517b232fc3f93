"""Benchmark of the cuffed wearer: step cost against the rigid env, vector env throughput, and
transparency (cuff force RMS of ``transparent`` against PD's). Prints JSON.

Targets (issue 13): the single env's step with cuffs costs at most 2.5x the rigid env's (the same
commands, timed alternately in one run); the vector env with cuffs at 1,024 sub-environments
reaches at least 5x the single cuffed env's steps per second; in transparency mode the cuff force
RMS stays below 10 % of PD's while the wearer moves on their own.

The transparency wearer (this benchmark's, not the env's default): a person who walks the gait
on their own (:class:`exo_pin.sim.own_motion.OwnMotionWearer`), ``tau = RNEA_person(q_i, v_i, a_i) +
K (q_i - q) + D (v_i - v)`` on the human joints, where ``q_i`` is the desired trajectory
``--lag`` seconds late (their own timing) and ``K``, ``D`` a healthy leg's swing impedance;
PD keeps tracking the controller's reference, so it fights the wearer by the lag.

    python -m tools.bench_cuffs [--steps 3000] [--num-envs 1024] [--vector-steps 40]
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.pd import PD
from controllers.transparent import Transparent
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.own_motion import OwnMotionWearer
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wearer import DisturbanceConfig
from tools.bench_env import _best


def _pd_actions(config: EnvConfig, steps: int) -> np.ndarray:
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=0)
    pd = PD()
    pd.reset(env)
    out = np.zeros((steps, 2))
    for i in range(steps):
        out[i] = pd(obs, info)
        obs, _, term, trunc, info = env.step(out[i])
        if term or trunc or (i + 1) % config.max_episode_steps == 0:
            obs, info = env.reset(seed=0)
    return out


def _timed_run(config: EnvConfig, actions: np.ndarray) -> Callable[[], None]:
    env = ExoLeaderFollowerEnv(config)
    n_steps = config.max_episode_steps

    def run() -> None:
        env.reset(seed=0)
        k = 0
        for act in actions:
            *_, term, _, _ = env.step(act)
            k += 1
            if term or k == n_steps:
                env.reset(seed=0)
                k = 0

    return run


def bench_single(steps: int, cuffs: CuffConfig) -> dict[str, float]:
    """The rigid and the cuffed env on the same PD commands, timed alternately."""
    rigid_cfg = EnvConfig()
    actions = _pd_actions(rigid_cfg, steps)
    runs = {
        "rigid": _timed_run(rigid_cfg, actions),
        "cuffs": _timed_run(replace(rigid_cfg, cuffs=cuffs), actions),
    }
    best = {name: float("inf") for name in runs}
    for _ in range(3):
        for name, run in runs.items():
            best[name] = min(best[name], _best(run, repeats=1))
    rigid, cuffed = best["rigid"] / steps, best["cuffs"] / steps
    return {
        "rigid_step_us": rigid * 1e6,
        "cuffs_step_us": cuffed * 1e6,
        "cuffs_over_rigid": cuffed / rigid,
        "cuffs_single_steps_per_s": 1.0 / cuffed,
    }


def bench_vector(num_envs: int, steps: int, cuffs: CuffConfig) -> dict[str, float]:
    """The cuffed vector env, random subjects."""
    config = EnvConfig(subjects=SubjectDistribution(), cuffs=cuffs)
    env = ExoLeaderFollowerVectorEnv(num_envs, config)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-5, 5, (steps, num_envs, 2))

    def run() -> None:
        for i in range(steps):
            env.step(actions[i])

    t = _best(run, repeats=2) / steps
    return {"step_ms": t * 1e3, "env_steps_per_s": num_envs / t}


def transparency_episode(
    controller: Controller, config: EnvConfig, seed: int, lag: float
) -> dict[str, Any]:
    """One episode of the wearer walking on their own; cuff force RMS and the human's RMSE
    against their own intended motion."""
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=seed)
    wearer = OwnMotionWearer(env, lag)
    wearer.install()
    controller.reset(env)
    forces, err = [], []
    for k in range(config.max_episode_steps):
        obs, _, term, _, info = env.step(controller(obs, info))
        forces.append(info["cuff_force_magnitude"])
        err.append(wearer.q[k + 1] - info["q_human"])
        if term:
            break
    f = np.sqrt(np.mean(np.square(forces), axis=0))
    return {
        "completed": not term,
        "force_rms_n": f,
        "human_rmse_deg": np.degrees(np.sqrt(np.mean(np.square(err), axis=0))),
    }


def bench_transparency(episodes: int, lag: float, cuffs: CuffConfig) -> dict[str, Any]:
    """PD against transparency mode (with and without the cuff force sensor)."""
    base = EnvConfig(
        subjects=SubjectDistribution(), cuffs=cuffs, disturbance=DisturbanceConfig.clean()
    )
    runs: list[tuple[str, Controller, EnvConfig]] = [
        ("pd", PD(), base),
        ("transparent", Transparent(), base),
        (
            "transparent_sensor",
            Transparent(name="transparent_sensor"),
            replace(base, cuff_sensor=True),
        ),
    ]
    out: dict[str, Any] = {}
    for name, controller, config in runs:
        eps = [
            transparency_episode(controller, config, 3_000_000_000 + i, lag)
            for i in range(episodes)
        ]
        forces = np.array([e["force_rms_n"] for e in eps])
        out[name] = {
            "completed_episodes": int(sum(e["completed"] for e in eps)),
            "cuff_force_rms_n": {
                "thigh": float(np.sqrt(np.mean(forces[:, 0] ** 2))),
                "shank": float(np.sqrt(np.mean(forces[:, 1] ** 2))),
            },  # fmt: skip
            "human_rmse_own_motion_deg": np.mean(
                [e["human_rmse_deg"] for e in eps], axis=0
            ).tolist(),
        }
    pd_f = out["pd"]["cuff_force_rms_n"]
    for name in ("transparent", "transparent_sensor"):
        f = out[name]["cuff_force_rms_n"]
        out[name]["force_rms_over_pd"] = {c: f[c] / pd_f[c] for c in ("thigh", "shank")}
    out["kinematic_floor"] = kinematic_floor(base, lag, episodes, pd_f)
    return out


def kinematic_floor(
    config: EnvConfig, lag: float, episodes: int, pd_force: dict[str, float]
) -> dict[str, Any]:
    """The least cuff force any two-joint exo leaves on the transparency wearer moving exactly
    as they intend (``CuffedLeg.kinematic_floor``), over the same episodes' subjects.

    Over whole strides ``mean |k d + c d'|^2 = k^2 mean |d|^2 + c^2 mean |d'|^2`` (the cross
    term is the mean of ``d/dt |d|^2 / 2``, zero over a period), so the thigh and shank force
    RMS together, ``sqrt(F_t^2 + F_s^2)``, are at least ``k`` times the least stretch's RMS
    (``combined_n``), whatever the exo does. Below 10 % of PD's on both cuffs would need the
    combined figure below ``0.1 sqrt(P_t^2 + P_s^2)`` (``combined_over_pd``): above 0.1, the
    target is out of any two-joint device's reach on this wearer.
    """
    k = config.cuffs.stiffness if config.cuffs is not None else math.nan
    per_cuff, combined = [], []
    for i in range(episodes):
        env = ExoLeaderFollowerEnv(config)
        env.reset(seed=3_000_000_000 + i)
        assert env.episode.cuffed is not None
        wearer = OwnMotionWearer(env, lag)
        steps = config.max_episode_steps
        forces = env.episode.cuffed.kinematic_floor(wearer.q[1 : steps + 1], k)
        per_cuff.append(np.mean(np.square(forces), axis=0))
        combined.append(np.mean(np.sum(np.square(forces), axis=1)))
    rms = np.sqrt(np.mean(per_cuff, axis=0))
    both = float(np.sqrt(np.mean(combined)))
    pd_both = math.hypot(pd_force["thigh"], pd_force["shank"])
    return {
        "least_stretch_force_rms_n": {"thigh": float(rms[0]), "shank": float(rms[1])},
        "combined_n": both,
        "combined_over_pd": both / pd_both,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="single-env steps timed")
    parser.add_argument("--num-envs", type=int, default=1024, help="vector env size")
    parser.add_argument("--vector-steps", type=int, default=40, help="vector steps timed")
    parser.add_argument("--episodes", type=int, default=3, help="transparency episodes")
    parser.add_argument("--lag", type=float, default=0.1, help="the wearer's own lag [s]")
    parser.add_argument("--misalignment", type=float, default=0.02, help="anterior [m]")
    args = parser.parse_args(argv)
    cuffs = CuffConfig(misalignment_m=(args.misalignment, 0.0))
    single = bench_single(args.steps, cuffs)
    vector = bench_vector(args.num_envs, args.vector_steps, cuffs)
    vector["speedup_over_single_cuffs"] = (
        vector["env_steps_per_s"] / single["cuffs_single_steps_per_s"]
    )
    transparency = {
        f"misalignment_{mis:g}_m": bench_transparency(
            args.episodes, args.lag, replace(cuffs, misalignment_m=(mis, 0.0))
        )
        for mis in (0.0, args.misalignment)
    }
    aligned = transparency["misalignment_0_m"]["transparent_sensor"]
    ratio = max(aligned["force_rms_over_pd"].values())
    result = {
        "cuffs": {
            "misalignment_m": list(cuffs.misalignment_m),
            "stiffness": cuffs.stiffness,
            "damping": cuffs.damping,
            "armature": list(cuffs.armature),
        },  # fmt: skip
        "single": single,
        "vector": {**vector, "num_envs": args.num_envs},
        "transparency": transparency,
        "targets": {
            "cuffs_over_rigid_max": 2.5,
            "vector_speedup_min": 5.0,
            "transparent_force_over_pd_max": 0.1,
            "transparency_judged_on": "aligned cuffs, transparent with the cuff sensor",
            "met": {
                "step_cost": single["cuffs_over_rigid"] <= 2.5,
                "vector": vector["speedup_over_single_cuffs"] >= 5.0,
                "transparency": ratio < 0.1,
            },
        },
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
