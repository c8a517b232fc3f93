"""Running an exciting trajectory on a simulated subject, as the real device would.

:func:`simulate_excitation`: physics at 2 kHz (RK4, 4 substeps per control step), a
computed-torque tracking controller on a *nominal* model at 500 Hz, saturated at the device torque
limit, and a log of what the device records: quantised, noisy encoder angles and noisy joint
torques (a :class:`~exo_pin.sysid.device_log.DeviceLog`). Tests and benchmarks identify from it
and compare with the truth it keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from exo_pin.conventions import CONTROL_RATE, PHYSICS_SUBSTEPS
from exo_pin.exceptions import IdentificationError, ParameterError
from exo_pin.model.integrate import rk4_step
from exo_pin.model.leg import ExoLegModel
from exo_pin.sysid.base_parameters import JointFriction
from exo_pin.sysid.device_log import DeviceLog, SensorNoise
from exo_pin.sysid.fourier import FourierTrajectory


@dataclass(frozen=True)
class SimulatedExcitation:
    """A simulated run: the device's log and the truth it was made from (for tests and benchmarks).

    Attributes:
        log: What the device logged (quantised noisy angles, noisy torques).
        q: True angles at the log's samples (N, 2) [rad].
        v: True velocities (N, 2) [rad/s].
        a: True accelerations, from ABA with the applied torque and friction (N, 2) [rad/s^2].
        tau: Torque applied at the joints, after saturation (N, 2) [N m].
        q_des: Desired angles (N, 2) [rad].
        saturated: Fraction of control steps where a joint hit the torque limit [-].
    """

    log: DeviceLog
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    q_des: np.ndarray
    saturated: float

    @property
    def tracking_rmse(self) -> np.ndarray:
        """RMS of ``q_des - q`` per joint [rad]."""
        return np.sqrt(np.mean((self.q_des - self.q) ** 2, axis=0))


def simulate_excitation(
    trajectory: FourierTrajectory,
    subject: ExoLegModel,
    *,
    nominal: ExoLegModel | None = None,
    friction: JointFriction | None = None,
    duration: float | None = None,
    noise: SensorNoise | None = None,
    seed: int = 0,
    bandwidth: float = 3.0,
    velocity_filter: float = 30.0,
) -> SimulatedExcitation:
    """Run ``trajectory`` on a simulated subject and return what the device would log.

    Physics: RK4 at ``CONTROL_RATE * PHYSICS_SUBSTEPS`` = 2 kHz on the subject's ABA, joint
    friction ``friction`` (evaluated at the start of each physics step) opposing the motion.
    Control at 500 Hz, zero-order hold: computed torque on the *nominal* model,
    ``M(q)(a_d + Kp e + Kd de) + h(q, v)`` with ``Kp = (2 pi bandwidth)^2``,
    ``Kd = 4 pi bandwidth``, on the encoder angle and a finite-difference velocity low-passed at
    ``velocity_filter`` Hz, saturated at the device torque limit. The leg starts at rest at
    ``q_des(0)``.

    Args:
        trajectory: Desired trajectory.
        subject: The true leg (its parameters are what identification should recover).
        nominal: Model used by the controller; default ``subject`` (perfect model).
        friction: The subject's joint friction; default the URDF's damping, no Coulomb friction.
        duration: Length of the run [s]; default two periods of the trajectory.
        noise: Sensor model; default ``SensorNoise()``.
        seed: Seed of the sensor noise.
        bandwidth: Closed-loop bandwidth of the tracking controller [Hz].
        velocity_filter: Cut-off of the velocity estimate's first-order low-pass [Hz].

    Returns:
        The log and the truth.

    Raises:
        IdentificationError: the leg leaves the range of motion (the trajectory is unsafe).
    """
    nominal = nominal if nominal is not None else subject
    friction = friction if friction is not None else JointFriction(subject.device.damping)
    noise = noise if noise is not None else SensorNoise()
    duration = 2.0 * trajectory.period if duration is None else float(duration)
    if not 0.0 < duration < math.inf:
        raise ParameterError(f"duration={duration!r} must be a finite number > 0 [s]")
    rng = np.random.default_rng(seed)
    dt, n = 1.0 / CONTROL_RATE, int(round(duration * CONTROL_RATE))
    h = dt / PHYSICS_SUBSTEPS
    time = np.arange(n) * dt
    q_des, v_des, a_des = trajectory.evaluate(time)
    kp, kd = (2.0 * math.pi * bandwidth) ** 2, 4.0 * math.pi * bandwidth
    alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_filter * dt)
    limit, tau_max = subject.limits, subject.limits.effort
    model, data, nom_model, nom_data = subject.model, subject.data, nominal.model, nominal.data
    q, v = q_des[0].copy(), np.zeros(2)
    out = {key: np.empty((n, 2)) for key in ("q", "v", "a", "tau", "q_meas", "tau_meas")}
    q_prev = noise.encoder(q, rng)
    v_hat = np.zeros(2)
    saturated = 0
    for k in range(n):
        q_meas = noise.encoder(q, rng)
        if k:
            v_hat += alpha * ((q_meas - q_prev) / dt - v_hat)
        q_prev = q_meas
        command = a_des[k] + kp * (q_des[k] - q_meas) + kd * (v_des[k] - v_hat)
        M = pin.crba(nom_model, nom_data, q_meas)
        M = np.triu(M) + np.triu(M, 1).T
        tau = M @ command + pin.nonLinearEffects(nom_model, nom_data, q_meas, v_hat)
        if np.any(np.abs(tau) > tau_max):
            saturated += 1
            tau = np.clip(tau, -tau_max, tau_max)  # the drive saturates: this is the physics
        out["q"][k], out["v"][k], out["tau"][k], out["q_meas"][k] = q, v, tau, q_meas
        out["a"][k] = pin.aba(model, data, q, v, tau - friction.torque(v))
        out["tau_meas"][k] = tau + rng.normal(0.0, noise.torque_std, 2)
        for _ in range(PHYSICS_SUBSTEPS):
            q, v = rk4_step(model, data, q, v, tau - friction.torque(v), h)
        if np.any(q < limit.lower) or np.any(q > limit.upper):
            raise IdentificationError(
                f"the simulated leg left the range of motion at t={(k + 1) * dt:.3f} s: "
                f"q={q.tolist()} rad, range {limit.lower.tolist()} .. {limit.upper.tolist()} rad; "
                "the trajectory is unsafe for this subject (widen the margins of the design)"
            )
    log = DeviceLog(
        time,
        out["q_meas"],
        out["tau_meas"],
        source=f"simulated run of {subject.source}, noise seed {seed}",
    )
    return SimulatedExcitation(
        log, out["q"], out["v"], out["a"], out["tau"], q_des, saturated / max(n, 1)
    )
