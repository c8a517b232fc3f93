"""TD3's collection: the adapter task as a torchrl env and the collector of one episode per batch.

:func:`make_env` wraps :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` in ``TimeLimit``,
:class:`~exo_pin.sim.wrappers.PDAdapterWrapper` (the scale action), :class:`HoldScale` (one
decision per ``action_repeat`` control steps) and :class:`EpisodeSeeder` (the ``n``-th episode's
env seed is ``training_seed(run_seed, n)``), then torchrl's ``GymWrapper``, ``InitTracker`` and
``RewardScaling``. :func:`make_collector` builds torchrl's ``Collector`` (a reset at each batch)
behind the :class:`~controllers.learning.run.RunCollector` interface (:class:`EpisodeCollector`).
:class:`TensorWriter` is the collecting policy's ``TensorDictModule``, without the cost of
tensordict's output conversion on every step.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import Compose, GymWrapper, InitTracker, RewardScaling, TransformedEnv

from controllers.evaluation import training_seed
from controllers.learning.safe_task import safe_env, task_env
from controllers.learning.td3_config import TD3Config
from exo_pin.sim.wrappers import PDAdapterWrapper

if TYPE_CHECKING:
    from controllers.learning.run import TrainingRun

__all__ = [
    "CollectionStart",
    "EpisodeCollector",
    "EpisodeSeeder",
    "HoldScale",
    "TensorWriter",
    "make_collector",
    "make_env",
]


class HoldScale(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Holds each scale for ``repeat`` control steps; the rewards of those steps are summed.

    The PD torque is recomputed every control step by the wrapped
    :class:`~exo_pin.sim.wrappers.PDAdapterWrapper`; only the scale is held. The episode may end
    inside the repeat (the remaining steps are not run).
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], repeat: int) -> None:
        super().__init__(env)
        self.repeat = int(repeat)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class EpisodeSeeder(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Seeds every reset with ``training_seed(run_seed, n)`` for the ``n``-th episode.

    ``next_episode`` is part of the resume state: set it to continue the sequence.
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], run_seed: int) -> None:
        super().__init__(env)
        self.run_seed = run_seed
        self.next_episode = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        episode_seed = training_seed(self.run_seed, self.next_episode)
        self.next_episode += 1
        return self.env.reset(seed=episode_seed, options=options)


class TensorWriter(TensorDictModule):
    """A ``TensorDictModule`` that writes its output tensors into the TensorDict as they are.

    ``TensorDictModule`` passes every output through ``TensorDict.from_any``, which calls
    ``importlib.util.find_spec("pandas")`` each time: a search of ``sys.path`` when pandas is not
    installed (~0.3-0.7 ms, more than the policy's arithmetic on one observation). The
    collecting policy writes one plain tensor a step, so this writes it directly: the same
    tensor, the same TensorDict.
    """

    def _write_to_tensordict(
        self,
        tensordict: TensorDictBase,
        tensors: list[torch.Tensor],
        tensordict_out: TensorDictBase | None = None,
        out_keys: Iterable[NestedKey] | None = None,
    ) -> TensorDictBase:
        keys = list(self.out_keys_source if out_keys is None else out_keys)
        plain = all(isinstance(t, torch.Tensor) for t in tensors) and len(keys) == len(tensors)
        if tensordict_out is not None or self.inplace is not True or not plain:
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        for key, tensor in zip(keys, tensors, strict=True):
            if key != "_":
                tensordict.set(key, tensor)
        return tensordict


def make_env(config: TD3Config) -> tuple[TransformedEnv, EpisodeSeeder]:
    """The adapter task as a torchrl env (``GymWrapper`` + ``InitTracker``) and its seeder."""
    task = config.task
    repeat = config.collector.action_repeat
    held: gym.Env[np.ndarray, np.ndarray]
    if task.safety != "none":
        held = safe_env(task, repeat)
    else:
        adapter = PDAdapterWrapper(task_env(task), bounds=task.bounds, kp=task.kp, kd=task.kd)
        held = HoldScale(adapter, repeat) if repeat > 1 else adapter
    seeder = EpisodeSeeder(held, config.seed)
    env = TransformedEnv(
        GymWrapper(seeder, device="cpu"),
        Compose(InitTracker(), RewardScaling(loc=0.0, scale=config.optim.reward_multiplier)),
    )
    return env, seeder


class EpisodeCollector:
    """torchrl's ``Collector`` (one episode per batch) as a :class:`~controllers.learning.run.
    RunCollector`: its progress is the seeder's next episode index."""

    boundary = 1

    def __init__(self, collector: Collector, seeder: EpisodeSeeder) -> None:
        self.collector, self.seeder = collector, seeder

    def __iter__(self) -> Iterator[TensorDictBase]:
        return iter(self.collector)

    def progress(self) -> dict[str, int]:
        return {"next_episode": self.seeder.next_episode}

    def update_policy_weights_(self) -> None:
        self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        self.collector.shutdown()


@dataclass(frozen=True)
class CollectionStart:
    """Where a run's collection starts: the batches it still needs, the transitions and
    episodes collected before (``0`` for a fresh run; the resume state's when resuming)."""

    remaining_batches: int
    frames: int
    next_episode: int

    @classmethod
    def of(cls, run: TrainingRun) -> CollectionStart:
        """The start of ``run``'s collection in this call."""
        counters = run.counters
        return cls(run.remaining_batches, int(counters["frames"]), counters.get("next_episode", 0))


def make_collector(
    config: TD3Config,
    env: TransformedEnv,
    seeder: EpisodeSeeder,
    policy: TensorDictSequential,
    start: CollectionStart,
) -> EpisodeCollector:
    """The collector of the batches a run still needs, continuing its episode sequence."""
    frames_per_batch = config.frames_per_batch
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=max(start.remaining_batches, 1) * frames_per_batch,
        init_random_frames=max(0, config.collector.init_random_frames - start.frames),
        reset_at_each_iter=True,
    )
    # The collector may reset the env while it is built: put the episode sequence where the run
    # stands, so a resumed run draws what an uninterrupted one would.
    seeder.next_episode = start.next_episode
    return EpisodeCollector(collector, seeder)
