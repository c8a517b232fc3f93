"""Benchmark: the torque-limited floor against PD, computed torque, the TD3 adapter and the MPC.

Prints JSON. On ``--subjects`` randomised subjects unseen in training (evaluation seeds, as
``tools.bench_controllers``), the bundled gait cycle and the default scenario, every controller
runs the same episodes through ``controllers.evaluation``; for each it reports the RMSE per joint
and summed, the torque's smoothness (RMS of the applied torque's second difference over its RMS,
per joint) and its saturation (fraction of steps with the applied torque at the limit, per joint),
and ``floor_share``: the floor's RMSE over the controller's, per joint and summed (the part of the
controller's error that the best tracking found under the limits cannot avoid either). The floor
is solved per episode (wall and CPU time reported) and replayed with its feedback gains; with
``--unlimited`` a second floor on a device with 10x the torque limits separates what the limits
cost from what the unknown disturbances cost. The MPC's replan times (p50 / p99 / max) and
deadline misses are reported.

Targets (printed, met or not): MPC replan p99 <= 10 ms; MPC summed RMSE <= 1.3x the floor and
below computed torque with the same (true) model; the floor of a default episode solved in under a
minute (wall time, on whatever the machine gives: state the load).

    python -m tools.bench_floor [--subjects 3] [--seed 0] [--cache DIR] [--unlimited]
        [--corners]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.evaluation import evaluate_controller, evaluation_config, evaluation_seed
from controllers.optimal.floor import FloorController
from controllers.optimal.mpc import PreviewMPC
from controllers.registry import make_controller
from exo_pin.conventions import EPISODE_DURATION, JOINTS
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.wearer import HumanConfig


def _pair(x: np.ndarray, digits: int = 4) -> dict[str, float]:
    return {j: round(float(x[i]), digits) for i, j in enumerate(JOINTS)}


def torque_quality(result: dict[str, Any], limit: np.ndarray) -> dict[str, Any]:
    """Smoothness and saturation of the applied torque, pooled over the episodes."""
    taus = [r.tau_applied for r in result["rollouts"]]
    d2 = np.concatenate([np.diff(t, n=2, axis=0) for t in taus])
    tau = np.concatenate(taus)
    rms = np.sqrt(np.mean(tau**2, axis=0))
    return {
        "smoothness": _pair(np.sqrt(np.mean(d2**2, axis=0)) / rms),
        "at_limit_fraction": _pair(np.mean(np.abs(tau) >= 0.999 * limit, axis=0)),
    }


def run_controller(
    controller: Controller, config: EnvConfig, seeds: list[int]
) -> tuple[dict[str, Any], float]:
    t0 = time.perf_counter()
    res = evaluate_controller(controller, config, seeds)
    wall = time.perf_counter() - t0
    r = res["rmse_deg"]
    out = {
        "rmse_deg": {k: round(v, 4) for k, v in r.items()},
        "rmse_sum_deg": round(r["hip"] + r["knee"], 4),
        "max_abs_err_deg": {k: round(v, 3) for k, v in res["max_abs_err_deg"].items()},
        "torque_rms_nm": {k: round(v, 3) for k, v in res["torque_rms_nm"].items()},
        **torque_quality(res, config.device.torque_limit),
        "rom_violations": res["rom_violations"],
        "velocity_clips": res["velocity_clips"],
        "episode_rmse_sum_deg": [round(e["hip"] + e["knee"], 4) for e in res["episode_rmse_deg"]],
    }
    return out, wall


def _floor_report(floor: FloorController) -> dict[str, Any]:
    return {
        "solve_wall_s": [round(t, 1) for t in floor.solve_times],
        "solve_cpu_s": [round(t, 1) for t in floor.solve_cpu_times],
        "planned_rmse_deg": [
            {j: round(v, 4) for j, v in zip(JOINTS, p, strict=True)} for p in floor.planned_rmse
        ],
        "best_guess": floor.best_guesses,
        "guess_costs": floor.guess_costs,
    }


def compare(config: EnvConfig, seeds: list[int], cache: Path | None, unlimited: bool) -> dict:
    """Every controller on the same episodes, and the floor's share of each one's error."""
    floor = FloorController(cache_dir=cache)
    mpc = PreviewMPC()
    controllers: dict[str, Controller] = {
        "pd": make_controller("pd"),
        "ct": make_controller("ct"),
        "td3": make_controller("td3"),
        "mpc": mpc,
        "floor": floor,
    }
    results: dict[str, Any] = {}
    walls: dict[str, float] = {}
    for key, c in controllers.items():
        results[key], walls[key] = run_controller(c, config, seeds)
    out: dict[str, Any] = {
        "controllers": results,
        "eval_wall_s": {k: round(v, 1) for k, v in walls.items()},
    }
    out["floor_solve"] = _floor_report(floor)
    out["mpc_compute"] = mpc.compute_report()
    if unlimited:
        hip, knee = config.device.max_torque
        big = replace(config, device=replace(config.device, max_torque=(10 * hip, 10 * knee)))
        free = FloorController(cache_dir=cache, name="floor_10x_limit")
        results["floor_10x_limit"], _ = run_controller(free, big, seeds)
        out["floor_10x_limit_solve"] = _floor_report(free)
    fl = results["floor"]
    for key, res in results.items():
        if key.startswith("floor"):
            continue
        res["floor_share"] = {
            j: round(fl["rmse_deg"][j] / res["rmse_deg"][j], 4) for j in JOINTS
        } | {"sum": round(fl["rmse_sum_deg"] / res["rmse_sum_deg"], 4)}
    return out


def targets(out: dict[str, Any]) -> dict[str, Any]:
    res = out["controllers"]
    mpc, floor, ct = res["mpc"], res["floor"], res["ct"]
    ratio = mpc["rmse_sum_deg"] / floor["rmse_sum_deg"]
    p99 = out["mpc_compute"].get("p99_ms", float("inf"))
    solved = [t for t in out["floor_solve"]["solve_wall_s"] if t > 0.0]  # 0: from the cache
    solve = max(solved) if solved else None
    return {
        "mpc_replan_p99_at_most_10_ms": {"p99_ms": p99, "met": p99 <= 10.0},
        "mpc_rmse_sum_at_most_1.3x_floor": {"ratio": round(ratio, 3), "met": ratio <= 1.3},
        "mpc_better_than_ct_same_model": {
            "mpc_rmse_sum_deg": mpc["rmse_sum_deg"],
            "ct_rmse_sum_deg": ct["rmse_sum_deg"],
            "met": mpc["rmse_sum_deg"] < ct["rmse_sum_deg"],
        },
        "floor_default_episode_under_60_s": {
            "max_solve_wall_s": solve,
            "met": None if solve is None else solve < 60.0,
            "note": "wall time under this machine's load (load_average); None: every floor came "
            "from --cache, rerun without it to time the solves",
        },
    }


def corners(seed: int, cache: Path | None) -> dict[str, Any]:
    """A stated subset of harder and easier conditions: one subject each, floor vs ct vs mpc."""
    cases = {
        "light_wearer_1.0s": (1.0, 0.1),
        "heavy_wearer_1.0s": (1.0, 0.5),
        "light_wearer_1.3s": (1.3, 0.1),
        "heavy_wearer_1.3s": (1.3, 0.5),
    }
    out: dict[str, Any] = {}
    for name, (cycle, residual) in cases.items():
        human = replace(HumanConfig.default_scenario(), residual_fraction=residual)
        cfg = evaluation_config("gait", cycle_duration=cycle, human=human)
        seeds = [evaluation_seed(seed, 0)]
        row: dict[str, Any] = {"cycle_s": cycle, "residual_fraction": residual}
        for key, c in (
            ("ct", make_controller("ct")),
            ("mpc", PreviewMPC()),
            ("floor", FloorController(cache_dir=cache)),
        ):
            res, _ = run_controller(c, cfg, seeds)
            row[key] = {"rmse_deg": res["rmse_deg"], "rmse_sum_deg": res["rmse_sum_deg"]}
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_floor", description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=3, help="randomised unseen subjects")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--cache", type=Path, default=None, help="folder of solved floors")
    parser.add_argument("--unlimited", action="store_true", help="also a floor with 10x limits")
    parser.add_argument("--corners", action="store_true", help="light/heavy wearer, 1.0/1.3 s")
    parser.add_argument("--duration", type=float, default=EPISODE_DURATION, help="episode [s]")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    config = evaluation_config("gait", episode_duration=args.duration)
    seeds = [evaluation_seed(args.seed, i) for i in range(args.subjects)]
    out = compare(config, seeds, args.cache, args.unlimited)
    report: dict[str, Any] = {
        "scenario": {
            "reference": "gait (bundled real cycle)",
            "cycle_duration_s": config.reference.cycle_duration,
            "episode_duration_s": config.episode_duration,
            "episodes": args.subjects,
            "seeds": seeds,
            "scenario": "default (residual 30 %, passive stiffness/damping, noise, pushes)",
        },
        **out,
        "targets": targets(out),
    }
    if args.corners:
        report["corners"] = corners(args.seed, args.cache)
    report["load_average"] = [round(x, 2) for x in os.getloadavg()]
    report["cpu_count"] = os.cpu_count()
    report["wall_time_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
