"""Runs, evaluations and sweeps as tasks on a real local Ray (this machine only, 2 CPUs).

A sweep on Ray gives the same run folders and results as the sequential path; a worker killed
by its process id mid-run is retried and the run resumes from its checkpoint to the result of
an uninterrupted run; the evaluation split into one task per controller gives what
:func:`controllers.evaluation.evaluate` gives for all of them at once.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest
import torch

from controllers.cluster import (
    RayOptions,
    RunSpec,
    Task,
    evaluate_part,
    import_ray,
    merge_evaluations,
    run_sweep,
    run_tasks,
    storage_path,
    sweep_from_dict,
    train_run,
)
from controllers.cluster.tasks import ATTEMPTS_FILE
from controllers.evaluation import evaluate
from controllers.learning.td3 import TD3Config
from controllers.registry import make_controller
from exo_pin.exceptions import ClusterError, ParameterError

TINY = {
    "total_frames": 60,
    "init_random_frames": 10,
    "episode_duration": 0.2,
    "batch_size": 8,
    "buffer_size": 1000,
    "actor_hidden": [8],
    "critic_hidden": [8],
    "eval_every": 2,
    "eval_episodes": 1,
    "checkpoint_every": 1,
}
#: What differs between two equal runs: clocks, the machine, the folders they were written to
#: (and the commands, which name the folders).
VOLATILE = {
    "wall_time_s", "cpu_time_s", "train_wall_time_s", "machine", "folder", "checkpoint", "command"
}  # fmt: skip


@pytest.fixture(scope="module")
def local_ray() -> Iterator[Any]:
    """A new local Ray of this test module with 2 CPUs, no dashboard, shut down at its end."""
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)


def _assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    for name in wa:
        assert torch.equal(wa[name], wb[name]), f"{name} differs between {a} and {b}"


def _stable(value: Any) -> Any:
    """``value`` without the fields that differ between two equal runs (clocks, folders)."""
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


@pytest.mark.slow
def test_a_sweep_on_ray_gives_the_sequential_results(local_ray: Any, tmp_path: Path) -> None:
    sweep = sweep_from_dict(
        {"seeds": [0], "base": TINY, "axes": {"reward": ["sparse", "dense"]}}, "tiny.toml"
    )
    on_ray = run_sweep(sweep, tmp_path / "ray", RayOptions(workers=2), progress=False)
    here = run_sweep(sweep, tmp_path / "here", None, progress=False)
    assert [p["label"] for p in on_ray["points"]] == ["td3/reward=sparse/s0", "td3/reward=dense/s0"]
    assert _stable(on_ray["points"]) == _stable(here["points"])
    assert _stable(on_ray["groups"]) == _stable(here["groups"])
    written = json.loads((tmp_path / "ray" / "results.json").read_text())
    assert (
        written["points"][1]["validation_rmse_sum_deg"]
        == here["points"][1]["validation_rmse_sum_deg"]
    )
    for reward in ("sparse", "dense"):
        run = Path("td3") / f"reward={reward}" / "seed0"
        _assert_same_weights(
            tmp_path / "ray" / run / f"td3_{reward}.pt",
            tmp_path / "here" / run / f"td3_{reward}.pt",
        )
        ray_log = (tmp_path / "ray" / run / "log.jsonl").read_text().splitlines()
        here_log = (tmp_path / "here" / run / "log.jsonl").read_text().splitlines()
        assert [_stable(json.loads(x)) for x in ray_log] == [
            _stable(json.loads(x)) for x in here_log
        ]
        assert "training: exo train td3" in (tmp_path / "ray" / run / "run.log").read_text()
        attempts = (tmp_path / "ray" / run / ATTEMPTS_FILE).read_text().splitlines()
        assert len(attempts) == 1 and json.loads(attempts[0])["pid"] != os.getpid()
    # the same sweep again: every run is found finished and reused, nothing is retrained
    again = run_sweep(sweep, tmp_path / "ray", RayOptions(workers=2), progress=False)
    assert [p["reused"] for p in again["points"]] == [True, True]
    unflagged = [[{**p, "reused": None} for p in r["points"]] for r in (again, on_ray)]
    assert _stable(unflagged[0]) == _stable(unflagged[1])


def _attempts(folder: Path) -> list[dict[str, Any]]:
    path = folder / ATTEMPTS_FILE
    return [json.loads(x) for x in path.read_text().splitlines()] if path.is_file() else []


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_resumes_to_the_uninterrupted_run(
    local_ray: Any, tmp_path: Path
) -> None:
    config = TD3Config(**{**TINY, "total_frames": 200})  # type: ignore[arg-type]
    spec = RunSpec("td3/s0", "td3", config.as_dict(), tmp_path / "killed", "test")
    results: list[Any] = []
    errors: list[BaseException] = []

    def submit() -> None:
        try:
            task = Task(spec.label, train_run, (spec,))
            results.extend(run_tasks([task], RayOptions(max_retries=2), progress=False))
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=submit)
    thread.start()
    counters = spec.folder / "resume" / "counters.json"
    deadline = time.monotonic() + 120
    pid = None
    while time.monotonic() < deadline and thread.is_alive():
        attempts = _attempts(spec.folder)
        if attempts and counters.is_file():
            try:
                batches = json.loads(counters.read_text())["batches"]
            except (OSError, ValueError, KeyError):
                batches = 0  # being replaced right now
            if batches >= 3:
                pid = attempts[-1]["pid"]
                break
        time.sleep(0.02)
    assert pid is not None, "the run finished (or never started) before it could be killed"
    assert not spec.checkpoint.exists(), "the run finished before it could be killed"
    os.kill(pid, signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive() and not errors, errors
    attempts = _attempts(spec.folder)
    assert [a["resumed"] for a in attempts] == [False, True], attempts
    assert attempts[0]["pid"] == pid and attempts[1]["pid"] != pid
    assert results[0]["metrics"]["finished"] and results[0]["metrics"]["frames"] == 200
    from controllers.learning.td3 import train_td3

    full = train_td3(config, tmp_path / "full", progress=False, command="test")
    _assert_same_weights(tmp_path / "full" / "td3_sparse.pt", spec.checkpoint)
    assert _stable(full["history"]) == _stable(results[0]["metrics"]["history"])
    assert full["updates"] == results[0]["metrics"]["updates"]


def test_evaluations_split_per_controller_merge_to_the_joint_evaluation() -> None:
    specs = ["pd", "const:2"]
    tasks = [Task(s, evaluate_part, (partial(make_controller, s), 1, 3)) for s in specs]
    merged = merge_evaluations(run_tasks(tasks, None, progress=False))
    joint = evaluate(specs, n_subjects=1, seed=3)
    assert merged["config"] == joint["config"] and merged["seeds"] == joint["seeds"]
    assert list(merged["controllers"]) == list(joint["controllers"]) == ["pd", "const:2/2"]
    assert merged["controllers"] == joint["controllers"]
    for name in joint["rollouts"]:
        a, b = merged["rollouts"][name][0], joint["rollouts"][name][0]
        assert (a.q == b.q).all() and (a.tau_applied == b.tau_applied).all()
    with pytest.raises(ParameterError, match="evaluated twice"):
        merge_evaluations([merged, merged])


def test_storage_paths_and_uris(tmp_path: Path) -> None:
    assert storage_path(f"file://{tmp_path}/runs") == tmp_path / "runs"
    assert storage_path("file:///a%20b/c") == Path("/a b/c")
    assert storage_path("relative/runs") == Path.cwd() / "relative" / "runs"
    with pytest.raises(ParameterError, match=r"s3:// storage is not supported, mount it"):
        storage_path("s3://bucket/runs", "--out")
    with pytest.raises(ParameterError, match="got host 'elsewhere'"):
        storage_path("file://elsewhere/runs")


def test_without_ray_the_library_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    with pytest.raises(
        ClusterError, match=r"^Ray is not installed; run `pip install -e \.\[cluster\]`"
    ):
        import_ray()
    with pytest.raises(ClusterError, match="Ray is not installed"):
        run_tasks([Task("t", len, ("ab",))], RayOptions(), progress=False)
    assert run_tasks([Task("t", len, ("ab",))], None, progress=False) == [2]  # no Ray needed


TINY_PPO = {
    "num_envs": 2,
    "rollout_steps": 25,
    "episode_duration": 0.1,
    "frames": 4,
    "channels": [4, 4],
    "dilations": [1, 2],
    "epochs": 2,
    "minibatch_size": 32,
    "eval_every": 2,
    "eval_episodes": 1,
}


@pytest.mark.slow
def test_the_study_on_ray_trains_the_sequential_runs_and_gathers_the_same_results(
    local_ray: Any, tmp_path: Path
) -> None:
    """``exo study --ray`` trains on Ray; the sequential study then finds exactly those runs
    (same configurations and folders: it refuses any other) and gives the same numbers."""
    from tools.cli import main

    sets = [x for k, v in TINY.items() if k != "total_frames" for x in ("--td3-set", f"{k}={v}")]
    sets += [x for k, v in TINY_PPO.items() for x in ("--ppo-set", f"{k}={json.dumps(v)}")]
    args = ["study", "--seeds", "0", "--min-seeds", "1", "--ppo-steps", "100", "--td3-steps"]
    args += ["60", "--subjects", "1", "--out", str(tmp_path / "runs"), "--no-progress", *sets]
    assert main([*args, "--ray", "--docs", str(tmp_path / "ray")]) == 0
    assert main([*args, "--skip-train", "--docs", str(tmp_path / "here")]) == 0
    on_ray, here = (
        json.loads((tmp_path / d / "study" / "results.json").read_text()) for d in ("ray", "here")
    )
    from controllers.study import DEFAULT_ALGORITHMS

    runs = len(DEFAULT_ALGORITHMS)  # one run each
    assert [r["reused"] for r in on_ray["runs"]] == [False] * runs
    assert [r["reused"] for r in here["runs"]] == [True] * runs
    assert on_ray["controllers"] == here["controllers"] and on_ray["config"] == here["config"]
    for row in (*on_ray["rows"].values(), *here["rows"].values()):
        row.pop("inference_us")  # a timing
    assert on_ray["rows"] == here["rows"]
    assert "--ray" in on_ray["info"]["command"] and "Run with --ray" in on_ray["info"]["note"]


def test_a_worker_that_keeps_dying_ends_in_one_line_naming_the_task(local_ray: Any) -> None:
    with pytest.raises(
        ClusterError, match=r"^task 'dies': its worker died 1 times \(max_retries=0\)"
    ):
        run_tasks([Task("dies", os.abort)], RayOptions(max_retries=0), progress=False)


def test_a_study_evaluates_a_td3_checkpoint_as_exo_evaluate_does() -> None:
    """The adapter holds each decision as it was trained (the checkpoint's hold_steps)."""
    from controllers.cluster.tasks import learned_controller
    from controllers.registry import SHIPPED_TD3, make_controller

    study = learned_controller("td3_sparse", SHIPPED_TD3, "td3_sparse seed 0")
    evaluate = make_controller(f"td3:{SHIPPED_TD3}")
    assert study.name == "td3_sparse seed 0"
    assert study.hold_steps == evaluate.hold_steps == 10
