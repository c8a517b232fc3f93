"""``exo playback``: replay saved rollouts (``.npz``) in Rerun, or write them to an ``.rrd``.

Each rollout becomes one controller under ``/controllers/<name>`` (named from its
``meta["controller"]``, else the file name). Where there is a display (``--spawn``, or ``DISPLAY`` /
``WAYLAND_DISPLAY`` set) the Rerun viewer opens; headless, the recording is written to ``--rrd``
(default: the first rollout's path with ``.rrd``). Every file is checked before anything is
written, and the ``.rrd`` is written to a temporary file then renamed.

Examples::

    exo playback runs/pd.npz runs/td3.npz --rrd runs/compare.rrd
    exo playback runs/pd.npz --spawn
    exo playback runs/pd.npz --urdf my_leg.urdf      # draw this leg for every rollout

The 3D leg of each rollout is its own subject when its ``meta`` has ``subject_parameters`` (as
``exo evaluate --rollouts`` writes them), else the committed URDF.

Exit codes: 0 done, 2 bad input (missing, truncated or wrong-schema file), 1 the viewer failed.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Mapping
from pathlib import Path

from exo_pin.exceptions import CheckpointError, ExoPinError
from exo_pin.io import check_output
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.record.rerun_log import APPLICATION_ID, build_blueprint, log_rollouts, record_rollouts
from exo_pin.record.rollout import Rollout
from tools.arguments import Parser
from tools.errors import main_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo playback", description=__doc__.splitlines()[0])
    parser.add_argument(
        "rollouts",
        nargs="+",
        type=Path,
        metavar="ROLLOUT.npz",
        help="rollout files written by Rollout.save",
    )
    parser.add_argument(
        "--rrd",
        type=Path,
        default=None,
        help="write the recording here (default when headless: FIRST.rrd)",
    )
    parser.add_argument(
        "--spawn", action="store_true", help="open the Rerun viewer even if no DISPLAY is set"
    )
    parser.add_argument(
        "--no-spawn", action="store_true", help="never open the viewer (only write the .rrd)"
    )
    parser.add_argument(
        "--urdf",
        type=Path,
        default=None,
        help="URDF of the leg drawn in 3D (default urdf/exo_leg.urdf)",
    )
    parser.add_argument(
        "--no-desired-leg",
        action="store_true",
        help="do not draw the translucent leg at the desired angles",
    )
    return parser


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def load_rollouts(paths: list[Path]) -> dict[str, Rollout]:
    """Load rollout files, named from ``meta["controller"]`` (else the file stem), made unique.

    Raises:
        CheckpointError: a file is missing, truncated, or does not follow the schema.
    """
    named: dict[str, Rollout] = {}
    for path in paths:
        rollout = Rollout.load(path)
        label = str(rollout.meta.get("controller") or path.stem)
        base = re.sub(r"[^A-Za-z0-9_.\-]+", "_", label).strip("_") or "rollout"
        name, k = base, 2
        while name in named:
            name, k = f"{base}_{k}", k + 1
        named[name] = rollout
    return named


def subject_models(rollouts: dict[str, Rollout], default: ExoLegModel) -> dict[str, ExoLegModel]:
    """Each rollout's own leg (:meth:`Rollout.subject`, as ``exo evaluate`` stores it), else
    ``default``.

    Raises:
        CheckpointError: a rollout's stored subject is not a valid leg.
    """
    models = {}
    for name, rollout in rollouts.items():
        try:
            leg = rollout.subject()
        except ExoPinError as exc:
            raise CheckpointError(f"rollout {name!r}: {exc}") from exc
        models[name] = default if leg is None else load_model(leg, default.device)
    return models


def _spawn(rollouts: dict[str, Rollout], model: dict[str, ExoLegModel], desired_leg: bool) -> None:
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID)
    rec.spawn(default_blueprint=build_blueprint(list(rollouts)))
    log_rollouts(rec, rollouts, model=model, desired_leg=desired_leg)
    rec.flush()


def run(args: argparse.Namespace) -> int:
    if args.spawn and args.no_spawn:
        print("error: --spawn and --no-spawn contradict each other", file=sys.stderr)
        return 2
    spawn = args.spawn or (not args.no_spawn and has_display())
    target = args.rrd
    if target is None and not spawn:
        target = args.rollouts[0].with_suffix(".rrd")
    try:
        if target is not None:  # before any work; never over an input (the .npz, the URDF)
            check_output(target, inputs=[*args.rollouts, args.urdf], what="--rrd")
        rollouts = load_rollouts(args.rollouts)
        if args.urdf is not None:
            model = dict.fromkeys(rollouts, load_model(args.urdf))
        else:
            model = subject_models(rollouts, load_model())
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    desired_leg = not args.no_desired_leg
    if target is not None:
        try:
            record_rollouts(rollouts, target, model=model, desired_leg=desired_leg)
        except ExoPinError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        names = ", ".join(rollouts)
        print(
            f"wrote {target} ({len(rollouts)} rollout(s): {names}); open it with `rerun {target}`"
        )
    if spawn:
        try:
            _spawn(rollouts, model, desired_leg)
        except (RuntimeError, OSError) as exc:
            hint = "" if target is not None else "; without a display, use --rrd OUT.rrd"
            print(f"error: could not open the Rerun viewer: {exc}{hint}", file=sys.stderr)
            return 1
        print(f"sent {len(rollouts)} rollout(s) to the Rerun viewer")
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo playback", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
