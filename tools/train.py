"""``exo train ALGORITHM``: train a learned PD adapter (``td3``; more via :data:`TRAINERS`).

Examples::

    exo train td3 --reward sparse --seed 0 --steps 110000 --out runs/td3_sparse
    exo train td3 --reward sparse --seed 0 --steps 110000 --out runs/td3_sparse --resume
    exo train td3 --set optim.updates_per_frame=0.5 --set optim.gamma=0.99 --out runs/try

Each algorithm is a module with ``build_parser(parser)`` and ``run(args)``, listed in
:data:`TRAINERS`; adding one is one line there.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tools.arguments import Parser
from tools.errors import main_for

#: algorithm -> (module, one-line help)
TRAINERS: dict[str, tuple[str, str]] = {
    "td3": ("tools.train_td3", "TD3 PD adapter with torchrl (dense or sparse reward)"),
    "ppo": ("tools.train_ppo", "PPO PD adapter (TCN + Beta policy) on the batched env"),
}


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo train", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="algorithm", required=True, metavar="ALGORITHM")
    for name, (module, help_text) in TRAINERS.items():
        algo = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).build_parser(algo)
    return parser


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(TRAINERS[args.algorithm][0])
    return int(module.run(args))


def main(argv: list[str] | None = None) -> int:
    return main_for("exo train", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
