"""TD3's collection in a process beside the learner (``collector.pipelined = true``).

In-process (the default) the learner and the collector take turns on one core: episode ``n`` is
collected with the weights learnt from episodes ``0..n-1``, then learnt from. Pipelined, a
collector process (:data:`START_METHOD`) collects episode ``n + 1`` while the learner
learns from episode ``n``, so the two use both cores. The price is one batch of policy lag:
episode ``n`` is collected with the weights learnt from episodes ``0..n-2`` (episodes 0 and 1
both with the initial weights), as in the asynchronous collectors of distributed RL (Ape-X,
R2D2), here with a lag fixed at one batch rather than one that depends on the timing.

Each job carries the weights to collect it with and the index of the episode sequence it starts
from (the env seeds, :class:`~controllers.learning.td3_collect.EpisodeSeeder`, as in-process);
the worker loads the weights and seeds torch with that index's training seed before the episode
(the exploration noise and the warm-up's random scales then depend only on the run seed and the
index). So:

* a pipelined run gives the same weights every time, whatever the timing of the two processes;
* a pipelined run stopped (or killed) and resumed gives the weights of an uninterrupted one: the
  resume state also holds the weights the next episode is collected with
  (``collecting_policy``);
* it does **not** give the in-process run's numbers (the lag and the RNG streams differ): the
  two are different modes, recorded in the configuration (``collector.pipelined``), and a run
  resumes only in its own mode.

A collector process that dies without a word (killed, out of memory) is started again where
the learner stands (the batches, transitions and episode index it has taken) and given the job
in flight with the same weights, which it collects the same: the run goes on to the
uninterrupted run's weights (at most :data:`MAX_RESTARTS` times; one that reports an error
stops the run with its traceback). Validation stays in the learner's process, between batches,
as in-process.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
from collections.abc import Callable, Iterator
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential

from controllers.evaluation import training_seed
from controllers.learning.td3_collect import CollectionStart, make_collector, make_env
from controllers.learning.td3_config import TD3Config
from exo_pin.child import ChildProcess
from exo_pin.exceptions import ExoPinError

__all__ = ["CollectorProcessError", "PipelinedCollector"]

#: How the collector process starts: ``fork`` where there is one (the learner's imports are
#: inherited: torch, torchrl and Pinocchio take seconds to import afresh; torch's own DataLoader
#: workers start the same way), else ``spawn``.
START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
#: Seconds the learner waits for the collector process to start (imports, the env) or to
#: deliver one episode.
START_TIMEOUT = 300.0
EPISODE_TIMEOUT = 600.0
#: Times a run starts its collector process again after it died without a word.
MAX_RESTARTS = 3
LOG = logging.getLogger(__name__)
#: Seconds the learner waits for the collector process to exit once told to stop.
STOP_TIMEOUT = 30.0


class CollectorProcessError(ExoPinError, RuntimeError):
    """The collector process failed, died or did not answer."""


#: Builds the collecting policy in the collector process: ``(config, action_spec) -> (actor,
#: actor plus exploration noise)`` (:func:`controllers.learning.td3.collecting_policy`).
PolicyFactory = Callable[[TD3Config, Any], tuple[TensorDictModule, TensorDictSequential]]


def _serve(
    conn: Any, config: TD3Config, start: CollectionStart, make_policy: PolicyFactory
) -> None:
    """The collector process: one episode per job, with the job's weights and seed."""
    collector = None
    try:
        torch.set_num_threads(config.threads)
        env, seeder = make_env(config)
        actor, explore = make_policy(config, env.action_spec)
        collector = make_collector(config, env, seeder, explore, start)
        batches = iter(collector)
        conn.send(("ready", None))
        while True:
            job = conn.recv()
            if job is None:
                return
            episode, weights = job
            if seeder.next_episode != episode:
                raise CollectorProcessError(
                    f"asked for the batch from episode index {episode}; the collector stands "
                    f"at {seeder.next_episode}"
                )
            actor.module.load_state_dict(weights)
            collector.update_policy_weights_()
            torch.manual_seed(training_seed(config.seed, episode))
            batch = next(batches)
            conn.send(("batch", (batch, seeder.next_episode)))
    finally:  # an exception goes to the learner (exo_pin.child)
        if collector is not None:
            collector.shutdown()


class PipelinedCollector:
    """Batches from a collector process, one episode ahead of the learner (module docstring).

    A :class:`~controllers.learning.run.RunCollector`.

    Args:
        config: The run's configuration.
        start: Where the collection starts (:meth:`CollectionStart.of` the run).
        learner: The learner's policy module (its weights are read after each batch).
        collecting: The weights the next episode is collected with (part of the resume state:
            a fresh run's initial weights, a resumed run's restored ones); updated in place.
        make_policy: Builds the collecting policy in the process (:data:`PolicyFactory`).

    Raises:
        CollectorProcessError: the process did not start within :data:`START_TIMEOUT`.
    """

    boundary = 1

    def __init__(
        self,
        config: TD3Config,
        start: CollectionStart,
        learner: torch.nn.Module,
        collecting: torch.nn.Module,
        make_policy: PolicyFactory,
    ) -> None:
        self.learner, self.collecting = learner, collecting
        self.config, self._make_policy = config, make_policy
        self._remaining = start.remaining_batches
        self._next_episode, self._frames = start.next_episode, start.frames
        self._in_flight = False
        #: Collector processes started again after one died (:data:`MAX_RESTARTS` at most).
        self.restarts = 0
        self._child = self._start(start)

    def _start(self, start: CollectionStart) -> ChildProcess:
        return ChildProcess(
            _serve,
            (self.config, start, self._make_policy),
            name="exo-pin-collector",
            method=START_METHOD,
            error=CollectorProcessError,
            what="the collector process",
            start_timeout=START_TIMEOUT,
        )

    def _receive(self, left: int) -> tuple[TensorDictBase, int]:
        """The batch in flight and the episode index after it. A collector process that died
        without a word (killed, out of memory) is started again where the learner stands and
        given the same job, which it collects the same (module docstring), so the run goes on
        as if nothing happened; one that reported an error is not."""
        while True:
            try:
                return self._child.expect("batch", EPISODE_TIMEOUT)
            except CollectorProcessError:
                if not self._child.ended_silently or self.restarts >= MAX_RESTARTS:
                    raise
            self.restarts += 1
            LOG.warning(
                "the collector process died (exit code %s); starting it again at episode "
                "index %d (restart %d of at most %d)",
                self._child.process.exitcode, self._next_episode, self.restarts, MAX_RESTARTS,
            )  # fmt: skip
            self._child.stop(0.0)
            self._child = self._start(CollectionStart(left, self._frames, self._next_episode))
            self._send()

    def _send(self) -> None:
        weights = {k: v.detach().clone() for k, v in self.collecting.state_dict().items()}
        self._in_flight = True
        # if it died, the next receive finds the pipe's end and starts it again
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            self._child.send((self._next_episode, weights))

    def __iter__(self) -> Iterator[TensorDictBase]:
        if self._remaining <= 0:
            return
        self._send()
        for i in range(self._remaining):
            batch, self._next_episode = self._receive(self._remaining - i)
            self._in_flight = False
            self._frames += batch.numel()
            # the next episode's weights: the learner's before it learns from this batch (also
            # after the call's last batch: the resume state written after it holds them)
            self.collecting.load_state_dict(self.learner.state_dict())
            if i + 1 < self._remaining:  # collected while this batch is learnt
                self._send()
            yield batch

    def progress(self) -> dict[str, int]:
        """The collector's episode index after the last batch the learner took (the env seeds'
        sequence, as in-process: the collector's process reports it with each batch)."""
        return {"next_episode": self._next_episode}

    def update_policy_weights_(self) -> None:
        """Nothing: each job carries its weights (read when it is sent)."""

    def shutdown(self) -> None:
        """Stop the process (after the episode in flight, if any, which is discarded)."""
        if self._child.process.is_alive():
            try:
                if self._in_flight:
                    self._child.expect("batch", EPISODE_TIMEOUT)
                self._child.send(None)
            except (CollectorProcessError, BrokenPipeError, OSError):
                pass
        self._child.stop(STOP_TIMEOUT)
