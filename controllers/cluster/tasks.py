"""The units of work a study or a sweep hands out: train (or resume, or load) one run; evaluate.

:func:`train_run` is what one Ray task (or one sequential step) does for a :class:`RunSpec`: it
loads the finished checkpoint of the same configuration if the run folder holds one, resumes
the run from its checkpoint (``OUT/resume/``, :mod:`controllers.learning.resume`) if a previous
attempt was killed, and trains it from the start otherwise, through the public entry points
:func:`controllers.learning.td3.train_td3` / :func:`controllers.learning.ppo.train_ppo` on one
torch thread. Each attempt appends its process id, host and whether it resumed to
``OUT/attempts.jsonl``, and everything the run prints goes to ``OUT/run.log`` (one log file per
run). The folder lies on storage every worker sees (:func:`storage_path`).

:func:`evaluate_part` evaluates one controller on the evaluation subjects and
:func:`merge_evaluations` joins the parts into what :func:`controllers.evaluation.evaluate`
returns for all of them at once (the same numbers: each controller meets the same episodes).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote, urlparse

from exo_pin.exceptions import CheckpointError, ParameterError

if TYPE_CHECKING:
    from controllers.base import Controller
    from controllers.learning.config import TrainingConfig

#: The trainers by name.
ALGORITHMS = ("td3", "ppo")
#: Each attempt of a run task, one JSON object a line (``OUT/attempts.jsonl``).
ATTEMPTS_FILE = "attempts.jsonl"
#: What a run task prints (``OUT/run.log``).
RUN_LOG = "run.log"


def storage_path(location: str | os.PathLike[str], what: str = "storage") -> Path:
    """The absolute folder of a path or ``file://`` URI (the same on every node of a cluster).

    Raises:
        ParameterError: another URI scheme (``s3://``, ``gs://``, ...): those would need the
            run folders copied to and from object storage around each checkpoint (e.g. with
            ``pyarrow.fs``); mount the bucket instead (s3fs, gcsfuse, NFS) and pass the path.
    """
    text = os.fspath(location)
    parsed = urlparse(text)
    if parsed.scheme == "file":
        if parsed.netloc not in ("", "localhost"):
            raise ParameterError(
                f"{what} {text!r}: a file:// URI names a local path (file:///PATH); "
                f"got host {parsed.netloc!r}"
            )
        return Path(unquote(parsed.path)).resolve()
    if parsed.scheme and len(parsed.scheme) > 1:  # "C:" is a drive, not a scheme
        raise ParameterError(
            f"{what} {text!r}: expected a path or a file:// URI; {parsed.scheme}:// storage is "
            "not supported, mount it (s3fs, gcsfuse, NFS) on every node and pass the path"
        )
    return Path(text).resolve()


def trainer_of(algorithm: str) -> str:
    """``ppo`` or ``td3``: the trainer (``exo train`` command) of a study algorithm
    (``ppo``, ``ppo_safe``, ``td3_dense``, ``td3_residual_sparse``, ...)."""
    return "ppo" if algorithm.startswith("ppo") else "td3"


def config_class(algorithm: str) -> type[TrainingConfig]:
    """The configuration dataclass of ``algorithm`` (``td3`` or ``ppo``)."""
    if algorithm == "td3":
        from controllers.learning.td3 import TD3Config

        return TD3Config
    if algorithm == "ppo":
        from controllers.learning.ppo import PPOConfig

        return PPOConfig
    raise ParameterError(f"algorithm {algorithm!r}: expected one of {list(ALGORITHMS)}")


@dataclass(frozen=True)
class RunSpec:
    """One training run to do.

    Attributes:
        label: Its name in the progress line and the results (``td3_dense/s0``).
        algorithm: ``td3`` or ``ppo``.
        config: The configuration's :meth:`~controllers.learning.config.TrainingConfig.as_dict`.
        folder: The run folder (absolute, on storage every worker sees).
        command: The ``exo train`` command that reproduces the run (recorded with it).
    """

    label: str
    algorithm: str
    config: dict[str, Any]
    folder: Path
    command: str = ""

    def training_config(self) -> TrainingConfig:
        """The configuration object."""
        return config_class(self.algorithm).from_dict(self.config)

    @property
    def checkpoint(self) -> Path:
        """The finished policy's file."""
        return self.folder / checkpoint_file(self.algorithm, self.training_config())


def checkpoint_file(algorithm: str, config: TrainingConfig) -> str:
    """The finished policy's file name of a ``td3`` or ``ppo`` run with ``config`` (each
    trainer's ``checkpoint_name``: the task, safe or residual, and the reward are in it)."""
    if algorithm == "td3":
        from controllers.learning.td3 import checkpoint_name

        return checkpoint_name(config)  # type: ignore[arg-type]
    from controllers.learning.ppo import checkpoint_name as ppo_checkpoint

    return ppo_checkpoint(config)  # type: ignore[arg-type]


def finished_metrics(path: Path, config: TrainingConfig) -> dict[str, Any] | None:
    """The metrics of the finished checkpoint at ``path`` (``None`` if there is none).

    Raises:
        CheckpointError: it was trained with another configuration (the fields named).
    """
    if not path.is_file():
        return None
    from controllers.learning.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    diff = config.differing_fields(ckpt.config)
    if diff:
        raise CheckpointError(
            f"{str(path)!r} was trained with another configuration (fields {diff}); use "
            "another --out or delete the run folder"
        )
    return dict(ckpt.metrics)


@contextmanager
def output_to(log: Path) -> Iterator[None]:
    """Send this process's standard output and error to ``log`` (file descriptors 1, 2 and
    ``sys.stdout``, ``sys.stderr``), for the block."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with log.open("a") as stream:
        os.dup2(stream.fileno(), 1)
        os.dup2(stream.fileno(), 2)
        try:
            with redirect_stdout(stream), redirect_stderr(stream):
                yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def train_run(spec: RunSpec) -> dict[str, Any]:
    """Load, resume or train the run of ``spec`` on one torch thread (module docstring).

    Returns:
        ``{"label", "checkpoint", "metrics", "reused"}``: the finished checkpoint's path, its
        training metrics, and whether it was loaded instead of trained.
    """
    import torch

    from controllers.learning.resume import has_resume_state

    torch.set_num_threads(1)
    config = spec.training_config()
    spec.folder.mkdir(parents=True, exist_ok=True)
    metrics = finished_metrics(spec.checkpoint, config)
    resume = metrics is None and has_resume_state(spec.folder)
    attempt = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "time": time.time(),
        "reused": metrics is not None,
        "resumed": resume,
    }
    with (spec.folder / ATTEMPTS_FILE).open("a") as file:
        file.write(json.dumps(attempt) + "\n")
    if metrics is None:
        train = _trainer(spec.algorithm)
        with output_to(spec.folder / RUN_LOG):
            print(f"[{spec.label}] {'resuming' if resume else 'training'}: {spec.command}")
            metrics = train(
                config, spec.folder, resume=resume, progress=False, command=spec.command
            )
    return {
        "label": spec.label,
        "checkpoint": str(spec.checkpoint),
        "metrics": metrics,
        "reused": bool(attempt["reused"]),
    }


def _trainer(algorithm: str) -> Callable[..., dict[str, Any]]:
    if algorithm == "td3":
        from controllers.learning.td3 import train_td3

        return train_td3
    from controllers.learning.ppo import train_ppo

    return train_ppo


def learned_controller(algorithm: str, checkpoint: str | Path, name: str) -> Controller:
    """The controller of a checkpoint (``ppo`` / ``ppo_safe``, or ``td3`` / ``td3_<...>``), named
    ``name``; each runs with the options its run trained with."""
    if trainer_of(algorithm) == "ppo":
        from controllers.learning.ppo_policy import load_ppo_adapter

        return load_ppo_adapter(Path(checkpoint), name=name)
    from controllers.registry import td3_adapter

    return td3_adapter(Path(checkpoint), name=name)  # decisions held as trained


def evaluate_part(
    make: Callable[[], Controller],
    n_subjects: int,
    seed: int,
    log: Path | None = None,
    *after: Any,
) -> dict[str, Any]:
    """:func:`controllers.evaluation.evaluate` of the one controller ``make()`` builds.

    Args:
        make: Builds the controller (picklable: a module-level function or a partial of one).
        n_subjects: Evaluation subjects.
        seed: Evaluation seed.
        log: Where the evaluation's output goes (``None``: left as it is).
        after: Results of tasks this one waits for (ignored).

    Returns:
        ``evaluate``'s result without ``"models"`` and ``"references"`` (Pinocchio objects).
    """
    import torch

    from controllers.evaluation import evaluate

    del after
    torch.set_num_threads(1)
    if log is None:
        result = evaluate([make()], n_subjects=n_subjects, seed=seed)
    else:
        log.parent.mkdir(parents=True, exist_ok=True)
        with output_to(log):
            result = evaluate([make()], n_subjects=n_subjects, seed=seed)
    result.pop("models")
    result.pop("references")
    return result


def merge_evaluations(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One :func:`evaluate_part` result per controller -> the result for all of them.

    Raises:
        ParameterError: no parts, parts on different episodes, or a controller name twice.
    """
    if not parts:
        raise ParameterError("merge_evaluations: no evaluations given; expected one or more")
    first = parts[0]
    controllers: dict[str, Any] = {}
    rollouts: dict[str, Any] = {}
    for part in parts:
        if part["seeds"] != first["seeds"] or part["config"] != first["config"]:
            raise ParameterError(
                f"evaluations of {list(part['controllers'])} ran on seeds {part['seeds']}; "
                f"expected the same episodes as the first part ({first['seeds']})"
            )
        for name, metrics in part["controllers"].items():
            if name in controllers:
                raise ParameterError(f"controller {name!r} evaluated twice; expected unique names")
            controllers[name] = metrics
            rollouts[name] = part["rollouts"][name]
    failed = [name for name, m in controllers.items() if m["status"] == "failed"]
    return {
        "config": first["config"],
        "seeds": first["seeds"],
        "status": "failed" if failed else "ok",
        "failed_controllers": failed,
        "controllers": controllers,
        "rollouts": rollouts,
    }
