"""The figure of ``docs/cuffs.md``: cuff interaction force over a stride, PD, the paper's TD3
adapter and the shipped adapter for cuffed wearers (``td3_cuffs``), on the cuffed wearer with
2 cm of knee-axis misalignment.

    python -m tools.cuffs_figure [--misalignment 0.02] [--out docs/figures/cuffs/interaction.png]

One evaluation episode (``exo evaluate``'s first seed, the default scenario) per controller; the
plotted stride is the third (``t`` in ``[2 T, 3 T]``, ``T`` the 1.1 s cycle), after the start-up.
Top: thigh cuff force magnitude; middle: shank cuff; bottom: the shank cuff's shear (the
component along the exo shank, which misalignment produces).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from controllers.evaluation import evaluate  # noqa: E402
from exo_pin.conventions import CYCLE_DURATION  # noqa: E402
from exo_pin.io import atomic_path  # noqa: E402
from exo_pin.sim.cuffs import CuffConfig  # noqa: E402

DEFAULT_OUT = Path("docs/figures/cuffs/interaction.png")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--misalignment", type=float, default=0.02, help="anterior [m]")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    cuffs = CuffConfig(misalignment_m=(args.misalignment, 0.0))
    styles = {"pd": "-", "td3": "--", "td3_cuffs": ":"}
    result = evaluate(list(styles), n_subjects=1, cuffs=cuffs)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for name, style in styles.items():
        ro = result["rollouts"][name][0]
        window = (ro.time >= 2 * CYCLE_DURATION) & (ro.time < 3 * CYCLE_DURATION)
        phase = 100.0 * (ro.time[window] - 2 * CYCLE_DURATION) / CYCLE_DURATION
        force = ro.extras["cuff_force_magnitude"][window]
        shear = ro.extras["cuff_link_force"][window][:, 1, 1]
        m = result["controllers"][name]["interaction_force_rms_n"]
        label = f"{name} (episode RMS thigh {m['thigh']:.0f} N, shank {m['shank']:.0f} N)"
        axes[0].plot(phase, force[:, 0], style, label=label)
        axes[1].plot(phase, force[:, 1], style, label=name)
        axes[2].plot(phase, shear, style, label=name)
    axes[0].set_ylabel("thigh cuff |F| [N]")
    axes[1].set_ylabel("shank cuff |F| [N]")
    axes[2].set_ylabel("shank shear [N]")
    axes[2].set_xlabel("time in the stride [% of the 1.1 s cycle]")
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"cuffed wearer, {100 * args.misalignment:g} cm knee-axis misalignment, "
        f"subject {result['config']['subjects'][0]}",
        fontsize=9,
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
