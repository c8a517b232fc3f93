"""Benchmark: PD vs TD3 vs the best constant scale vs computed torque, and the device's limits.

Prints JSON. On randomised subjects unseen in training (evaluation seeds), the bundled real gait
cycle (1.1 s stride) and the default scenario (residual voluntary torque 30 %, passive stiffness
and damping, band-limited torque noise, pushes at 0.2 /s), it reports for each controller the
metrics of ``exo evaluate`` and checks the targets of issue 4:

* TD3's RMSE summed over hip and knee is at most 0.7x PD's, not worse on either joint, and it
  has no range-of-motion violations;
* TD3 is at least as good as the best *constant* per-joint scale, found by a grid search over
  the action bounds on the same episodes (batched on the vector env, then re-run through the
  same evaluation loop as the others);
* computed torque with the true model and with a 20 %-too-heavy nominal model is reported beside
  them, and so is computed torque on a device with 10x the torque limit, in the default and in
  the clean scenario (``ct_clean``, ``ct_clean_10x``): the gap between a controller with the
  real limits and one without them is the error the device's limits set. The inverse dynamics
  peak of the desired trajectory is compared with the limits (33.8 / 30.6 N m).

    python -m tools.bench_controllers [--subjects 10] [--seed 0] [--grid 8] [--checkpoint PATH]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from controllers.computed_torque import ComputedTorque
from controllers.evaluation import evaluate_controller, evaluation_config, evaluation_seed
from controllers.registry import SHIPPED_TD3, make_controller
from controllers.targets import targets
from exo_pin.conventions import TD3_BOUNDS
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wrappers import PDAdapterVectorWrapper


def constant_scale_rmse(config: EnvConfig, seeds: list[int], scales: np.ndarray) -> np.ndarray:
    """RMSE [deg] (hip, knee) of PD with each constant scale, pooled over the episodes.

    Batched: one vector env with ``len(scales) * len(seeds)`` sub-envs. A scale whose episode
    leaves the range of motion gets an infinite RMSE (it is not a valid candidate).
    """
    n_s, n_e = len(scales), len(seeds)
    env = PDAdapterVectorWrapper(ExoLeaderFollowerVectorEnv(n_s * n_e, config), TD3_BOUNDS)
    _, info = env.reset(seed=[s for _ in range(n_s) for s in seeds])
    actions = np.repeat(np.asarray(scales, dtype=np.float64), n_e, axis=0)
    alive = np.ones(n_s * n_e, dtype=bool)
    exited = np.zeros(n_s * n_e, dtype=bool)
    sq = np.zeros((n_s * n_e, 2))
    count = np.zeros(n_s * n_e)
    for _ in range(config.max_episode_steps):
        sq[alive] += info["error"][alive] ** 2
        count[alive] += 1
        _, _, terminated, truncated, info = env.step(actions)
        exited |= alive & terminated
        alive &= ~(terminated | truncated)
        if not alive.any():
            break
    per_scale_sq = sq.reshape(n_s, n_e, 2).sum(axis=1)
    per_scale_n = count.reshape(n_s, n_e).sum(axis=1)
    rmse = np.degrees(np.sqrt(per_scale_sq / per_scale_n[:, None]))
    rmse[exited.reshape(n_s, n_e).any(axis=1)] = np.inf
    return rmse


def best_constant_scale(config: EnvConfig, seeds: list[int], points: int) -> dict[str, Any]:
    """Grid search over the bounds (``points`` per joint), then a finer grid around the best."""
    lo, hi = TD3_BOUNDS
    axis = np.linspace(lo, hi, points)
    grid = np.array([(a, b) for a in axis for b in axis])
    rmse = constant_scale_rmse(config, seeds, grid)
    best = grid[int(np.argmin(rmse.sum(axis=1)))]
    step = (hi - lo) / (points - 1)
    fine_axes = [np.clip(np.linspace(b - step, b + step, 5), lo, hi) for b in best]
    fine = np.unique(np.array([(a, b) for a in fine_axes[0] for b in fine_axes[1]]), axis=0)
    fine_rmse = constant_scale_rmse(config, seeds, fine)
    all_scales = np.concatenate([grid, fine])
    all_rmse = np.concatenate([rmse, fine_rmse])
    i = int(np.argmin(all_rmse.sum(axis=1)))
    return {
        "scale": [float(x) for x in all_scales[i]],
        "grid_rmse_sum_deg": float(all_rmse[i].sum()),
        "candidates": int(len(all_scales)),
        "coarse_points_per_joint": points,
    }


def device_limit_report(config: EnvConfig, seeds: list[int]) -> dict[str, Any]:
    """Torque the desired trajectory needs, against the device's limit, on these episodes.

    ``inverse_dynamics`` is RNEA on the desired trajectory plus the joint damping (what a perfect
    tracker would apply with no wearer); ``net_of_wearer`` subtracts the wearer's residual and
    passive torques on the desired trajectory (what the actuators must add).
    """
    env = ExoLeaderFollowerEnv(config)
    n = config.max_episode_steps
    peaks_id, peaks_net, over_id, over_net = [], [], [], []
    for seed in seeds:
        env.reset(seed=seed)
        ep = env.episode
        model, data = ep.model.model, ep.model.model.createData()
        ref = ep.reference
        tau_id = (
            np.array([pin.rnea(model, data, ref.q[k], ref.v[k], ref.a[k]) for k in range(n)])
            + np.asarray(ep.model.device.damping) * ref.v[:n]
        )
        human = ep.human.residual[:n] + ep.human.passive(ref.q[:n], ref.v[:n])
        net = tau_id - human
        limit = ep.model.device.torque_limit
        peaks_id.append(np.abs(tau_id).max(axis=0))
        peaks_net.append(np.abs(net).max(axis=0))
        over_id.append(np.mean(np.abs(tau_id) > limit, axis=0))
        over_net.append(np.mean(np.abs(net) > limit, axis=0))
    limit = env.episode.model.device.torque_limit

    def pair(x: np.ndarray) -> dict[str, float]:
        return {"hip": round(float(x[0]), 3), "knee": round(float(x[1]), 3)}

    return {
        "torque_limit_nm": pair(limit),
        "inverse_dynamics_peak_nm": pair(np.max(peaks_id, axis=0)),
        "inverse_dynamics_steps_over_limit": pair(np.mean(over_id, axis=0)),
        "net_of_wearer_peak_nm": pair(np.max(peaks_net, axis=0)),
        "net_of_wearer_steps_over_limit": pair(np.mean(over_net, axis=0)),
    }


def _rounded(pair: dict[str, float] | None, digits: int) -> dict[str, float] | None:
    return None if pair is None else {k: round(v, digits) for k, v in pair.items()}


def _summary(result: dict[str, Any]) -> dict[str, Any]:
    """The benchmark's row of a controller. A failed one (an episode ended early) has
    ``status: "failed"``, its failed episodes and no ranking figure (``rmse_deg: null``)."""
    r = result["rmse_deg"]
    return {
        "status": result["status"],
        "failed_episodes": result["failed_episodes"],
        "rmse_deg": _rounded(r, 4),
        "rmse_sum_deg": None if r is None else round(r["hip"] + r["knee"], 4),
        "rmse_completed_deg": _rounded(result["rmse_completed_deg"], 4),
        "max_abs_err_deg": _rounded(result["max_abs_err_deg"], 3),
        "torque_rms_nm": _rounded(result["torque_rms_nm"], 3),
        "saturation_fraction": _rounded(result["saturation_fraction"], 4),
        "rom_violations": result["rom_violations"],
        "velocity_clips": result["velocity_clips"],
        "return_mean": round(result["return_mean"], 2),
    }


def bench(subjects: int, seed: int, grid: int, checkpoint: Path) -> dict[str, Any]:
    t0 = time.perf_counter()
    config = evaluation_config("gait")
    seeds = [evaluation_seed(seed, i) for i in range(subjects)]
    search = best_constant_scale(config, seeds, grid)
    best = search["scale"]
    specs = {
        "pd": "pd",
        "td3": "td3" if checkpoint == SHIPPED_TD3 else f"td3:{checkpoint}",
        "best_constant": f"const:{best[0]:.6g}/{best[1]:.6g}",
        "ct": "ct",
        "ct:0.2": "ct:0.2",
    }
    results: dict[str, Any] = {}
    for key, spec in specs.items():
        results[key] = _summary(evaluate_controller(make_controller(spec), config, seeds))
    # Where the device sets the error: computed torque (true model) with 10x the torque limit,
    # in the default scenario and in the clean one (no wearer torque, no disturbance).
    clean = evaluation_config("gait", clean=True)
    for key, base in (("ct_10x_torque_limit", config), ("ct_clean", None), ("ct_clean_10x", clean)):
        if base is None:
            cfg = clean
        else:
            hip, knee = base.device.max_torque
            limit = (10.0 * hip, 10.0 * knee)
            cfg = replace(base, device=replace(base.device, max_torque=limit))
        results[key] = _summary(evaluate_controller(ComputedTorque(name=key), cfg, seeds))
    return {
        "scenario": scenario(config, subjects, seeds),
        "constant_scale_search": search,
        "controllers": results,
        "failed_controllers": [k for k, v in results.items() if v["status"] == "failed"],
        "targets": targets(results),
        "device_limits": device_limit_report(config, seeds),
        "wall_time_s": round(time.perf_counter() - t0, 1),
    }


def scenario(config: EnvConfig, subjects: int, seeds: list[int]) -> dict[str, Any]:
    """What the benchmark ran on."""
    return {
        "reference": "gait (bundled real cycle)",
        "cycle_duration_s": config.reference.cycle_duration,
        "episode_duration_s": config.episode_duration,
        "subjects": "randomised (SubjectDistribution), evaluation seeds unseen in training",
        "episodes": subjects,
        "seeds": seeds,
        "human": {
            "residual_fraction": config.human.residual_fraction,
            "stiffness": list(config.human.stiffness),
            "damping": list(config.human.damping),
        },
        "disturbance": {
            "noise_std": list(config.disturbance.noise_std),
            "push_rate": config.disturbance.push_rate,
            "push_magnitude": list(config.disturbance.push_magnitude),
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_controllers", description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=10, help="randomised unseen subjects")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--grid", type=int, default=8, help="coarse grid points per joint")
    parser.add_argument("--checkpoint", type=Path, default=SHIPPED_TD3)
    args = parser.parse_args(argv)
    print(json.dumps(bench(args.subjects, args.seed, args.grid, args.checkpoint), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
