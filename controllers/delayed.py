"""A controller that sees the measured state late: the bus latency of a device, in simulation.

``Delayed(controller, steps)`` hands ``controller`` the observation whose measured part
(``q``, ``v``, ``a``) is the one of ``steps`` control steps earlier (the first one before that),
the desired preview unchanged: what the runtime sees on a bus whose replies arrive ``steps``
periods late (:mod:`exo_pin.device.simulated`). ``exo evaluate --latency S`` wraps every
controller in it, so the simulation and the device are compared at the same latency.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import Controller
from exo_pin.conventions import ObservationLayout
from exo_pin.exceptions import ParameterError

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv


class Delayed(Controller):
    """``controller`` fed the measured state ``steps`` control steps late.

    Args:
        controller: The controller to wrap (its name is kept).
        steps: Delay [control steps], >= 0.
    """

    def __init__(self, controller: Controller, steps: int) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ParameterError(f"steps={steps!r} must be an integer >= 0")
        self.inner = controller
        self.steps = steps
        self.name = controller.name
        self.last_scale = None
        self._past: deque[np.ndarray] = deque()

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        # what it was told plus its own delay, before the inner controller certifies anything
        self.inner.set_measurement_delay(self.measurement_delay + self.steps)
        self.inner.reset(env)
        self._past = deque(maxlen=self.steps + 1)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        arr = np.array(obs, copy=True)
        n = ObservationLayout.of(self.preview_points).measured_size
        self._past.append(arr[:n].copy())
        arr[:n] = self._past[0]
        torque = self.inner(arr, info)
        self.last_scale = self.inner.last_scale
        return torque
