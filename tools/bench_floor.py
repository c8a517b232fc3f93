"""Benchmark: the torque-limited floor against PD, computed torque, the adapters and the MPC.

Prints JSON. On ``--subjects`` randomised subjects unseen in training (evaluation seeds, as
``tools.bench_controllers``), the bundled gait cycle and the default scenario (noise, pushes,
residual 30 %: every controller and the floor on the same episodes, with the same disturbance
draws), every controller runs through ``controllers.evaluation``; for each it reports the RMSE per
joint and summed, ``floor_share`` (the floor's RMSE over the controller's), saturation, and the
applied torque's smoothness by the project's definitions (``controllers/smoothness.py``,
``docs/smoothness.md``), as ``controllers.evaluation`` pools them over the completed episodes:
``torque_sign_flip_rate``, ``torque_hf_fraction`` (Hann-windowed periodogram, above 25 Hz),
``torque_rate_rms_nm_s`` and ``chatter_events`` (per joint), and three bench-only extras over
all episodes: ``max_torque_step_nm``, ``roughness`` (RMS of the second difference over the RMS,
the first version's figure) and ``at_limit_fraction`` (``|tau| >= 0.999 limit``).

Controllers: ``pd``, ``ct`` (true model), ``ctw`` (computed torque leaving the wearer their
estimated share), ``td3``, ``td3_residual``, ``td3_ctw`` and ``ppo`` (shipped), ``mpc`` (as shipped,
20 ms deadline timed on this machine: a late plan is discarded), ``mpc_unbounded`` (the same
with no deadline: what it tracks given the compute), ``mpc_observer`` (the wearer estimate held
constant), ``mpc_v1`` (the first version, the baseline: zero-order-hold knots, observer, effort
1e-2, 2 iterations, 20 ms deadline), ``preview_oracle``
(the MPC knowing the true wearer torque and disturbances over its 0.2 s preview: not causal; the
floor restricted to the preview), ``floor`` (whole episode, disturbances known) and, with
``--unlimited``, ``floor_10x_limit``. ``torque_need`` states the share of steps whose required
device torque (inverse dynamics of the reference less the wearer's residual and passive torque)
exceeds the limit. With ``--corners`` the floor, PD, ct and the MPC run on the suite's corners
(``controllers.suite``), one wearer each; every corner result is cached under ``--cache``
(``results/<hash of condition, controller, seed, duration>.json``) so a rerun is fast.

    python -m tools.bench_floor [--subjects 3] [--seed 0] [--cache DIR] [--unlimited]
        [--corners | --only-corners] [--duration S]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.evaluation import evaluate_controller, evaluation_seed
from controllers.optimal.floor import FloorController
from controllers.optimal.mpc import PreviewMPC
from controllers.optimal.problem import TrackingWeights
from controllers.registry import make_controller
from controllers.suite import CORNERS, DEFAULT, Condition, condition
from controllers.suite_run import pd_like_smoothness
from exo_pin.conventions import EPISODE_DURATION, JOINTS
from exo_pin.io import atomic_write_text
from exo_pin.sim.config import EnvConfig

NO_DEADLINE = 1e9


def _pair(x: np.ndarray, digits: int = 4) -> dict[str, float]:
    return {j: round(float(x[i]), digits) for i, j in enumerate(JOINTS)}


def _rounded(pair: dict[str, float] | None, digits: int = 4) -> dict[str, float] | None:
    return None if pair is None else {j: round(float(pair[j]), digits) for j in JOINTS}


def _significant(pair: dict[str, float] | None, digits: int = 4) -> dict[str, float] | None:
    """Rounded to ``digits`` significant digits: the smoothness fractions are compared with
    PD's (issue 16's rules), whose HF fraction at the hip is about 4e-5, 0.0 to four decimals."""
    return None if pair is None else {j: float(f"{float(pair[j]):.{digits}g}") for j in JOINTS}


def torque_quality(result: dict[str, Any], limit: np.ndarray) -> dict[str, Any]:
    """Smoothness (module docstring) and saturation of the applied torque, over the episodes.

    The smoothness figures are ``result``'s own (``controllers.evaluation``, completed episodes;
    ``None`` when none completed); the extras are computed here over all episodes.
    """
    taus = [r.tau_applied for r in result["rollouts"]]
    tau = np.concatenate(taus)
    d2 = np.concatenate([np.diff(t, n=2, axis=0) for t in taus])
    return {
        "torque_sign_flip_rate": _significant(result["torque_sign_flip_rate"]),
        "torque_hf_fraction": _significant(result["torque_hf_fraction"]),
        "chatter_events": result["chatter_events"],
        "torque_rate_rms_nm_s": _rounded(result["torque_rate_rms_nm_s"], 1),
        "max_torque_step_nm": _pair(np.abs(np.diff(tau, axis=0)).max(axis=0), 3),
        "roughness": _pair(np.sqrt(np.mean(d2**2, axis=0)) / np.sqrt(np.mean(tau**2, axis=0))),
        "at_limit_fraction": _pair(np.mean(np.abs(tau) >= 0.999 * limit, axis=0)),
    }


def torque_need(result: dict[str, Any], config: EnvConfig) -> dict[str, Any]:
    """Share of steps whose required device torque exceeds the limit, and its peak [N m]."""
    over, peak, steps = np.zeros(2), np.zeros(2), 0
    for model, ref, ro in zip(
        result["models"], result["references"], result["rollouts"], strict=True
    ):
        n = ro.tau_applied.shape[0]
        need = ref.inverse_dynamics(model)[:n] - ro.tau_human  # wearer's torque as applied
        over += np.sum(np.abs(need) > config.device.torque_limit, axis=0)
        peak = np.maximum(peak, np.abs(need).max(axis=0))
        steps += n
    return {"over_limit_fraction": _pair(over / steps), "peak_need_nm": _pair(peak, 1)}


def run_controller(controller: Controller, config: EnvConfig, seeds: list[int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    res = evaluate_controller(controller, config, seeds)
    r = res["rmse_deg"] or res["rmse_completed_deg"]
    out: dict[str, Any] = {
        "status": res.get("status", "ok"),
        "rmse_deg": {k: round(v, 4) for k, v in r.items()},
        "rmse_sum_deg": round(r["hip"] + r["knee"], 4),
        "torque_rms_nm": {k: round(v, 3) for k, v in res["torque_rms_nm"].items()},
        **torque_quality(res, config.device.torque_limit),
        "rom_violations": res["rom_violations"],
        "velocity_clips": res["velocity_clips"],
        "episode_rmse_sum_deg": [
            None if e is None else round(e["hip"] + e["knee"], 4) for e in res["episode_rmse_deg"]
        ],
        "eval_wall_s": round(time.perf_counter() - t0, 1),
    }
    if isinstance(controller, PreviewMPC):
        out["compute"] = controller.compute_report()
    if isinstance(controller, FloorController):
        out["solve"] = _floor_report(controller)
    out["_need"] = torque_need(res, config)
    return out


def _floor_report(floor: FloorController) -> dict[str, Any]:
    return {
        "solve_wall_s": [round(t, 1) for t in floor.solve_times],
        "solve_cpu_s": [round(t, 1) for t in floor.solve_cpu_times],
        "best_guess": floor.best_guesses,
    }


#: The controllers compared on the default condition, in order.
KEYS = (
    "pd",
    "ct",
    "ctw",
    "td3",
    "td3_residual",
    "td3_ctw",
    "ppo",
    "mpc",
    "mpc_unbounded",
    "mpc_observer",
    "mpc_v1",
    "preview_oracle",
    "floor",
)


def make(key: str, cache: Path | None) -> Controller:
    """The benchmark's controller ``key`` (module docstring)."""
    if key in ("pd", "ct", "ctw", "td3", "td3_residual", "td3_ctw", "ppo"):
        return make_controller(key)
    return {
        "mpc": lambda: PreviewMPC(),
        "mpc_unbounded": lambda: PreviewMPC(deadline=NO_DEADLINE, name="mpc_unbounded"),
        "mpc_observer": lambda: PreviewMPC(
            deadline=NO_DEADLINE, wearer="observer", name="mpc_observer"
        ),
        "mpc_v1": lambda: PreviewMPC(
            max_iterations=2,
            wearer="observer",
            weights=TrackingWeights(effort=1e-2),
            rate_weight=None,
            name="mpc_v1",
        ),
        "preview_oracle": lambda: PreviewMPC(
            deadline=NO_DEADLINE, wearer="oracle", name="mpc:oracle"
        ),
        "floor": lambda: FloorController(cache_dir=cache),
    }[key]()


def compare(config: EnvConfig, seeds: list[int], cache: Path | None, unlimited: bool) -> dict:
    """Every controller on the same episodes, and the floor's share of each one's error."""
    results = {key: run_controller(make(key, cache), config, seeds) for key in KEYS}
    if unlimited:
        hip, knee = config.device.max_torque
        big = replace(config, device=replace(config.device, max_torque=(10 * hip, 10 * knee)))
        free = FloorController(cache_dir=cache, name="floor_10x_limit")
        results["floor_10x_limit"] = run_controller(free, big, seeds)
    need = results["pd"]["_need"]
    for res in results.values():
        res.pop("_need")
    fl = results["floor"]
    for key, res in results.items():
        if not key.startswith("floor"):
            res["floor_share"] = {
                j: round(fl["rmse_deg"][j] / res["rmse_deg"][j], 4) for j in JOINTS
            } | {"sum": round(fl["rmse_sum_deg"] / res["rmse_sum_deg"], 4)}
    return {"controllers": results, "torque_need": need}


def targets(res: dict[str, Any]) -> dict[str, Any]:
    mpc, floor, ct, pd = res["mpc"], res["floor"], res["ct"], res["pd"]
    ratio = mpc["rmse_sum_deg"] / floor["rmse_sum_deg"]
    p99 = mpc["compute"].get("p99_ms", float("inf"))
    solved = [t for t in floor["solve"]["solve_wall_s"] if t > 0.0]  # 0: from the cache
    solve = max(solved) if solved else None
    flips_ok, hf_ok = pd_like_smoothness(mpc, pd)
    return {
        "mpc_replan_p99_at_most_10_ms": {"p99_ms": p99, "met": p99 <= 10.0},
        "mpc_rmse_sum_at_most_1.3x_floor": {"ratio": round(ratio, 3), "met": ratio <= 1.3},
        "mpc_better_than_ct_same_model": {"met": mpc["rmse_sum_deg"] < ct["rmse_sum_deg"]},
        "mpc_pd_like_smooth": {
            "rule": "issue 16: flips <= 1.5 PD + 0.01, HF fraction <= 2 PD, 0 chatter events",
            "flips_met": flips_ok,
            "hf_met": hf_ok,
            "met": flips_ok and hf_ok and sum(mpc["chatter_events"].values()) == 0,
        },
        "floor_default_episode_under_60_s": {
            "max_solve_wall_s": solve,
            "met": None if solve is None else solve < 60.0,
        },
    }


def _cached(cache: Path | None, key: str, run: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    path = None if cache is None else cache / "results" / f"{key}.json"
    if path is not None and path.is_file():
        return dict(json.loads(path.read_text()), cached=True)
    out = run()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(out))
    return out


def _corner_result(
    key: str, cfg: EnvConfig, seeds: list[int], cache: Path | None
) -> dict[str, Any]:
    res = run_controller(make(key, cache), cfg, seeds)
    keep = ("status", "rmse_deg", "rmse_sum_deg", "torque_sign_flip_rate", "torque_hf_fraction")
    return {k: res[k] for k in keep} | {
        "chatter_events": res["chatter_events"],
        "at_limit_fraction": res["at_limit_fraction"],
        "torque_need": res["_need"],
        "eval_wall_s": res["eval_wall_s"],
    }


def corner_rows(
    names: tuple[str, ...], seed: int, cache: Path | None, duration: float
) -> dict[str, Any]:
    """PD, ct, the MPC and the floor on each named condition, one episode each (cached)."""
    out: dict[str, Any] = {}
    for name in names:
        cond: Condition = condition(name)
        cfg = cond.env_config(duration)
        seeds = [evaluation_seed(seed, 0)]
        row: dict[str, Any] = {"description": cond.description}
        for key in ("pd", "ct", "mpc_unbounded", "floor"):
            run = functools.partial(_corner_result, key, cfg, seeds, cache)
            row[key] = _cached(cache, cond.key(key, seeds, duration, "bench_floor/3"), run)
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_floor", description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=3, help="randomised unseen subjects")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--cache", type=Path, default=None, help="folder of solved floors")
    parser.add_argument("--unlimited", action="store_true", help="also a floor with 10x limits")
    parser.add_argument("--corners", action="store_true", help="the suite's corners")
    parser.add_argument("--duration", type=float, default=EPISODE_DURATION, help="episode [s]")
    parser.add_argument("--only-corners", action="store_true", help="skip the default condition")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.only_corners:
        report: dict[str, Any] = {
            "corners": corner_rows(CORNERS, args.seed, args.cache, args.duration)
        }
        report["load_average"] = [round(x, 2) for x in os.getloadavg()]
        report["wall_time_s"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(report, indent=2))
        return 0
    config = DEFAULT.env_config(args.duration)
    seeds = [evaluation_seed(args.seed, i) for i in range(args.subjects)]
    out = compare(config, seeds, args.cache, args.unlimited)
    report = {
        "scenario": {
            "condition": DEFAULT.name,
            "cycle_duration_s": config.reference.cycle_duration,
            "episode_duration_s": config.episode_duration,
            "seeds": seeds,
            "scenario": "default (residual 30 %, passive stiffness/damping, noise, pushes)",
        },
        **out,
        "targets": targets(out["controllers"]),
    }
    if args.corners:
        report["corners"] = corner_rows(CORNERS, args.seed, args.cache, args.duration)
    report["load_average"] = [round(x, 2) for x in os.getloadavg()]
    report["cpu_count"] = os.cpu_count()
    report["wall_time_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
