"""``exo evaluate``: run controllers on the same subjects, references and seeds; print a table.

Examples::

    exo evaluate --controllers pd,ct,ct:0.2,td3 --subjects 10 --json eval.json --plots figs/
    exo evaluate --controllers pd,td3 --reference eq8 --clean
    exo evaluate --controllers pd,td3:runs/x/td3_sparse.pt --subject urdf/default.toml
    exo evaluate --controllers pd,td3 --rrd eval.rrd --rollouts rollouts/

Controllers: ``pd``, ``ct`` (computed torque, true model), ``ct:E`` (nominal masses and
inertias ``1 + E`` times the true ones), ``td3`` (the shipped adapter), ``td3:PATH``,
``const:A[/B]`` (PD with a constant scale), ``mpc`` (preview MPC), ``floor`` and any registered
later (``ppo``). ``--floor`` adds the floor (the best tracking found under the torque limits)
as the entry ``floor`` with the same metrics.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION
from exo_pin.exceptions import ExoPinError
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="exo evaluate", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--controllers", default="pd,ct,td3", help="comma-separated specs (default pd,ct,td3)"
    )
    parser.add_argument(
        "--reference", default="gait", help="gait (bundled real cycle), eq8, or a CSV path"
    )
    parser.add_argument(
        "--cycle", type=float, default=CYCLE_DURATION, help="gait cycle duration [s]"
    )
    parser.add_argument(
        "--feasibility",
        default=None,
        help="feasibility map: affine, fit, soft, none (default: fit for eq8, else affine)",
    )
    parser.add_argument("--subject", type=Path, default=None, help="parameters file or URDF")
    parser.add_argument(
        "--subjects", type=int, default=5, help="episodes (randomised subjects unless --subject)"
    )
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (>= 0)")
    parser.add_argument(
        "--duration", type=float, default=EPISODE_DURATION, help="episode length [s]"
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help="add 'floor': the best tracking found under the torque limits (controllers.optimal)",
    )
    parser.add_argument(
        "--floor-cache", type=Path, default=None, help="folder caching solved floors (NPZ)"
    )
    scenario = parser.add_argument_group("scenario (default: the default scenario)")
    scenario.add_argument("--clean", action="store_true", help="no wearer torque, no disturbance")
    scenario.add_argument(
        "--residual", type=float, default=None, help="residual voluntary fraction"
    )
    scenario.add_argument("--push-rate", type=float, default=None, help="pushes per second")
    scenario.add_argument(
        "--push-magnitude",
        type=float,
        nargs=2,
        default=None,
        metavar=("HIP", "KNEE"),
        help="peak push torque [N m]",
    )
    scenario.add_argument(
        "--noise",
        type=float,
        nargs=2,
        default=None,
        metavar=("HIP", "KNEE"),
        help="disturbance torque noise std [N m]",
    )
    out = parser.add_argument_group("outputs")
    out.add_argument("--json", type=Path, default=None, help="write the metrics as JSON")
    out.add_argument("--plots", type=Path, default=None, help="write Fig. 4/5 PNGs here")
    out.add_argument("--rrd", type=Path, default=None, help="write a Rerun recording")
    out.add_argument(
        "--rrd-episodes",
        choices=("all", "first"),
        default="all",
        help="record every episode (default; the RMSE can be recomputed from the recording) "
        "or each controller's first",
    )
    out.add_argument("--rollouts", type=Path, default=None, help="save every rollout as NPZ")
    return parser


def scenario_from_args(
    args: argparse.Namespace,
) -> tuple[HumanConfig | None, DisturbanceConfig | None]:
    """The human and disturbance configurations the options ask for (``None``: default)."""
    from dataclasses import replace

    human = disturbance = None
    base_h = HumanConfig.clean() if args.clean else HumanConfig.default_scenario()
    base_d = DisturbanceConfig.clean() if args.clean else DisturbanceConfig.default_scenario()
    if args.residual is not None:
        human = replace(base_h, residual_fraction=args.residual)
    changes: dict[str, Any] = {}
    if args.push_rate is not None:
        changes["push_rate"] = args.push_rate
    if args.push_magnitude is not None:
        changes["push_magnitude"] = tuple(args.push_magnitude)
    if args.noise is not None:
        changes["noise_std"] = tuple(args.noise)
    if changes:
        disturbance = replace(base_d, **changes)
    return human, disturbance


def format_table(controllers: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table of the main metrics, one row per controller."""
    header = (
        f"{'controller':<16} {'RMSE hip':>9} {'knee':>6} {'sum':>6} {'max hip':>8} {'knee':>6} "
        f"{'tau_rms hip':>11} {'knee':>6} {'sat hip':>8} {'knee':>6} {'ROM':>4} {'vclip':>6} "
        f"{'return':>9}"
    )
    lines = [
        header,
        f"{'':<16} {'[deg]':>9} {'':>6} {'':>6} {'[deg]':>8} {'':>6} "
        f"{'[N m]':>11} {'':>6} {'[%]':>8}",
        "-" * len(header),
    ]
    for name, m in controllers.items():
        r, e, t, s = (
            m["rmse_deg"],
            m["max_abs_err_deg"],
            m["torque_rms_nm"],
            m["saturation_fraction"],
        )
        lines.append(
            f"{name:<16} {r['hip']:>9.3f} {r['knee']:>6.3f} {r['hip'] + r['knee']:>6.3f} "
            f"{e['hip']:>8.2f} {e['knee']:>6.2f} {t['hip']:>11.2f} {t['knee']:>6.2f} "
            f"{100 * s['hip']:>8.1f} {100 * s['knee']:>6.1f} {m['rom_violations']:>4d} "
            f"{m['velocity_clips']:>6d} {m['return_mean']:>9.1f}"
        )
    return "\n".join(lines)


def _safe(name: str) -> str:
    """A controller name as a file / entity name (``td3:x/y.pt`` -> ``td3_x_y.pt``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", name)


def recording_names(result: dict[str, Any], episodes: str = "all") -> dict[str, list[str]]:
    """The entity name of each recorded episode, per controller (``pd_ep00``, ``pd_ep01``, ...)."""
    return {
        name: [f"{_safe(name)}_ep{i:02d}" for i in range(len(eps) if episodes == "all" else 1)]
        for name, eps in result["rollouts"].items()
    }


def record(result: dict[str, Any], path: Path, episodes: str = "all") -> Path:
    """Write the episodes of every controller to a Rerun ``.rrd``, each on its own subject.

    With ``episodes="all"`` the recording holds every episode, so the evaluation's pooled RMSE
    can be recomputed from it (``exo_pin.record.rerun_read.recorded_rmse_deg(path, names)`` with the
    names of :func:`recording_names`); ``"first"`` records each controller's first episode.
    """
    from exo_pin.record.rerun_log import record_rollouts

    rollouts, models = {}, []
    names = recording_names(result, episodes)
    for name, eps in result["rollouts"].items():
        for i, entity in enumerate(names[name]):
            rollouts[entity] = eps[i]
            models.append(result["models"][i])
    return record_rollouts(rollouts, path, model=models)


def save_rollouts(result: dict[str, Any], folder: Path) -> list[Path]:
    """Save every rollout as ``<controller>_<episode>.npz`` in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, eps in result["rollouts"].items():
        safe = _safe(name)
        for i, ro in enumerate(eps):
            paths.append(ro.save(folder / f"{safe}_{i:03d}.npz"))
    return paths


def json_ready(result: dict[str, Any]) -> dict[str, Any]:
    """The result without rollouts and models (what ``--json`` writes)."""
    return {k: v for k, v in result.items() if k not in ("rollouts", "models")}


def write_outputs(result: dict[str, Any], args: argparse.Namespace) -> list[Path]:
    """Write ``--json``, ``--plots``, ``--rrd`` and ``--rollouts``; return the paths written."""
    written: list[Path] = []
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(json_ready(result), indent=2) + "\n")
        written.append(args.json)
    if args.plots is not None:
        from controllers.plots import write_figures

        written += write_figures(result["rollouts"], result["controllers"], args.plots)
    if args.rrd is not None:
        args.rrd.parent.mkdir(parents=True, exist_ok=True)
        written.append(record(result, args.rrd, getattr(args, "rrd_episodes", "all")))
    if args.rollouts is not None:
        written += save_rollouts(result, args.rollouts)
    return written


def run(args: argparse.Namespace) -> int:
    from controllers.evaluation import evaluate

    specs: list[Any] = [s for s in (x.strip() for x in args.controllers.split(",")) if s]
    if getattr(args, "floor", False):
        from controllers.optimal.floor import FloorController

        specs.append(FloorController(cache_dir=getattr(args, "floor_cache", None)))
    try:
        human, disturbance = scenario_from_args(args)
        result = evaluate(
            specs,
            reference=args.reference,
            subject_file=args.subject,
            n_subjects=args.subjects,
            seed=args.seed,
            clean=args.clean,
            human=human,
            disturbance=disturbance,
            episode_duration=args.duration,
            cycle_duration=args.cycle,
            feasibility=args.feasibility,
        )
        cfg = result["config"]
        print(
            f"reference {cfg['reference']} (cycle {cfg['cycle_duration_s']} s, feasibility "
            f"{cfg['feasibility']}), "
            f"{len(result['seeds'])} episode(s) of {cfg['episode_duration_s']} s, "
            f"scenario {cfg['scenario']}, evaluation seed {cfg['seed']}"
        )
        print(format_table(result["controllers"]))
        for path in write_outputs(result, args):
            print(f"wrote {path}")
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
