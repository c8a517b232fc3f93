"""The study's numbers: runs, their spread over seeds, and the paper's claims checked against them.

``exo study`` (:mod:`tools.study`) trains or loads the runs and evaluates them; :func:`summarize`
turns the per-controller metrics into one row per algorithm (mean, std, min, max over seeds) and
:func:`claims` writes the comparison with the paper's claims from those rows, so the text cannot
disagree with the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from exo_pin.conventions import JOINTS

#: Learned algorithms of the study, in table order, with their labels.
LEARNED = {
    "ppo": "PPO (TCN + Beta)",
    "td3_dense": "TD3 dense",
    "td3_sparse": "TD3 sparse",
    "td3_safe_dense": "TD3 safe dense",
    "td3_safe_sparse": "TD3 safe sparse",
    "td3_residual_sparse": "TD3 residual sparse",
    "ppo_safe": "PPO safe",
}
#: What ``exo study`` trains unless ``--algorithms`` says otherwise: all but ``ppo_safe``, whose
#: run steps the physics ten times per decision (a decision per 10 control steps), about ten
#: times a paper's PPO run at the same ``--ppo-steps``.
DEFAULT_ALGORITHMS = tuple(a for a in LEARNED if a != "ppo_safe")
#: The learning curves' colour of each learned algorithm.
COLOURS = dict(
    zip(
        LEARNED,
        ("tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive"),
        strict=True,
    )
)
#: The paper's algorithms (its claims are about these); the others are the safe adapters
#: (``exo train td3 --safe``, ``--residual``, ``exo train ppo --safe``,
#: ``docs/safe_adaptation.md``), not in the paper.
PAPER = ("ppo", "td3_dense", "td3_sparse")
#: Smoothness figures per group: mean over the seeds of each seed's pooled value, per joint.
SMOOTHNESS = ("torque_sign_flip_rate", "torque_hf_fraction", "saturation_fraction")


#: A mean RMSE ratio to PD at or above this counts as "no significant reduction" (< 10 %).
NOT_SIGNIFICANT_RATIO = 0.9


@dataclass
class Run:
    """One training run of the study.

    Attributes:
        algorithm: A key of :data:`LEARNED` (``"ppo"``, ``"td3_dense"``, ``"td3_safe_sparse"``).
        seed: Run seed.
        checkpoint: The policy file.
        metrics: The checkpoint's training metrics (wall time, history, ...).
        command: The ``exo train`` command that reproduces the run.
        reused: Whether this call loaded it instead of training it.
        config: The run's configuration (``as_dict`` of its config dataclass).
    """

    algorithm: str
    seed: int
    checkpoint: Path
    metrics: dict[str, Any] = field(default_factory=dict)
    command: str = ""
    reused: bool = False
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.algorithm}/s{self.seed}"


def spread(values: list[float]) -> dict[str, float]:
    """Mean, sample std (0 for one value), min and max of ``values``."""
    arr = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(arr.mean()),
        "std": float(arr.std(ddof=1)) if arr.size > 1 else 0.0,
        "min": float(arr.min()),
        "max": float(arr.max()),
    }


def summarize(
    controllers: dict[str, dict[str, Any]], runs: list[Run], references: list[str]
) -> dict[str, Any]:
    """Per algorithm: RMSE per joint and summed (mean, std over seeds, min, max), safety counts.

    A group with a failed controller (:func:`controllers.evaluation.metrics_from_rollouts`) has
    ``status: "failed"``, its ``failed_controllers`` and no RMSE (``None``): a failure never
    ranks; with a failed PD no group has a ``ratio_to_pd``.
    """
    groups: dict[str, list[str]] = {"pd": ["pd"]}
    groups.update({ref: [ref] for ref in references})
    for algorithm in LEARNED:
        labels = [r.label for r in runs if r.algorithm == algorithm]
        if labels:
            groups[algorithm] = labels
    rows: dict[str, Any] = {}
    pd = controllers["pd"]["rmse_deg"]
    pd_sum = None if pd is None else pd["hip"] + pd["knee"]
    for group, names in groups.items():
        per_seed = {name: controllers[name]["rmse_deg"] for name in names}
        failed = [
            n
            for n in names
            if controllers[n].get("status") == "failed" or controllers[n]["rmse_deg"] is None
        ]
        row = {
            "controllers": names,
            # a group with a failed controller (an episode ended early) fails: no RMSE at all
            "status": "failed" if failed else "ok",
            "failed_controllers": failed,
            "rmse_deg": None,
            "rmse_sum_deg": None,
            "ratio_to_pd": None,
            "rom_violations": int(sum(controllers[n]["rom_violations"] for n in names)),
            "velocity_clips": int(sum(controllers[n]["velocity_clips"] for n in names)),
            "per_seed_rmse_deg": per_seed,
        }
        if not failed:
            sums = [v["hip"] + v["knee"] for v in per_seed.values()]
            row["rmse_deg"] = {j: spread([v[j] for v in per_seed.values()]) for j in JOINTS}
            row["rmse_sum_deg"] = spread(sums)
            if pd_sum is not None:
                row["ratio_to_pd"] = spread([s / pd_sum for s in sums])
        for key in SMOOTHNESS:
            values: list[dict[str, float]] = [controllers[n].get(key) or {} for n in names]
            if all(values):
                row[key] = {j: float(np.mean([v[j] for v in values])) for j in JOINTS}
        chatter: list[dict[str, int]] = [controllers[n].get("chatter_events") or {} for n in names]
        if all(chatter):
            row["chatter_events"] = int(sum(sum(c.values()) for c in chatter))
        trained = [r for r in runs if r.algorithm == group]
        if trained:
            row["train_wall_time_s"] = spread([float(r.metrics["wall_time_s"]) for r in trained])
            row["train_frames"] = int(trained[0].metrics["frames"])
        rows[group] = row
    return rows


def _gap(a: dict[str, float], b: dict[str, float]) -> tuple[str, bool]:
    """Two spread summaries' difference as text, and whether it exceeds their seed spread."""
    diff, spread = abs(a["mean"] - b["mean"]), max(a["std"], b["std"])
    size = "larger than" if diff > spread else "within"
    return f"difference {diff:.2f} deg, {size} the seed spread of {spread:.2f} deg", diff > spread


def _verdict(agrees: bool, resolved: bool) -> str:
    if not resolved:
        return "cannot tell the two apart at this budget (within the seed spread)"
    return "agrees" if agrees else "differs"


def failed_groups(rows: dict[str, Any]) -> list[str]:
    """The groups with a failed controller (an episode ended early: no RMSE, never ranked)."""
    return [g for g, row in rows.items() if row.get("status") == "failed"]


def _failure_claims(rows: dict[str, Any]) -> list[str]:
    failed = failed_groups(rows)
    labels = {"pd": "PD", **LEARNED}
    out = [
        f"**{labels.get(g, g)} failed**: an evaluation episode ended early (left the range of "
        f"motion) for {', '.join(rows[g]['failed_controllers'])}; a failed controller has no "
        "RMSE and ranks nowhere."
        for g in failed
    ]
    if any(g in failed for g in ("pd", *PAPER)):
        out.append(
            "**The paper's claims are not checked**: they compare PD and the learned adapters, "
            "and at least one of them failed."
        )
    return out


def claims(rows: dict[str, Any]) -> list[str]:
    """The paper's claims against our numbers (sentences generated from ``rows``).

    A failed group (:func:`failed_groups`) is reported as failed; when PD or a learned adapter
    failed, no claim comparing them is made.
    """
    failures = _failure_claims(rows)
    if any(g not in rows for g in PAPER):
        return [
            *failures,
            "**The paper's claims are not checked**: the study ran without "
            "all of its algorithms (ppo, td3_dense, td3_sparse).",
            *smoothness_claims(rows),
        ]
    if any(g in failed_groups(rows) for g in ("pd", *PAPER)):
        return failures
    mean = {g: rows[g]["rmse_sum_deg"]["mean"] for g in ("pd", *PAPER)}
    best = min(PAPER, key=lambda g: mean[g])
    out = []
    runner_up = "td3_dense" if best == "td3_sparse" else "td3_sparse"
    gap, resolved = _gap(rows[best]["rmse_sum_deg"], rows[runner_up]["rmse_sum_deg"])
    verdict = _verdict(best == "td3_sparse", resolved)
    out.append(
        f"**Paper: TD3 with sparse reward tracks best.** Here the best learned adapter (mean "
        f"RMSE summed over hip and knee) is {LEARNED[best]} ({mean[best]:.2f} deg; TD3 sparse "
        f"{mean['td3_sparse']:.2f}, TD3 dense {mean['td3_dense']:.2f}, PPO {mean['ppo']:.2f}, "
        f"PD {mean['pd']:.2f}; {LEARNED[best]} vs {LEARNED[runner_up]}: {gap}): our result "
        f"{verdict}."
    )
    ppo, pd = rows["ppo"]["rmse_sum_deg"], mean["pd"]
    ratio = rows["ppo"]["ratio_to_pd"]
    if ratio["mean"] >= 1.0:
        ppo_text = "no reduction on average: our result agrees"
    elif ratio["mean"] >= NOT_SIGNIFICANT_RATIO:
        ppo_text = (
            f"a reduction of {1 - ratio['mean']:.0%} on average (best seed "
            f"{1 - ratio['min']:.0%}), under {1 - NOT_SIGNIFICANT_RATIO:.0%}: our result agrees"
        )
    elif ratio["max"] < NOT_SIGNIFICANT_RATIO:
        ppo_text = (
            f"a reduction of {1 - ratio['mean']:.0%} on average, over "
            f"{1 - NOT_SIGNIFICANT_RATIO:.0%} on every seed: our result differs"
        )
    else:
        ppo_text = (
            f"a reduction of {1 - ratio['mean']:.0%} on average, over "
            f"{1 - NOT_SIGNIFICANT_RATIO:.0%} on some seeds only: our result partly agrees"
        )
    out.append(
        f"**Paper: PPO does not reduce the error significantly compared with PD.** PPO's summed "
        f"RMSE is {ppo['mean']:.2f} deg (seeds {ppo['min']:.2f}-{ppo['max']:.2f}) against PD's "
        f"{pd:.2f} deg (ratio {ratio['mean']:.2f}): {ppo_text}."
    )
    for group in ("td3_dense", "td3_sparse"):
        g_ratio = rows[group]["ratio_to_pd"]
        relation = "better" if g_ratio["max"] < 1 else ("worse" if g_ratio["min"] > 1 else "mixed")
        out.append(
            f"**Paper: {LEARNED[group]} outperforms PD.** Ratio to PD {g_ratio['mean']:.2f} "
            f"(seeds {g_ratio['min']:.2f}-{g_ratio['max']:.2f}): {relation} than PD "
            f"{'on every seed' if relation != 'mixed' else 'depending on the seed'}."
        )
    for ref in (g for g in rows if g not in ("pd", *LEARNED, *failed_groups(rows))):
        value = rows[ref]["rmse_sum_deg"]["mean"]
        beaten = [
            LEARNED[g]
            for g in LEARNED
            if g in rows
            and g not in failed_groups(rows)
            and rows[g]["rmse_sum_deg"]["mean"] < value
        ]
        out.append(
            f"**Not in the paper: the constant scale {ref}** (PD with the gains scaled, no "
            f"learning) gives {value:.2f} deg (ratio {rows[ref]['ratio_to_pd']['mean']:.2f}); "
            f"learned adapters better than it on the mean: {', '.join(beaten) or 'none'}."
        )
    knee_s, knee_d = (rows[g]["rmse_deg"]["knee"] for g in ("td3_sparse", "td3_dense"))
    gap, resolved = _gap(knee_s, knee_d)
    out.append(
        f"**Paper: sparse rewards help especially at the knee.** Knee RMSE TD3 sparse "
        f"{knee_s['mean']:.2f} deg vs TD3 dense {knee_d['mean']:.2f} deg ({gap}): our result "
        f"{_verdict(knee_s['mean'] < knee_d['mean'], resolved)}."
    )
    out += smoothness_claims(rows)
    return failures + out


def smoothness_claims(rows: dict[str, Any]) -> list[str]:
    """Sentences on the torque each group applies against PD's (issue 16's rules)."""
    pd = rows["pd"]
    if "torque_hf_fraction" not in pd:
        return []
    out = []
    for group, row in rows.items():
        if group == "pd" or "torque_hf_fraction" not in row or row.get("status") == "failed":
            continue
        hf = {j: row["torque_hf_fraction"][j] / max(pd["torque_hf_fraction"][j], 1e-12)
              for j in JOINTS}  # fmt: skip
        flips_ok = all(
            row["torque_sign_flip_rate"][j] <= 1.5 * pd["torque_sign_flip_rate"][j] + 0.01
            for j in JOINTS
        )
        smooth = flips_ok and max(hf.values()) <= 2.0 and row.get("chatter_events", 0) == 0
        label = LEARNED.get(group, group)
        out.append(
            f"**Torque of {label}:** HF fraction {hf['hip']:.1f}x / {hf['knee']:.1f}x PD's "
            f"(hip / knee), {row.get('chatter_events', 0)} chatter events, sign flips "
            f"{100 * row['torque_sign_flip_rate']['hip']:.1f} % / "
            f"{100 * row['torque_sign_flip_rate']['knee']:.1f} % of steps (PD "
            f"{100 * pd['torque_sign_flip_rate']['hip']:.1f} % / "
            f"{100 * pd['torque_sign_flip_rate']['knee']:.1f} %): "
            + ("PD-like by issue 16's rules." if smooth else "rougher than issue 16's rules allow.")
        )
    return out
