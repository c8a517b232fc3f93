"""The walking figure of ``docs/walking.md``: estimated vs true stride period and phase error.

    python -m tools.walking_figure [--profile stop_and_go] [--seed 0] [--duration 20]
                                   [--out docs/figures/walking/walking.png]

One clean episode with PD on a generated walk, with ``delay="phase"`` and with the paper's
``delay="fixed"``. Top: the walk's true stride time, the event estimator's predicted stride, the
phase-mode delay and the walk's true half stride. Middle: the phase error at each follower swing
knee peak (% of a stride; hollow markers: fewer than 3 strides since a start, not counted).
Bottom: the hold weight and the leader's standing weight.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers.evaluation import evaluate_controller
from controllers.registry import make_controller
from exo_pin.gait.leader import leader_motion  # noqa: E402
from exo_pin.gait.metrics import knee_peak_phase, knee_peaks  # noqa: E402
from exo_pin.gait.reference import ReferenceConfig  # noqa: E402
from exo_pin.sim.config import EnvConfig  # noqa: E402

DEFAULT_OUT = Path("docs/figures/walking/walking.png")


def _events(rollout, walk, phi_k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = knee_peaks(rollout.time, rollout.q[:, 1])
    phase = walk.phase_at(t)
    err = 100.0 * (((phi_k - (phase - 0.5)) + 0.5) % 1.0 - 0.5)
    starts = np.array(walk.starts)
    last = np.searchsorted(starts, t, side="right") - 1
    settled = phase - walk.phase_at(starts[np.maximum(last, 0)]) >= 3.0
    walking = (walk.standing_at(t) < 1e-6) & (
        walk.standing_at(walk.time_at_phase(phase - 0.5)) < 1e-6
    )
    return t[walking], err[walking], settled[walking]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.walking_figure", description=__doc__)
    parser.add_argument("--profile", default="stop_and_go")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--controller", default="pd")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    phi_k = knee_peak_phase(leader_motion("gait", 1.0, 6)(np.arange(512) / 512.0))
    runs = {}
    for delay in ("phase", "fixed"):
        ref = ReferenceConfig(source=f"walk:{args.profile}:{args.seed}", delay=delay)
        cfg = replace(EnvConfig.clean(), reference=ref, episode_duration=args.duration)
        from exo_pin.sim.env import ExoLeaderFollowerEnv

        env = ExoLeaderFollowerEnv(cfg)
        res = evaluate_controller(make_controller(args.controller), cfg, [args.seed])
        env.reset(seed=args.seed)
        runs[delay] = (res["rollouts"][0], env.episode.reference)
    rollout, reference = runs["phase"]
    walk, log = reference.walk, reference.phase_log
    if log is None:
        raise SystemExit("internal: the phase-mode reference has no phase log")
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ticks = log["imu_time"]
    shown = (ticks >= 0) & (ticks <= args.duration)
    ax = axes[0]
    ax.plot(walk.time, walk.period, "k-", lw=2, label="true stride time")
    ax.plot(ticks[shown], log["period"][shown], "C0-", label="estimated stride (events)")
    ax.plot(ticks[shown], log["delay"][shown] * 2, "C1--", label="2 x phase-mode delay")
    ax.axhline(reference.cycle_duration, color="C3", ls=":", label="2 x fixed delay (--cycle)")
    ax.set_ylabel("[s]")
    ax.set_ylim(0.8, 1.6)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"walk:{args.profile}:{args.seed}, {args.controller}, clean")
    ax = axes[1]
    for delay, color in (("phase", "C0"), ("fixed", "C3")):
        t, err, settled = _events(runs[delay][0], walk, phi_k)
        ax.plot(t[settled], err[settled], "o", color=color, label=f"delay={delay}")
        ax.plot(t[~settled], err[~settled], "o", mfc="none", color=color)
    ax.axhspan(-5, 5, color="0.9", zorder=0)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("phase error [% stride]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    ax.plot(walk.time, walk.standing, "k-", label="leader standing weight")
    ax.plot(ticks[shown], log["hold"][shown], "C0-", label="hold weight (estimator)")
    ax.set_ylabel("[-]")
    ax.set_xlabel("time [s]")
    ax.set_xlim(0, args.duration)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
