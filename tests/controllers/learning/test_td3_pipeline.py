"""TD3 with the collector in a process beside the learner: deterministic, resumable to the bit,
one batch of policy lag, and a mode of its own (not the in-process run's numbers)."""

from __future__ import annotations

import copy
import os
import signal
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDictBase
from test_td3 import (  # the same directory (pytest puts it on the path)
    TINY,
    _weights,
    start_cli_run,
)

from controllers.learning.td3 import TD3Config, collecting_policy, make_actor, train_td3
from controllers.learning.td3_collect import CollectionStart
from controllers.learning.td3_pipeline import CollectorProcessError, PipelinedCollector
from exo_pin.exceptions import CheckpointError, ParameterError

#: test_td3's tiny run, collected in a process beside the learner.
PIPELINED = TD3Config(**{**TINY.as_dict(), "pipelined": True})  # type: ignore[arg-type]


def _same(a: Path, b: Path) -> bool:
    wa, wb = _weights(a), _weights(b)
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_pipelined_run_resumes_to_the_bit_and_is_its_own_mode(tmp_path: Path) -> None:
    first = train_td3(PIPELINED, tmp_path / "a", progress=False)
    assert first["finished"] and first["frames"] == 60 and first["updates"] == 60
    # stopped after 3 of 6 batches (an episode in flight is discarded), then resumed
    part = train_td3(PIPELINED, tmp_path / "split", progress=False, stop_after_batches=3)
    assert not part["finished"] and part["batches"] == 3
    resumed = train_td3(PIPELINED, tmp_path / "split", resume=True, progress=False)
    assert _same(tmp_path / "a" / "td3_sparse.pt", tmp_path / "split" / "td3_sparse.pt")
    assert resumed["history"] == first["history"]
    # the in-process run of the same seed learns from other transitions (one batch less lag)
    train_td3(TINY, tmp_path / "in_process", progress=False)
    assert not _same(tmp_path / "a" / "td3_sparse.pt", tmp_path / "in_process" / "td3_sparse.pt")
    # and a run resumes only in its own mode, by name
    train_td3(TINY, tmp_path / "mixed", progress=False, stop_after_batches=2)
    with pytest.raises(CheckpointError, match=r"fields differ: \['pipelined'\]"):
        train_td3(PIPELINED, tmp_path / "mixed", resume=True, progress=False)


def test_the_first_two_episodes_use_the_initial_weights_then_lag_one_batch() -> None:
    """Episode n is collected with the weights the learner had before learning from episode
    n - 1: each job's weights are read when the previous batch arrives."""
    learner = make_actor(PIPELINED).module
    collecting = copy.deepcopy(learner)
    start = CollectionStart(remaining_batches=3, frames=0, next_episode=0)
    collector = PipelinedCollector(PIPELINED, start, learner, collecting, collecting_policy)
    first = next(iter(learner.parameters()))
    sent: list[torch.Tensor] = []
    real_send = collector._send  # noqa: SLF001 (the weights of each job, as sent)

    def record() -> None:
        sent.append(next(iter(collecting.parameters())).detach().clone())
        real_send()

    collector._send = record  # type: ignore[method-assign]  # noqa: SLF001
    initial = first.detach().clone()
    learnt = []
    try:
        for batch in collector:
            assert batch.numel() == 10
            with torch.no_grad():
                first.add_(1.0)  # "learning" from the batch
            learnt.append(first.detach().clone())
    finally:
        collector.shutdown()
    assert len(sent) == 3
    assert torch.equal(sent[0], initial) and torch.equal(sent[1], initial)
    assert torch.equal(sent[2], learnt[0])
    # after the last batch the next episode's weights are the learner's before learning from it
    assert torch.equal(next(iter(collecting.parameters())), learnt[1])


def _collect(kill_after: int | None) -> tuple[list[TensorDictBase], int]:
    """Four batches from a pipelined collector whose learner moves its weights after each;
    with ``kill_after``, the collector process is SIGKILLed right after that batch arrives."""
    torch.manual_seed(0)
    learner = make_actor(PIPELINED).module
    start = CollectionStart(remaining_batches=4, frames=0, next_episode=0)
    collector = PipelinedCollector(
        PIPELINED, start, learner, copy.deepcopy(learner), collecting_policy
    )
    first = next(iter(learner.parameters()))
    batches = []
    try:
        for i, batch in enumerate(collector):
            batches.append(batch.exclude("collector"))  # its trajectory ids count per process
            with torch.no_grad():
                first.add_(0.01)
            if i == kill_after:
                os.kill(collector._child.process.pid, signal.SIGKILL)  # noqa: SLF001
    finally:
        collector.shutdown()
    return batches, collector.restarts


def test_a_collector_process_killed_mid_run_is_started_again_with_the_same_job() -> None:
    """The job in flight is collected again, the same: the learner sees the batches of a run
    nobody killed (warm-up random scales, exploration noise and env seeds included)."""
    calm, no_restart = _collect(None)
    killed, restarts = _collect(1)
    assert (no_restart, restarts) == (0, 1)
    assert len(killed) == len(calm) == 4
    for a, b in zip(calm, killed, strict=True):
        assert (a == b).all(), "a batch differs after the restart"


def test_a_collector_process_that_fails_says_why() -> None:
    start = CollectionStart(remaining_batches=2, frames=0, next_episode=0)
    wrong = torch.nn.Linear(3, 2)  # not the actor: the worker cannot load its weights
    collector = PipelinedCollector(PIPELINED, start, wrong, copy.deepcopy(wrong), collecting_policy)
    try:
        with pytest.raises(CollectorProcessError, match="collector process failed") as info:
            next(iter(collector))
        assert "Error(s) in loading state_dict for ScalePolicy" in str(info.value)
        assert collector.restarts == 0  # an error it reported is not retried
    finally:
        collector.shutdown()
    assert not collector._child.process.is_alive()  # noqa: SLF001


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.slow
def test_a_pipelined_run_killed_with_sigkill_resumes_and_leaves_no_collector(
    tmp_path: Path,
) -> None:
    """SIGKILL of the learner: its collector process ends too (its pipe closes), and --resume
    finishes with the uninterrupted pipelined run's weights."""
    from tools.train import main

    config = TD3Config(**{**PIPELINED.as_dict(), "total_frames": 400})  # type: ignore[arg-type]
    proc, args = start_cli_run(config, tmp_path / "killed", "--pipelined")
    collectors = _children(proc.pid)
    assert collectors, "no collector process beside the learner"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{c}").exists() for c in collectors):
        time.sleep(0.05)
    assert not any(Path(f"/proc/{c}").exists() for c in collectors), "the collector outlived it"
    assert main([*args, "--resume"]) == 0
    train_td3(config, tmp_path / "full", progress=False)
    assert _same(tmp_path / "full" / "td3_sparse.pt", tmp_path / "killed" / "td3_sparse.pt")


def test_pipelined_must_be_a_boolean() -> None:
    with pytest.raises(ParameterError, match="pipelined='yes' must be true or false"):
        TD3Config(pipelined="yes")  # type: ignore[arg-type]
