"""Benchmark: what recording a rollout to Rerun costs next to simulating it. Prints JSON.

The default workload is what ``exo evaluate`` records by default: 15 rollouts (3 controllers x 5
subjects) of 4.4 s. The rollouts are episodes of the Gymnasium environment under the paper's PD
controller, the cheapest controller to run (``--source env``, the default) or, with ``--source
rk4``, :func:`exo_pin.record.pd_rollout.simulate_pd_rollout` (RK4 at 2 kHz, control at 500 Hz,
PD with inverse-dynamics feedforward; also used by the tests). The target is a recording cost of
at most 10% of the simulation's, in wall time (best of repeated timings) and in process CPU time
(all threads).

Usage::

    python tools/bench_recording.py [--rollouts 15] [--duration 4.4] [--source rk4]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

from exo_pin.conventions import EPISODE_DURATION
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.record.pd_rollout import env_rollout, simulate_pd_rollout
from exo_pin.record.rerun_log import record_rollouts
from exo_pin.record.rollout import Rollout

_SOURCES = {
    "env": "ExoLeaderFollowerEnv episode (RK4 at 2 kHz) under the paper's PD, eq. 7",
    "rk4": "simulate_pd_rollout: rk4_step at 2 kHz + PD with inverse-dynamics feedforward",
}


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="bench_recording", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--duration", type=float, default=EPISODE_DURATION, help="simulated s per rollout"
    )
    parser.add_argument(
        "--rollouts", type=int, default=15, help="rollouts in one recording (default: 3 x 5)"
    )
    parser.add_argument("--repeat", type=int, default=7, help="recordings timed")
    parser.add_argument("--sim-repeat", type=int, default=3, help="simulations timed")
    parser.add_argument(
        "--source",
        choices=("env", "rk4"),
        default="env",
        help="rollouts from the Gymnasium env (PD, eq. 7) or from simulate_pd_rollout",
    )
    return parser


def _simulate(args: argparse.Namespace, model: ExoLegModel) -> dict[str, Rollout]:
    rollouts = {}
    for i in range(args.rollouts):
        if args.source == "env":
            rollouts[f"pd_{i}"] = env_rollout(args.duration, seed=i, controller="pd")
        else:
            rollouts[f"pd_{i}"] = simulate_pd_rollout(
                args.duration, model=model, seed=i, adaptive=i % 2 == 1, controller="pd"
            )
    return rollouts


def _timed(function: Callable[[], object], repeat: int) -> tuple[list[float], list[float], object]:
    """Wall and process-CPU times [s] (all threads) of ``repeat`` calls, and the last result."""
    walls, cpus, result = [], [], None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = function()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return walls, cpus, result


def run(args: argparse.Namespace) -> int:
    if args.duration <= 0 or args.rollouts < 1 or args.repeat < 1 or args.sim_repeat < 1:
        print(
            f"error: need duration > 0 and rollouts, repeat, sim-repeat >= 1; got {vars(args)}",
            file=sys.stderr,
        )
        return 2
    model = load_model()
    sim_wall, sim_cpu, last = _timed(lambda: _simulate(args, model), args.sim_repeat)
    rollouts = cast(dict[str, Rollout], last)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        rec_wall, rec_cpu, _ = _timed(
            lambda: record_rollouts(rollouts, path, model=model), args.repeat
        )
        size = path.stat().st_size
    # Other processes slow both parts: the best times are the least disturbed; CPU time (of all
    # of this process's threads, Rerun's writers included) is the least sensitive to them.
    ratios = {
        "wall_best": min(rec_wall) / min(sim_wall),
        "wall_median": statistics.median(rec_wall) / statistics.median(sim_wall),
        "cpu_best": min(rec_cpu) / min(sim_cpu),
        "cpu_median": statistics.median(rec_cpu) / statistics.median(sim_cpu),
    }
    result = {
        "benchmark": "recording",
        "rollout_source": _SOURCES[args.source],
        "rollouts": args.rollouts,
        "simulated_s_per_rollout": args.duration,
        "control_steps_per_rollout": len(next(iter(rollouts.values()))),
        "simulation_wall_s": [round(t, 4) for t in sim_wall],
        "simulation_cpu_s": [round(t, 4) for t in sim_cpu],
        "recording_wall_s": [round(t, 4) for t in rec_wall],
        "recording_cpu_s": [round(t, 4) for t in rec_cpu],
        "recording_cpu_ms_per_rollout_best": round(1e3 * min(rec_cpu) / args.rollouts, 2),
        "ratio": {k: round(v, 4) for k, v in ratios.items()},
        "target_ratio": 0.1,
        "ok": ratios["wall_best"] <= 0.1 and ratios["cpu_best"] <= 0.1,
        "rrd_bytes": size,
    }
    print(json.dumps(result, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
