"""The ``exo`` command: one entry point, one subcommand per tool.

Each subcommand lives in its own module under ``tools/`` with ``build_parser`` and ``run``.
Every failure ends in one line on stderr and an exit code (:mod:`tools.errors`: 2 for bad input,
1 for an internal error, with the traceback only under ``--debug`` or ``EXO_DEBUG=1``).
"""

from __future__ import annotations

import importlib
import sys

from tools.arguments import Parser
from tools.errors import call, pop_debug

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "urdf": ("tools.urdf", "regenerate urdf/exo_leg.urdf from a parameters file (--check)"),
    "info": ("tools.info", "print the model summary and a dynamics self-check"),
    "reference": ("tools.reference", "peak torque the leader reference needs vs device limits"),
    "identify": ("tools.identify", "identify a subject from an excitation run, write its URDF"),
    "playback": ("tools.playback", "replay saved rollouts (.npz) in Rerun or write an .rrd"),
    "view": ("tools.view", "show the leg / animate a rollout in the browser (Meshcat, --html)"),
    "train": ("tools.train", "train a learned PD adapter (exo train td3 ...)"),
    "evaluate": ("tools.evaluate", "run controllers on the same subjects and seeds; table, JSON"),
    "demo": ("tools.demo", "PD vs computed torque vs the shipped TD3 adapter (plots, JSON)"),
    "study": (
        "tools.study",
        "the paper's comparison over seeds: PD, PPO, TD3 dense/sparse and the safe TD3",
    ),
    "sweep": ("tools.sweep", "train every point of a grid of configurations (TOML), on Ray"),
    "export": ("tools.export", "export a trained adapter: ONNX, NumPy weights, contract.json"),
    "run": ("tools.run_device", "the 500 Hz runtime over CAN against the simulated device"),
}


def main(argv: list[str] | None = None) -> int:
    argv, debug = pop_debug(list(sys.argv[1:] if argv is None else argv))
    parser = Parser(
        prog="exo",
        description="exo-pin command-line tools",
        epilog="--debug (anywhere) or EXO_DEBUG=1: print the traceback of an internal error",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        if argv and argv[0] != name:
            sub.add_parser(name, help=help_text, add_help=False)
            continue
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).build_parser(sub_parser)
    args = parser.parse_args(argv)
    tool = importlib.import_module(SUBCOMMANDS[args.command][0])
    return call(f"exo {args.command}", lambda: int(tool.run(args)), debug)


if __name__ == "__main__":
    raise SystemExit(main())
