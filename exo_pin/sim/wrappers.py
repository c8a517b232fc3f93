"""The paper's adapter task: the action scales a PD torque computed from the observation.

Section 3.2 of the paper: ``tau = a * tau_PD`` per joint, with the PD law of eq. (7),
``tau_PD = Kp (q_goal - q) + Kd (v_goal - v)``, ``Kp = diag(100, 100)``, ``Kd = diag(50, 50)``,
computed from the *measured* angles and velocities and the desired ones at the current step (the
first preview sample). The scale ``a`` is bounded: ``[0, 2]`` in the paper's PPO experiment,
``[-0.1, 2]`` in its TD3 experiments (the "small trick" that lets the adapter flip the sign).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorWrapper

from exo_pin.conventions import PAPER_KD, PAPER_KP, TD3_BOUNDS, ObservationLayout
from exo_pin.exceptions import ParameterError, ShapeError


def pd_torque(obs: np.ndarray, preview_points: int, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """Eq. (7) from an observation (or a batch of them, leading axes broadcast) [N m].

    Args:
        obs: Flat observation(s) of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`, shape (..., n).
        preview_points: The env's ``preview_points`` (to find the desired samples).
        kp: Proportional gains (hip, knee) [N m/rad].
        kd: Derivative gains (hip, knee) [N m s/rad].
    """
    layout = ObservationLayout.of(preview_points)
    sl = layout.slices
    q, v = obs[..., sl["q"]], obs[..., sl["v"]]
    q_des, v_des = obs[..., layout.q_des_now], obs[..., layout.v_des_now]
    return kp * (q_des - q) + kd * (v_des - v)


def _check_bounds(bounds: tuple[float, float]) -> tuple[float, float]:
    lo, hi = (float(b) for b in bounds)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ParameterError(f"scale bounds={bounds!r} must be finite with low < high")
    return lo, hi


def _check_gains(name: str, gains: tuple[float, float]) -> np.ndarray:
    arr = np.array(gains, dtype=np.float64)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ParameterError(f"{name}={gains!r} must be two finite gains >= 0 (hip, knee)")
    return arr


class ScaledPD:
    """What the adapter wrappers share: checked bounds and gains, eq. (7), the bounds check
    (:class:`PDAdapterWrapper`, :class:`PDAdapterVectorWrapper` and the safe task's
    ``controllers.learning.safe_task.SafeAdapterWrapper``)."""

    bounds: tuple[float, float]
    kp: np.ndarray
    kd: np.ndarray
    _preview_points: int

    def _configure(
        self,
        config: Any,
        bounds: tuple[float, float],
        kp: tuple[float, float],
        kd: tuple[float, float],
    ) -> None:
        """Check and keep the bounds and gains; the env must take torques."""
        if config.action_mode != "torque":
            raise ParameterError(
                f"{type(self).__name__} needs action_mode='torque'; got {config.action_mode!r}"
            )
        self.bounds = _check_bounds(bounds)
        self.kp, self.kd = _check_gains("kp", kp), _check_gains("kd", kd)
        self._preview_points = config.preview_points

    def _pd(self, obs: np.ndarray) -> np.ndarray:
        """Eq. (7) from the (batch of) observation(s) [N m]."""
        return pd_torque(obs.astype(np.float64), self._preview_points, self.kp, self.kd)

    def _in_bounds(self, scale: np.ndarray) -> bool:
        """Whether every scale is finite and within the bounds (to 1e-6)."""
        lo, hi = self.bounds
        return bool(
            np.all(np.isfinite(scale)) and np.all(scale >= lo - 1e-6) and np.all(scale <= hi + 1e-6)
        )


class PDAdapterWrapper(ScaledPD, gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Turns :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` into the adapter task.

    The action is the per-joint scale ``a`` in ``Box(low, high, (2,))``; the wrapped env receives
    ``a * tau_PD`` [N m]. ``info["scale"]`` and ``info["tau_pd"]`` report both factors. A scale
    outside the bounds is an error (the policy's output layer must respect them).

    Args:
        env: The leader-follower env (``action_mode="torque"``).
        bounds: ``(low, high)`` of the scale; default the paper's TD3 ``[-0.1, 2]``.
        kp: PD proportional gains [N m/rad].
        kd: PD derivative gains [N m s/rad].
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        bounds: tuple[float, float] = TD3_BOUNDS,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
    ) -> None:
        super().__init__(env)
        self._configure(env.unwrapped.config, bounds, kp, kd)  # type: ignore[attr-defined]
        self.action_space = spaces.Box(self.bounds[0], self.bounds[1], (2,), dtype=np.float32)
        self._tau_pd = np.zeros(2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._tau_pd = self._pd(obs)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        scale = np.asarray(action, dtype=np.float64)
        if scale.shape != (2,):
            raise ShapeError(f"scale has shape {scale.shape}; expected (2,) (hip, knee)")
        if not self._in_bounds(scale):
            lo, hi = self.bounds
            raise ParameterError(f"scale={scale.tolist()} outside the bounds [{lo}, {hi}]")
        tau_pd = self._tau_pd
        obs, reward, terminated, truncated, info = self.env.step(scale * tau_pd)
        info["scale"] = scale
        info["tau_pd"] = tau_pd
        self._tau_pd = self._pd(obs)
        return obs, float(reward), terminated, truncated, info


class PDAdapterVectorWrapper(ScaledPD, VectorWrapper):
    """The adapter task on :class:`~exo_pin.sim.vector_env.ExoLeaderFollowerVectorEnv` (batched).

    Same arguments and semantics as :class:`PDAdapterWrapper`; the action has shape
    ``(num_envs, 2)``.
    """

    def __init__(
        self,
        env: Any,
        bounds: tuple[float, float] = TD3_BOUNDS,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
    ) -> None:
        super().__init__(env)
        self._configure(env.unwrapped.config, bounds, kp, kd)
        self.single_action_space = spaces.Box(self.bounds[0], self.bounds[1], (2,), np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, env.num_envs)
        self._tau_pd = np.zeros((env.num_envs, 2))

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        self._tau_pd = self._pd(obs)
        return obs, info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        scale = np.asarray(actions, dtype=np.float64)
        if scale.shape != self._tau_pd.shape:
            raise ShapeError(f"scale has shape {scale.shape}; expected {self._tau_pd.shape}")
        if not self._in_bounds(scale):
            lo, hi = self.bounds
            raise ParameterError(f"scale outside the bounds [{lo}, {hi}]")
        obs, reward, terminated, truncated, info = self.env.step(scale * self._tau_pd)
        info["scale"] = scale
        self._tau_pd = self._pd(obs)
        return obs, reward, terminated, truncated, info
