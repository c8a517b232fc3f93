"""Computed torque: Pinocchio RNEA feed-forward on the desired trajectory plus PD feedback.

    tau = RNEA_nominal(q_des, v_des, a_des) + D v_des + F tanh(v_des / s)
          + Kp (q_des - q) + Kd (v_des - v)

``RNEA_nominal`` is the inverse dynamics of a *nominal* model of the leg, which may differ from
the simulated subject (the controller never sees the true dynamics unless told to), ``D`` and
``F`` are the device's viscous and Coulomb joint friction (known properties of the actuators,
read from the env at reset; ``s`` is the env's friction smoothing velocity), and the
feedback uses the measured angles and velocities of the observation. The wearer's residual and
passive torques and the disturbances are unknown to the controller.

Model error (``model_error = e``): the nominal model's segment masses and inertias are ``1 + e``
times those of the reference model (centres of mass unchanged). RNEA is linear in the inertial
parameters, so this scales the feed-forward torque by exactly ``1 + e``: ``e = 0.2`` is a model
20 % too heavy, ``e = -0.2`` one 20 % too light (a mis-weighed subject).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from controllers.base import Controller, gain_pair
from exo_pin.conventions import PAPER_KD, PAPER_KP
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.model.parameters import FRICTION_SMOOTHING, DeviceParameters, LegParameters

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv


def scaled_parameters(leg: LegParameters, model_error: float) -> LegParameters:
    """``leg`` with masses and inertias times ``1 + model_error`` (a mis-weighed nominal model)."""
    f = 1.0 + model_error
    return leg.replace(
        m_t=leg.m_t * f,
        m_s=leg.m_s * f,
        I_t=leg.I_t * f,
        I_s=leg.I_s * f,
        name=f"{leg.name} (masses and inertias x{f:g})",
    )


class ComputedTorque(Controller):
    """RNEA feed-forward on the desired trajectory from a nominal model, plus PD feedback.

    Args:
        nominal: The nominal model: ``None`` uses the true model of each episode (read at
            :meth:`reset`); an :class:`~exo_pin.model.leg.ExoLegModel` or
            :class:`~exo_pin.model.parameters.LegParameters` is used for every episode, whatever the
            simulated subject.
        kp: Feedback proportional gains (hip, knee) [N m/rad]; default the paper's PD gains.
        kd: Feedback derivative gains (hip, knee) [N m s/rad].
        model_error: Relative error ``e`` of the nominal masses and inertias (module docstring),
            in (-1, 10].
        name: Label for reports; default ``"ct"`` or ``"ct:<e>"``.

    Raises:
        ParameterError: a gain or ``model_error`` is invalid, or ``nominal`` has the wrong type.
    """

    def __init__(
        self,
        nominal: ExoLegModel | LegParameters | None = None,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
        model_error: float = 0.0,
        name: str | None = None,
    ) -> None:
        if nominal is not None and not isinstance(nominal, ExoLegModel | LegParameters):
            raise ParameterError(
                f"nominal is a {type(nominal).__name__}; expected None, ExoLegModel or "
                "LegParameters"
            )
        err = float(model_error)
        if not (np.isfinite(err) and -1.0 < err <= 10.0):
            raise ParameterError(f"model_error={model_error!r} must be finite and in (-1, 10]")
        self.kp = gain_pair("kp", kp)
        self.kd = gain_pair("kd", kd)
        self.model_error = err
        self.nominal = nominal
        self.name = name if name is not None else ("ct" if err == 0.0 else f"ct:{err:g}")
        self.last_scale = None
        self._fixed: ExoLegModel | None = None
        self._model: ExoLegModel | None = None
        if nominal is not None:
            leg = nominal.parameters if isinstance(nominal, ExoLegModel) else nominal
            device = nominal.device if isinstance(nominal, ExoLegModel) else DeviceParameters()
            if err == 0.0 and isinstance(nominal, ExoLegModel):
                self._fixed = nominal
            else:
                self._fixed = load_model(scaled_parameters(leg, err), device)

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        true_model = env.episode.model
        if self._fixed is not None:
            self._model = self._fixed
        elif self.model_error == 0.0:
            self._model = true_model
        else:
            self._model = load_model(
                scaled_parameters(true_model.parameters, self.model_error), true_model.device
            )
        self._damping = np.array(true_model.device.damping, dtype=np.float64)
        self._friction = np.array(true_model.device.friction, dtype=np.float64)
        self._pin_model, self._pin_data = self._model.model, self._model.model.createData()

    @property
    def model(self) -> ExoLegModel:
        """The nominal model used in the current episode."""
        if self._model is None:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        return self._model

    def joint_friction(self, v: np.ndarray) -> np.ndarray:
        """The device's joint friction at velocity ``v``, ``D v + F tanh(v / s)`` [N m]."""
        return self._damping * v + self._friction * np.tanh(v / FRICTION_SMOOTHING)

    def feedforward(self, q_des: np.ndarray, v_des: np.ndarray, a_des: np.ndarray) -> np.ndarray:
        """``RNEA_nominal(q_des, v_des, a_des) + D v_des + F tanh(v_des / s)`` [N m]."""
        tau = pin.rnea(self._pin_model, self._pin_data, q_des, v_des, a_des)
        return np.asarray(tau) + self.joint_friction(v_des)

    def step_feedforward(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """This step's feed-forward [N m] on the desired trajectory of the step's ``info``: the
        model-aware base a learned residual adds to (``task.base="ct"``); the caller reports the
        step's whole command with :meth:`command`."""
        return self.feedforward(
            np.asarray(info["q_des"], dtype=np.float64),
            np.asarray(info["v_des"], dtype=np.float64),
            np.asarray(info["a_des"], dtype=np.float64),
        )

    def command(self, tau: np.ndarray) -> np.ndarray:
        """The step's whole command [N m] as it is sent: computed torque sends it as it is and
        keeps nothing of it (:class:`~controllers.wearer_share.WearerShareCT` bends it below the
        torque limit and records it for its estimate)."""
        return tau

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        obs = self._check_obs(obs)
        if self._model is None:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        q_des = np.asarray(info["q_des"], dtype=np.float64)
        v_des = np.asarray(info["v_des"], dtype=np.float64)
        a_des = np.asarray(info["a_des"], dtype=np.float64)
        feedback = self.kp * (q_des - obs[0:2]) + self.kd * (v_des - obs[2:4])
        return self.feedforward(q_des, v_des, a_des) + feedback
