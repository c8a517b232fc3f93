"""``exo evaluate``: run controllers on the same subjects, references and seeds; print a table.

Examples::

    exo evaluate --controllers pd,ct,ct:0.2,td3 --subjects 10 --json eval.json --plots figs/
    exo evaluate --controllers pd,td3 --reference eq8 --clean
    exo evaluate --controllers pd,td3:runs/x/td3_sparse.pt --subject urdf/default.toml
    exo evaluate --controllers pd,td3 --rrd eval.rrd --rollouts rollouts/
    exo evaluate --controllers pd,td3,transparent --wearer cuffs --misalignment 0.02

Controllers: ``pd``, ``ct`` (computed torque, true model), ``ct:E`` (nominal masses and
inertias ``1 + E`` times the true ones), ``td3`` (the shipped adapter), ``td3:PATH``,
``const:A[/B]`` (PD with a constant scale), ``mpc`` (preview MPC), ``floor`` and any registered
later (``ppo``). ``--floor`` adds the floor (the best tracking found under the torque limits)
as the entry ``floor`` with the same metrics.

An episode that ends early (the leg left the range of motion) is a failure: the controller's row
shows ``FAILED`` instead of numbers, each failed episode is listed with the step and time it
ended at, and ``--json`` holds ``"status": "failed"``, ``failed_episodes`` and ``rmse_deg:
null`` (the completed episodes' RMSE is under ``rmse_completed_deg``, not a ranking figure).

Exit codes: 0 every controller completed every episode; 2 bad input (one-line error); 3 the
evaluation ran (outputs are written) but a controller failed.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION
from exo_pin.exceptions import ExoPinError, OutputError, ParameterError
from exo_pin.io import is_stdout
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig
from tools.arguments import (
    MAX_CYCLE_DURATION,
    MAX_EPISODE_DURATION,
    MAX_SUBJECTS,
    MIN_CYCLE_DURATION,
    Parser,
    bounded_int,
    finite_float,
)
from tools.errors import main_for

#: ``--duration`` and ``--cycle`` [s]: finite, positive, bounded.
DURATION = finite_float(0.0, MAX_EPISODE_DURATION, low_open=True, unit="s")
CYCLE = finite_float(MIN_CYCLE_DURATION, MAX_CYCLE_DURATION, unit="s")

#: Exit code when the evaluation ran but a controller failed (an episode ended early, e.g. it
#: left the range of motion); 2 is bad input, 0 every controller completed every episode.
EXIT_FAILED = 3


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo evaluate", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--controllers", default="pd,ct,td3", help="comma-separated specs (default pd,ct,td3)"
    )
    parser.add_argument(
        "--reference",
        default="gait",
        help="gait (bundled real cycle), eq8, a CSV path, an OpenSim .mot/.sto or .c3d recording "
        "(replayed once), or walk[:profile[:seed]] (profiles "
        "steady, accelerating, decelerating, stop_and_go; without a seed, one walk per episode "
        "drawn from the episode's seed)",
    )
    parser.add_argument(
        "--delay",
        choices=("fixed", "phase"),
        default="fixed",
        help="fixed: half the --cycle (the paper's); phase: half a stride behind the leader's "
        "estimated phase (--cycle is the initial guess)",
    )
    parser.add_argument(
        "--columns",
        nargs=2,
        default=("hip_flexion_r", "knee_angle_r"),
        metavar=("HIP", "KNEE"),
        help="hip and knee columns of an OpenSim .mot/.sto --reference",
    )
    parser.add_argument(
        "--knee-sign",
        type=float,
        choices=(1.0, -1.0),
        default=1.0,
        help="-1 if the .mot knee angle is negative in flexion (OpenSim gait2392)",
    )
    parser.add_argument(
        "--side", choices=("L", "R"), default="L", help="side of a .c3d --reference's angles"
    )
    parser.add_argument(
        "--cycle", type=CYCLE, default=CYCLE_DURATION, help="gait cycle duration [s]"
    )
    parser.add_argument(
        "--feasibility",
        default=None,
        help="feasibility map: affine, fit, soft, none (default: fit for eq8, else affine)",
    )
    parser.add_argument("--subject", type=Path, default=None, help="parameters file or URDF")
    parser.add_argument(
        "--subjects",
        type=bounded_int(1, MAX_SUBJECTS),
        default=5,
        help="episodes (randomised subjects unless --subject)",
    )
    parser.add_argument("--seed", type=bounded_int(0), default=0, help="evaluation seed (>= 0)")
    parser.add_argument(
        "--duration", type=DURATION, default=EPISODE_DURATION, help="episode length [s]"
    )
    parser.add_argument(
        "--floor",
        action="store_true",
        help="add 'floor': the best tracking found under the torque limits (controllers.optimal)",
    )
    parser.add_argument(
        "--floor-cache", type=Path, default=None, help="folder caching solved floors (NPZ)"
    )
    parser.add_argument(
        "--latency",
        type=finite_float(0.0, 1.0, unit="s"),
        default=0.0,
        help="feed the controllers the measured state this late [s] (a device's bus latency; "
        "default 0)",
    )
    parser.add_argument(
        "--encoder-bits",
        type=bounded_int(1, 32),
        default=None,
        help="quantise the measured angles to 2**BITS counts a turn (default: exact)",
    )
    scenario = parser.add_argument_group("scenario (default: the default scenario)")
    scenario.add_argument(
        "--scenario",
        choices=tuple(SCENARIOS),
        default=DEFAULT_SCENARIO,
        help="the wearer (docs/wearer.md): "
        + "; ".join(f"{s.name}: {s.description}" for s in SCENARIOS.values()).replace("%", "%%"),
    )
    scenario.add_argument("--clean", action="store_true", help="no wearer torque, no disturbance")
    scenario.add_argument(
        "--residual", type=finite_float(0.0, 1.0), default=None, help="residual voluntary fraction"
    )
    scenario.add_argument(
        "--push-rate",
        type=finite_float(0.0, 100.0, unit="1/s"),
        default=None,
        help="pushes per second",
    )
    scenario.add_argument(
        "--push-magnitude",
        type=finite_float(0.0, 1000.0, unit="N m"),
        nargs=2,
        default=None,
        metavar=("HIP", "KNEE"),
        help="peak push torque [N m]",
    )
    scenario.add_argument(
        "--noise",
        type=finite_float(0.0, 1000.0, unit="N m"),
        nargs=2,
        default=None,
        metavar=("HIP", "KNEE"),
        help="disturbance torque noise std [N m]",
    )
    wearer = parser.add_argument_group("wearer (docs/cuffs.md)")
    wearer.add_argument(
        "--wearer",
        choices=("rigid", "cuffs"),
        default="rigid",
        help="rigid: person and device one body per segment (default); cuffs: the person's "
        "segments strapped to the device by spring-damper cuffs, metrics on the human joints",
    )
    wearer.add_argument(
        "--misalignment",
        type=finite_float(-0.1, 0.1, unit="m"),
        default=0.0,
        help="with --wearer cuffs: anterior offset of the human knee axis from the exo's [m]",
    )
    wearer.add_argument(
        "--cuff-stiffness",
        type=finite_float(1.0, 1.0e7, unit="N/m"),
        default=None,
        help="with --wearer cuffs: each cuff's strap stiffness [N/m] (default 5000)",
    )
    wearer.add_argument(
        "--cuff-sensor",
        action="store_true",
        help="with --wearer cuffs: give controllers the cuff load cells in the observation",
    )
    out = parser.add_argument_group("outputs")
    out.add_argument(
        "--json", type=Path, default=None, help="write the metrics as JSON ('-': standard output)"
    )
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
    parser.epilog = (
        "exit codes: 0 every controller completed every episode; 2 bad input; 3 a controller "
        "failed (an episode ended early: its row shows FAILED; outputs are still written)"
    )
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


def cuffs_from_args(args: argparse.Namespace) -> CuffConfig | None:
    """The cuffed wearer the options ask for, or ``None`` (the rigid wearer).

    Raises:
        ParameterError: a cuff option without ``--wearer cuffs`` (it would be ignored).
    """
    if args.wearer == "rigid":
        given = [
            name
            for name, value in (
                ("--misalignment", args.misalignment != 0.0),
                ("--cuff-stiffness", args.cuff_stiffness is not None),
                ("--cuff-sensor", args.cuff_sensor),
            )
            if value
        ]
        if given:
            raise ParameterError(f"{', '.join(given)} needs --wearer cuffs (got --wearer rigid)")
        return None
    changes: dict[str, Any] = {"misalignment_m": (args.misalignment, 0.0)}
    if args.cuff_stiffness is not None:
        changes["stiffness"] = args.cuff_stiffness
    return CuffConfig(**changes)


def format_interaction(controllers: dict[str, dict[str, Any]]) -> str:
    """The cuffed wearer's table: human-joint RMSE beside the encoders', cuff forces, work."""
    header = (
        f"{'controller':<16} {'human RMSE hip':>14} {'knee':>6} {'exo RMSE hip':>12} {'knee':>6} "
        f"{'F rms thigh':>11} {'shank':>6} {'F peak thigh':>12} {'shank':>6} "
        f"{'shear rms':>9} {'shank':>6} {'W+ [J]':>7} {'W- [J]':>7}"
    )
    lines = [header, "-" * len(header)]
    for name, m in controllers.items():
        if "interaction_force_rms_n" not in m:
            lines.append(f"{name:<16} {'-':>14}")
            continue
        r = m["rmse_completed_deg"]
        e = m["exo_encoders"]["rmse_deg"]
        f, p, sh = m["interaction_force_rms_n"], m["interaction_force_peak_n"], m["shear_rms_n"]
        w = m["work_on_wearer_j"]
        tag = " (FAILED: completed episodes only)" if m.get("status") == "failed" else ""
        lines.append(
            f"{name:<16} {r['hip']:>14.3f} {r['knee']:>6.3f} {e['hip']:>12.3f} {e['knee']:>6.3f} "
            f"{f['thigh']:>11.1f} {f['shank']:>6.1f} {p['thigh']:>12.1f} {p['shank']:>6.1f} "
            f"{sh['thigh']:>9.1f} {sh['shank']:>6.1f} {w['positive']:>7.2f} {w['negative']:>7.2f}"
            f"{tag}"
        )
    return "\n".join(lines)


def format_table(controllers: dict[str, dict[str, Any]]) -> str:
    """A fixed-width table of the main metrics, one row per controller."""
    header = (
        f"{'controller':<16} {'RMSE hip':>9} {'knee':>6} {'sum':>6} {'max hip':>8} {'knee':>6} "
        f"{'tau_rms hip':>11} {'knee':>6} {'sat hip':>8} {'knee':>6} {'ROM':>4} {'vclip':>6} "
        f"{'return':>9} {'flip hip':>9} {'knee':>6} {'HF hip':>7} {'knee':>6} {'chatter':>8}"
    )
    lines = [
        header,
        f"{'':<16} {'[deg]':>9} {'':>6} {'':>6} {'[deg]':>8} {'':>6} "
        f"{'[N m]':>11} {'':>6} {'[%]':>8} {'':>6} {'':>4} {'':>6} {'':>9} {'[%]':>9} {'':>6} "
        f"{'[%]':>7} {'':>6} {'[0.5 s]':>8}",
        "-" * len(header),
    ]
    for name, m in controllers.items():
        if m.get("status") == "failed":
            lines.append(
                f"{name:<16} {'FAILED':>9} {'-':>6} {'-':>6} {'-':>8} {'-':>6} {'-':>11} {'-':>6} "
                f"{'-':>8} {'-':>6} {m['rom_violations']:>4d} {m['velocity_clips']:>6d} "
                f"{'-':>9}"
            )
            continue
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
            f"{m['velocity_clips']:>6d} {m['return_mean']:>9.1f}{smoothness_cells(m)}"
        )
    lines += failure_lines(controllers)
    return "\n".join(lines)


def smoothness_cells(m: dict[str, Any]) -> str:
    """The table's smoothness columns: sign-flip rate and HF fraction [%], chatter windows."""
    flip, hf, chatter = (m.get(k) for k in ("torque_sign_flip_rate", "torque_hf_fraction",
                                            "chatter_events"))  # fmt: skip
    if flip is None or hf is None or chatter is None:
        return ""
    return (
        f" {100 * flip['hip']:>9.1f} {100 * flip['knee']:>6.1f} {100 * hf['hip']:>7.1f} "
        f"{100 * hf['knee']:>6.1f} {chatter['hip'] + chatter['knee']:>8d}"
    )


def failure_lines(controllers: dict[str, dict[str, Any]]) -> list[str]:
    """One line per failed episode, and the completed episodes' RMSE (not a ranking figure)."""
    lines: list[str] = []
    for name, m in controllers.items():
        failed = m.get("failed_episodes") or []
        if not failed:
            continue
        lines.append(
            f"FAILED {name}: {len(failed)} of {m['episodes']} episode(s) ended early; the "
            "controller fails this evaluation (no RMSE is reported for it)"
        )
        for f in failed:
            lines.append(
                f"  episode {f['episode']} (seed {f['seed']}): {f['reason']} at step {f['step']} "
                f"(t = {f['time_s']:.3f} s)"
            )
        done = m.get("rmse_completed_deg")
        if done is not None:
            lines.append(
                f"  RMSE of the {m['completed_episodes']} completed episode(s) only, not "
                f"comparable: hip {done['hip']:.3f}, knee {done['knee']:.3f} deg"
            )
    return lines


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

    refs = result.get("references", [])
    gait_names = [f"ep{i:02d}" for i, ref in enumerate(refs) if ref.phase_log is not None]

    def gait(rec: Any) -> None:  # the estimated phase and delay of each episode (phase mode)
        from exo_pin.record.rerun_gait import log_gait

        for i, ref in enumerate(refs):
            log_gait(rec, f"ep{i:02d}", ref)
        log_smoothness_series(rec, rollouts)

    return record_rollouts(
        rollouts, path, model=models, extra=gait, gait_views=gait_names, smoothness_views=True
    )


def log_smoothness_series(rec: Any, rollouts: dict[str, Any]) -> None:
    """Each recorded episode's rolling sign-flip rate and HF fraction, and a guard's weight."""
    from controllers.guard import weight_series
    from controllers.smoothness import (
        CONTROL_DT,
        rolling_flip_rate,
        rolling_hf_fraction,
        window_steps,
    )
    from exo_pin.record.rerun_smoothness import log_smoothness

    for entity, ro in rollouts.items():
        dt = float(ro.meta.get("control_dt", CONTROL_DT))
        if len(ro) < max(2, window_steps(dt)):
            continue
        events = ro.meta.get("guard_events")
        weight = None if events is None else weight_series(events, len(ro))
        tau = ro.tau_applied
        flips, hf = rolling_flip_rate(tau, dt), rolling_hf_fraction(tau, dt)
        log_smoothness(rec, entity, ro.time, flips, hf, weight)


def save_rollouts(result: dict[str, Any], folder: Path) -> list[Path]:
    """Save every rollout as ``<controller>_<episode>.npz`` in ``folder`` (each atomically)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, eps in result["rollouts"].items():
        safe = _safe(name)
        for i, ro in enumerate(eps):
            paths.append(ro.save(folder / f"{safe}_{i:03d}.npz"))
    return paths


def json_ready(result: dict[str, Any]) -> dict[str, Any]:
    """The result without rollouts and models (what ``--json`` writes)."""
    return {k: v for k, v in result.items() if k not in ("rollouts", "models", "references")}


def input_paths(args: argparse.Namespace, specs: list[Any]) -> list[Path]:
    """The files an evaluation reads (reference CSV, subject, checkpoints and their JSON).

    ``specs`` are controller specifications (``"td3:PATH"``) or controller objects (no file).
    """
    paths = [Path(args.reference), *([args.subject] if args.subject is not None else [])]
    for spec in specs:
        if not isinstance(spec, str):
            continue
        _, sep, arg = spec.partition(":")
        if sep and arg:
            paths += [Path(arg), Path(arg).with_suffix(".json")]
    return paths


def check_outputs(args: argparse.Namespace, inputs: list[Path]) -> None:
    """Refuse bad ``--json``, ``--plots``, ``--rrd``, ``--rollouts`` before the run starts.

    Raises:
        OutputError: a target that cannot be written (:func:`exo_pin.io.check_output`), one
            that is an input of the run, or two outputs on one path.
    """
    from exo_pin.io import check_output, check_output_folder

    files = {"--json": args.json, "--rrd": args.rrd}
    folders = {"--plots": args.plots, "--rollouts": args.rollouts}
    seen: dict[Path, str] = {}
    for option, path in (*files.items(), *folders.items()):
        if path is None or is_stdout(path):
            continue
        resolved = Path(path).resolve()
        if resolved in seen and not (option in folders and seen[resolved] in folders):
            raise OutputError(f"{option} {str(path)!r} is also {seen[resolved]}: give two paths")
        seen[resolved] = option
    if args.json is not None:
        check_output(args.json, inputs=inputs, what="--json", allow_stdout=True)
    if args.rrd is not None:
        check_output(args.rrd, inputs=inputs, what="--rrd")
    for option, folder in folders.items():
        if folder is not None:
            check_output_folder(folder, inputs=inputs, what=option)


def write_outputs(result: dict[str, Any], args: argparse.Namespace) -> list[Path]:
    """Write ``--json``, ``--plots``, ``--rrd`` and ``--rollouts``; return the paths written.

    Each file is written atomically (:mod:`exo_pin.io`): a failure or a kill leaves the previous
    file, never a partial one. ``--json -`` writes the JSON to standard output.
    """
    from exo_pin.io import write_text_output

    written: list[Path] = []
    if args.json is not None:
        write_text_output(args.json, json.dumps(json_ready(result), indent=2) + "\n")
        if not is_stdout(args.json):
            written.append(args.json)
    if args.plots is not None:
        from controllers.plots import write_figures

        written += write_figures(result["rollouts"], result["controllers"], args.plots)
    if args.rrd is not None:
        written.append(record(result, args.rrd, getattr(args, "rrd_episodes", "all")))
    if args.rollouts is not None:
        written += save_rollouts(result, args.rollouts)
    return written


def run(args: argparse.Namespace) -> int:
    from controllers.evaluation import evaluate

    specs: list[Any] = [s for s in (x.strip() for x in args.controllers.split(",")) if s]
    # with --json -, stdout carries the JSON: the table goes to stderr
    stream = sys.stderr if is_stdout(args.json) else sys.stdout
    if getattr(args, "floor", False):
        from controllers.optimal.floor import FloorController

        specs.append(FloorController(cache_dir=getattr(args, "floor_cache", None)))
    try:
        check_outputs(args, input_paths(args, specs))
        human, disturbance = scenario_from_args(args)
        cuffs = cuffs_from_args(args)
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
            delay=args.delay,
            columns=tuple(args.columns),
            knee_sign=args.knee_sign,
            side=args.side,
            latency=getattr(args, "latency", 0.0),
            encoder_bits=getattr(args, "encoder_bits", None),
            wearer_scenario=args.scenario,
            cuffs=cuffs,
            cuff_sensor=args.cuff_sensor,
        )
        cfg = result["config"]
        print(
            f"reference {cfg['reference']} (cycle {cfg['cycle_duration_s']} s, feasibility "
            f"{cfg['feasibility']}), "
            f"{len(result['seeds'])} episode(s) of {cfg['episode_duration_s']} s, "
            f"scenario {cfg['scenario']}, wearer {cfg['wearer_scenario']}, evaluation seed "
            f"{cfg['seed']}",
            file=stream,
        )
        print(format_table(result["controllers"]), file=stream)
        if cuffs is not None:
            print(format_interaction(result["controllers"]), file=stream)
        for name, res in result["controllers"].items():
            if "walking" in res:
                w = res["walking"]
                pe = w["phase_error_pct"]
                print(
                    f"{name}: phase error {pe['rms']:.2f} % rms, {pe['max']:.2f} % max over "
                    f"{pe['events']} events; symmetry error hip/knee "
                    f"{w['symmetry_error_deg']['hip']:.2f} / {w['symmetry_error_deg']['knee']:.2f}"
                    f" deg (delay {cfg['delay']}; ground truth: {w['ground_truth']})",
                    file=stream,
                )
                if w.get("leader_samples_held"):
                    print(
                        f"{name}: {w['leader_samples_held']} leader IMU samples held over "
                        "the recording's gaps (repeated, flagged, not measured)",
                        file=stream,
                    )
        for path in write_outputs(result, args):
            print(f"wrote {path}", file=stream)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if result["status"] == "failed":
        print(
            f"error: controller(s) {', '.join(result['failed_controllers'])} failed: an episode "
            f"ended early (exit code {EXIT_FAILED})",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo evaluate", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
