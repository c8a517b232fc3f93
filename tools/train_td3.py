"""``exo train td3``: train the TD3 PD adapter (:func:`controllers.learning.td3.train_td3`).

``--safe`` trains the safe adapter (the certified bound and smoothness in the loop, on the
suite's training split: ``docs/safe_adaptation.md``) into ``OUT/td3_safe_<reward>.pt``.
``--pipelined`` collects in a process beside the learner (``collector.pipelined``).

Writes ``OUT/td3_<reward>.pt`` and its JSON (configuration, seed, command, wall time, metrics),
the resume state ``OUT/resume/`` and a per-episode log ``OUT/log.jsonl``. ``--resume`` continues
a killed run with the same options.
"""

from __future__ import annotations

import argparse
import sys

from tools.arguments import Parser
from tools.errors import main_for
from tools.train_common import add_arguments, add_safe_argument, run_training


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo train td3", description=__doc__.splitlines()[0])
    steps_help = (
        "policy decisions (transitions) to collect, each held for action_repeat (10) "
        "control steps; default 33000 (150 episodes)"
    )
    from controllers.learning.td3_config import RESIDUAL_TASK, SAFE_TASK

    add_arguments(parser, "TD3Config", steps_help, "optim.gamma=0.99")
    add_safe_argument(parser, SAFE_TASK, RESIDUAL_TASK)
    parser.add_argument(
        "--pipelined",
        action="store_true",
        help="collect in a process beside the learner, one episode ahead (both cores; "
        "deterministic, but another mode than the default: docs/training.md)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.learning.td3 import TD3Config, checkpoint_name, train_td3

    return run_training(args, "td3", TD3Config, train_td3, checkpoint_name)


def main(argv: list[str] | None = None) -> int:
    return main_for("exo train td3", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
