"""What ``exo train td3`` and ``exo train ppo`` share: the options, ``--set``, the run and report.

Each algorithm's module names its configuration class, its training function and its checkpoint;
:func:`add_arguments` and :func:`run_training` do the rest.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import types
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from exo_pin.exceptions import ExoPinError
from exo_pin.io import check_output_folder
from tools.arguments import MAX_TRAIN_STEPS, bounded_int

#: Field types in words, for messages.
_TYPE_WORDS = {float: "a finite number (float)", int: "an integer", bool: "true or false"}


def _type_name(hint: Any) -> str:
    """A field type in words (``an integer``, ``tuple[float, float]``, ``str``)."""
    if hint in _TYPE_WORDS:
        return _TYPE_WORDS[hint]
    if get_origin(hint) is not None:
        return str(hint).replace("typing.", "")
    return str(getattr(hint, "__name__", hint))


def _coerce(item: str, key: str, value: Any, hint: Any) -> Any:
    """``value`` (parsed JSON) as the field's type ``hint``, or an error naming key and type."""
    origin, targs = get_origin(hint), get_args(hint)
    wanted = _type_name(hint)
    bad = ExoPinError(
        f"--set {item!r}: {key} expects {wanted}; got {type(value).__name__} {value!r}"
    )
    if origin in (types.UnionType, Union):
        if value is None and type(None) in targs:
            return None
        for option in targs:
            if option is type(None):
                continue
            try:
                return _coerce(item, key, value, option)
            except ExoPinError:
                continue
        raise bad
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad
        if len(targs) == 2 and targs[1] is Ellipsis:
            return tuple(_coerce(item, key, v, targs[0]) for v in value)
        if len(value) != len(targs):
            raise ExoPinError(
                f"--set {item!r}: {key} expects {len(targs)} values ({wanted}); got {len(value)}"
            )
        return tuple(_coerce(item, key, v, t) for v, t in zip(value, targs, strict=True))
    if hint is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        if not math.isfinite(value):
            raise bad
        return float(value)
    if hint is str:
        return value if isinstance(value, str) else json.dumps(value)
    return value


def parse_set(items: list[str], config_cls: type) -> dict[str, Any]:
    """``["FIELD=JSON", ...]`` -> overrides of ``config_cls``'s fields, each of the field's type.

    A value that is not JSON is taken as a string; JSON lists become tuples. Unknown fields, a
    value of another type (``gamma=abc``), and non-finite numbers (``lr_actor=nan``) raise
    :class:`ExoPinError` naming the field and the type expected.
    """
    names = {f.name for f in fields(config_cls)}
    hints = get_type_hints(config_cls)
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
        if key in hints:
            out[key] = _coerce(item, key, value, hints[key])
        else:
            out[key] = tuple(value) if isinstance(value, list) else value
    return out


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
        help=f"override any {config_name} field (JSON value), e.g. --set {set_example}",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run_training(
    args: argparse.Namespace,
    algorithm: str,
    config_cls: type,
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
        config = config_cls(**changes)
        check_output_folder(args.out, what="--out")
        argv = ["exo", "train", algorithm, "--reward", args.reward, "--seed", str(args.seed)]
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
