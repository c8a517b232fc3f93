"""``exo reference``: the torque inverse dynamics needs to follow the leader reference.

Prints, for a subject and cadence, the peak ``|RNEA|`` per joint over one gait cycle of the
feasible desired trajectory, beside the device's torque limits, and the same figure for the
naive alternative (clip the 500 Hz desired angles into the band, differentiate numerically).

Examples::

    exo reference                           # default subject, 1.1 s cycle, bundled gait cycle
    exo reference --cycle 1.0 --json        # one JSON object
    exo reference --feasibility soft --urdf my_leg.urdf
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from exo_pin.conventions import CYCLE_DURATION, JOINTS
from exo_pin.exceptions import ExoPinError
from exo_pin.gait.clipping import clipped_torque
from exo_pin.gait.reference import build_reference
from exo_pin.gait.trajectory import FEASIBILITY_MODES, ReferenceConfig
from exo_pin.model.leg import ExoLegModel, load_model
from tools.arguments import (
    MAX_CYCLE_DURATION,
    MAX_HARMONICS,
    MIN_CYCLE_DURATION,
    Parser,
    bounded_int,
    finite_float,
    optional,
)
from tools.errors import main_for

CYCLE = finite_float(MIN_CYCLE_DURATION, MAX_CYCLE_DURATION, unit="s")


def reference_info(config: ReferenceConfig, model: ExoLegModel) -> dict:
    """Peak torques of the feasible and the naively clipped reference, and the device limits."""
    ref = build_reference(config, config.cycle_duration, 0.0, None, model.device)
    peak = ref.peak_torque(model)
    return {
        "source": ref.source,
        "subject": model.source,
        "cycle_duration_s": ref.cycle_duration,
        "feasibility": config.feasibility,
        "harmonics": config.harmonics,
        "peak_torque_nm": {"hip": round(float(peak[0]), 2), "knee": round(float(peak[1]), 2)},
        "device_max_torque_nm": {
            "hip": float(model.device.max_torque[0]),
            "knee": float(model.device.max_torque[1]),
        },
        "peak_velocity_rad_s": {
            j: round(float(x), 3) for j, x in zip(JOINTS, np.abs(ref.v).max(axis=0), strict=True)
        },
        "range_deg": {
            j: [round(math.degrees(lo), 2), round(math.degrees(hi), 2)]
            for j, lo, hi in zip(JOINTS, ref.q.min(axis=0), ref.q.max(axis=0), strict=True)
        },
        "naive_clip_peak_torque_nm": {
            j: round(float(x), 1)
            for j, x in zip(JOINTS, clipped_torque(config, model), strict=True)
        },
    }


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo reference", description=__doc__)
    parser.add_argument("--urdf", type=Path, default=None, help="subject URDF (default: committed)")
    parser.add_argument("--source", default="gait", help="'gait', 'eq8' or a CSV path")
    parser.add_argument("--cycle", type=CYCLE, default=CYCLE_DURATION, help="cycle duration [s]")
    parser.add_argument("--feasibility", choices=FEASIBILITY_MODES, default="affine")
    parser.add_argument(
        "--harmonics",
        type=optional(bounded_int(1, MAX_HARMONICS)),
        default=6,
        help="low-pass harmonics, or 'none' (default 6)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args: argparse.Namespace) -> int:
    try:
        model = load_model(args.urdf)
        config = ReferenceConfig(
            source=args.source,
            cycle_duration=args.cycle,
            feasibility=args.feasibility,
            harmonics=args.harmonics,
        )
        info = reference_info(config, model)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(info))
        return 0
    peak, limit, naive = (
        info["peak_torque_nm"], info["device_max_torque_nm"], info["naive_clip_peak_torque_nm"]
    )  # fmt: skip
    print(f"reference {info['source']!r}, cycle {info['cycle_duration_s']} s, "
          f"feasibility {info['feasibility']!r}, subject {info['subject']}")  # fmt: skip
    for joint in JOINTS:
        lo, hi = info["range_deg"][joint]
        print(
            f"  {joint}: peak inverse-dynamics torque {peak[joint]:.1f} N m "
            f"(device limit {limit[joint]:.1f} N m; naive clipping {naive[joint]:.0f} N m), "
            f"range [{lo:.1f}, {hi:.1f}] deg, peak velocity "
            f"{info['peak_velocity_rad_s'][joint]:.2f} rad/s"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo reference", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
