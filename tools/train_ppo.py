"""``exo train ppo``: train the PPO PD adapter (:func:`controllers.learning.ppo.train_ppo`).

The paper's PPO adapter: the last 50 frames of the state through a causal TCN (16/32/64/128
channels, kernel 3, receptive field 61), the PD scale in ``[0, 2]`` drawn from a Beta
distribution, trained with torchrl's ``ClipPPOLoss`` and ``GAE`` on the batched environment.
Writes ``OUT/ppo.pt`` and its JSON (configuration, seed, command, wall time, metrics) and the
resume state ``OUT/resume/``; ``--resume`` continues a killed run with the same options.

Examples::

    exo train ppo --seed 0 --steps 140800 --out runs/ppo
    exo train ppo --reward dense --set collector.num_envs=32 --set optim.lr=0.001 --out runs/dense
    exo train ppo --safe --seed 0 --out runs/ppo_safe   # the safe task: OUT/ppo_safe_sparse.pt
    exo train ppo --residual --seed 0 --out runs/ppo_residual   # OUT/ppo_residual_sparse.pt
"""

from __future__ import annotations

import argparse
import sys

from tools.arguments import Parser
from tools.errors import main_for
from tools.train_common import add_arguments, add_safe_argument, run_training


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo train ppo", description=__doc__.splitlines()[0])
    steps_help = (
        "decisions over all sub-envs (total_frames): control steps on the paper's task, one "
        "per 10 control steps with --safe"
    )
    from controllers.learning.ppo_config import RESIDUAL_PPO, SAFE_PPO

    add_arguments(parser, "PPOConfig", steps_help, "collector.num_envs=32")
    add_safe_argument(parser, SAFE_PPO, RESIDUAL_PPO)
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.learning.ppo import PPOConfig, checkpoint_name, train_ppo

    return run_training(args, "ppo", PPOConfig, train_ppo, checkpoint_name)


def main(argv: list[str] | None = None) -> int:
    return main_for("exo train ppo", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
