"""What ``exo train td3`` and ``exo train ppo`` share: the options, ``--set``, the run and report.

Each algorithm's module names its configuration class, its training function and its checkpoint;
:func:`add_arguments` and :func:`run_training` do the rest.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controllers.learning.overrides import parse_set
from exo_pin.exceptions import ExoPinError, ParameterError
from exo_pin.io import check_output_folder
from tools.arguments import MAX_TRAIN_STEPS, bounded_int

if TYPE_CHECKING:
    from controllers.learning.config import TrainingConfig


def add_arguments(
    parser: argparse.ArgumentParser, config_name: str, steps_help: str, set_example: str
) -> argparse.ArgumentParser:
    """The options every trainer takes: ``--reward --seed --steps --out --resume --set``."""
    parser.add_argument("--reward", choices=("sparse", "dense"), default="sparse")
    parser.add_argument("--seed", type=bounded_int(0, 999), default=0, help="run seed (0-999)")
    parser.add_argument(
        "--steps", type=bounded_int(1, MAX_TRAIN_STEPS), default=None, help=steps_help
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=(
            f"override any {config_name} field (JSON value), by its path group.name or its "
            f"bare name, e.g. --set {set_example}; the fields are listed in docs/training.md"
        ),
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def add_safe_argument(
    parser: argparse.ArgumentParser,
    preset: dict[str, object],
    residual: dict[str, object] | None = None,
) -> None:
    """``--safe``: start from ``preset`` (the safe task); with ``residual``, ``--residual`` starts
    from it (the residual adapter's task); ``--set`` still overrides either."""
    names = ", ".join(f"{k}={v}" for k, v in preset.items())
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--safe",
        action="store_true",
        help=f"train the safe adapter (docs/safe_adaptation.md): {names}",
    )
    parser.set_defaults(safe_preset=preset, residual=False)
    if residual is not None:
        extra = ", ".join(f"{k}={v}" for k, v in residual.items() if preset.get(k) != v)
        group.add_argument(
            "--residual",
            action="store_true",
            help=f"train the residual adapter (docs/safe_adaptation.md): --safe with {extra}",
        )
        parser.set_defaults(residual_preset=residual)


def with_preset(
    config_cls: type[TrainingConfig], preset: dict[str, Any], changes: dict[str, Any]
) -> dict[str, Any]:
    """``changes`` over ``preset``: a preset field that ``changes`` names (by path or bare name)
    is left out, so the configuration never gets the same field twice and the change wins."""
    leaves = config_cls.field_paths()
    given = {leaves[k] for k in changes}
    return {**{k: v for k, v in preset.items() if leaves[k] not in given}, **changes}


def run_training(
    args: argparse.Namespace,
    algorithm: str,
    config_cls: type[TrainingConfig],
    train: Callable[..., dict[str, Any]],
    checkpoint: Callable[[Any], str],
) -> int:
    """Build the configuration from ``args``, train, print a JSON summary; 2 on a bad request.

    Args:
        args: Parsed :func:`add_arguments` options.
        algorithm: ``td3`` or ``ppo`` (recorded in the command line stored with the run).
        config_cls: The configuration dataclass.
        train: ``train(config, out_dir, resume=, progress=, command=) -> metrics``.
        checkpoint: File name of the trained checkpoint for a configuration.
    """
    try:
        changes = parse_set(args.set, config_cls)
        changes.update({"reward": args.reward, "seed": args.seed})
        if args.steps is not None:
            changes["total_frames"] = args.steps
        flag, preset = None, None
        if getattr(args, "safe", False):
            flag, preset = "--safe", args.safe_preset
        elif getattr(args, "residual", False):
            flag, preset = "--residual", args.residual_preset
        if preset is not None:  # --steps, like --set, wins over the preset's budget
            changes = with_preset(config_cls, preset, changes)
        pipelined = getattr(args, "pipelined", False)
        if pipelined:
            if "pipelined" in changes:
                raise ParameterError(
                    "pipelined is given twice (--pipelined and --set); give one of them"
                )
            changes["pipelined"] = True
        config = config_cls(**changes)
        check_output_folder(args.out, what="--out")
        argv = ["exo", "train", algorithm, "--reward", args.reward, "--seed", str(args.seed)]
        if flag is not None:
            argv.append(flag)
        if pipelined:
            argv.append("--pipelined")
        if args.steps is not None:
            argv += ["--steps", str(args.steps)]
        for item in args.set:
            argv += ["--set", item]
        argv += ["--out", str(args.out)]
        metrics = train(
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
        "checkpoint": str(args.out / checkpoint(config)),
        "wall_time_s": metrics["wall_time_s"],
        "frames": metrics["frames"],
        "validation_rmse_sum_deg": final.get("rmse_sum_deg"),
        "validation_pd_rmse_sum_deg": metrics["validation_pd"]["rmse_sum_deg"],
    }
    print(json.dumps(summary, indent=2))
    return 0
