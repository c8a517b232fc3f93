"""Benchmark: the safe task's trade-off for a constant action (JSON on stdout).

For each constant action ``u`` (``--actions``: the scale, clipped to each wearer's certified
bound, as ``exo train td3 --safe`` applies it; with ``--fraction``, a fraction of the bound), on
``--episodes`` training episodes of the safe task (the suite's training split, drawn per episode
by seed): the tracking reward and the smoothness penalty per decision at the task's weight; and
on as many validation episodes (one per training condition, in turn), the summed RMSE and the HF
fraction of the applied torque (``controllers.smoothness``) relative to PD's on the same
episodes. It is how the weight of ``--safe`` was chosen (``docs/safe_adaptation.md``).

    python -m tools.bench_safe_task [--episodes 6] [--actions 1,1.25,1.5,2] [--reward dense]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError
from tools.arguments import Parser, bounded_int
from tools.errors import main_for


def _actions(text: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None
    bad = [v for v in values if not 0.3 <= v <= 2.0]
    if not values or bad:
        raise argparse.ArgumentTypeError(
            f"{text!r}: every action must be in [0.3, 2] (the --safe bounds; with --fraction, "
            "at most 1)"
        )
    return values


def _rollout(wrapper: Any, u: np.ndarray, seed: int) -> tuple[float, float, int]:
    """One training episode at the constant fraction ``u``: tracking reward, penalty, decisions."""
    wrapper.reset(seed=seed)
    reward = penalty = 0.0
    decisions = 0
    while True:
        _, r, term, trunc, info = wrapper.step(u)
        reward += r + info["smoothness_penalty"]
        penalty += info["smoothness_penalty"]
        decisions += 1
        if term or trunc:
            return reward, penalty, decisions


def _constant(u: np.ndarray) -> Any:
    """A policy that always answers ``u``."""
    return lambda obs: u


def run(args: argparse.Namespace) -> int:
    from controllers.adapter import AdapterConfig, PDAdapter
    from controllers.learning.safe_task import (
        ConditionMixture,
        SafeAdapterWrapper,
        mixture_configs,
        mixture_validation,
    )
    from controllers.learning.td3_config import SAFE_TASK, TD3Config
    from controllers.pd import PD

    changes: dict[str, Any] = {**SAFE_TASK, "reward": args.reward}
    if args.fraction:
        if max(args.actions) > 1.0:
            raise ParameterError(f"--fraction: actions {args.actions} must be at most 1")
        changes.update({"task.safety": "fraction", "task.bounds": (0.3, 1.0)})
    config = TD3Config(**changes)
    task = config.task
    repeat = config.collector.action_repeat
    wrapper = SafeAdapterWrapper(
        ConditionMixture(mixture_configs(task)),
        task.bounds,
        task.kp,
        task.kd,
        repeat,
        task.smoothness_weight,
        relative=args.fraction,
    )
    pd = mixture_validation(PD(task.kp, task.kd), task, args.episodes)
    rows: dict[str, Any] = {}
    for v in args.actions:
        u = np.array([v, v])
        reward = penalty = 0.0
        decisions = 0
        for seed in range(args.episodes):
            r, p, n = _rollout(wrapper, u, seed)
            reward, penalty, decisions = reward + r, penalty + p, decisions + n
        adapter = PDAdapter(
            _constant(u),
            task.bounds,
            hold_steps=repeat,
            config=AdapterConfig.safe(args.fraction),
        )
        val = mixture_validation(adapter, task, args.episodes)
        rows[f"{v:g}"] = {
            "tracking_reward_per_decision": round(reward / decisions, 4),
            "penalty_per_decision": round(penalty / decisions, 4),
            "net_per_decision": round((reward - penalty) / decisions, 4),
            "validation_rmse_vs_pd": round(val["rmse_sum_deg"] / pd["rmse_sum_deg"], 4),
            "hf_fraction_vs_pd": {
                j: round(val[f"hf_fraction_{j}"] / pd[f"hf_fraction_{j}"], 3) for j in JOINTS
            },
        }
    out = {
        "weight": task.smoothness_weight,
        "reward": args.reward,
        "action": "fraction of the bound" if args.fraction else "scale, clipped to the bound",
        "episodes": args.episodes,
        "pd_validation_rmse_sum_deg": round(pd["rmse_sum_deg"], 4),
        "actions": rows,
    }
    print(json.dumps(out, indent=2))
    return 0


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(
        prog="python -m tools.bench_safe_task", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--episodes", type=bounded_int(1, 100), default=6, help="episodes each")
    parser.add_argument("--actions", type=_actions, default=[1.0, 1.25, 1.5, 2.0])
    parser.add_argument("--fraction", action="store_true", help="actions are fractions of b")
    parser.add_argument("--reward", choices=("sparse", "dense"), default="dense")
    return parser


def main(argv: list[str] | None = None) -> int:
    return main_for("bench_safe_task", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
