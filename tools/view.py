"""``exo view``: show the leg in the browser (Meshcat), animate a rollout, or export HTML.

Starts a private meshcat server on loopback, loads the leg with Pinocchio's
``MeshcatVisualizer``, animates ``ROLLOUT.npz``'s joint angles (or shows the leg at ``--q``), then
either writes one standalone HTML page (``--html``) and stops, or prints the page's URL and keeps
the server up until Ctrl-C (or ``--hold`` seconds). The server is stopped in every case.

Examples::

    exo view runs/pd.npz --html pd.html       # standalone animation, open it in any browser
    exo view runs/pd.npz --open               # live page, opened in the default browser
    exo view --q 30 60 --html pose.html       # still leg, hip 30 deg, knee 60 deg

Exit codes: 0 done, 2 bad input, 1 the meshcat server failed or did not answer.
"""

from __future__ import annotations

import argparse
import sys
import time
import webbrowser
from pathlib import Path

import numpy as np

from exo_pin.exceptions import ExoPinError
from exo_pin.io import check_output
from exo_pin.model.leg import load_model
from exo_pin.record.meshcat_view import (
    DEFAULT_FPS,
    DEFAULT_TIMEOUT,
    LegViewer,
    MeshcatServer,
    ViewerError,
    check_pose,
    export_html,
)
from exo_pin.record.rollout import Rollout
from tools.arguments import Parser, finite_float
from tools.errors import main_for


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo view", description=__doc__.splitlines()[0])
    parser.add_argument(
        "rollout",
        nargs="?",
        type=Path,
        default=None,
        metavar="ROLLOUT.npz",
        help="rollout to animate (Rollout.save); default: a still leg",
    )
    parser.add_argument(
        "--q",
        nargs=2,
        type=finite_float(-360.0, 360.0, unit="deg"),
        default=None,
        metavar=("HIP", "KNEE"),
        help="still pose in degrees (instead of a rollout)",
    )
    parser.add_argument(
        "--urdf",
        type=Path,
        default=None,
        help="URDF of the leg (default: the rollout's subject if stored, else urdf/exo_leg.urdf)",
    )
    parser.add_argument(
        "--html", type=Path, default=None, help="write a standalone HTML page here and exit"
    )
    parser.add_argument(
        "--fps",
        type=finite_float(0.0, 1000.0, low_open=True, unit="frames/s"),
        default=DEFAULT_FPS,
        help=f"animation frames per second (default {DEFAULT_FPS:g})",
    )
    parser.add_argument("--open", action="store_true", help="open the live page in a browser")
    parser.add_argument(
        "--hold",
        type=finite_float(0.0, 7 * 24 * 3600.0, unit="s"),
        default=None,
        help="live mode: stop after this many seconds (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--timeout",
        type=finite_float(0.0, 3600.0, low_open=True, unit="s"),
        default=DEFAULT_TIMEOUT,
        help=f"seconds to wait for the meshcat server (default {DEFAULT_TIMEOUT:g})",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        if args.rollout is not None and args.q is not None:
            raise ExoPinError("give ROLLOUT.npz or --q, not both")
        if args.html is not None:  # before any work; never over an input
            check_output(args.html, inputs=[args.rollout, args.urdf], what="--html")
        rollout = Rollout.load(args.rollout) if args.rollout is not None else None
        q = np.radians(args.q) if args.q is not None else None
        subject = rollout.subject() if rollout is not None and args.urdf is None else None
        if args.urdf is not None:
            model = load_model(args.urdf)
        else:
            model = load_model(subject) if subject is not None else load_model()
        if q is not None:
            q = check_pose(model, q)
        if args.html is not None:
            export_html(args.html, rollout, q=q, model=model, fps=args.fps, timeout=args.timeout)
            what = f"animation of {args.rollout}" if rollout is not None else "still leg"
            print(f"wrote {args.html} ({what})")
            return 0
        with MeshcatServer(timeout=args.timeout) as server:
            viewer = LegViewer(server.connect(), model=model)
            if rollout is not None:
                viewer.animate(rollout, fps=args.fps)
            elif q is not None:
                viewer.show(q)
            print(f"meshcat: {server.web_url}  (Ctrl-C to stop)", flush=True)
            if args.open:
                webbrowser.open(server.web_url, new=2)
            try:
                if args.hold is None:
                    while True:
                        time.sleep(3600)
                else:
                    time.sleep(max(args.hold, 0.0))
            except KeyboardInterrupt:
                pass
        return 0
    except ViewerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    return main_for("exo view", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
