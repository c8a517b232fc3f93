"""``exo export``: a trained adapter as ONNX, NumPy weights and a contract, for a device runtime.

Examples::

    exo export --controller td3 --out exported/td3
    exo export --controller td3:runs/x/td3_sparse.pt --out exported/x

The folder is loaded by ``exo_pin.device.policy.ExportedPolicy`` (NumPy or onnxruntime, no
torch) and run by ``exo run --controller exported:DIR`` (docs/device.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exo_pin.exceptions import ExoPinError
from tools.arguments import Parser
from tools.errors import main_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo export", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--controller",
        default="td3",
        help=(
            "td3 (the shipped adapter), td3_safe[:dense] (the safe ones), td3_residual (the "
            "residual one) or td3:CHECKPOINT"
        ),
    )
    parser.add_argument("--out", type=Path, required=True, help="folder to write (created)")
    return parser


def run(args: argparse.Namespace) -> int:
    from controllers.learning.checkpoint import sidecar_path
    from controllers.learning.export import checkpoint_of, export_policy
    from exo_pin.io import check_output_folder

    try:
        ckpt = checkpoint_of(args.controller)
        check_output_folder(args.out, inputs=[ckpt, sidecar_path(ckpt)], what="--out")
        contract = export_policy(args.controller, args.out)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    err = contract["network"]["onnx_max_error_vs_torch"]
    print(
        f"exported {contract['controller']} to {args.out}: policy.onnx (max |onnx - torch| "
        f"{err:.2g}), weights.npz, contract.json ({contract['observation']['preview_points']} "
        f"preview points, decision {contract['rates']['decision_hz']:g} Hz)"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo export", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
