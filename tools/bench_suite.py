"""Benchmark suite (issue 16, item 4): every controller on every named condition, split train /
held-out wearers / held-out gaits, with issue 16's targets per adapter.

Per condition (``controllers.suite``; split ``controllers.suite.SPLITS``), on ``--episodes``
evaluation episodes (the same seeds for every controller): ``pd``; ``best_const``, the best
``const:a/b`` of a per-joint grid within the condition's certified stability bound
(``controllers.suite_run``; it knows the condition: an oracle baseline) and ``best_smooth_const``,
the best of the same grid whose torque meets the smoothness targets (sign flips, HF fraction, no
chatter: what a constant can do within the rules); ``ct`` (true model); ``pdg``; ``ctw`` (computed
torque leaving the wearer the share it estimates online, ``controllers.wearer_share``); the adapters
``td3`` (shipped, the paper's task), ``td3_bounded`` (the same policy with the bound and linear
interpolation, ``controllers.adapter.AdapterConfig``), ``td3_safe`` and ``td3_safe_dense`` (the safe
adapters trained on the training split with the bound and smoothness in the loop,
``docs/safe_adaptation.md``), ``td3_residual`` (PD plus a bounded, low-passed residual torque,
trained the same way), ``td3_ctw`` and ``td3_cuffs`` (the same residual over ``ctw``'s command, and
over ``ctw_cuffs``'s strap-leading one, trained with cuffs), ``ppo`` (shipped), ``ppo_safe`` (PPO on
the safe task) and ``ppo_residual`` (PPO's residual adapter); and, unless ``--no-floor``, the
optimal-control ``floor`` on the first episode of the ``--floor-conditions`` (cached under
``--cache`` by ``Condition.key``). Metrics per controller: RMSE per joint and summed, its ratio to
PD's, sign-flip rate, HF fraction, chatter events, saturation, ROM exits; issue 16's targets
(``controllers.suite_run.target_checks``) for every controller but PD; per condition ``limit``: ct's
saturation share, the torque need over the limit (:data:`LIMITED_SHARE`) and, with the floor, floor
/ ct on episode 0; ``pdg_vs_pd``: whether ``pdg`` beats PD, and the torque left to PD's feedback
with and without ``G`` with the ratio it predicts (:func:`controllers.gravity.feedback_budget`).

    python -m tools.bench_suite [--conditions a,b] [--episodes 2] [--no-floor] [--cache DIR]
        [--quick] [--json FILE] [--docs] [--figure FILE] [--floor-conditions a,b]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from controllers.adapter import AdapterConfig
from controllers.base import Controller
from controllers.evaluation import evaluate_controller, evaluation_seed
from controllers.registry import make_controller, td3_adapter
from controllers.suite import CORNERS, SPLITS, condition
from controllers.suite_run import (
    check_split,
    condition_bound,
    constant_grid,
    model_aware_checks,
    pd_like_smoothness,
    person_summary,
    person_table,
    rounded,
    target_checks,
)
from exo_pin.conventions import JOINTS
from exo_pin.io import atomic_write_text
from tools.arguments import Parser, bounded_int
from tools.bench_floor import torque_need
from tools.errors import main_for

#: Controllers every condition runs (``best_const`` and ``floor`` besides).
BASE = (
    "pd", "ct", "pdg", "ctw", "td3", "td3_bounded", "td3_safe", "td3_safe_dense", "td3_residual",
    "td3_ctw", "td3_cuffs", "ppo", "ppo_safe", "ppo_residual",
)  # fmt: skip
#: Adapters whose targets the report counts.
ADAPTERS = (
    "td3", "td3_bounded", "td3_safe", "td3_safe_dense", "td3_residual", "td3_ctw", "td3_cuffs",
    "ppo", "ppo_safe", "ppo_residual",
)  # fmt: skip
#: Model-aware controllers whose issue-17 targets the report counts
#: (:func:`controllers.suite_run.model_aware_checks`).
MODEL_AWARE = ("pdg", "ctw", "td3_ctw", "td3_cuffs")
#: Issue 17 asks ``pdg`` to beat PD where the wearer's residual voluntary torque is at most this.
PDG_RESIDUAL = 0.3
#: Column order of the reports.
COLUMNS = ("pd", "best_const", "best_smooth_const", "ct", "pdg", "ctw", *ADAPTERS, "floor")
#: Registry specifications of the keys that are not one.
SPECS = {"td3_safe_dense": "td3_safe:dense"}
#: Conditions of ``--quick`` (episode 1.1 s, one episode).
QUICK = ("default", "45kg_1.50m")
QUICK_DURATION = 1.1
#: Floor conditions by default: the default condition and the wearer corners.
FLOOR_DEFAULT = ("default", *(n for n in CORNERS if n.endswith("m")))
#: Markers of the generated table in docs/suite.md.
START, END = "<!-- bench_suite:table:start -->", "<!-- bench_suite:table:end -->"
DOCS = Path(__file__).resolve().parents[1] / "docs" / "suite.md"
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "suite" / "rmse_vs_pd.png"
VERSION = "bench_suite/1"
#: A condition is torque-limited when the device torque its reference needs (inverse dynamics
#: less the wearer's torque as applied, ``tools.bench_floor.torque_need``, on ct's episodes) is
#: over the limit on more than this share of a joint's steps; where the floor ran, when the
#: floor's summed RMSE is more than half ct's (episode 0).
LIMITED_SHARE = 0.01


def make(key: str, cache: Path | None) -> Controller:
    """The suite's controller ``key`` (module docstring)."""
    if key == "td3_bounded":
        cfg = AdapterConfig(
            stability_bound=True, stability_loop="simulator", scale_interpolation="linear"
        )
        return td3_adapter(None, cfg, name="td3_bounded")
    if key == "floor":
        from controllers.optimal.floor import FloorController

        return FloorController(cache_dir=None if cache is None else cache / "floor")
    ctrl = make_controller(SPECS.get(key, key))
    ctrl.name = key
    return ctrl


def summary(res: dict[str, Any]) -> dict[str, Any]:
    """The report's figures of one :func:`evaluate_controller` result."""
    r = res["rmse_deg"]
    return {
        "status": res["status"],
        "rmse_deg": None if r is None else {j: round(r[j], 4) for j in JOINTS},
        "rmse_sum_deg": None if r is None else round(r["hip"] + r["knee"], 4),
        "episode_rmse_sum_deg": [
            None if e is None else round(e["hip"] + e["knee"], 4) for e in res["episode_rmse_deg"]
        ],
        "torque_sign_flip_rate": rounded(res["torque_sign_flip_rate"], 6),
        "torque_hf_fraction": rounded(res["torque_hf_fraction"], 6),
        "chatter_events": sum((res["chatter_events"] or {}).values()),
        "saturation_fraction": rounded(res["saturation_fraction"]),
        "rom_violations": res["rom_violations"],
        **person_summary(res),
    }


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else round(a / b, 4)


def run_condition(
    name: str, episodes: int, seed: int, duration: float | None, floor: bool, cache: Path | None
) -> dict[str, Any]:
    """Every controller on condition ``name`` (module docstring)."""
    cond = condition(name)
    cfg = cond.env_config() if duration is None else cond.env_config(duration)
    seeds = [evaluation_seed(seed, i) for i in range(episodes)]
    t0 = time.perf_counter()
    bound = condition_bound(cond, seeds)
    rows: dict[str, Any] = {}
    need: dict[str, Any] | None = None
    for key in BASE:
        res = evaluate_controller(make(key, cache), cfg, seeds)
        rows[key] = summary(res)
        if key == "ct":
            need = torque_need(res, cfg)
    grid: dict[str, float | None] = {}
    best: tuple[float, str, dict[str, Any]] | None = None
    smooth: tuple[float, str, dict[str, Any]] | None = None
    for spec in constant_grid((bound["per_joint"]["hip"], bound["per_joint"]["knee"])):
        s = summary(evaluate_controller(make_controller(spec), cfg, seeds))
        grid[spec] = s["rmse_sum_deg"]
        if s["rmse_sum_deg"] is None:
            continue
        if best is None or s["rmse_sum_deg"] < best[0]:
            best = (s["rmse_sum_deg"], spec, s)
        smooth_ok = all(pd_like_smoothness(s, rows["pd"])) and s["chatter_events"] == 0
        if smooth_ok and (smooth is None or s["rmse_sum_deg"] < smooth[0]):
            smooth = (s["rmse_sum_deg"], spec, s)
    if best is not None:
        rows["best_const"] = {**best[2], "spec": best[1]}
    if smooth is not None:  # the best constant whose torque meets the smoothness targets
        rows["best_smooth_const"] = {**smooth[2], "spec": smooth[1]}
    if floor:
        rows["floor"] = _floor_row(cond, cfg, seeds[0], cache)
    pd = rows["pd"]
    for key, row in rows.items():
        if key == "floor":  # one episode: against PD's and ct's first episode
            row["rmse_vs_pd"] = _ratio(row["rmse_sum_deg"], pd["episode_rmse_sum_deg"][0])
        else:
            row["rmse_vs_pd"] = _ratio(row["rmse_sum_deg"], pd["rmse_sum_deg"])
    targets = {k: target_checks(rows[k], pd, rows["ct"]) for k in rows if k not in ("pd", "floor")}
    ct = rows["ct"]
    model_aware = {k: model_aware_checks(rows[k], pd, ct) for k in MODEL_AWARE}
    pdg_sum, pd_sum = rows["pdg"]["rmse_sum_deg"], pd["rmse_sum_deg"]
    pdg = {
        "residual_fraction": cond.residual_fraction,
        "scenario": cond.scenario,
        "asked": cond.residual_fraction <= PDG_RESIDUAL,
        "beats_pd": pdg_sum is not None and pd_sum is not None and pdg_sum < pd_sum,
        "measured_ratio": _ratio(pdg_sum, pd_sum),
        "budget": pdg_budget(cfg, seeds[0]),
    }
    limit: dict[str, Any] = {"ct_saturation_fraction": ct["saturation_fraction"], "need": need}
    over = None if need is None else max(need["over_limit_fraction"].values())
    limit["torque_limited"] = over is not None and over > LIMITED_SHARE
    if "floor" in rows:
        share = _ratio(rows["floor"]["rmse_sum_deg"], ct["episode_rmse_sum_deg"][0])
        limit["floor_vs_ct_episode0"] = share
        limit["torque_limited"] = share is not None and share > 0.5
    return {
        "description": cond.description,
        "source": cond.source,
        "key": cond.key(),
        "seeds": seeds,
        "episode_duration_s": cfg.episode_duration,
        "bound": bound,
        "grid_rmse_sum_deg": grid,
        "controllers": rows,
        "targets": targets,
        "model_aware_targets": model_aware,
        "pdg_vs_pd": pdg,
        "limit": limit,
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def pdg_budget(cfg: Any, seed: int) -> dict[str, Any] | None:
    """:func:`controllers.gravity.feedback_budget` on the condition's first episode: the torque
    PD's feedback is left to make with and without ``G``, and the ``pdg`` / PD error ratio it
    predicts; ``None`` where the wearer is a person or cuffed (no torque along the reference)."""
    from controllers.gravity import feedback_budget
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=seed)
    if env.episode.person is not None or env.episode.cuffed is not None:
        return None
    budget = feedback_budget(env)
    return {
        "left_rms_nm": {k: [round(x, 2) for x in v] for k, v in budget["left_rms_nm"].items()},
        "gravity_rms_nm": [round(x, 2) for x in budget["gravity_rms_nm"]],
        "predicted_ratio": round(budget["predicted_ratio"], 3),
    }


def _floor_row(cond: Any, cfg: Any, seed: int, cache: Path | None) -> dict[str, Any]:
    """The floor on one episode, its summary cached as ``results/<key>.json``."""
    path = None
    if cache is not None:
        key = cond.key("floor", seed, cfg.episode_duration, VERSION)
        path = cache / "results" / f"{key}.json"
        if path.is_file():
            return {**json.loads(path.read_text()), "cached": True}
    t0 = time.perf_counter()
    row = summary(evaluate_controller(make("floor", cache), cfg, [seed]))
    row["solve_wall_s"] = round(time.perf_counter() - t0, 1)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(row))
    return row


def split_summary(conditions: dict[str, Any]) -> dict[str, Any]:
    """Per split: mean ratio to PD per controller, and each adapter's passes of all targets."""
    out: dict[str, Any] = {}
    for part, names in SPLITS.items():
        ran = [n for n in names if n in conditions]
        if not ran:
            continue
        ratios: dict[str, float | None] = {}
        for key in COLUMNS:
            vals = [conditions[n]["controllers"].get(key, {}).get("rmse_vs_pd") for n in ran]
            vals = [v for v in vals if v is not None]
            ratios[key] = round(sum(vals) / len(vals), 4) if vals else None
        passes = {
            a: sum(bool(conditions[n]["targets"].get(a, {}).get("all")) for n in ran)
            for a in ADAPTERS
        }
        aware = {
            a: sum(bool(conditions[n]["model_aware_targets"][a]["all"]) for n in ran)
            for a in MODEL_AWARE
        }
        asked = [n for n in ran if conditions[n]["pdg_vs_pd"]["asked"]]
        out[part] = {
            "conditions": ran,
            "mean_rmse_vs_pd": ratios,
            "all_targets_met": passes,
            "model_aware_targets_met": aware,
            "pdg_beats_pd": {
                "asked": len(asked),
                "met": sum(conditions[n]["pdg_vs_pd"]["beats_pd"] for n in asked),
            },
        }
    return out


def _cell(row: dict[str, Any] | None) -> str:
    if row is None or row.get("rmse_vs_pd") is None:
        return "-" if row is None else "failed"
    return f"{row['rmse_vs_pd']:.2f}"


def _checks(t: dict[str, Any] | None) -> str:
    if t is None:
        return "-"
    if t["all"]:
        return "pass"
    short = {
        "no_joint_worse_than_pd": "joint",
        "flip_rate": "flip",
        "hf_fraction": "hf",
        "no_chatter": "chatter",
        "no_rom_exit": "rom",
        "rmse_sum": "sum",
    }
    return "fail: " + " ".join(v for k, v in short.items() if not t[k])


def markdown(report: dict[str, Any]) -> str:
    """The summary table: per condition the RMSE ratio to PD and the adapters' target checks."""
    shown = ("ct", "pdg", "ctw", *ADAPTERS, "floor")
    head = (
        "| split | condition | PD sum [deg] | best const / smooth | "
        + " | ".join(shown)
        + " | need > limit | bound | "
        + " | ".join(ADAPTERS)
        + " |"
    )
    ncols = 4 + len(shown) + 2 + len(ADAPTERS)
    lines = [head, "|" + "---|" * ncols]
    for part, names in SPLITS.items():
        for n in names:
            c = report["conditions"].get(n)
            if c is None:
                continue
            rows, t = c["controllers"], c["targets"]
            need = c["limit"]["need"]
            sat_s = "-"
            if need is not None:
                sat_s = f"{100 * max(need['over_limit_fraction'].values()):.1f} %"
            if c["limit"]["torque_limited"]:
                sat_s += " (limit)"
            best = rows.get("best_const")
            best_s = "-" if best is None else f"{_cell(best)} ({best['spec'][6:]})"
            sm = rows.get("best_smooth_const")
            best_s += " / " + ("none" if sm is None else f"{_cell(sm)} ({sm['spec'][6:]})")
            pd_sum = rows["pd"]["rmse_sum_deg"]
            cells = [
                part, n, "failed" if pd_sum is None else f"{pd_sum:.2f}", best_s,
                *(_cell(rows.get(k)) for k in shown),
                sat_s, f"{c['bound']['common']:.2f}",
                *(_checks(t.get(a)) for a in ADAPTERS),
            ]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines += person_table(report, SPLITS, COLUMNS)
    passes = " | ".join(f"{a} pass" for a in ADAPTERS)
    lines.append("| split | " + " | ".join(COLUMNS) + " | " + passes + " |")
    lines.append("|" + "---|" * (len(COLUMNS) + 1 + len(ADAPTERS)))
    for part, s in report["splits"].items():
        r = s["mean_rmse_vs_pd"]
        cells = [part, *("-" if r[k] is None else f"{r[k]:.2f}" for k in COLUMNS)]
        total = len(s["conditions"])
        cells += [f"{s['all_targets_met'][a]}/{total}" for a in ADAPTERS]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    aware = " | ".join(f"{a}: issue 17" for a in MODEL_AWARE)
    lines.append(f"| split | {aware} | `pdg` beats PD (residual <= {PDG_RESIDUAL}) |")
    lines.append("|" + "---|" * (len(MODEL_AWARE) + 2))
    for part, s in report["splits"].items():
        total = len(s["conditions"])
        cells = [part, *(f"{s['model_aware_targets_met'][a]}/{total}" for a in MODEL_AWARE)]
        asked = s["pdg_beats_pd"]
        cells.append(f"{asked['met']}/{asked['asked']}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "| condition | `pdg` / PD, measured | predicted from the torque left to the feedback | "
        "left hip, PD / `pdg` [N m] | left knee, PD / `pdg` [N m] | G rms hip / knee [N m] |"
    )
    lines.append("|---|---|---|---|---|---|")
    for name, cond in report["conditions"].items():
        pdg = cond["pdg_vs_pd"]
        budget = pdg.get("budget")
        if not pdg["asked"] or budget is None:
            continue
        left, g = budget["left_rms_nm"], budget["gravity_rms_nm"]
        measured = "failed" if pdg["measured_ratio"] is None else f"{pdg['measured_ratio']:.2f}"
        lines.append(
            f"| {name} | {measured} | {budget['predicted_ratio']:.2f} | "
            f"{left['pd'][0]:.1f} / {left['pdg'][0]:.1f} | {left['pd'][1]:.1f} / "
            f"{left['pdg'][1]:.1f} | {g[0]:.1f} / {g[1]:.1f} |"
        )
    return "\n".join(lines) + "\n"


def heatmap(report: dict[str, Any], path: Path) -> Path:
    """Conditions x controllers, summed RMSE relative to PD (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [n for names in SPLITS.values() for n in names if n in report["conditions"]]
    data = np.full((len(names), len(COLUMNS)), np.nan)
    for i, n in enumerate(names):
        for j, k in enumerate(COLUMNS):
            v = report["conditions"][n]["controllers"].get(k, {}).get("rmse_vs_pd")
            if v is not None:
                data[i, j] = v
    fig, ax = plt.subplots(figsize=(10.0, 0.42 * len(names) + 1.6))
    im = ax.imshow(data, cmap="RdYlGn_r", vmin=0.0, vmax=2.0, aspect="auto")
    for i in range(len(names)):
        for j in range(len(COLUMNS)):
            text = "-" if np.isnan(data[i, j]) else f"{data[i, j]:.2f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
    part_of = {n: p for p, ns in SPLITS.items() for n in ns}
    ax.set_yticks(range(len(names)), [f"{n} [{part_of[n]}]" for n in names], fontsize=7)
    ax.set_xticks(range(len(COLUMNS)), COLUMNS, fontsize=8, rotation=30)
    ax.set_title("summed RMSE relative to PD (floor: episode 0)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.04)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def write_docs(table: str, path: Path = DOCS) -> None:
    """Replace the generated table between the markers of ``path``."""
    text = path.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{path}: the markers {START} / {END} are missing")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    atomic_write_text(path, f"{head}{START}\n{table}{END}{tail}")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m tools.bench_suite", description=__doc__.splitlines()[0])
    p.add_argument("--conditions", default=None, help="comma-separated subset (default: all)")
    p.add_argument("--episodes", type=bounded_int(1, 20), default=2, help="episodes each")
    p.add_argument("--seed", type=bounded_int(0, 10_000), default=0, help="evaluation seed")
    p.add_argument("--no-floor", action="store_true", help="skip the optimal-control floor")
    p.add_argument("--floor-conditions", default=",".join(FLOOR_DEFAULT), help="floor subset")
    p.add_argument("--cache", type=Path, default=None, help="folder of cached floor results")
    p.add_argument("--quick", action="store_true", help=f"smoke test: {QUICK}, 1 episode, 1.1 s")
    p.add_argument("--json", type=Path, default=None, help="write the JSON here (not stdout)")
    p.add_argument("--docs", action="store_true", help="write the table into docs/suite.md")
    p.add_argument("--figure", type=Path, default=None, help="heat map PNG (with --docs: docs')")
    return p


def run(args: argparse.Namespace) -> int:
    check_split()
    t0 = time.perf_counter()
    names = [n for ns in SPLITS.values() for n in ns]
    duration, episodes = None, args.episodes
    if args.quick:
        names, duration, episodes = list(QUICK), QUICK_DURATION, 1
    if args.conditions:
        names = [s.strip() for s in args.conditions.split(",") if s.strip()]
    for n in names:
        condition(n)  # an unknown name is refused before any run
    floor_names = set() if args.no_floor else set(args.floor_conditions.split(","))
    conditions = {}
    for n in names:
        floor = n in floor_names
        conditions[n] = run_condition(n, episodes, args.seed, duration, floor, args.cache)
        print(f"bench_suite: {n} done in {conditions[n]['wall_s']} s", file=sys.stderr, flush=True)
    report: dict[str, Any] = {
        "version": VERSION,
        "episodes": episodes,
        "seed": args.seed,
        "quick": bool(args.quick),
        "splits_declared": {k: list(v) for k, v in SPLITS.items()},
        "conditions": conditions,
    }
    report["splits"] = split_summary(conditions)
    report["table_md"] = markdown(report)
    report["load_average"] = [round(x, 2) for x in os.getloadavg()]
    report["cpu_count"] = os.cpu_count()
    report["wall_time_s"] = round(time.perf_counter() - t0, 1)
    figure = args.figure if args.figure is not None else (FIGURE if args.docs else None)
    if figure is not None:
        report["figure"] = str(heatmap(report, figure))
    if args.docs:
        write_docs(report["table_md"])
    text = json.dumps(report, indent=2)
    if args.json is not None:
        atomic_write_text(args.json, text + "\n")
    else:
        print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("python -m tools.bench_suite", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
