"""Computed torque that leaves the wearer their own share: the share estimated online (``ctw``).

Computed torque (:mod:`controllers.computed_torque`) adds the nominal model's whole inverse
dynamics on the desired trajectory. A wearer who still produces part of that torque then gets it
twice: on the suite's 60 %-residual wearer ``ct`` is 1.5x PD's error. The device can measure how
much the wearer gives. Over each control step the leg obeys
``M(q) a + h(q, v) + D v + F tanh(v / s) = u + tau_w`` (device torque ``u``, wearer ``tau_w``,
disturbances in ``tau_w``), so with the nominal model the wearer's torque over the last step is

    tau_w_hat[k] = RNEA(q, v, a)[k] + D v + F tanh(v / s) - u[k - 1]

from the encoders' angle, velocity and acceleration (the observation's ``q``, ``v``, ``a``) and
the torque the device applied (its own command, saturated at the limit as the driver saturates
it). Per joint, recursive least squares with exponential forgetting (time constant ``tau_s``)
fits ``tau_w_hat[k] ~ s_j ff_j[k - 1] + c_j`` on the last step's inverse dynamics of the
reference, ``ff = RNEA(q_d, v_d, a_d)``, and a constant ``c_j`` for the wearer's torque that does
not follow the gait (passive springs about a rest angle, a steady push). The share ``s_j``,
bounded to ``[0, 1]`` (the wearer neither fights the gait nor gives more than all of it), passes
a critically damped low-pass (``cutoff_hz``, :class:`~controllers.filters.ScaleSmoother`) and
leaves

    tau = (1 - s) RNEA(q_d, v_d, a_d) + D v_d + F tanh(v_d / s) + Kp (q_d - q) + Kd (v_d - v)

The desired acceleration is the reference spline's, piecewise linear between the leader's 50 Hz
samples: its kinks every 20 ms put computed torque's command above 25 Hz (on the default
condition's first episode 2.1e-4 of ``ct``'s commanded hip torque power, PD's 1.3e-5; ``ctw``'s
1.2e-5; what remains in the *applied* torque is the corners of the driver's saturation, where the
feed-forward asks for more than the limit). ``ctw`` uses instead the acceleration averaged over two
leader periods centred on the step, ``(v_d(k + 10) - v_d(k - 10)) / (20 dt)``: the observation's
second preview sample (10 control steps ahead) less the first one of 10 steps before
(:data:`WINDOW_STEPS`; the spline's own ``a_d`` until then, and throughout when the preview is
not spaced one leader period). Whole leader periods cancel the kinks' harmonics, the centring
adds no lag, and two periods also smooth the phase-delay reference's re-timing (on the suite's
stop-and-go walk one period left the hip's command at 3.7x PD's share above 25 Hz, two at
0.8x). The share starts at 0 (``ct`` itself) each episode.

The command is bent smoothly below the torque limit (:func:`soft_limit`, from 30 % of it): where
the feed-forward asks for more than the hip's limit (a fifth to two thirds of the steps on the
suite's conditions), a command clipped by the driver has corners that put 3-20x PD's share of
the torque above 25 Hz; bent, issue 16's HF rule (2x PD's) holds on 16 of the 17 completed
conditions, for -5 % to +26 % tracking error (``docs/controllers.md``).

Where the gait needs far more than the device has, the bend alone is not enough: a feed-forward
at four times the hip's limit, bent, is nearly a square wave, its corners where the need crosses
the limit (on the suite's 120 kg, 1.95 m wearer 4.1x PD's torque power above 25 Hz). So the
feed-forward is first scaled by ``g = min(1, FEASIBLE_PEAK L / p)``, ``p`` its own recent peak per
joint (the running maximum of ``|ff|``, decaying with a :data:`PEAK_TIME_S` time constant): a
need within :data:`FEASIBLE_PEAK` times the limit passes unchanged, a larger one is shrunk to
that peak, smoothly and slowly, before the bend (:meth:`WearerShareCT.step_feedforward`;
``feasible_peak=None`` turns it off).

The feedback is the paper's PD, unscaled; the share only scales a feed-forward that depends on the
reference, so the certified bound of the PD loop (:mod:`controllers.stability`) is the loop's while
the share is constant. The estimator closes a slow second loop (through the measured acceleration),
kept apart from the PD loop's time scale by its 1 s forgetting and the 1 Hz filter: argued by that
separation, not certified.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from controllers.computed_torque import ComputedTorque
from controllers.filters import ScaleSmoother
from exo_pin.conventions import CONTROL_RATE, IMU_RATE
from exo_pin.exceptions import ParameterError

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Forgetting time constant of the share's least squares [s] (about a stride).
SHARE_TIME_CONSTANT_S = 1.0
#: Cut-off of the share's low-pass [Hz].
SHARE_CUTOFF_HZ = 1.0
#: Control steps per leader sample: the averaging window of the desired acceleration.
LEADER_PERIOD_STEPS = int(round(CONTROL_RATE / IMU_RATE))
#: Half the averaging window of the desired acceleration: two leader periods, centred.
WINDOW_STEPS = LEADER_PERIOD_STEPS
#: Where the command's smooth limit starts bending, as a fraction of the torque limit.
SOFT_LIMIT_KNEE = 0.3
#: The feed-forward's recent peak is scaled to at most this many torque limits before the bend
#: (module docstring).
FEASIBLE_PEAK = 1.5
#: Decay time constant of the feed-forward's running peak [s] (a few strides).
PEAK_TIME_S = 3.0
#: Clip of the bias input of :meth:`WearerShareCT.estimator_inputs` [torque limits].
BIAS_INPUT_RANGE = 2.0
#: ``(low, high)`` of :meth:`WearerShareCT.estimator_inputs` (share hip, knee; bias hip, knee).
ESTIMATOR_INPUT_BOUNDS = (
    (0.0, 0.0, -BIAS_INPUT_RANGE, -BIAS_INPUT_RANGE),
    (1.0, 1.0, BIAS_INPUT_RANGE, BIAS_INPUT_RANGE),
)
#: ``ctw_cuffs``'s default :attr:`WearerShareCT.strap_compliance`.
STRAP_COMPLIANCE = 0.15


def check_strap_gain(name: str, value: Any) -> None:
    """Raise :class:`ParameterError` naming ``name`` unless ``value`` is a share of the straps'
    stretch to lead by, a finite number in [0, 1] (0: off; :meth:`WearerShareCT.strap_lead`)."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if not (number and np.isfinite(value) and 0.0 <= value <= 1.0):
        raise ParameterError(
            f"{name}={value!r} must be a share of the straps' stretch in [0, 1] (0: off)"
        )


#: Initial covariance of the least squares (a diffuse prior: the first strides decide).
PRIOR_COVARIANCE = 1.0e2


class WearerShareCT(ComputedTorque):
    """Computed torque with the wearer's share of the feed-forward estimated online (module
    docstring).

    Args:
        time_constant: Forgetting time constant of the least squares [s], > 0.
        cutoff_hz: Cut-off of the share's low-pass [Hz], > 0.
        soft_limit: Where the command starts to bend toward the torque limit, a fraction of it
            in (0, 1) (:func:`soft_limit`), or ``None``: the command as computed, clipped by the
            motor driver.
        strap_compliance: With a cuffed wearer, lead the PD's reference by this share of the
            strap stretch the person's motion needs (:meth:`strap_lead`), in [0, 1]; 0: off.
        feasible_peak: Scale the feed-forward so its recent peak is at most this many torque
            limits (module docstring), > 0; ``None``: off.
        nominal, kp, kd, model_error: As :class:`~controllers.computed_torque.ComputedTorque`
            (the estimator uses the same nominal model as the feed-forward).
        name: Label; default ``"ctw"`` or ``"ctw:<e>"``.

    Attributes:
        share: The filtered share (hip, knee) of the last call, in [0, 1].
        raw_share: The least squares' share before the bound and the filter.
    """

    def __init__(
        self,
        time_constant: float = SHARE_TIME_CONSTANT_S,
        cutoff_hz: float = SHARE_CUTOFF_HZ,
        soft_limit: float | None = SOFT_LIMIT_KNEE,
        strap_compliance: float = 0.0,
        feasible_peak: float | None = FEASIBLE_PEAK,
        nominal: Any = None,
        kp: tuple[float, float] | None = None,
        kd: tuple[float, float] | None = None,
        model_error: float = 0.0,
        name: str | None = None,
    ) -> None:
        for label, value in (("time_constant", time_constant), ("cutoff_hz", cutoff_hz)):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{label}={value!r} must be a number > 0")
            if not (np.isfinite(value) and value > 0.0):
                raise ParameterError(f"{label}={value!r} must be finite and > 0")
        if soft_limit is not None and not (
            isinstance(soft_limit, int | float)
            and not isinstance(soft_limit, bool)
            and 0.0 < soft_limit < 1.0
        ):
            raise ParameterError(
                f"soft_limit={soft_limit!r} must be a fraction of the torque limit in (0, 1), "
                "or None (the driver clips)"
            )
        self.soft_limit = None if soft_limit is None else float(soft_limit)
        check_strap_gain("strap_compliance", strap_compliance)
        self.strap_compliance = float(strap_compliance)
        if feasible_peak is not None and (
            isinstance(feasible_peak, bool)
            or not isinstance(feasible_peak, int | float)
            or not (np.isfinite(feasible_peak) and feasible_peak > 0.0)
        ):
            raise ParameterError(
                f"feasible_peak={feasible_peak!r} must be a number of torque limits > 0, or None"
            )
        self.feasible_peak = None if feasible_peak is None else float(feasible_peak)
        gains: dict[str, Any] = {}
        if kp is not None:
            gains["kp"] = kp
        if kd is not None:
            gains["kd"] = kd
        super().__init__(nominal=nominal, model_error=model_error, **gains)
        if name is None:
            name = "ctw" if self.model_error == 0.0 else f"ctw:{self.model_error:g}"
        self.name = name
        self.time_constant = float(time_constant)
        self.cutoff_hz = float(cutoff_hz)
        self.share = np.zeros(2)
        self.raw_share = np.zeros(2)

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        dt = float(env.config.control_dt)
        if self.time_constant <= dt:
            raise ParameterError(
                f"time_constant={self.time_constant!r} s must exceed the control period {dt} s"
            )
        self._dt = dt
        self._forget = 1.0 - dt / self.time_constant
        self._cov = np.stack([np.eye(2) * PRIOR_COVARIANCE for _ in range(2)])
        self._theta = np.zeros((2, 2))
        self._smoother = ScaleSmoother(self.cutoff_hz, dt)
        self._smoother.reset(np.zeros(2))
        self._limit = np.asarray(env.config.device.torque_limit, dtype=np.float64)
        self._last_u: np.ndarray | None = None
        self._last_ff = np.zeros(2)
        self._peak = np.zeros(2)
        self._peak_decay = float(np.exp(-dt / PEAK_TIME_S))
        self.share = np.zeros(2)
        self.raw_share = np.zeros(2)
        offsets = env.config.preview_offsets
        self._window = len(offsets) > 1 and int(offsets[1]) == LEADER_PERIOD_STEPS
        p = int(env.config.preview_points)
        v0 = 6 + 2 * p  # the observation's v_des block: (offset, joint) row-major
        self._v_now, self._v_next = slice(v0, v0 + 2), slice(v0 + 2, v0 + 4)
        self._past_v: list[np.ndarray] = []
        self._straps: tuple[Any, Any, Any, float] | None = None
        self._rnea_cmd = np.zeros(2)
        if self.strap_compliance > 0.0:
            cuffs = env.config.cuffs
            if cuffs is None:
                raise ParameterError(
                    f"{self.name}: strap_compliance={self.strap_compliance} needs a cuffed "
                    "wearer (--wearer cuffs): the straps' stiffness and positions"
                )
            from exo_pin.model.cuffed import CuffedLeg

            # the device's view: its identified leg split at its own link masses, the straps
            # where it fastens them, the axes aligned (the misalignment is not known)
            model = self._model
            assert model is not None
            leg = CuffedLeg(
                model.parameters, model.device, (0.0, 0.0), cuffs.thigh_cuff, cuffs.shank_cuff
            )
            human = leg.human.model
            self._straps = (leg, human, human.createData(), float(cuffs.stiffness))

    def wearer_torque(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """The wearer's torque the nominal model says the last step took [N m] (module
        docstring): ``RNEA(q, v, a) + D v + F tanh(v / s) - u``."""
        tau = np.asarray(pin.rnea(self._pin_model, self._pin_data, q, v, a))
        return tau + self.joint_friction(v) - u

    def _update(self, tau_w: np.ndarray) -> None:
        """One forgetting least-squares step per joint on ``(ff[k - 1], 1)``."""
        lam = self._forget
        for j in range(2):
            x = np.array([self._last_ff[j], 1.0])
            cov = self._cov[j]
            px = cov @ x
            gain = px / (lam + x @ px)
            self._theta[j] += gain * (tau_w[j] - x @ self._theta[j])
            self._cov[j] = (cov - np.outer(gain, px)) / lam
        self.raw_share = self._theta[:, 0].copy()

    def step_feedforward(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """One step's feed-forward [N m], ``(1 - s) RNEA(q_d, v_d, a_s) + D v_d + F tanh(v_d / s)``
        scaled to a feasible peak (:attr:`feasible_peak`, module docstring), after the estimator
        has taken the last step (the torque :meth:`command` last recorded); with
        :attr:`strap_compliance` on a cuffed wearer plus ``Kp dq``, the PD's reference led by
        :meth:`strap_lead` (the same torque as the PD on ``q_d + dq``).
        The base of a learned residual (``task.base="ctw"``) calls this, adds its own terms and
        reports the total with :meth:`command`."""
        if self._model is None:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        q = np.asarray(obs[0:2], dtype=np.float64)
        v = np.asarray(obs[2:4], dtype=np.float64)
        if self._last_u is not None:
            a = np.asarray(obs[4:6], dtype=np.float64)
            self._update(self.wearer_torque(q, v, a, self._last_u))
        self.share = self._smoother.step(np.clip(self.raw_share, 0.0, 1.0))
        q_des = np.asarray(info["q_des"], dtype=np.float64)
        v_des = np.asarray(info["v_des"], dtype=np.float64)
        a_des = np.asarray(info["a_des"], dtype=np.float64)
        # the regressor: the reference's own inverse dynamics (what the gait needs, the spline's
        # a_d); the command: the same with the averaged acceleration
        self._last_ff = np.asarray(
            pin.rnea(self._pin_model, self._pin_data, q_des, v_des, a_des)
        ).copy()
        rnea = self._last_ff
        if self._window:
            self._past_v.append(np.asarray(obs[self._v_now], dtype=np.float64))
            if len(self._past_v) > WINDOW_STEPS:
                v_next = np.asarray(obs[self._v_next], dtype=np.float64)
                a_des = (v_next - self._past_v.pop(0)) / (2 * WINDOW_STEPS * self._dt)
                rnea = np.asarray(pin.rnea(self._pin_model, self._pin_data, q_des, v_des, a_des))
        self._rnea_cmd, self._a_cmd = np.array(rnea), a_des
        ff = (1.0 - self.share) * rnea + self.joint_friction(v_des)
        if self.feasible_peak is not None:
            # the need's recent peak scaled to a feasible one before the bend (module docstring)
            self._peak = np.maximum(np.abs(ff), self._peak * self._peak_decay)
            ff = ff * np.minimum(
                1.0, self.feasible_peak * self._limit / np.maximum(self._peak, 1e-9)
            )
        if self._straps is not None:  # the PD's reference led by the straps' stretch
            ff = ff + self.kp * self.strap_lead(q_des, v_des)
        return ff

    def estimator_inputs(self) -> np.ndarray:
        """What the estimator knows of the wearer, for a learned residual over this base to read
        (``task.base="ctw_est"``): the share :attr:`share` (hip, knee, in [0, 1]) and the fit's
        bias ``c`` over the torque limit, clipped to [-2, 2] (hip, knee): the part of the
        wearer's torque the share does not explain, on average over the forgetting time."""
        bias = np.clip(self._theta[:, 1] / self._limit, -BIAS_INPUT_RANGE, BIAS_INPUT_RANGE)
        return np.concatenate([self.share, bias])

    def strap_lead(self, q_des: np.ndarray, v_des: np.ndarray) -> np.ndarray:
        """The exo's lead over the person [rad] that stretches the straps by what the person's
        motion needs, times :attr:`strap_compliance`.

        The straps must carry the torque of the person's segments that the wearer does not give,
        ``tau_s = RNEA_person(q_d, v_d, a) - s ff`` (the aligned split of the nominal leg; ``ff``
        and ``a`` this step's command's); with the exo ahead by ``dq`` they carry
        ``k J^T J dq`` (``J``: the cuff points' Jacobian at ``q_d``, ``k`` the straps'
        stiffness), so ``dq = (k J^T J)^-1 tau_s``. The gain below 1 leaves the damping, the
        misalignment and the model's error their margin."""
        assert self._straps is not None
        leg, human, data, k = self._straps
        tau_s = np.asarray(pin.rnea(human, data, q_des, v_des, self._a_cmd))
        tau_s = tau_s - self.share * self._rnea_cmd
        eps = 1e-6
        jac = np.empty((4, 2))
        base = leg.cuff_offsets(q_des, q_des).ravel()
        for j in range(2):
            dq = np.zeros(2)
            dq[j] = eps
            jac[:, j] = (base - leg.cuff_offsets(q_des + dq, q_des).ravel()) / eps
        return self.strap_compliance * np.linalg.solve(k * jac.T @ jac, tau_s)

    def command(self, tau: np.ndarray) -> np.ndarray:
        """The step's whole command [N m] as sent: bent below the torque limit
        (:func:`soft_limit`, unless :attr:`soft_limit` is ``None``) and recorded, saturated at
        the limit as the driver does, as the device torque the next step's estimate subtracts.
        A learned residual over this base (``task.base="ctw"``) sends its total through here,
        so the driver never clips it either."""
        if self.soft_limit is not None:
            tau = soft_limit(tau, self._limit, self.soft_limit)
        self._last_u = np.clip(np.asarray(tau, dtype=np.float64), -self._limit, self._limit)
        return tau

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        obs = self._check_obs(obs)
        ff = self.step_feedforward(obs, info)  # with cuffs, the strap lead's Kp dq in it
        q_des = np.asarray(info["q_des"], dtype=np.float64)
        v_des = np.asarray(info["v_des"], dtype=np.float64)
        return self.command(ff + self.kp * (q_des - obs[0:2]) + self.kd * (v_des - obs[2:4]))


def soft_limit(tau: np.ndarray, limit: np.ndarray, knee: float) -> np.ndarray:
    """``tau`` [N m] bent smoothly below ``limit`` [N m]: unchanged up to ``a = knee limit``,
    then ``a + (limit - a) tanh((|tau| - a) / (limit - a))`` with the sign of ``tau``.

    Continuous with two derivatives at ``a`` (``tanh'(0) = 1``, ``tanh''(0) = 0``) and below the
    limit everywhere, so the driver never clips: a clipped command has a corner each time it
    meets the limit, which puts torque power above 25 Hz. The cost: the torque between ``a``
    and the limit is lower than asked (at ``|tau| = limit``, ``a + (limit - a) tanh(1)``:
    0.83x the limit at ``knee`` 0.3)."""
    a = knee * limit
    x = np.abs(tau)
    return np.sign(tau) * np.where(x <= a, x, a + (limit - a) * np.tanh((x - a) / (limit - a)))
