"""``exo run``: the 500 Hz runtime on a CAN bus, against the simulated device.

Examples::

    exo run --bus virtual --controller pd --duration 10 --json run.json
    exo run --bus virtual --controller exported:exported/td3 --latency 0.002 --encoder-bits 14
    exo run --bus virtual --fault silent_motor@1.0:1 --fault leader_freeze@2.0 --json faults.json
    exo run --bus udp --controller td3_residual --duration 10 --json own_process.json

The JSON holds ``loop`` (``period_us_p50``, ``jitter_us_p99``, ``compute_us_p99``,
``overrun_fraction``; compute is the reference, controller, supervisor, encoding and decoding, the
bus's own I/O apart in ``bus_io_us_p99`` and both together in ``cycle_us_p99``), ``stages`` (per-
stage compute times), ``controllers`` (the metrics of ``exo evaluate`` for the same episode: run
``exo evaluate --subjects 1 --latency ... --encoder-bits ...`` to compare), ``faults`` (each
injected fault, its deadline and when it was detected), ``health_events`` and
``supervisor_events``. Faults: ``KIND[@START[+DURATION]] [:JOINT][=VALUE]`` with KIND one of drop,
delay, silent_motor, bus_off, encoder_glitch, leader_freeze, overrun (docs/device.md). Exit codes:
0 done; 2 bad input; 3 the episode ended early (the leg left the range of motion).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from exo_pin.conventions import CYCLE_DURATION
from exo_pin.exceptions import ExoPinError
from tools.arguments import (
    MAX_CYCLE_DURATION,
    MAX_EPISODE_DURATION,
    MIN_CYCLE_DURATION,
    Parser,
    bounded_int,
    finite_float,
)
from tools.errors import main_for

#: Exit code when the run ended early (as ``exo evaluate``).
EXIT_FAILED = 3
#: ``--bus`` (``controllers.runtime.session.BUSES``, not imported here: ``exo --help`` stays
#: light) and how the summary names each.
BUS_NAMES = {"virtual": "virtual bus", "udp": "loopback bus (device in its own process)"}
BUSES = tuple(BUS_NAMES)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo run", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--bus",
        choices=BUSES,
        default="virtual",
        help="virtual: the simulated device in this process; udp: in its own process, on a "
        "loopback-only bus (the same run; the runtime alone in this process)",
    )
    parser.add_argument(
        "--controller", default="pd", help="pd, td3[:CKPT], const:A, exported[:onnx]:DIR"
    )
    parser.add_argument(
        "--duration",
        type=finite_float(0.0, MAX_EPISODE_DURATION, low_open=True, unit="s"),
        default=10.0,
        help="run length [s]",
    )
    parser.add_argument(
        "--cycle",
        type=finite_float(MIN_CYCLE_DURATION, MAX_CYCLE_DURATION, unit="s"),
        default=CYCLE_DURATION,
        help="gait cycle [s]",
    )
    parser.add_argument("--subject", type=Path, default=None, help="parameters file or URDF")
    parser.add_argument("--seed", type=bounded_int(0), default=0, help="exo evaluate's --seed")
    parser.add_argument("--clean", action="store_true", help="no wearer torque, no disturbance")
    parser.add_argument(
        "--latency", type=finite_float(0.0, 1.0, unit="s"), default=0.0, help="bus latency [s]"
    )
    parser.add_argument(
        "--encoder-bits", type=bounded_int(1, 32), default=None, help="encoder counts 2**BITS"
    )
    parser.add_argument(
        "--fault", action="append", default=[], help="inject a fault (repeatable, see above)"
    )
    parser.add_argument(
        "--realtime",
        type=bounded_int(1, 99),
        default=None,
        metavar="PRIORITY",
        help="run the loop under SCHED_FIFO at this priority (needs CAP_SYS_NICE)",
    )
    parser.add_argument(
        "--no-supervisor",
        action="store_true",
        help="send the controller's torque unsupervised (simulated device only; for tests)",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the results ('-': stdout)")
    parser.add_argument("--rrd", type=Path, default=None, help="write a Rerun recording")
    parser.add_argument(
        "--live",
        default=None,
        metavar="URL",
        help="stream the run's angles and torques to a Rerun viewer while it runs (50 Hz), "
        "e.g. rerun+http://127.0.0.1:9876/proxy (start the viewer with `rerun`)",
    )
    parser.epilog = "exit codes: 0 done; 2 bad input; 3 the episode ended early"
    return parser


def json_ready(result: dict[str, Any]) -> dict[str, Any]:
    """The result without arrays and objects (what ``--json`` holds)."""
    return {k: v for k, v in result.items() if k not in ("rollout", "model", "signals")}


def run(args: argparse.Namespace) -> int:
    from controllers.evaluation import evaluation_config, evaluation_seed
    from controllers.runtime.session import run_virtual, standard_supervisor
    from exo_pin.device.faults import Fault
    from exo_pin.io import check_output, is_stdout, write_text_output

    stream = sys.stderr if is_stdout(args.json) else sys.stdout
    try:
        faults = [Fault.parse(text) for text in args.fault]
        inputs = [args.subject] if args.subject is not None else []
        if args.json is not None:
            check_output(args.json, inputs=inputs, what="--json", allow_stdout=True)
        if args.rrd is not None:
            check_output(args.rrd, inputs=inputs, what="--rrd")
        config = evaluation_config(
            subject_file=args.subject,
            clean=args.clean,
            episode_duration=args.duration,
            cycle_duration=args.cycle,
            encoder_bits=args.encoder_bits,
        )
        result = run_virtual(
            args.controller,
            config,
            evaluation_seed(args.seed, 0),
            latency=args.latency,
            faults=faults,
            supervisor=None if args.no_supervisor else standard_supervisor,
            realtime_priority=args.realtime,
            bus=args.bus,
            live=args.live,
        )
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    loop = result["loop"]
    name, metrics = next(iter(result["controllers"].items()))
    rmse = metrics["rmse_deg"]
    tracking = (
        f"RMSE hip {rmse['hip']:.3f} deg, knee {rmse['knee']:.3f} deg"
        if rmse is not None
        else "FAILED: " + "; ".join(f["reason"] for f in metrics["failed_episodes"])
    )
    print(
        f"{name} on the {BUS_NAMES[args.bus]} for {args.duration:g} s: period p50 "
        f"{loop['period_us_p50']:.0f} us, jitter p99 {loop['jitter_us_p99']:.0f} us, compute "
        f"p99 {loop['compute_us_p99']:.0f} us (bus I/O p99 {loop['bus_io_us_p99']:.0f} us), "
        f"overruns {100 * loop['overrun_fraction']:.2f} %; "
        f"{tracking}",
        file=stream,
    )
    for fault in result["faults"]:
        seen = fault["detected_s"]
        print(
            f"fault {fault['kind']} at {fault['start_s']:g} s: "
            + ("NOT detected" if seen is None else f"detected after {fault['latency_s']:.4f} s")
            + f" (deadline {fault['deadline_s']:.4f} s)",
            file=stream,
        )
    for event in result["supervisor_events"]:
        print(
            f"supervisor {event['t_s']:.3f} s: {event['from']} -> {event['to']} "
            f"({event['reason']})",
            file=stream,
        )
    for warning in result["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    if args.json is not None:
        write_text_output(args.json, json.dumps(json_ready(result), indent=2) + "\n")
        if not is_stdout(args.json):
            print(f"wrote {args.json}", file=stream)
    if args.rrd is not None:
        from exo_pin.record.rerun_log import record_rollouts

        record_rollouts({f"run_{name}": result["rollout"]}, args.rrd, model=result["model"])
        print(f"wrote {args.rrd}", file=stream)
    return EXIT_FAILED if metrics["status"] == "failed" else 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo run", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
