"""The report of ``exo study``: the figures and ``study.md``.

Everything here is computed from the evaluation result and the runs' recorded metrics
(:mod:`tools.study` gathers them; :mod:`controllers.study` summarises them and checks the paper's
claims), so the text cannot disagree with the numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.study import COLOURS, LEARNED, claims, failed_groups
from exo_pin.conventions import JOINTS
from exo_pin.io import atomic_path, atomic_write_text

if TYPE_CHECKING:
    from controllers.study import Run


# --- figures --------------------------------------------------------------------------------------
def write_plots(
    result: dict[str, Any], rows: dict[str, Any], runs: list[Run], folder: Path
) -> list[Path]:
    """Fig. 4, Fig. 5 and the learning curves as PNG in ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from controllers.plots import plot_tracking

    folder.mkdir(parents=True, exist_ok=True)
    rollouts = result["rollouts"]
    first_seed = min(r.seed for r in runs)
    shown = {"PD": rollouts["pd"]}
    for algorithm, label in LEARNED.items():
        if f"{algorithm}/s{first_seed}" in rollouts:
            shown[f"{label}, seed {first_seed}"] = rollouts[f"{algorithm}/s{first_seed}"]
    paths = [plot_tracking(shown, folder / "fig4_tracking.png")]

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8), gridspec_kw={"width_ratios": [2, 2, 1.6]})
    for j, joint in enumerate(JOINTS):
        for name, eps in shown.items():
            ro = eps[0]
            axes[j].plot(ro.time, np.degrees(ro.error[:, j]), lw=0.9, label=name)
        axes[j].axhline(0.0, color="k", lw=0.6)
        axes[j].set(
            title=f"{joint} error q_des - q (first subject)",
            xlabel="time [s]",
            ylabel="error [deg]",
        )
        axes[j].grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    groups = [
        "pd",
        *[g for g in rows if g not in ("pd", *LEARNED)],
        *(g for g in LEARNED if g in rows),
    ]
    x = np.arange(len(groups))
    failed = failed_groups(rows)
    for j, joint in enumerate(JOINTS):
        # a failed group has no RMSE: no bar, a "FAILED" label
        means = [np.nan if g in failed else rows[g]["rmse_deg"][joint]["mean"] for g in groups]
        stds = [np.nan if g in failed else rows[g]["rmse_deg"][joint]["std"] for g in groups]
        axes[2].bar(x + (j - 0.5) * 0.38, means, 0.38, yerr=stds, capsize=3, label=joint)
    for i, g in enumerate(groups):
        if g in failed:
            axes[2].text(
                i, 0.5, "FAILED", transform=axes[2].get_xaxis_transform(), rotation=90,
                ha="center", va="center", color="red",
            )  # fmt: skip
    if failed:
        axes[2].set_xlim(-0.6, len(groups) - 0.4)  # keep the empty slot of a failed group
    names = {"pd": "PD", **LEARNED}
    axes[2].set_xticks(x, [names.get(g, g) for g in groups], rotation=20, ha="right", fontsize=8)
    n_seeds = len({r.seed for r in runs})
    n_eps = result["controllers"]["pd"]["episodes"]
    axes[2].set(
        ylabel="RMSE [deg]", title=f"RMSE, {n_eps} subjects, mean +/- std over {n_seeds} seeds"
    )
    axes[2].legend(fontsize=8)
    axes[2].grid(alpha=0.3, axis="y")
    fig.tight_layout()
    with atomic_path(folder / "fig5_tracking_error.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    paths.append(folder / "fig5_tracking_error.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    colours = COLOURS
    for run in runs:
        hist = [h for h in run.metrics.get("history", []) if "val_rmse_sum_deg" in h]
        if hist:
            ax.plot(
                [h["frames"] for h in hist],
                [h["val_rmse_sum_deg"] for h in hist],
                "o-",
                ms=3,
                lw=1,
                color=colours[run.algorithm],
                alpha=0.8,
                label=LEARNED[run.algorithm] if run.seed == first_seed else None,
            )
    pd_val = runs[0].metrics.get("validation_pd", {}).get("rmse_sum_deg")
    if pd_val is not None:
        ax.axhline(pd_val, color="k", ls="--", lw=1, label="PD")
    ax.set(
        xlabel="training control steps",
        ylabel="validation RMSE hip + knee [deg]",
        title="Learning curves (validation subjects; one line per seed)",
    )
    ax.set_yscale("log")  # early TD3 validations can be 10x worse than PD
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(folder / "learning_curves.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    paths.append(folder / "learning_curves.png")
    return paths


# --- report ---------------------------------------------------------------------------------------
def ppo_notes(runs: list[Run]) -> list[str]:
    """How the PPO runs went: scale chosen, value fit, validation curve (from their histories)."""
    from controllers.learning.tcn import receptive_field

    cfg = next(r.config for r in runs if r.algorithm == "ppo")
    field = receptive_field(cfg["kernel_size"], cfg["dilations"])
    lines = [
        f"The policy and the critic read the last {cfg['frames']} observations through their "
        f"own causal TCN ({len(cfg['channels'])} residual blocks of two convolutions, channels "
        f"{'/'.join(map(str, cfg['channels']))}, kernel {cfg['kernel_size']}, dilations "
        f"{'/'.join(map(str, cfg['dilations']))}: receptive field 1 + 2 (k - 1) sum(d) = "
        f"{field} frames; the paper's is 61); the PD scale is drawn from a Beta distribution "
        f"stretched to {list(cfg['bounds'])}, initialised at the middle of the bounds (scale 1 "
        f"for [0, 2]: the PD controller itself). Training: torchrl `ClipPPOLoss` + `GAE` on "
        f"{cfg['num_envs']} batched sub-envs, {cfg['reward']} reward, {cfg['epochs']} epochs "
        f"per iteration of {cfg['num_envs'] * cfg['rollout_steps']} steps. Evaluation uses the "
        "Beta mean.",
        "",
        "| run | validation RMSE hip + knee [deg]: untrained -> best | mean scale (hip, knee) "
        "sampled in the last iteration | value explained variance, last iteration |",
        "|---|---|---|---|",
    ]
    for run in (r for r in runs if r.algorithm == "ppo"):
        hist = run.metrics.get("history", [])
        val = [h["val_rmse_sum_deg"] for h in hist if "val_rmse_sum_deg" in h]
        last: dict[str, Any] = next((h for h in reversed(hist) if "mean_scale" in h), {})
        scale = last.get("mean_scale", [float("nan")] * 2)
        explained = last.get("value_explained_variance", float("nan"))
        best = min(val) if val else float("nan")
        first = val[0] if val else float("nan")
        lines.append(
            f"| {run.label} | {first:.2f} -> {best:.2f} | {scale[0]:.2f}, {scale[1]:.2f} | "
            f"{explained:.3f} |"
        )
    lines += [
        "",
        "Why PPO moves slowly here: one action lasts 2 ms (500 Hz) and the exploration noise "
        "is independent from step to step, so a single action changes the return very little "
        "compared with how much the return varies from state to state. The advantage only "
        "carries that small signal if the critic explains almost all of the return's variance "
        "(the table's explained variance); until it does, the policy gradient is mostly noise. "
        "TD3 learns the same task from a replay buffer with a deterministic policy and a Q "
        "function of the action, which does not need that precision.",
    ]
    return lines


def _pm(s: dict[str, float]) -> str:
    return f"{s['mean']:.2f} ± {s['std']:.2f} ({s['min']:.2f}-{s['max']:.2f})"


def _smoothness_cells(row: dict[str, Any], pd: dict[str, Any]) -> str:
    """Sign flips, HF fraction relative to PD's, chatter events, saturation (mean over seeds)."""
    if "torque_hf_fraction" not in row or "torque_hf_fraction" not in pd:
        return "- | - | - | -"
    flips = row["torque_sign_flip_rate"]
    hf, hf_pd = row["torque_hf_fraction"], pd["torque_hf_fraction"]
    sat = row["saturation_fraction"]
    ratio = [hf[j] / hf_pd[j] if hf_pd[j] > 0 else float("nan") for j in JOINTS]
    return (
        f"{100 * flips['hip']:.1f} / {100 * flips['knee']:.1f} | "
        f"{ratio[0]:.1f} / {ratio[1]:.1f} | {row.get('chatter_events', 0)} | "
        f"{100 * sat['hip']:.1f} / {100 * sat['knee']:.1f}"
    )


def write_markdown(
    path: Path, info: dict[str, Any], rows: dict[str, Any], runs: list[Run], plots: list[Path]
) -> Path:
    """``study.md``: setup, table, per-seed values, figures, claims, commands, times."""
    labels = {"pd": "PD (Kp 100, Kd 50)", **LEARNED, **{r: r for r in info["references"]}}
    lines = [
        "# The paper's comparison, reproduced: PD vs PPO vs TD3 dense vs TD3 sparse, and the safe "
        "adapters",
        "",
        f"<!-- Generated by `{info['command']}` on {info['date']}; do not edit by hand. -->",
        "",
        f"Generated by `{info['command']}` ({info['date']}, {info['machine']}).",
        "",
        "## Setup",
        "",
        f"- Seeds: {info['seeds']} (network initialisation, exploration and training subjects).",
        f"- Training budgets: PPO {info['ppo_steps']} control steps "
        f"({info['ppo_reward']} reward), TD3 {info['td3_steps']} control steps per run. These are "
        "short budgets chosen to fit a shared 2-core machine; they are flags "
        "(`--ppo-steps`, `--td3-steps`).",
        f"- Evaluation: {info['subjects']} randomised subjects (evaluation seeds "
        f"{info['eval_seeds'][0]}..{info['eval_seeds'][-1]}, never used in training or "
        f"validation), {info['scenario']}, the real gait reference, "
        f"{info['episode_duration_s']} s episodes; every controller meets the same episodes.",
        "- RMSE per joint [deg] is pooled over all control steps of the subjects; the spread is "
        "over the seeds: mean ± sample std (min-max). PD has no seed. `call [us]`: median time "
        "of one controller call (policy and PD law, one observation, CPU, 1 thread; the 500 Hz "
        "loop has 2000 us). Torque (issue 16's metrics, `docs/smoothness.md`, of the applied "
        "torque, mean over the seeds): sign flips per control step, HF fraction (power above "
        "25 Hz) relative to PD's, chatter events (0.5 s windows over the thresholds, summed over "
        "seeds and joints) and the share of saturated steps. The safe adapters (`exo train td3 "
        "--safe`, the residual one `--residual`, `docs/safe_adaptation.md`) are trained on the "
        "benchmark suite's training split, not on the default condition alone, with the same TD3 "
        "budget; the paper's claims are about the other three.",
        "",
        "## Results",
        "",
        "| controller | hip RMSE [deg] | knee RMSE [deg] | hip + knee [deg] | / PD "
        "| sign flips hip / knee [%] | HF fraction hip / knee [x PD] | chatter events "
        "| saturated hip / knee [%] | ROM exits | velocity clips | training [s / seed] "
        "| call [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    pd_row = rows["pd"]
    for group, row in rows.items():
        wall = row.get("train_wall_time_s")
        wall_text = f"{wall['mean']:.0f} ({wall['min']:.0f}-{wall['max']:.0f})" if wall else "-"
        smooth = _smoothness_cells(row, pd_row)
        if row.get("status") == "failed":
            lines.append(
                f"| {labels[group]} | FAILED ({', '.join(row['failed_controllers'])}: an episode "
                f"ended early) | - | - | - | {smooth} | {row['rom_violations']} | "
                f"{row['velocity_clips']} | {wall_text} | {row['inference_us']:.0f} |"
            )
            continue
        lines.append(
            f"| {labels[group]} | {_pm(row['rmse_deg']['hip'])} | {_pm(row['rmse_deg']['knee'])} "
            f"| {_pm(row['rmse_sum_deg'])} | {row['ratio_to_pd']['mean']:.2f} | {smooth} | "
            f"{row['rom_violations']} | {row['velocity_clips']} | {wall_text} | "
            f"{row['inference_us']:.0f} |"
        )
    lines += [
        "",
        "Per seed (hip / knee RMSE [deg]):",
        "",
        "| controller | " + " | ".join(f"seed {s}" for s in info["seeds"]) + " |",
        "|---|" + "---|" * len(info["seeds"]),
    ]
    for algorithm, label in LEARNED.items():
        if algorithm not in rows:
            continue
        cells = [rows[algorithm]["per_seed_rmse_deg"][f"{algorithm}/s{s}"] for s in info["seeds"]]
        lines.append(
            f"| {label} | "
            + " | ".join(
                "FAILED" if c is None else f"{c['hip']:.2f} / {c['knee']:.2f}" for c in cells
            )
            + " |"
        )
    lines += ["", "## Against the paper's claims", ""]
    lines += [f"- {text}" for text in claims(rows)]
    lines += ["", "## Notes on the PPO adapter", ""]
    lines += ppo_notes(runs)
    lines += ["", "## Figures", ""]
    for plot in plots:
        lines.append(f"![{plot.stem}]({plot.relative_to(path.parent).as_posix()})")
        lines.append("")
    lines += [
        "`fig4_tracking.png`: desired (leader, delayed half a cycle) vs actual angle, first "
        "evaluation subject, the paper's Fig. 4. `fig5_tracking_error.png`: the tracking error "
        "over time and the RMSE bars with the spread over seeds, the paper's Fig. 5. "
        "`learning_curves.png`: validation RMSE during training.",
        "",
        "## Commands and wall-clock times",
        "",
        *([info["note"], ""] if info.get("note") else []),
        "The whole study:",
        "",
        "```",
        info["command"],
        "```",
        "",
        f"Wall time of this call: {info['wall_time_s']:.0f} s (training in this call "
        f"{info['train_time_s']:.0f} s, evaluation {info['eval_time_s']:.0f} s). Each run alone:",
        "",
        "A run marked reused was loaded from its folder (trained earlier by the command shown; "
        "its time is the training time recorded in its checkpoint).",
        "",
        "| run | command | training wall time [s] | reused |",
        "|---|---|---|---|",
    ]
    for run in runs:
        lines.append(
            f"| {run.label} | `{run.command}` | {float(run.metrics['wall_time_s']):.0f} "
            f"| {'yes' if run.reused else 'no'} |"
        )
    lines += ["", "Evaluate one seed's policies alone:", "", "```"]
    for seed in info["seeds"]:
        specs = [
            "pd",
            *(
                f"{'ppo' if a == 'ppo' else 'td3'}:{r.checkpoint}"
                for a in LEARNED
                for r in runs
                if r.algorithm == a and r.seed == seed
            ),
        ]
        lines.append(
            f"exo evaluate --controllers {','.join(specs)} --subjects "
            f"{info['subjects']} --seed {info['eval_seed']}"
        )
    lines += ["```", ""]
    atomic_write_text(path, "\n".join(lines))
    return path
