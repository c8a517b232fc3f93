"""``exo train td3``: train the TD3 PD adapter (:func:`controllers.td3.train_td3`).

Writes ``OUT/td3_<reward>.pt`` and its JSON (configuration, seed, command, wall time, metrics),
the resume state ``OUT/resume/`` and a per-episode log ``OUT/log.jsonl``. ``--resume`` continues
a killed run with the same options.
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


def _parse_set(items: list[str]) -> dict[str, Any]:
    from controllers.td3 import TD3Config

    names = {f.name for f in fields(TD3Config)}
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
        prog="exo train td3", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--reward", choices=("sparse", "dense"), default="sparse")
    parser.add_argument("--seed", type=int, default=0, help="run seed (0-999)")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="policy decisions (transitions) to collect, each held for action_repeat (10) "
        "control steps; default 33000 (150 episodes)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override any TD3Config field (JSON value), e.g. --set gamma=0.99",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.td3 import TD3Config, train_td3

    try:
        changes = _parse_set(args.set)
        changes.update({"reward": args.reward, "seed": args.seed})
        if args.steps is not None:
            changes["total_frames"] = args.steps
        config = TD3Config(**changes)
        argv = ["exo", "train", "td3", "--reward", args.reward, "--seed", str(args.seed)]
        if args.steps is not None:
            argv += ["--steps", str(args.steps)]
        for item in args.set:
            argv += ["--set", item]
        argv += ["--out", str(args.out)]
        metrics = train_td3(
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
        "checkpoint": str(args.out / f"td3_{config.reward}.pt"),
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
