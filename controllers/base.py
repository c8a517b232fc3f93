"""The controller interface: every controller maps an observation to joint torques [N m].

A controller is reset after each ``env.reset`` with the *unwrapped*
:class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` (so it can read the preview layout, the episode's
model and the device limits), then called once per control step with the flat observation and
the env's ``info``. The PD baseline, computed torque and the learned adapters all implement it,
so one evaluation loop (:func:`controllers.evaluation.run_episode`) runs them all.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

import numpy as np

from exo_pin.exceptions import ParameterError, ShapeError

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv


def gain_pair(name: str, gains: object) -> np.ndarray:
    """Two finite, non-negative gains (hip, knee) as a fresh float64 array.

    Raises:
        ParameterError: not two finite numbers >= 0.
    """
    try:
        arr = np.array(gains, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name}={gains!r} must be two numbers (hip, knee)") from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ParameterError(f"{name}={gains!r} must be two finite gains >= 0 (hip, knee)")
    arr.setflags(write=False)
    return arr


class Controller(ABC):
    """A joint-torque controller for the leader-follower task.

    Attributes:
        name: Label used in tables, plots, recordings and JSON keys.
        last_scale: The adapter scale ``a`` (hip, knee) of the last call, or ``None`` for
            controllers that are not adapters.
    """

    name: str = "controller"
    last_scale: np.ndarray | None = None
    #: Control periods between a measurement and the torque computed from it acting (0 in the
    #: simulator; the bus latency on a device): :meth:`set_measurement_delay`.
    measurement_delay: int = 0

    def set_measurement_delay(self, steps: int) -> None:
        """Tell the controller that its measured state arrives ``steps`` control periods late
        (``controllers.delayed.Delayed``, ``exo evaluate --latency``, the runtime on a bus with
        latency); a controller whose safety depends on the loop (the safe adapters' certified
        bound) takes it into account from its next :meth:`reset`. Wrappers pass it on."""
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ParameterError(f"measurement delay steps={steps!r} must be an integer >= 0")
        self.measurement_delay = steps

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        """Prepare for a new episode (called after ``env.reset``).

        Args:
            env: The unwrapped environment, already reset.
        """
        self._preview_points = int(env.config.preview_points)
        #: Observation values after the layout (the cuff force sensor, when configured).
        shape = env.observation_space.shape or (0,)
        self._extra_obs = max(0, int(shape[0]) - (6 + 4 * self._preview_points))
        self.last_scale = None

    @property
    def preview_points(self) -> int:
        """The ``preview_points`` of the env this controller was reset with."""
        try:
            return self._preview_points
        except AttributeError:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step") from None

    @abstractmethod
    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Joint torques (hip, knee) [N m] for the observation ``obs`` and the env's ``info``."""

    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float64)
        expected = 6 + 4 * self.preview_points + getattr(self, "_extra_obs", 0)
        if arr.shape != (expected,):
            raise ShapeError(
                f"{self.name}: observation has shape {arr.shape}; expected ({expected},) for "
                f"preview_points={self.preview_points}"
            )
        return arr

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
