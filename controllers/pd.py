"""The paper's PD baseline (eq. 7): ``tau = Kp (q_goal - q) + Kd (v_goal - v)``."""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import Controller, gain_pair
from exo_pin.conventions import PAPER_KD, PAPER_KP
from exo_pin.sim.wrappers import pd_torque


class PD(Controller):
    """PD tracking of the current desired sample, from the measured angles and velocities.

    The goal is the first preview sample of the observation (the desired angle and velocity at
    the current control step), exactly as :class:`exo_pin.sim.wrappers.PDAdapterWrapper` computes
    the torque it scales.

    Args:
        kp: Proportional gains ``Kp`` (hip, knee) [N m/rad]; the paper's ``diag(100, 100)``.
        kd: Derivative gains ``Kd`` (hip, knee) [N m s/rad]; the paper's ``diag(50, 50)``.
        name: Label for reports.
    """

    def __init__(
        self,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
        name: str = "pd",
    ) -> None:
        self.kp = gain_pair("kp", kp)
        self.kd = gain_pair("kd", kd)
        self.name = name
        self.last_scale = None

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return np.asarray(pd_torque(self._check_obs(obs), self.preview_points, self.kp, self.kd))
