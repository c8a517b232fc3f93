"""The run object every trainer drives: counters, resume, validation, best policy, the record.

A trainer (:func:`controllers.learning.td3.train_td3`, :func:`controllers.learning.ppo.
train_ppo`) reads as a list of ``make_*`` steps over one :class:`TrainingRun`, as torchrl's
``sota-implementations/td3`` does::

    run = TrainingRun(config, out, Unit("td3", "batch", "batches"), resume=resume)
    env = make_env(config); actor = make_actor(config); loss = make_loss(...)
    run.restore({"loss": loss, ...}, buffer)        # the resume state, if resuming
    collector = make_collector(config, ..., run)     # a RunCollector
    return run.train(collector, update, TrainedPolicy(...))

:class:`TrainingRun` owns what every trainer shares:

* **counters**: batches (TD3 episodes, PPO iterations), frames, updates, wall and CPU time,
  the history of per-batch entries (also appended to ``OUT/log.jsonl``);
* **resume**: ``OUT/resume/`` (:mod:`controllers.learning.resume`) is written at the
  collector's resumable points every ``checkpoint_every`` of them, at the end and where
  ``stop_after_batches`` stops the call; ``resume=True`` reads it back (same configuration
  required: the differing fields are named), a fresh run refuses a folder that holds one;
* **validation** every ``evaluation.eval_every`` batches and after the last (the PD baseline
  once), the last validated weights in ``OUT/last_policy.pt``, the best one (lowest RMSE hip
  + knee without a range-of-motion exit) kept in ``OUT/best_policy.pt`` and restored at the end;
* **the finished-policy record**: ``OUT/<file>`` with its sidecar (configuration, algorithm,
  architecture, bounds, command, observation layout, metrics).

The collector is one ``make_*`` step behind the small :class:`RunCollector` interface (batches,
the progress counters to resume the collection from, the policy-weight sync and shutdown), so a
collector running in a process beside the learner can replace the in-process one.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol, TypedDict

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from tqdm import tqdm

from controllers.learning.checkpoint import save_checkpoint
from controllers.learning.config import TrainingConfig
from controllers.learning.resume import (
    BUFFER_DIR,
    keep_best_policy,
    read_resume,
    restore_best_policy,
    write_resume,
)
from controllers.learning.safe_task import admissible, task_validation
from controllers.pd import PD
from exo_pin.exceptions import CheckpointError
from exo_pin.io import atomic_path
from exo_pin.sim.spaces import observation_layout

__all__ = [
    "Metrics",
    "RunCollector",
    "RunOptions",
    "TrainedPolicy",
    "TrainingRun",
    "Unit",
    "UpdateStep",
]

#: A run's metrics (JSON-ready), as the checkpoint's sidecar records them.
Metrics = dict[str, Any]
#: Per-batch entries of the history, one JSON object a line (``OUT/log.jsonl``).
LOG_FILE = "log.jsonl"
#: The weights of the last validated policy (``OUT/last_policy.pt``).
LAST_POLICY_FILE = "last_policy.pt"


class Unit(NamedTuple):
    """A trainer's name and what it calls one collector batch in its counters and history."""

    algorithm: str
    singular: str
    plural: str


class RunOptions(TypedDict, total=False):
    """The options every trainer's entry point takes and hands to :class:`TrainingRun`.

    Attributes:
        resume: Continue the run whose state is in ``OUT/resume/`` (same configuration
            required; default false).
        progress: Show a tqdm progress bar (default true).
        command: The command line recorded in the checkpoint's JSON.
    """

    resume: bool
    progress: bool
    command: str | None


class RunCollector(Protocol):
    """What :class:`TrainingRun` drives: batches of transitions from the current policy.

    Attributes:
        boundary: Batches between the points where the whole run state is the network,
            optimiser, buffer and RNG tensors plus the counters (TD3: 1, every batch starts
            with a reset; PPO: the iterations of one synchronised episode).
    """

    boundary: int

    def __iter__(self) -> Iterator[TensorDictBase]:
        """Batches, until the run has what it asked for (the run may stop earlier)."""
        ...

    def progress(self) -> dict[str, int]:
        """Counters to resume the collection from after the last batch (kept in the run's)."""
        ...

    def update_policy_weights_(self) -> None:
        """Give the collecting policy the learner's current weights."""
        ...

    def shutdown(self) -> None:
        """Release the environments (and processes)."""
        ...


class UpdateStep(Protocol):
    """The algorithm's learning from one batch: counts its gradient steps in ``counters``."""

    def __call__(self, data: TensorDictBase, counters: dict[str, Any]) -> dict[str, Any]:
        """Learn from ``data``; return the batch's entries for the history (losses, ...)."""
        ...


@dataclass(frozen=True)
class TrainedPolicy:
    """The policy a run validates, keeps and ships.

    Attributes:
        module: The network whose weights are validated, kept and written.
        validate: Validation metrics of its current weights (``rmse_sum_deg``,
            ``rom_violations``, ...) on the validation episodes.
        architecture: What rebuilds it from the checkpoint (recorded as ``"policy"``).
        file_name: The checkpoint's name in the output folder.
    """

    module: torch.nn.Module
    validate: Callable[[], dict[str, float]]
    architecture: Mapping[str, Any]
    file_name: str


class TrainingRun:
    """One training run in ``out_dir`` (module docstring).

    Creating it creates the folder, sets torch's threads and seeds torch (the ``make_*`` steps
    that follow draw the initial weights), and reads the resume state when ``resume``.

    Args:
        config: The run's configuration (hyperparameters).
        out_dir: Output folder (created).
        unit: The algorithm (``"td3"``, ``"ppo"``: recorded in the checkpoint) and the names of
            a batch in the counters and history.
        resume: Continue the run whose state is in ``OUT/resume/`` (same ``config`` required).
        stop_after_batches: Stop after this many batches in this call (a multiple of the
            collector's ``boundary``), as a kill right after a checkpoint would; ``None`` runs
            to the end.
        progress: Show a tqdm progress bar.
        command: The command line recorded in the checkpoint's JSON.

    Raises:
        CheckpointError: ``resume`` without a resume state, with one of another configuration,
            or a fresh run in a folder that holds one.
    """

    def __init__(
        self,
        config: TrainingConfig,
        out_dir: str | Path,
        unit: Unit,
        *,
        resume: bool = False,
        stop_after_batches: int | None = None,
        progress: bool = True,
        command: str | None = None,
    ) -> None:
        self.config, self.algorithm, self.unit = config, unit.algorithm, unit
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.show_progress, self.command = progress, command
        torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        self.total_batches = config.total_batches
        self.pd_validation: dict[str, float] = {}
        self.counters: dict[str, Any] = {
            "config": config.as_dict(),
            unit.plural: 0,
            "frames": 0,
            "updates": 0,
            "wall_time_s": 0.0,
            "cpu_time_s": 0.0,
            "best_rmse_sum_deg": None,
            "history": [],
        }
        self._state: dict[str, Any] | None = None
        self._folder: Path | None = None
        if resume:
            counters, self._state, self._folder = read_resume(self.out)
            differ = config.differing_fields(counters.get("config") or {})
            if differ:
                raise CheckpointError(
                    f"resume state in {str(self._folder)!r} was written with another "
                    f"configuration (fields differ: {differ}); resume with the same options"
                )
            self.counters.update(counters)
        elif (self.out / "resume").exists():
            raise CheckpointError(
                f"{str(self.out / 'resume')!r} exists: pass resume=True (--resume) to continue "
                "that run, or choose another output folder"
            )
        remaining = self.total_batches - self.batches
        if stop_after_batches is not None:
            remaining = min(remaining, stop_after_batches)
        #: Batches this call runs.
        self.remaining_batches = remaining
        self._stateful: Mapping[str, Any] = {}
        self._buffer: TensorDictReplayBuffer | None = None

    @property
    def batches(self) -> int:
        """Batches collected and learnt from so far (this call and the resumed ones)."""
        return int(self.counters[self.unit.plural])

    def restore(
        self, stateful: Mapping[str, Any], buffer: TensorDictReplayBuffer | None = None
    ) -> None:
        """Name what the resume state holds; load it into them when resuming.

        Args:
            stateful: Objects with ``state_dict()`` / ``load_state_dict()`` (the loss module
                with its target networks, the optimisers), by name.
            buffer: The replay buffer (off-policy), or ``None``.
        """
        self._stateful, self._buffer = stateful, buffer
        if self._state is None:
            return
        for name, obj in stateful.items():
            obj.load_state_dict(self._state[name])
        if buffer is not None and self._folder is not None:
            buffer.loads(self._folder / BUFFER_DIR)

    def train(
        self,
        collector: RunCollector,
        update: UpdateStep,
        policy: TrainedPolicy,
        *,
        validate_untrained: bool = False,
    ) -> dict[str, Any]:
        """Collect, learn, validate and checkpoint until done; write the finished policy.

        Args:
            collector: The batches (built after :meth:`restore`, from :attr:`counters`).
            update: The algorithm's update step.
            policy: What is validated, kept and written.
            validate_untrained: Start the history with the untrained policy's validation
                (batch 0), the baseline of the learning curve.

        Returns:
            The metrics (``finished`` false if the call stopped early); when finished, also
            written to the checkpoint's sidecar with ``final``, the validation of the best
            policy.
        """
        if self._state is not None:  # the RNG where the run stood, after the collector's build
            torch.set_rng_state(self._state["torch_rng"])
        task = self.config.task
        self.pd_validation = task_validation(
            PD(task.kp, task.kd), task, self.config.evaluation.eval_episodes
        )
        if validate_untrained and not self.counters["history"]:
            untrained = {f"val_{k}": v for k, v in policy.validate().items()}
            self.counters["history"].append({self.unit.singular: 0, "frames": 0, **untrained})
        frames_per_batch = self.config.frames_per_batch
        bar = tqdm(
            total=self.total_batches * frames_per_batch,
            initial=self.counters["frames"],
            unit="step",
            disable=not self.show_progress,
            desc=f"{self.algorithm} {task.reward} seed {self.config.seed}",
        )
        self._clock_start()
        stop_at = self.batches + self.remaining_batches
        for data in collector:
            if self.batches >= stop_at:
                break
            self.counters["frames"] += data.numel()
            self.counters[self.unit.plural] += 1
            self.counters.update(collector.progress())
            entry = {
                self.unit.singular: self.batches,
                "frames": self.counters["frames"],
                **update(data, self.counters),
            }
            collector.update_policy_weights_()
            bar.update(data.numel())
            evaluation = self.config.evaluation
            if self.batches % evaluation.eval_every == 0 or self.batches == self.total_batches:
                entry.update(self._validate(policy, bar))
            self._log(entry)
            self._clock()
            if self._resumable(collector.boundary, stop_at):
                write_resume(self.out, self._stateful, self._buffer, self.counters)
            if self.batches >= stop_at:
                break
        collector.shutdown()
        bar.close()
        self._clock()
        return self._finish(policy)

    # --- the steps of train() --------------------------------------------------------------------
    def _validate(self, policy: TrainedPolicy, bar: tqdm) -> dict[str, float]:
        val = policy.validate()
        with atomic_path(self.out / LAST_POLICY_FILE) as tmp:
            torch.save(policy.module.state_dict(), tmp)
        best = self.counters["best_rmse_sum_deg"]
        budget = self.config.evaluation.cuff_force_budget
        kept = val["rom_violations"] == 0 and admissible(val, self.pd_validation, budget)
        if kept and (best is None or val["rmse_sum_deg"] < best):
            self.counters["best_rmse_sum_deg"] = val["rmse_sum_deg"]
            self.counters[f"best_{self.unit.singular}"] = self.batches
            keep_best_policy(self.out, policy.module)
        pd_rmse = self.pd_validation["rmse_sum_deg"]
        bar.set_postfix(val_rmse=f"{val['rmse_sum_deg']:.3f}", pd=f"{pd_rmse:.3f}")
        return {f"val_{k}": v for k, v in val.items()}

    def _log(self, entry: dict[str, Any]) -> None:
        self.counters["history"].append(entry)
        with (self.out / LOG_FILE).open("a") as log:
            log.write(json.dumps(entry) + "\n")

    def _resumable(self, boundary: int, stop_at: int) -> bool:
        done = self.batches
        if done % boundary != 0:
            return False
        period = boundary * self.config.checkpoint_every
        return done % period == 0 or done == self.total_batches or done == stop_at

    def _clock_start(self) -> None:
        self._t0, self._cpu0 = time.perf_counter(), time.process_time()
        self._wall_before = float(self.counters["wall_time_s"])
        self._cpu_before = float(self.counters.get("cpu_time_s", 0.0))

    def _clock(self) -> None:
        self.counters["wall_time_s"] = self._wall_before + time.perf_counter() - self._t0
        self.counters["cpu_time_s"] = self._cpu_before + time.process_time() - self._cpu0

    def _finish(self, policy: TrainedPolicy) -> dict[str, Any]:
        if self.batches < self.total_batches:
            return {"finished": False, **self.public_metrics()}
        # the best validated policy (the last one if none was validated without ROM exits)
        restore_best_policy(self.out, policy.module)
        metrics = {"finished": True, **self.public_metrics(), "final": policy.validate()}
        record = {
            **self.config.as_dict(),
            "algorithm": self.algorithm,
            "policy": dict(policy.architecture),
            "bounds": list(self.config.task.bounds),
            "command": self.command,
        }
        layout = observation_layout(self.config.env_config())
        path = self.out / policy.file_name
        save_checkpoint(path, policy.module.state_dict(), record, metrics, layout=layout)
        return metrics

    def public_metrics(self) -> dict[str, Any]:
        """The counters, validation baseline and machine, as the sidecar's metrics hold them."""
        c = self.counters
        hidden = {"config", "history", "wall_time_s", "cpu_time_s", "best_rmse_sum_deg"}
        counts = {k: v for k, v in c.items() if k not in hidden and not k.startswith("best_")}
        return {
            "wall_time_s": round(float(c["wall_time_s"]), 1),
            "cpu_time_s": round(float(c["cpu_time_s"]), 1),
            **counts,
            "best_rmse_sum_deg": c["best_rmse_sum_deg"],
            f"best_{self.unit.singular}": c.get(f"best_{self.unit.singular}"),
            "validation_pd": self.pd_validation,
            "validation_episodes": self.config.evaluation.eval_episodes,
            "threads": self.config.threads,
            "machine": {
                "cpu_count": os.cpu_count(),
                "platform": platform.platform(),
                "python": sys.version.split()[0],
                "torch": torch.__version__,
            },
            "history": c["history"],
        }
