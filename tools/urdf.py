"""``exo urdf``: regenerate ``urdf/exo_leg.urdf`` from a parameters file, or check it is current.

Examples::

    exo urdf                                  # urdf/default.toml -> urdf/exo_leg.urdf
    exo urdf --params my_subject.yaml -o my_leg.urdf
    exo urdf --check                          # exit 1 if the committed URDF is stale
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exo_pin.exceptions import ExoPinError
from exo_pin.io import check_output, is_stdout, write_text_output
from exo_pin.model.leg import DEFAULT_PARAMETERS, DEFAULT_URDF, load_model
from exo_pin.model.parameter_files import load_parameters
from exo_pin.model.urdf_gen import generate_urdf
from tools.arguments import Parser
from tools.errors import main_for


def _relative(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(DEFAULT_URDF.parent.parent))
    except ValueError:
        return str(path)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo urdf", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--params",
        type=Path,
        default=DEFAULT_PARAMETERS,
        help="parameters file (.toml or .yaml); default urdf/default.toml",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=DEFAULT_URDF,
        help="URDF to write, '-' for standard output; default urdf/exo_leg.urdf",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="do not write: exit 1 if the output differs from what would be generated",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    if not args.check:
        check_output(args.output, inputs=[args.params], what="URDF", allow_stdout=True)
    try:
        params = load_parameters(args.params)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = "exo urdf"
    if args.params.resolve() != DEFAULT_PARAMETERS.resolve():
        command += f" --params {_relative(args.params)}"
    if not is_stdout(args.output) and args.output.resolve() != DEFAULT_URDF.resolve():
        command += f" --output {_relative(args.output)}"
    text = generate_urdf(params.leg, params.device, source=_relative(args.params), command=command)
    if args.check:
        if not args.output.is_file():
            print(f"stale: {args.output} does not exist; run `{command}`", file=sys.stderr)
            return 1
        if args.output.read_text() != text:
            print(
                f"stale: {args.output} differs from {args.params}; run `{command}`", file=sys.stderr
            )
            return 1
        print(f"ok: {args.output} is up to date with {args.params}")
        return 0
    try:
        load_model(text)
    except ExoPinError as exc:
        print(f"error: generated URDF does not load: {exc}", file=sys.stderr)
        return 2
    write_text_output(args.output, text)
    if not is_stdout(args.output):
        print(f"wrote {args.output} ({params.leg.name})")
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo urdf", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
