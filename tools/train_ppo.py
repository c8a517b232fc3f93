"""``exo train ppo``: train the PPO PD adapter (:func:`controllers.ppo.train_ppo`).

The paper's PPO adapter: the last 50 frames of the state through a causal TCN (16/32/64/128
channels, kernel 3, receptive field 61), the PD scale in ``[0, 2]`` drawn from a Beta
distribution, trained with torchrl's ``ClipPPOLoss`` and ``GAE`` on the batched environment.
Writes ``OUT/ppo.pt`` and its JSON (configuration, seed, command, wall time, metrics) and the
resume state ``OUT/resume/``; ``--resume`` continues a killed run with the same options.

Examples::

    exo train ppo --seed 0 --steps 140800 --out runs/ppo
    exo train ppo --reward dense --set num_envs=32 --set lr=0.001 --out runs/ppo_dense
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from exo_pin.exceptions import ExoPinError


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["FIELD=JSON", ...]`` -> PPOConfig overrides (unknown fields are an error)."""
    from controllers.ppo import PPOConfig

    names = {f.name for f in fields(PPOConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in names:
            raise ExoPinError(
                f"--set {item!r}: expected FIELD=VALUE with FIELD one of {sorted(names)}"
            )
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="exo train ppo", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--reward", choices=("sparse", "dense"), default="sparse")
    parser.add_argument("--seed", type=int, default=0, help="run seed (0-999)")
    parser.add_argument(
        "--steps", type=int, default=None, help="control steps over all sub-envs (total_frames)"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any PPOConfig field (JSON value), e.g. --set num_envs=32",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.ppo import PPOConfig, train_ppo

    try:
        changes = parse_set(args.set)
        changes.update({"reward": args.reward, "seed": args.seed})
        if args.steps is not None:
            changes["total_frames"] = args.steps
        config = PPOConfig(**changes)
        argv = ["exo", "train", "ppo", "--reward", args.reward, "--seed", str(args.seed)]
        if args.steps is not None:
            argv += ["--steps", str(args.steps)]
        for item in args.set:
            argv += ["--set", item]
        argv += ["--out", str(args.out)]
        metrics = train_ppo(
            config,
            args.out,
            resume=args.resume,
            progress=not args.no_progress,
            command=shlex.join(argv),
        )
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    final = metrics.get("final", {})
    summary = {
        "checkpoint": str(args.out / "ppo.pt"),
        "wall_time_s": metrics["wall_time_s"],
        "frames": metrics["frames"],
        "validation_rmse_sum_deg": final.get("rmse_sum_deg"),
        "validation_pd_rmse_sum_deg": metrics["validation_pd"]["rmse_sum_deg"],
    }
    print(json.dumps(summary, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
