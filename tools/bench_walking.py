"""Benchmark: the phase-mode reference on generated walks (issue 12's targets), printed as JSON.

    python -m tools.bench_walking [--seeds 2] [--duration 20] [--controllers pd,td3]
                                  [--scenario clean|default]

For each profile (steady, accelerating, decelerating, stop_and_go) and walk seed, every controller
runs one episode (``--scenario clean``, the default: no wearer torque, no disturbance; or the
default scenario's wearer and disturbances; the committed default subject) with
``delay="phase"`` (event estimator) and, for comparison, PD with the paper's ``delay="fixed"``.
Reported per controller and delay mode: the phase error at the follower's swing knee peaks (% of a
stride, once 3 strides have passed since a start; RMS and max over all events), symmetry error,
tracking RMSE, ROM exits. Estimator-only figures from the walks' IMU samples: the stride-period
estimate's error in steady walking (after 3 strides), the online phase error of both estimators,
and the stop detection latency (strides from the leader coming to rest). Targets: phase error RMS
<= 2 % and max <= 5 %; period within 3 % (steady); a stop detected within one stride; no ROM exit.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from typing import Any

import numpy as np

from controllers.evaluation import evaluate_controller
from controllers.registry import make_controller
from exo_pin.conventions import JOINTS
from exo_pin.gait.phase import make_estimator
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.gait.walks import PROFILES, make_walk
from exo_pin.sim.config import EnvConfig

TARGETS = {"phase_rms_pct": 2.0, "phase_max_pct": 5.0, "period_pct": 3.0, "stop_strides": 1.0}


def estimator_figures(seeds: list[int], duration: float) -> dict[str, Any]:
    """Online estimates vs the walks' truth, from the 50 Hz samples alone."""
    out: dict[str, Any] = {}
    for name in ("events", "oscillators"):
        period_err, phase_err, stops = [], [], []
        for profile in PROFILES:
            for seed in seeds:
                walk = make_walk(profile, seed, duration)
                t = np.arange(math.ceil(walk.time[0] / 0.02), int(duration / 0.02)) * 0.02
                y = walk.angles_at(t)
                est = make_estimator(name)
                res = [est.update(ti, *yi) for ti, yi in zip(t, y, strict=True)]
                phase = np.array([r.phase for r in res])
                period = np.array([r.period for r in res])
                walking = np.array([r.state == "walking" for r in res])
                true = walk.phase_at(t)
                settled = walking & (true - true[0] >= 3.0) & (walk.standing_at(t) < 1e-6)
                for start in walk.starts[1:]:
                    settled &= ~((t >= start) & (true < walk.phase_at(start) + 3.0))
                err = 100.0 * ((phase - true + 0.5) % 1.0 - 0.5)
                phase_err.extend(err[settled].tolist())
                if profile == "steady":
                    rel = 100.0 * np.abs(period / walk.period_at(t) - 1.0)
                    period_err.extend(rel[settled].tolist())
                for t_stop in walk.stops:
                    late = np.flatnonzero((t >= t_stop - walk.period_at(t_stop)) & ~walking)
                    lat = (t[late[0]] - t_stop) / walk.period_at(t_stop) if late.size else math.nan
                    stops.append(float(lat))
        pe = np.array(phase_err)
        out[name] = {
            "online_phase_error_pct": {
                "rms": float(np.sqrt(np.mean(pe**2))),
                "max": float(np.abs(pe).max()),
            },
            "steady_period_error_pct_max": float(max(period_err)),
            "stop_detection_strides": stops,
        }
    return out


def run_walks(
    controllers: list[str], seeds: list[int], duration: float, scenario: str = "clean"
) -> dict[str, dict[str, Any]]:
    """Closed-loop figures per (controller, delay) over every profile and seed."""
    runs = [(c, "phase") for c in controllers] + [("pd", "fixed")]
    out: dict[str, dict[str, Any]] = {}
    for spec, delay in runs:
        rows: list[dict[str, Any]] = []
        rmse = []
        rom = 0
        for profile in PROFILES:
            for seed in seeds:
                ref = ReferenceConfig(source=f"walk:{profile}:{seed}", delay=delay)
                base = EnvConfig.clean() if scenario == "clean" else EnvConfig()
                cfg = replace(base, reference=ref, episode_duration=duration)
                res = evaluate_controller(make_controller(spec), cfg, [seed])
                w = res["walking"]["episodes"][0]
                rows.append({"profile": profile, "seed": seed, **w})
                rmse.append(res["rmse_deg"]["hip"] + res["rmse_deg"]["knee"])
                rom += res["rom_violations"]
        n = sum(r["phase_error_pct"]["events"] for r in rows)
        sq = sum(r["phase_error_pct"]["rms"] ** 2 * r["phase_error_pct"]["events"] for r in rows
                 if r["phase_error_pct"]["events"])  # fmt: skip
        out[f"{spec}/{delay}"] = {
            "phase_error_pct": {
                "rms": float(np.sqrt(sq / n)),
                "max": float(max(r["phase_error_pct"]["max"] for r in rows)),
                "events": int(n),
            },
            "per_profile_phase_error_pct": {
                p: {
                    "rms": float(
                        np.sqrt(
                            np.mean(
                                [
                                    r["phase_error_pct"]["rms"] ** 2
                                    for r in rows
                                    if r["profile"] == p
                                ]
                            )
                        )
                    ),  # fmt: skip
                    "max": float(
                        max(r["phase_error_pct"]["max"] for r in rows if r["profile"] == p)
                    ),  # fmt: skip
                }
                for p in PROFILES
            },
            "symmetry_error_deg": {
                j: float(np.mean([r["symmetry_error_deg"][j] for r in rows])) for j in JOINTS
            },
            "rmse_sum_deg_mean": float(np.mean(rmse)),
            "rom_violations": int(rom),
            "stop_detection_strides": [x for r in rows for x in r["stop_detection_strides"]],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench_walking", description=__doc__)
    parser.add_argument("--seeds", type=int, default=2, help="walk seeds per profile")
    parser.add_argument("--duration", type=float, default=20.0, help="episode length [s]")
    parser.add_argument("--controllers", default="pd,td3", help="comma-separated specs")
    parser.add_argument(
        "--scenario",
        choices=("clean", "default"),
        default="clean",
        help="clean (no wearer torque, no disturbance) or the default scenario",
    )
    args = parser.parse_args(argv)
    seeds = list(range(args.seeds))
    controllers = [c for c in args.controllers.split(",") if c]
    result = {
        "targets": TARGETS,
        "seeds": seeds,
        "duration_s": args.duration,
        "scenario": args.scenario,
        "estimators": estimator_figures(seeds, args.duration),
        "closed_loop": run_walks(controllers, seeds, args.duration, args.scenario),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
