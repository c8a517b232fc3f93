"""``exo study``: the paper's comparison over seeds: PD, PPO, TD3 dense/sparse and the safe ones.

For every seed it trains (or loads, when the run folder already holds a finished checkpoint with
the same configuration; or resumes a killed run) the PPO adapter (:func:`controllers.learning.ppo.
train_ppo`), the TD3 adapter with dense and with sparse reward (:func:`controllers.learning.td3.
train_td3`), the safe TD3 adapters (``td3_safe_dense``, ``td3_safe_sparse``: ``exo train td3
--safe``), the residual one (``td3_residual_sparse``: ``exo train td3 --residual``) and PPO on the
safe task (``ppo_safe``: ``exo train ppo --safe``; docs/safe_adaptation.md; ``--algorithms``
picks a subset), then evaluates every policy
and the PD baseline with
:func:`controllers.evaluation.evaluate` on the same randomised subjects (evaluation seeds,
disjoint from the training and validation seeds), and writes

* ``DOCS/study.md``: the results table (mean and spread over the seeds, RMSE per joint in
  degrees, the torque's sign flips, HF fraction, chatter events and saturation), per-seed
  values, the commands, wall-clock times and the comparison with the paper's claims (generated
  from the numbers);
* ``DOCS/study/*.png``: Fig. 4 (desired vs actual angle per controller), Fig. 5 (tracking error
  over time and RMSE bars with the spread over seeds), and the learning curves;
* ``DOCS/study/results.json``: every number.

Examples::

    exo study --seeds 0,1,2 --ppo-steps 105600 --td3-steps 17600 --out out/study
    exo study --seeds 0,1,2 --out out/study --skip-train     # re-evaluate the saved policies
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from controllers.cluster.tasks import trainer_of
from controllers.study import DEFAULT_ALGORITHMS, LEARNED, Run, summarize
from exo_pin.exceptions import CheckpointError, ExoPinError, ParameterError
from exo_pin.io import atomic_write_text, check_output, check_output_folder
from tools.arguments import MAX_SUBJECTS, MAX_TRAIN_STEPS, Parser, bounded_int
from tools.errors import main_for
from tools.ray_options import add_ray_arguments, ray_options
from tools.study_report import write_markdown, write_plots


def _preset_flag(algorithm: str) -> str | None:
    """The ``exo train`` preset of a study algorithm: ``--safe``, ``--residual`` or none."""
    if algorithm.startswith(("td3_safe_", "ppo_safe")):
        return "--safe"
    if algorithm.startswith("td3_residual_"):
        return "--residual"
    return None


def _config(algorithm: str, seed: int, args: argparse.Namespace) -> Any:
    from tools.train_common import parse_set, with_preset

    flag = _preset_flag(algorithm)
    if trainer_of(algorithm) == "ppo":
        from controllers.learning.ppo import PPOConfig
        from controllers.learning.ppo_config import SAFE_PPO

        changes = parse_set(args.ppo_set, PPOConfig)
        changes.update(seed=seed, total_frames=args.ppo_steps, reward=args.ppo_reward)
        if flag is not None:
            changes = with_preset(PPOConfig, SAFE_PPO, changes)
        return PPOConfig(**changes)
    from controllers.learning.td3_config import RESIDUAL_TASK, SAFE_TASK, TD3Config

    changes = parse_set(args.td3_set, TD3Config)
    changes.update(seed=seed, total_frames=args.td3_steps, reward=algorithm.split("_")[-1])
    if flag is not None:
        changes = with_preset(TD3Config, SAFE_TASK if flag == "--safe" else RESIDUAL_TASK, changes)
    return TD3Config(**changes)


def _command(algorithm: str, config: Any, folder: Path, sets: list[str]) -> str:
    name = trainer_of(algorithm)
    argv = ["exo", "train", name, "--reward", config.reward, "--seed", str(config.seed)]
    flag = _preset_flag(algorithm)
    if flag is not None:
        argv.append(flag)
    argv += ["--steps", str(config.total_frames)]
    for item in sets:
        argv += ["--set", item]
    return shlex.join([*argv, "--out", str(folder)])


def _planned(algorithm: str, seed: int, args: argparse.Namespace) -> tuple[Any, Path, str]:
    """One run's configuration, folder (under ``--out``) and ``exo train`` command."""
    config = _config(algorithm, seed, args)
    folder = args.out / algorithm / f"seed{seed}"
    sets = args.ppo_set if trainer_of(algorithm) == "ppo" else args.td3_set
    return config, folder, _command(algorithm, config, folder, sets)


def train_or_load(algorithm: str, seed: int, args: argparse.Namespace) -> Run:
    """Train, resume or load one run (see the module docstring)."""
    from controllers.cluster.tasks import checkpoint_file, finished_metrics
    from controllers.learning.resume import has_resume_state

    config, folder, command = _planned(algorithm, seed, args)
    path = folder / checkpoint_file(trainer_of(algorithm), config)
    finished = finished_metrics(path, config)
    if finished is not None:
        return Run(algorithm, seed, path, finished, command, True, config.as_dict())
    if args.skip_train:
        raise CheckpointError(f"--skip-train: {str(path)!r} does not exist; train it first")
    resume = has_resume_state(folder)
    print(f"[study] {'resuming' if resume else 'training'} {algorithm} seed {seed}: {command}")
    if trainer_of(algorithm) == "ppo":
        from controllers.learning.ppo import train_ppo

        metrics = train_ppo(config, folder, resume=resume, progress=args.progress, command=command)
    else:
        from controllers.learning.td3 import train_td3

        metrics = train_td3(config, folder, resume=resume, progress=args.progress, command=command)
    return Run(algorithm, seed, path, metrics, command, False, config.as_dict())


def _controller(run: Run) -> Any:
    from controllers.cluster.tasks import learned_controller

    return learned_controller(run.algorithm, run.checkpoint, run.label)


def _on_ray(args: argparse.Namespace) -> tuple[list[Run], dict[str, Any]]:
    """Train (or resume, or load) every run and evaluate every controller as Ray tasks.

    The tasks and their results are those of the sequential path: the same configurations,
    folders and commands, each controller on the same evaluation episodes; the evaluation parts
    are merged in the sequential order (PD, the references, the runs).
    """
    import torch

    from controllers.cluster.backend import After, Task, run_tasks
    from controllers.cluster.tasks import (
        RunSpec,
        evaluate_part,
        learned_controller,
        merge_evaluations,
        storage_path,
        train_run,
    )
    from controllers.registry import make_controller

    torch.set_num_threads(1)  # the driver's inference timings, as the sequential path's
    storage = storage_path(str(args.out), "--out")
    pairs = [(algorithm, seed) for seed in args.seeds for algorithm in args.algorithms]
    specs, tasks = [], []
    for algorithm, seed in pairs:
        config, _, command = _planned(algorithm, seed, args)
        name = trainer_of(algorithm)
        folder = storage / algorithm / f"seed{seed}"
        specs.append(RunSpec(f"{algorithm}/s{seed}", name, config.as_dict(), folder, command))
    if args.skip_train:
        runs = [train_or_load(algorithm, seed, args) for algorithm, seed in pairs]
    else:
        tasks = [Task(spec.label, train_run, (spec,)) for spec in specs]
    n, seed = args.subjects, args.eval_seed
    logs = storage / "evaluation"
    for reference in ("pd", *dict.fromkeys(args.reference_scale)):
        make = partial(make_controller, reference)
        log = logs / f"{reference.replace(':', '_')}.log"
        tasks.append(Task(f"evaluate {reference}", evaluate_part, (make, n, seed, log)))
    for i, (spec, (algorithm, _)) in enumerate(zip(specs, pairs, strict=True)):
        make = partial(learned_controller, algorithm, str(spec.checkpoint), spec.label)
        after = () if args.skip_train else (After(i),)
        log = spec.folder / "evaluation.log"
        tasks.append(Task(f"evaluate {spec.label}", evaluate_part, (make, n, seed, log, *after)))
    results = run_tasks(tasks, ray_options(args), progress=args.progress, desc="study")
    if not args.skip_train:
        trained, results = results[: len(specs)], results[len(specs) :]
        runs = [
            Run(a, s, args.out / a / f"seed{s}" / Path(t["checkpoint"]).name, t["metrics"],
                spec.command, t["reused"], spec.config)
            for (a, s), spec, t in zip(pairs, specs, trained, strict=True)
        ]  # fmt: skip
    return runs, merge_evaluations(results)


def inference_time_us(controller: Any, result: dict[str, Any], calls: int = 300) -> float:
    """Median time of one controller call [us] (policy + PD), on the first subject's states."""
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    env = ExoLeaderFollowerEnv(EnvConfig())
    obs, info = env.reset(seed=int(result["seeds"][0]))
    controller.reset(env)
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        torque = controller(obs, info)
        times.append(time.perf_counter() - start)
        obs, _, terminated, truncated, info = env.step(torque)
        if terminated or truncated:
            break
    return float(np.median(times) * 1e6)


# --- command line ---------------------------------------------------------------------------------
STEPS = bounded_int(1, MAX_TRAIN_STEPS)


def _seeds(text: str) -> list[int]:
    try:
        seeds = sorted({int(s) for s in text.split(",") if s.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected e.g. 0,1,2") from None
    if len(seeds) < 1:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected at least one seed")
    return seeds


def _algorithms(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in LEARNED]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a comma-separated subset of {', '.join(LEARNED)}"
        )
    return list(dict.fromkeys(names))


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo study", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=_seeds, default=[0, 1, 2], help="run seeds (0,1,2)")
    parser.add_argument(
        "--algorithms",
        type=_algorithms,
        default=list(DEFAULT_ALGORITHMS),
        help=f"comma-separated subset of {','.join(LEARNED)} (default: all but ppo_safe, "
        "whose run is about ten times a paper's PPO run; the paper's claims need ppo, td3_dense "
        "and td3_sparse)",
    )
    parser.add_argument("--out", type=Path, default=Path("out/study"), help="run folders")
    parser.add_argument(
        "--docs", type=Path, default=Path("docs"), help="where study.md and study/*.png go"
    )
    parser.add_argument(
        "--ppo-steps",
        type=STEPS,
        default=105_600,
        help="PPO decisions per run (all sub-envs; one per control step for ppo, one per 10 "
        "for ppo_safe)",
    )
    parser.add_argument(
        "--ppo-reward",
        choices=("sparse", "dense"),
        default="sparse",
        help="PPO reward (the paper: sparse)",
    )
    parser.add_argument("--td3-steps", type=STEPS, default=17_600, help="TD3 control steps per run")
    parser.add_argument(
        "--ppo-set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a PPOConfig field",
    )
    parser.add_argument(
        "--td3-set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a TD3Config field (both TD3 variants)",
    )
    parser.add_argument(
        "--subjects", type=bounded_int(1, MAX_SUBJECTS), default=5, help="evaluation subjects"
    )
    parser.add_argument("--eval-seed", type=bounded_int(0), default=0, help="evaluation seed")
    parser.add_argument(
        "--reference-scale",
        action="append",
        default=["const:2"],
        metavar="SPEC",
        help="extra reference controller, repeatable (const:2, PD with doubled gains, always)",
    )
    parser.add_argument("--skip-train", action="store_true", help="only load finished runs")
    parser.add_argument("--note", default="", help="a paragraph for study.md (how it was run)")
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    add_ray_arguments(parser, default_on=False)
    parser.add_argument("--min-seeds", type=int, default=3, help=argparse.SUPPRESS)
    return parser


def _argv(args: argparse.Namespace) -> str:
    argv = [
        "exo",
        "study",
        "--seeds",
        ",".join(str(s) for s in args.seeds),
        *(
            []
            if args.algorithms == list(DEFAULT_ALGORITHMS)
            else ["--algorithms", ",".join(args.algorithms)]
        ),
        "--ppo-steps",
        str(args.ppo_steps),
        "--ppo-reward",
        args.ppo_reward,
        "--td3-steps",
        str(args.td3_steps),
        "--subjects",
        str(args.subjects),
        "--eval-seed",
        str(args.eval_seed),
        "--out",
        str(args.out),
        "--docs",
        str(args.docs),
    ]
    for item in args.ppo_set:
        argv += ["--ppo-set", item]
    for item in args.td3_set:
        argv += ["--td3-set", item]
    if args.ray:
        argv.append("--ray")
        if args.ray_address is not None:
            argv += ["--ray-address", args.ray_address]
        if args.ray_workers is not None:
            argv += ["--ray-workers", str(args.ray_workers)]
    return shlex.join(argv)


def _note(args: argparse.Namespace) -> str:
    if not args.ray:
        return str(args.note)
    where = args.ray_address or "an embedded Ray on this machine"
    ray = (
        f"Run with --ray on {where} ({args.ray_workers or 'all the'} workers, one CPU and one "
        "torch thread per task): the training and evaluation tasks overlap, so the training "
        "time of this call includes the evaluation."
    )
    return f"{args.note} {ray}" if args.note else ray


def check_study_outputs(args: argparse.Namespace) -> None:
    """Refuse bad ``--out`` / ``--docs`` before any training (:mod:`exo_pin.io`)."""
    check_output_folder(args.out, what="--out")
    check_output_folder(args.docs / "study", what="--docs")
    check_output(args.docs / "study.md", what="--docs study.md")
    check_output(args.docs / "study" / "results.json", what="--docs study/results.json")


def run(args: argparse.Namespace) -> int:
    from controllers.cluster.tasks import storage_path
    from controllers.evaluation import evaluate
    from controllers.registry import make_controller

    t_start = time.perf_counter()
    try:
        if "://" in str(args.out) or str(args.out).startswith("file:"):
            args.out = storage_path(str(args.out), "--out")  # a file:// URI
        check_study_outputs(args)
        if len(args.seeds) < args.min_seeds:
            raise ParameterError(
                f"--seeds {args.seeds}: the study needs at least {args.min_seeds} seeds for a "
                "spread"
            )
        if args.ray:
            runs, result = _on_ray(args)
            t_trained = time.perf_counter()  # training and evaluation overlap on Ray
        else:
            runs = [
                train_or_load(algorithm, seed, args)
                for seed in args.seeds
                for algorithm in args.algorithms
            ]
            t_trained = time.perf_counter()
        extra = [make_controller(spec) for spec in dict.fromkeys(args.reference_scale)]
        references = [c.name for c in extra]
        controllers = [make_controller("pd"), *extra, *(_controller(run) for run in runs)]
        if not args.ray:
            result = evaluate(controllers, n_subjects=args.subjects, seed=args.eval_seed)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t_evaluated = time.perf_counter()
    rows = summarize(result["controllers"], runs, references)
    by_name = {c.name: c for c in controllers}
    for row in rows.values():
        row["inference_us"] = inference_time_us(by_name[row["controllers"][0]], result)
    info = {
        "command": _argv(args),
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPUs, torch threads 1",
        "seeds": args.seeds,
        "ppo_steps": args.ppo_steps,
        "ppo_reward": args.ppo_reward,
        "td3_steps": args.td3_steps,
        "subjects": args.subjects,
        "eval_seed": args.eval_seed,
        "eval_seeds": result["seeds"],
        "scenario": f"{result['config']['scenario']} scenario",
        "episode_duration_s": result["config"]["episode_duration_s"],
        "references": references,
        "train_time_s": t_trained - t_start,
        "eval_time_s": t_evaluated - t_trained,
        "note": _note(args),
    }
    figures = args.docs / "study"
    plots = write_plots(result, rows, runs, figures)
    info["wall_time_s"] = time.perf_counter() - t_start
    markdown = write_markdown(args.docs / "study.md", info, rows, runs, plots)
    summary = {
        "info": info,
        "rows": rows,
        "runs": [
            {
                "label": r.label,
                "checkpoint": str(r.checkpoint),
                "command": r.command,
                "wall_time_s": r.metrics.get("wall_time_s"),
                "reused": r.reused,
            }
            for r in runs
        ],
        "config": result["config"],
        "controllers": result["controllers"],
    }
    atomic_write_text(figures / "results.json", json.dumps(summary, indent=2, default=str) + "\n")
    print(markdown.read_text().split("## Against")[0].split("## Results")[1].strip())
    print(f"\nwrote {markdown}, {figures / 'results.json'} and {len(plots)} figures")
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo study", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
