"""TD3 training: a tiny run trains and checkpoints; a stopped-and-resumed run matches an
uninterrupted one to the bit; configuration and resume errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from controllers.adapter import scale_policy_from_checkpoint
from controllers.evaluation import training_seed, validation_seed
from controllers.learning.td3 import TD3Config, make_actor, make_env, train_td3
from controllers.registry import make_controller
from exo_pin.conventions import ObservationLayout
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.sim.env import ExoLeaderFollowerEnv

TINY = TD3Config(
    total_frames=60,
    init_random_frames=10,
    episode_duration=0.2,
    batch_size=8,
    buffer_size=1000,
    actor_hidden=(8,),
    critic_hidden=(8,),
    eval_every=2,
    eval_episodes=1,
    checkpoint_every=1,
)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)


def test_tiny_run_trains_and_writes_a_loadable_checkpoint(tmp_path: Path) -> None:
    torch.manual_seed(TINY.seed)
    initial = make_actor(TINY).module.state_dict()
    metrics = train_td3(TINY, tmp_path, progress=False, command="test")
    assert metrics["finished"] and metrics["frames"] == 60 and metrics["batches"] == 6
    # 10 frames per batch (0.2 s at 500 Hz, one decision per 10 steps), 1 update per frame,
    # from the batch that completes the 10 warm-up frames on
    assert metrics["updates"] == 60
    assert metrics["cpu_time_s"] > 0
    weights = _weights(tmp_path / "td3_sparse.pt")
    assert not torch.equal(weights["net.0.weight"], initial["net.0.weight"]), "actor never moved"
    side = json.loads((tmp_path / "td3_sparse.json").read_text())
    assert side["config"]["seed"] == 0 and side["config"]["bounds"] == [-0.1, 2.0]
    assert side["config"]["command"] == "test"
    assert side["observation_layout"] == ObservationLayout.of(6).as_dict()
    assert side["metrics"]["wall_time_s"] > 0
    assert all(h["batch"] == i + 1 for i, h in enumerate(side["metrics"]["history"]))
    controller = make_controller(f"td3:{tmp_path / 'td3_sparse.pt'}")
    assert controller.hold_steps == 10 and controller.bounds == (-0.1, 2.0)


def test_tiny_run_trains_on_a_walk_with_the_estimated_phase_delay(tmp_path: Path) -> None:
    config = TD3Config(
        **{  # type: ignore[arg-type]
            **TINY.as_dict(),
            "total_frames": 100,
            "episode_duration": 1.0,
            "reference": "walk:steady",
            "delay": "phase",
        }
    )
    env = ExoLeaderFollowerEnv(config.env_config())  # the training env's base
    env.reset(seed=0)
    reference = env.episode.reference
    assert reference.walk is not None and reference.phase_log is not None  # phase mode, a walk
    metrics = train_td3(config, tmp_path, progress=False, command="test")
    assert metrics["finished"] and metrics["frames"] == 100
    side = json.loads((tmp_path / "td3_sparse.json").read_text())
    assert side["config"]["delay"] == "phase" and side["config"]["reference"] == "walk:steady"
    assert (
        TD3Config.from_dict(
            {k: v for k, v in side["config"].items() if k not in ("algorithm", "policy", "command")}
        )
        == config
    )


def test_stopped_and_resumed_run_matches_the_uninterrupted_run(tmp_path: Path) -> None:
    full, split = tmp_path / "full", tmp_path / "split"
    m_full = train_td3(TINY, full, progress=False)
    m_part = train_td3(TINY, split, progress=False, stop_after_batches=3)
    assert not m_part["finished"] and m_part["batches"] == 3
    assert not (split / "td3_sparse.pt").exists()
    m_resumed = train_td3(TINY, split, resume=True, progress=False)
    a, b = _weights(full / "td3_sparse.pt"), _weights(split / "td3_sparse.pt")
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name
    assert m_full["history"] == m_resumed["history"]
    assert m_full["updates"] == m_resumed["updates"]


def test_resume_errors(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="nothing to resume"):
        train_td3(TINY, tmp_path, resume=True, progress=False)
    train_td3(TINY, tmp_path, progress=False, stop_after_batches=1)
    with pytest.raises(CheckpointError, match="pass resume=True"):
        train_td3(TINY, tmp_path, progress=False)
    other = TD3Config(**{**TINY.as_dict(), "gamma": 0.9})  # type: ignore[arg-type]
    with pytest.raises(CheckpointError, match=r"fields differ: \['gamma'\]"):
        train_td3(other, tmp_path, resume=True, progress=False)


def test_config_validation_and_round_trip() -> None:
    assert TD3Config.from_dict(TINY.as_dict()) == TINY
    with pytest.raises(ParameterError, match="reward='shaped'"):
        TD3Config(reward="shaped")
    with pytest.raises(ParameterError, match="gamma=1.0"):
        TD3Config(gamma=1.0)
    with pytest.raises(ParameterError, match=r"unknown TD3Config fields \['lr'\]"):
        TD3Config.from_dict({"lr": 1e-3})
    assert TD3Config().frames_per_batch == 220


def test_training_env_is_the_adapter_task_with_seeded_episodes() -> None:
    env, seeder = make_env(TINY)
    td = env.reset()
    assert seeder.next_episode == 1
    assert td["observation"].shape == (30,) and bool(td["is_init"])
    low, high = env.action_spec.space.low, env.action_spec.space.high
    assert torch.allclose(low, torch.tensor([-0.1, -0.1])) and torch.allclose(
        high, torch.tensor(2.0)
    )
    # the seed ranges of training and validation never meet
    assert training_seed(999, 999_999) < validation_seed(0)
    with pytest.raises(ParameterError, match="run_seed=1000"):
        training_seed(1000, 0)


def test_shipped_checkpoint_loads_with_its_recorded_configuration() -> None:
    from controllers.registry import SHIPPED_TD3

    policy, meta = scale_policy_from_checkpoint(SHIPPED_TD3)
    config = TD3Config.from_dict(
        {
            k: v
            for k, v in meta["config"].items()
            if k not in ("algorithm", "policy", "bounds", "command")
        }
    )
    assert config.reward == "sparse" and policy.bounds == (-0.1, 2.0)
    assert meta["metrics"]["wall_time_s"] <= 20 * 60
    assert meta["config"]["command"].startswith("exo train td3 --reward sparse --seed 0")


def start_cli_run(config: TD3Config, out: Path, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    """``exo train td3`` of ``config`` (its non-default fields through ``--set``) in a child
    process, once it has written the resume state of 3 batches; and its arguments."""
    sets = []
    for key in (
        "init_random_frames",
        "episode_duration",
        "batch_size",
        "buffer_size",
        "actor_hidden",
        "critic_hidden",
        "eval_every",
        "eval_episodes",
        "checkpoint_every",
    ):
        sets += ["--set", f"{key}={json.dumps(getattr(config, key))}"]
    steps = str(config.collector.total_frames)
    args = ["td3", "--steps", steps, "--out", str(out), "--no-progress", *extra, *sets]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.train", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    counters = out / "resume" / "counters.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if counters.is_file() and json.loads(counters.read_text())["batches"] >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    return proc, args


@pytest.mark.slow
def test_run_killed_with_sigkill_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    from tools.train import main

    config = TD3Config(**{**TINY.as_dict(), "total_frames": 400})  # type: ignore[arg-type]
    proc, args = start_cli_run(config, tmp_path / "killed")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "killed" / "td3_sparse.pt").exists()
    assert main([*args, "--resume"]) == 0
    train_td3(config, tmp_path / "full", progress=False)
    a = _weights(tmp_path / "full" / "td3_sparse.pt")
    b = _weights(tmp_path / "killed" / "td3_sparse.pt")
    for name in a:
        assert torch.equal(a[name], b[name]), name
