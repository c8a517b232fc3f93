"""Exciting trajectories for identification, and running them on a simulated subject.

A joint trajectory is a finite Fourier series per joint (Swevers et al., 1997), periodic with base
frequency ``f`` [Hz] and ``K`` harmonics, ``w = 2 pi f``::

    q_i(t) = c_i + sum_k  a_ik / (w k) sin(w k t) - b_ik / (w k) cos(w k t)
    v_i(t) =       sum_k  a_ik cos(w k t) + b_ik sin(w k t)

The first harmonic's coefficients are tied to the others (``a_i1 = -sum_k a_ik``,
``b_i1 = -sum_k k b_ik``) so that every period starts and ends at rest (zero velocity and
acceleration): the device can start it from standstill. :func:`design_excitation` optimises the
free coefficients (SLSQP) for the condition number of the stacked identification regressor, subject
to the range of motion (with a margin), the velocity limit and the torque limit (torques of a
nominal model, with a margin for its error and the feedback).

:func:`simulate_excitation` runs a trajectory on a simulated subject the way the real device would:
physics at 2 kHz (RK4, 4 substeps per control step), a computed-torque tracking controller on a
*nominal* model at 500 Hz, saturated at the device torque limit, and a log of what the device
records: quantised, noisy encoder angles and noisy joint torques (a
:class:`~exo_pin.sysid.device_log.DeviceLog`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from exo_pin.conventions import CONTROL_RATE
from exo_pin.exceptions import IdentificationError, ParameterError
from exo_pin.model.integrate import rk4_step
from exo_pin.model.leg import ExoLegModel
from exo_pin.sysid.base_parameters import JointFriction, Regressor, parameter_scale
from exo_pin.sysid.device_log import DeviceLog, SensorNoise

#: Sharpness of the soft minimum that aggregates each limit's margins over the samples (the soft
#: minimum lies at most log(n_points) / KS_RHO, ~2 % of the limit, below the true one).
KS_RHO = 200.0
#: Control (logging) rate [Hz] and physics substeps per control step (2 kHz physics).
PHYSICS_SUBSTEPS = 4


def _frozen(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ParameterError(f"{name} has shape {arr.shape}; expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}={arr.tolist()} contains non-finite values")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic joint trajectory, one finite Fourier series per joint (hip, knee).

    Attributes:
        base_frequency: Base frequency ``f`` [Hz]; the period is ``1 / f``.
        offset: Constant term ``c`` of each joint (2,) [rad].
        sin_coeffs: ``a_ik`` (2, K) [rad/s], multiplying ``sin(w k t) / (w k)`` in the angle.
        cos_coeffs: ``b_ik`` (2, K) [rad/s], multiplying ``-cos(w k t) / (w k)`` in the angle.
    """

    base_frequency: float
    offset: np.ndarray
    sin_coeffs: np.ndarray
    cos_coeffs: np.ndarray

    def __post_init__(self) -> None:
        f = self.base_frequency
        if isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 < f < math.inf:
            raise ParameterError(f"base_frequency={f!r} must be a finite number > 0 [Hz]")
        object.__setattr__(self, "base_frequency", float(f))
        object.__setattr__(self, "offset", _frozen(self.offset, (2,), "offset"))
        a = np.asarray(self.sin_coeffs, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != 2 or a.shape[1] < 1:
            raise ParameterError(f"sin_coeffs has shape {a.shape}; expected (2, K) with K >= 1")
        object.__setattr__(self, "sin_coeffs", _frozen(a, a.shape, "sin_coeffs"))
        object.__setattr__(self, "cos_coeffs", _frozen(self.cos_coeffs, a.shape, "cos_coeffs"))

    @property
    def harmonics(self) -> int:
        """Number of harmonics ``K``."""
        return int(self.sin_coeffs.shape[1])

    @property
    def period(self) -> float:
        """Period ``1 / f`` [s]."""
        return 1.0 / self.base_frequency

    @classmethod
    def from_free(
        cls, base_frequency: float, free: np.ndarray, harmonics: int
    ) -> FourierTrajectory:
        """Build a rest-to-rest trajectory from its free parameters.

        Args:
            base_frequency: Base frequency [Hz].
            free: ``[c (2), a_i2..a_iK (2 x (K-1)), b_i2..b_iK (2 x (K-1))]``, row-major per joint.
            harmonics: ``K >= 2``.
        """
        if harmonics < 2:
            raise ParameterError(f"harmonics={harmonics!r} must be >= 2 for a rest-to-rest design")
        n = harmonics - 1
        free = np.asarray(free, dtype=np.float64)
        if free.shape != (2 + 4 * n,):
            raise ParameterError(f"free has shape {free.shape}; expected ({2 + 4 * n},)")
        a_free = free[2 : 2 + 2 * n].reshape(2, n)
        b_free = free[2 + 2 * n :].reshape(2, n)
        k = np.arange(2, harmonics + 1)
        a = np.hstack([-a_free.sum(axis=1, keepdims=True), a_free])
        b = np.hstack([-(b_free * k).sum(axis=1, keepdims=True), b_free])
        return cls(base_frequency, free[:2], a, b)

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angles [rad], velocities [rad/s], accelerations [rad/s^2], each (N, 2), at times [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        w = 2.0 * math.pi * self.base_frequency
        wk = w * np.arange(1, self.harmonics + 1)
        phase = np.outer(t, wk)  # (N, K)
        s, c = np.sin(phase), np.cos(phase)
        a, b = self.sin_coeffs, self.cos_coeffs
        q = self.offset + s @ (a / wk).T - c @ (b / wk).T
        v = c @ a.T + s @ b.T
        acc = -s @ (a * wk).T + c @ (b * wk).T
        return q, v, acc


@dataclass(frozen=True)
class ExcitationDesign:
    """An optimised exciting trajectory and how it sits within the device's limits.

    Attributes:
        trajectory: The trajectory.
        condition_number: Condition number of the stacked base regressor over one period [-].
        peak_velocity: Largest ``|v|`` of each joint [rad/s].
        peak_torque: Largest ``|tau|`` of the nominal model on the trajectory, each joint [N m].
        angle_range: ``(min, max)`` angle of each joint, shape (2, 2) [rad].
        success: Whether the optimiser reported convergence with every constraint met.
    """

    trajectory: FourierTrajectory
    condition_number: float
    peak_velocity: np.ndarray
    peak_torque: np.ndarray
    angle_range: np.ndarray
    success: bool


def _nominal_torque(model: ExoLegModel, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.array([pin.rnea(model.model, model.data, *x) for x in zip(q, v, a, strict=True)])


def design_excitation(
    nominal: ExoLegModel,
    *,
    base_frequency: float = 0.2,
    harmonics: int = 5,
    seed: int = 0,
    rom_margin: float = math.radians(5.0),
    velocity_fraction: float = 0.8,
    torque_fraction: float = 0.7,
    n_points: int = 80,
    maxiter: int = 60,
    starts: int = 2,
    amplitude_weight: float = 0.5,
) -> ExcitationDesign:
    """Optimise a rest-to-rest Fourier trajectory for the identification's condition number.

    The regressor ``W`` (base parameters and friction,
    :class:`~exo_pin.sysid.base_parameters.Regressor`)
    is stacked over ``n_points`` samples of one period, its columns scaled by the nominal
    parameters' sizes (:func:`~exo_pin.sysid.base_parameters.parameter_scale`), and SLSQP minimises
    ``log cond(W) - w log sigma_min(W)``: the condition number (the relative precision of the
    parameters) plus a little of the smallest singular value (the information in the worst
    direction), since the condition number alone is nearly blind to the motion's amplitude and is
    happy with tiny, noise-dominated motions. The limits are imposed on a soft minimum of the
    margins over the samples, then checked on 1000 samples per period; a design that oversteps
    them between samples is scaled towards its static posture until it fits.

    Args:
        nominal: Model of the device and a nominal subject: its limits bound the trajectory and its
            RNEA torques are held within ``torque_fraction`` of the torque limit.
        base_frequency: Base frequency [Hz] (0.1-0.2 Hz is typical).
        harmonics: Number of harmonics ``K >= 2``.
        seed: Seed of the random initial coefficients.
        rom_margin: Margin kept from each end of the range of motion [rad].
        velocity_fraction: Fraction of the velocity limit the trajectory may use, in (0, 1].
        torque_fraction: Fraction of the torque limit the nominal torques may use, in (0, 1].
        n_points: Samples per period at which cost and constraints are evaluated.
        maxiter: SLSQP iterations per start.
        starts: Random starts; the best design over them is returned.
        amplitude_weight: Weight ``w`` of the smallest singular value in the cost (see below).

    Returns:
        The best design over the starts; it meets the limits on 1000 samples per period. Its
        ``success`` is False if SLSQP did not converge for it.

    Raises:
        ParameterError: an argument is out of range, or no trajectory meeting the limits was found.
    """
    for name, value in (
        ("velocity_fraction", velocity_fraction),
        ("torque_fraction", torque_fraction),
    ):
        if not 0.0 < value <= 1.0:
            raise ParameterError(f"{name}={value!r} must be in (0, 1]")
    if n_points < 20:
        raise ParameterError(f"n_points={n_points!r} must be >= 20")
    if starts < 1 or maxiter < 1:
        raise ParameterError(f"starts={starts!r} and maxiter={maxiter!r} must be >= 1")
    if not 0.0 <= amplitude_weight < math.inf:
        raise ParameterError(f"amplitude_weight={amplitude_weight!r} must be a finite number >= 0")
    lim = nominal.limits
    lo, hi = lim.lower + rom_margin, lim.upper - rom_margin
    if np.any(lo >= hi):
        raise ParameterError(
            f"rom_margin={rom_margin!r} rad leaves no range of motion: "
            f"{lim.lower.tolist()} .. {lim.upper.tolist()} rad"
        )
    vmax = velocity_fraction * lim.velocity
    tmax = torque_fraction * lim.effort
    t = np.arange(n_points) / (n_points * base_frequency)
    regressor = Regressor(nominal, coulomb_smoothing=0.1)
    scale = parameter_scale(nominal.parameters)
    n = harmonics - 1

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return FourierTrajectory.from_free(base_frequency, x, harmonics).evaluate(t)

    def cost(x: np.ndarray) -> float:
        q, v, a = unpack(x)
        singular = np.linalg.svd(regressor(q, v, a) * scale, compute_uv=False)
        return float(np.log(singular[0] / singular[-1]) - amplitude_weight * np.log(singular[-1]))

    def margins(x: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Margins to every limit at every sample, relative to the limit, shape (N, 8)."""
        q, v, a = FourierTrajectory.from_free(base_frequency, x, harmonics).evaluate(times)
        tau = _nominal_torque(nominal, q, v, a)
        span = hi - lo
        return np.hstack(
            [(q - lo) / span, (hi - q) / span, 1.0 - np.abs(v) / vmax, 1.0 - np.abs(tau) / tmax]
        )

    def constraints(x: np.ndarray, times: np.ndarray = t) -> np.ndarray:
        return margins(x, times).ravel()

    def smooth_constraints(x: np.ndarray) -> np.ndarray:
        # Kreisselmeier-Steinhauser soft minimum of each limit's margins over the samples: smooth,
        # never above the true minimum, and 8 constraints instead of 8 N for SLSQP's QP.
        m = margins(x, t)
        low = m.min(axis=0)
        return low - np.log(np.exp(-KS_RHO * (m - low)).sum(axis=0)) / KS_RHO

    rng = np.random.default_rng(seed)
    # Start small, at ~ a twentieth of the velocity limit, around the posture of the (margin-)
    # range of motion that best trades gravity torque against distance from the range's centre.
    axes = [np.linspace(lo[j], hi[j], 11)[1:-1] for j in (0, 1)]  # interior postures
    grid = np.stack(np.meshgrid(*axes), -1).reshape(-1, 2)
    gravity = np.array([nominal.gravity(g) for g in grid])
    centre = np.abs(2.0 * (grid - 0.5 * (lo + hi)) / (hi - lo))
    posture = grid[np.argmin(np.max(np.abs(gravity) / tmax, axis=1) + 0.5 * np.max(centre, axis=1))]
    if np.min(constraints(np.concatenate([posture, np.zeros(4 * n)]))) < 0.0:
        raise ParameterError(
            f"no posture within the limits was found: the nominal model's gravity torque "
            f"{nominal.gravity(posture).round(2).tolist()} N m at q={posture.round(3).tolist()} "
            f"rad exceeds torque_fraction={torque_fraction} of the torque limit "
            f"{lim.effort.tolist()} N m"
        )
    # The limits are imposed at n_points samples; between them the trajectory may overshoot a
    # little, so feasibility is checked on 1000 samples of the period.
    dense = np.linspace(0.0, 1.0 / base_frequency, 1000, endpoint=False)

    def shrink_to_fit(x: np.ndarray, times: np.ndarray) -> np.ndarray | None:
        """Scale the motion towards its static posture until it meets the limits (or None)."""

        def scaled(factor: float) -> np.ndarray:
            return np.concatenate([x[:2], factor * x[2:]])

        if np.min(constraints(x, times)) >= 0.0:
            return x
        if np.min(constraints(scaled(0.0), times)) < 0.0:
            return None
        low, high = 0.0, 1.0  # feasible, infeasible
        for _ in range(12):
            mid = 0.5 * (low + high)
            low, high = (
                (mid, high) if np.min(constraints(scaled(mid), times)) >= 0.0 else (low, mid)
            )
        return scaled(low)

    spread = 0.05 * np.repeat(lim.velocity, n)
    best: tuple[float, np.ndarray, bool] | None = None
    for _ in range(starts):
        start = np.concatenate([posture, rng.normal(0.0, 1.0, 4 * n) * np.tile(spread, 2)])
        x0 = shrink_to_fit(start, t)
        if x0 is None:  # cannot happen: the static posture meets the limits (checked above)
            raise ParameterError(f"the start posture {posture.tolist()} rad violates the limits")
        result = minimize(
            cost,
            x0,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": smooth_constraints}],
            options={"maxiter": maxiter, "ftol": 1e-4},
        )
        fitted = shrink_to_fit(result.x, dense)
        x = fitted if fitted is not None else shrink_to_fit(x0, dense)
        if x is None:
            continue
        value = cost(x)
        if best is None or value < best[0]:
            best = (value, x, bool(result.success) and fitted is not None)
    if best is None:
        raise ParameterError(f"no start of the design met the limits (seed={seed})")
    _, x, success = best
    trajectory = FourierTrajectory.from_free(base_frequency, x, harmonics)
    q, v, a = trajectory.evaluate(dense)
    tau = _nominal_torque(nominal, q, v, a)
    return ExcitationDesign(
        trajectory=trajectory,
        condition_number=float(np.linalg.cond(regressor(*unpack(x)) * scale)),
        peak_velocity=np.abs(v).max(axis=0),
        peak_torque=np.abs(tau).max(axis=0),
        angle_range=np.stack([q.min(axis=0), q.max(axis=0)], axis=1),
        success=success,
    )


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
