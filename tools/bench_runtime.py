"""The 500 Hz runtime on the virtual bus: timing, tracking against ``exo evaluate``, faults (JSON).

``python -m tools.bench_runtime`` runs, in one command:

1. a bare sleep-then-spin loop (no work) for ``--bare`` seconds: the machine's own jitter;
2. PD and the exported adapter (``exo export --controller ADAPTER``, default the shipped residual
   adapter ``td3_residual``, into a temporary folder; any exported adapter runs, the safe ones
   clipped to the certified bound of the loop with the bus latency's delay, docs/device.md)
   for ``--duration`` seconds each on the simulated device, supervised: loop period, jitter,
   compute per cycle (reference, controller, supervisor, encode/decode), overruns; their tracking
   RMSE beside ``exo evaluate``'s on the same episode, latency and quantisation, unsupervised too
   (the pipeline alone) over ``--pipeline`` seconds;
3. the same two with the device in its own process (``exo run --bus udp``: a loopback-only
   bus, the runtime alone in this process and off the device's core) for ``--own-process``
   seconds each: the same loop statistics and tracking, checked against the same thresholds in
   ``own_process_targets`` (reported beside ``targets``, not in ``all_met``: the issue's targets
   are the virtual bus's, and the UDP bus's own frames cost more to read and send than the
   virtual bus's, docs/device.md);
4. each fault kind injected once (``--fault-duration`` s runs): detected within its deadline,
   no torque over the supervisor's limits.

Targets (issue 18): jitter p99 <= 400 us and <= 2x the bare loop's; compute p99 <= 300 us for PD
and the adapter (compute as the issue lists it, estimator, controller, supervisor and
encode/decode: each run's ``loop`` also holds the bus's own I/O, ``bus_io_us_p99``, and the two
together, ``cycle_us_p99``, docs/device.md); overruns <= 0.5 %; RMSE within 5 % of ``exo
evaluate``; every fault detected in time with no torque over the limits. Timings depend on the
machine's load: ``--realtime P`` runs the timed loops (not the evaluations) under ``SCHED_FIFO``
priority P (docs/device.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from typing import Any

import numpy as np

from controllers.evaluation import evaluate, evaluation_config, evaluation_seed
from controllers.learning.export import export_policy
from controllers.runtime.clock import bare_loop, realtime
from controllers.runtime.session import run_virtual, standard_supervisor
from controllers.runtime.supervisor_limits import SupervisorLimits
from exo_pin.device.faults import FAULT_KINDS, Fault
from exo_pin.model.parameters import DeviceParameters

#: The faults injected (each in its own run), at 40 % of the run.
FAULT_VALUES = {"drop": 0.5, "delay": 4.0, "encoder_glitch": 0.3, "overrun": 0.005}
FAULT_DURATIONS = {"delay": 0.02, "encoder_glitch": 0.002, "overrun": 0.02}


def _rmse_ratio(run: dict[str, float] | None, sim: dict[str, float] | None) -> float | None:
    if run is None or sim is None:
        return None
    return max(abs(run[j] / sim[j] - 1.0) for j in ("hip", "knee"))


def _tracking(
    spec: str,
    duration: float,
    latency: float,
    bits: int,
    supervised: bool,
    rt: int | None,
    bus: str = "virtual",
) -> dict[str, Any]:
    config = evaluation_config(episode_duration=duration, encoder_bits=bits)
    run = run_virtual(
        spec,
        config,
        evaluation_seed(0, 0),
        bus=bus,
        latency=latency,
        supervisor=standard_supervisor if supervised else None,
        realtime_priority=rt,
    )
    sim = evaluate(
        [spec],
        n_subjects=1,
        episode_duration=duration,
        latency=latency,
        encoder_bits=bits,
    )
    name = next(iter(run["controllers"]))
    ours = run["controllers"][name]["rmse_deg"]
    theirs = sim["controllers"][name]["rmse_deg"]
    out = {
        "rmse_deg": ours,
        "evaluate_rmse_deg": theirs,
        "max_relative_difference": _rmse_ratio(ours, theirs),
        "status": run["controllers"][name]["status"],
    }
    if supervised:  # the supervisor's guard acts as exo evaluate's guarded:SPEC (beside it)
        guarded = evaluate(
            [f"guarded:{spec}"],
            n_subjects=1,
            episode_duration=duration,
            latency=latency,
            encoder_bits=bits,
        )
        out["evaluate_guarded_rmse_deg"] = guarded["controllers"][f"guarded:{name}"]["rmse_deg"]
        out["loop"] = run["loop"]
        out["stages"] = run["stages"]
        out["supervisor_events"] = run["supervisor_events"][:20]
    return out


def _fault(kind: str, duration: float, rt: int | None) -> dict[str, Any]:
    fault = Fault(
        kind,
        start=0.4 * duration,
        duration=FAULT_DURATIONS.get(kind, float("inf")),
        joint=1,
        value=FAULT_VALUES.get(kind, 0.0),
    )
    config = evaluation_config(episode_duration=duration)
    run = run_virtual(
        "pd",
        config,
        evaluation_seed(0, 0),
        faults=[fault],
        supervisor=standard_supervisor,
        realtime_priority=rt,
    )
    limits = SupervisorLimits.from_device(DeviceParameters())
    sent = run["signals"]["tau_sent"]
    ok = sent[np.isfinite(sent).all(axis=1)]
    over_torque = bool(np.any(np.abs(ok) > np.array(limits.torque_max) + 1e-9))
    step = float(np.abs(np.diff(ok, axis=0)).max()) if len(ok) > 1 else 0.0
    over_rate = step > max(limits.torque_rate_max) * config.control_dt + 1e-9
    (report,) = run["faults"]
    return {
        **report,
        "torque_over_limit": over_torque,
        "torque_rate_over_limit": bool(over_rate),
        "supervisor_end_state": run["supervisor_events"][-1]["to"],
        "supervisor_fault": next(
            (e["reason"] for e in run["supervisor_events"] if e["to"] == "fault"), None
        ),
    }


def _target(value: float | None, limit: float, *, below: bool = True) -> dict[str, Any]:
    met = value is not None and (value <= limit if below else value >= limit)
    return {"value": value, "target": limit, "met": bool(met)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m tools.bench_runtime")
    parser.add_argument("--duration", type=float, default=60.0, help="timed runs [s]")
    parser.add_argument("--bare", type=float, default=20.0, help="bare loop [s]")
    parser.add_argument("--pipeline", type=float, default=10.0, help="unsupervised runs [s]")
    parser.add_argument(
        "--own-process",
        type=float,
        default=20.0,
        help="runs with the device in its own process [s]",
    )
    parser.add_argument("--fault-duration", type=float, default=1.0, help="fault runs [s]")
    parser.add_argument("--latency", type=float, default=0.002, help="bus latency [s]")
    parser.add_argument("--encoder-bits", type=int, default=14, help="encoder bits")
    parser.add_argument("--realtime", type=int, default=None, help="SCHED_FIFO priority")
    parser.add_argument(
        "--adapter",
        default="td3_residual",
        help="the adapter exported and run (exo export --controller), default td3_residual",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with realtime(args.realtime):
        bare = bare_loop(args.bare, 500.0)
    with tempfile.TemporaryDirectory() as folder:
        export_policy(args.adapter, folder)
        exported = f"exported:{folder}"
        runs = {
            name: _tracking(
                spec, args.duration, args.latency, args.encoder_bits, True, args.realtime
            )
            for name, spec in (("pd", "pd"), ("exported", exported))
        }
        pipeline = {
            name: _tracking(spec, args.pipeline, args.latency, args.encoder_bits, False, None)
            for name, spec in (("pd", "pd"), ("exported", exported))
        }
        own_process = {
            name: _tracking(
                spec, args.own_process, args.latency, args.encoder_bits, True, args.realtime, "udp"
            )
            for name, spec in (("pd", "pd"), ("exported", exported))
        }
    faults = {kind: _fault(kind, args.fault_duration, args.realtime) for kind in FAULT_KINDS}
    targets: dict[str, Any] = {}
    own_targets: dict[str, Any] = {}
    for into, layout in ((targets, runs), (own_targets, own_process)):
        for name, res in layout.items():
            loop = res["loop"]
            into[f"{name}_jitter_us_p99"] = _target(loop["jitter_us_p99"], 400.0)
            into[f"{name}_jitter_vs_bare"] = _target(
                loop["jitter_us_p99"] / max(bare["jitter_us_p99"], 1e-3), 2.0
            )
            into[f"{name}_compute_us_p99"] = _target(loop["compute_us_p99"], 300.0)
            into[f"{name}_overrun_fraction"] = _target(loop["overrun_fraction"], 0.005)
            into[f"{name}_rmse_vs_evaluate"] = _target(res["max_relative_difference"], 0.05)
    for name, res in pipeline.items():
        targets[f"{name}_pipeline_rmse_vs_evaluate"] = _target(res["max_relative_difference"], 0.05)
    targets["faults_detected_in_time"] = _target(
        float(all(f["in_time"] for f in faults.values())), 1.0, below=False
    )
    targets["faults_no_torque_over_limits"] = _target(
        float(
            not any(f["torque_over_limit"] or f["torque_rate_over_limit"] for f in faults.values())
        ),
        1.0,
        below=False,
    )
    result = {
        "machine": {
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
            "realtime_priority": args.realtime,
        },
        "settings": vars(args),
        "bare_loop": bare,
        "runs": runs,
        "pipeline": pipeline,
        "own_process": own_process,
        "faults": faults,
        "targets": targets,
        "all_met": all(t["met"] for t in targets.values()),
        "own_process_targets": own_targets,
    }
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
