"""Batched rollouts for PPO: the frame-stacking vector wrapper, the collection loop, the collector.

:class:`FrameStackVectorWrapper` gives every sub-env of the vector env the last ``frames``
observations (``gymnasium.wrappers.FrameStackObservation`` semantics, autoreset-aware);
:func:`collect` steps all sub-envs with actions sampled from the Beta policy and returns a
tensordict ready for torchrl's ``GAE`` and ``ClipPPOLoss``; :class:`SynchronisedCollector`
yields those batches episode after episode as a :class:`~controllers.learning.run.RunCollector`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor

from controllers.evaluation import training_seed
from exo_pin.exceptions import ParameterError

#: The log-probability key shared by the actor and the loss.
LOG_PROB_KEY = "action_log_prob"


class FrameStackVectorWrapper(VectorWrapper):
    """The last ``frames`` observations of every sub-env, shape ``(num_envs, frames, n)``.

    Oldest frame first. Per sub-env this is ``gymnasium.wrappers.FrameStackObservation(env,
    frames, padding_type="reset")``: after a reset every frame is the first observation. It
    follows the vector env's ``NEXT_STEP`` autoreset: the step that starts a new episode fills
    that sub-env's frames with the new first observation (tested against the single-env
    wrapper).
    """

    def __init__(self, env: Any, frames: int) -> None:
        super().__init__(env)
        if not isinstance(frames, int) or frames < 1:
            raise ParameterError(f"frames={frames!r} must be an integer >= 1")
        self.frames = frames
        single = env.single_observation_space
        self.single_observation_space = spaces.Box(
            np.repeat(single.low[None], frames, axis=0),
            np.repeat(single.high[None], frames, axis=0),
            dtype=single.dtype,
        )
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._stack = np.zeros((env.num_envs, frames, single.shape[0]), dtype=single.dtype)
        self._restart = np.zeros(env.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        self._stack[:] = obs[:, None, :]
        self._restart[:] = False
        return self._stack.copy(), info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        self._stack[:, :-1] = self._stack[:, 1:].copy()
        self._stack[:, -1] = obs
        self._stack[self._restart] = obs[self._restart, None, :]
        self._restart = np.logical_or(terminated, truncated)
        return self._stack.copy(), reward, terminated, truncated, info


@dataclass
class RolloutState:
    """What carries over between iterations inside a synchronised episode.

    Attributes:
        obs: The current stacked observations, shape ``(num_envs, frames, n)``.
        restart: Sub-envs whose next step is the vector env's autoreset (masked out).
    """

    obs: np.ndarray
    restart: np.ndarray


def collect(
    env: FrameStackVectorWrapper,
    actor: ProbabilisticActor,
    state: RolloutState,
    steps: int,
    reward_multiplier: float = 1.0,
) -> tuple[TensorDict, RolloutState]:
    """``steps`` steps of every sub-env with actions sampled from the Beta policy (the rewards
    times ``reward_multiplier``).

    Returns:
        A tensordict of batch ``[num_envs, steps]`` (time last) with ``observation``,
        ``action``, the log-probability, ``valid`` (false on autoreset steps) and ``next``:
        ``observation``, ``reward``, ``done``, ``terminated``, ``truncated`` (``(..., 1)``); and
        the state to continue from.
    """
    n = env.num_envs
    obs_shape = state.obs.shape[1:]
    observation = torch.empty((steps, n, *obs_shape))
    next_observation = torch.empty((steps, n, *obs_shape))
    action = torch.empty((steps, n, 2))
    log_prob = torch.empty((steps, n))
    reward = torch.empty((steps, n, 1))
    terminated = torch.empty((steps, n, 1), dtype=torch.bool)
    truncated = torch.empty((steps, n, 1), dtype=torch.bool)
    valid = torch.empty((steps, n), dtype=torch.bool)
    obs, restart = state.obs, state.restart.copy()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for t in range(steps):
            current = torch.from_numpy(obs)
            out = actor(TensorDict({"observation": current}, batch_size=[n]))
            act = out["action"]
            obs, rew, term, trunc, _ = env.step(act.numpy().astype(np.float64))
            observation[t], next_observation[t] = current, torch.from_numpy(obs)
            action[t], log_prob[t] = act, out[LOG_PROB_KEY]
            reward[t, :, 0] = torch.from_numpy(np.asarray(rew, dtype=np.float32))
            if reward_multiplier != 1.0:
                reward[t, :, 0] *= reward_multiplier
            terminated[t, :, 0] = torch.from_numpy(term)
            truncated[t, :, 0] = torch.from_numpy(trunc)
            valid[t] = torch.from_numpy(~restart)
            restart = np.logical_or(term, trunc)
    terminated &= valid[..., None]
    truncated &= valid[..., None]
    data = TensorDict(
        {
            "observation": observation,
            "action": action,
            LOG_PROB_KEY: log_prob,
            "valid": valid,
            "next": {
                "observation": next_observation,
                "reward": reward,
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
        },
        batch_size=[steps, n],
    )
    return data.transpose(0, 1).contiguous(), RolloutState(obs, restart)


class SynchronisedCollector:
    """PPO's batches: ``rollout_steps`` steps of every sub-env, episode after episode.

    At the start of each synchronised episode all sub-envs are reset together, sub-env ``i`` of
    episode ``e`` with ``training_seed(run_seed, e * num_envs + i)``; so at an episode's end the
    collection resumes from the episode index alone (``boundary``: the iterations of one
    episode).

    Args:
        env: The frame-stacked vector env.
        actor: The Beta policy (sampled).
        run_seed: The run's seed.
        rollout_steps: Steps of every sub-env per batch.
        iterations_per_episode: Batches per synchronised episode.
        episodes: ``(first, stop)`` indices of the episodes to collect.
        reward_multiplier: Factor on the rewards (:func:`collect`).
    """

    def __init__(
        self,
        env: FrameStackVectorWrapper,
        actor: ProbabilisticActor,
        run_seed: int,
        rollout_steps: int,
        iterations_per_episode: int,
        episodes: tuple[int, int],
        reward_multiplier: float = 1.0,
    ) -> None:
        self.env, self.actor, self.run_seed = env, actor, run_seed
        self.reward_multiplier = float(reward_multiplier)
        self.rollout_steps, self.boundary = rollout_steps, iterations_per_episode
        self.first, self.stop = episodes
        self.episodes_done = self.first

    def __iter__(self) -> Iterator[TensorDict]:
        n = self.env.num_envs
        for episode in range(self.first, self.stop):
            seeds = [training_seed(self.run_seed, episode * n + i) for i in range(n)]
            obs, _ = self.env.reset(seed=seeds)
            state = RolloutState(obs, np.zeros(n, dtype=bool))
            for iteration in range(self.boundary):
                data, state = collect(
                    self.env, self.actor, state, self.rollout_steps, self.reward_multiplier
                )
                if iteration == self.boundary - 1:
                    self.episodes_done = episode + 1
                yield data

    def progress(self) -> dict[str, int]:
        """``{"episodes": synchronised episodes completed}``."""
        return {"episodes": self.episodes_done}

    def update_policy_weights_(self) -> None:
        """Nothing to do: the rollouts use the learner's module itself."""

    def shutdown(self) -> None:
        """Nothing to release (the vector env steps in this process)."""
