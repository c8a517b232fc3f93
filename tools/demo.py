"""``exo demo``: PD vs computed torque vs the shipped TD3 adapter on the real gait cycle.

Runs :func:`controllers.evaluation.evaluate` with ``pd,ct,td3`` on the bundled real gait cycle,
a few randomised subjects (unseen in training) and the default scenario (weakened, mildly
spastic wearer; torque noise and pushes), then writes into ``--out`` (default ``demo_out/``):
``metrics.json``, ``fig4_tracking.png``, ``fig5_tracking_error.png``, ``demo.rrd`` (Rerun, open
with ``rerun demo_out/demo.rrd``) and the rollouts as NPZ. No training needed. Exit codes as
``exo evaluate``: 0, 2 bad input, 3 a controller failed (an episode ended early; its row shows
``FAILED``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from exo_pin.exceptions import ExoPinError
from tools.arguments import MAX_SUBJECTS, Parser, bounded_int
from tools.errors import main_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    parser.add_argument(
        "--subjects", type=bounded_int(1, MAX_SUBJECTS), default=3, help="randomised subjects"
    )
    parser.add_argument("--seed", type=bounded_int(0), default=0, help="evaluation seed")
    parser.add_argument(
        "--controllers", default="pd,ct,td3", help="controllers (default pd,ct,td3)"
    )
    parser.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.evaluation import evaluate
    from exo_pin.io import check_output_folder
    from tools.evaluate import EXIT_FAILED, check_outputs, format_table, write_outputs

    t0 = time.perf_counter()
    out: Path = args.out
    try:
        specs = [s.strip() for s in args.controllers.split(",") if s.strip()]
        check_output_folder(out, what="--out")
        outputs = argparse.Namespace(
            json=out / "metrics.json",
            plots=out,
            rrd=None if args.no_rrd else out / "demo.rrd",
            rollouts=out / "rollouts",
        )
        inputs = [Path(arg) for _, _, arg in (spec.partition(":") for spec in specs) if arg]
        check_outputs(outputs, [*inputs, *(p.with_suffix(".json") for p in inputs)])
        result = evaluate(specs, reference="gait", n_subjects=args.subjects, seed=args.seed)
        print(
            f"exo-pin demo: {', '.join(specs)} on the bundled real gait cycle (1.1 s stride), "
            f"{args.subjects} randomised subjects unseen in training, default scenario"
        )
        print(format_table(result["controllers"]))
        written = write_outputs(result, outputs)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote into {out.resolve()}:")
    for path in written:
        if path.parent.name != "rollouts":
            print(f"  {path.name}")
    print(f"  rollouts/ ({sum(p.parent.name == 'rollouts' for p in written)} NPZ files)")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    if result["status"] == "failed":
        print(
            f"error: controller(s) {', '.join(result['failed_controllers'])} failed: an episode "
            f"ended early (exit code {EXIT_FAILED})",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo demo", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
