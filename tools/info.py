"""``exo info``: print the model summary and a dynamics self-check (ABA inverts RNEA)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from exo_pin.exceptions import ExoPinError
from exo_pin.model.leg import load_model
from tools.arguments import Parser
from tools.errors import main_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo info", description=__doc__)
    parser.add_argument("--urdf", type=Path, default=None, help="URDF to load (default: committed)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random states checked")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        model = load_model(args.urdf)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(model.summary())
    rng = np.random.default_rng(args.seed)
    worst = 0.0
    lim = model.limits
    for _ in range(1000):
        q = rng.uniform(lim.lower, lim.upper)
        v = rng.uniform(-lim.velocity, lim.velocity)
        a = rng.normal(0, 20, 2)
        worst = max(
            worst,
            float(np.abs(model.forward_dynamics(q, v, model.inverse_dynamics(q, v, a)) - a).max()),
        )
    print(f"dynamics check: max |aba(rnea(a)) - a| over 1000 random states = {worst:.2e} rad/s^2")
    return 0 if worst < 1e-8 else 1


def main(argv: list[str] | None = None) -> int:
    return main_for("exo info", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
