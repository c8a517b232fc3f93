"""Exciting trajectories for identification: optimised for the regressor's condition number.

The trajectories are rest-to-rest finite Fourier series per joint
(:class:`~exo_pin.sysid.fourier.FourierTrajectory`). :func:`design_excitation` optimises the
free coefficients (SLSQP) for the condition number of the stacked identification regressor, subject
to the range of motion (with a margin), the velocity limit and the torque limit (torques of a
nominal model, with a margin for its error and the feedback).
:func:`~exo_pin.sysid.simulate.simulate_excitation` runs a design on a simulated subject.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import ExoLegModel
from exo_pin.sysid.base_parameters import Regressor, parameter_scale
from exo_pin.sysid.fourier import FourierTrajectory

#: Sharpness of the soft minimum that aggregates each limit's margins over the samples (the soft
#: minimum lies at most log(n_points) / KS_RHO, ~2 % of the limit, below the true one).
KS_RHO = 200.0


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


def _check_design_arguments(
    velocity_fraction: float,
    torque_fraction: float,
    n_points: int,
    maxiter: int,
    starts: int,
    amplitude_weight: float,
) -> None:
    """Raise :class:`ParameterError` for an argument of :func:`design_excitation` out of range."""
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


def _scaled(x: np.ndarray, factor: float) -> np.ndarray:
    """Free parameters ``x`` with the motion (all but the offsets ``c``) scaled by ``factor``."""
    return np.concatenate([x[:2], factor * x[2:]])


@dataclass(frozen=True)
class _DesignProblem:
    """The optimisation of :func:`design_excitation` over the free parameters ``x``.

    ``x`` is :meth:`FourierTrajectory.from_free`'s vector ``[c, a_i2..a_iK, b_i2..b_iK]``.

    Attributes:
        nominal: Model whose RNEA torques and limits bound the trajectory.
        base_frequency: Base frequency [Hz].
        harmonics: Number of harmonics ``K``.
        amplitude_weight: Weight of ``log sigma_min`` in the cost.
        lower: Lowest angle allowed, the range of motion less the margin (2,) [rad].
        upper: Highest angle allowed (2,) [rad].
        max_velocity: Velocity bound (2,) [rad/s].
        max_torque: Bound on the nominal torques (2,) [N m].
        samples: Times of one period at which cost and constraints are evaluated (n_points,) [s].
        regressor: The identification regressor on the nominal model.
        scale: Column scale of the regressor (the nominal parameters' sizes).
    """

    nominal: ExoLegModel
    base_frequency: float
    harmonics: int
    amplitude_weight: float
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_torque: np.ndarray
    samples: np.ndarray
    regressor: Regressor
    scale: np.ndarray

    def trajectory(self, x: np.ndarray) -> FourierTrajectory:
        """The trajectory of free parameters ``x``."""
        return FourierTrajectory.from_free(self.base_frequency, x, self.harmonics)

    def condition_number(self, x: np.ndarray) -> float:
        """Condition number of the scaled regressor stacked over :attr:`samples` [-]."""
        q, v, a = self.trajectory(x).evaluate(self.samples)
        return float(np.linalg.cond(self.regressor(q, v, a) * self.scale))

    def cost(self, x: np.ndarray) -> float:
        """``log cond(W) - w log sigma_min(W)`` of the scaled regressor over :attr:`samples`."""
        q, v, a = self.trajectory(x).evaluate(self.samples)
        singular = np.linalg.svd(self.regressor(q, v, a) * self.scale, compute_uv=False)
        weight = self.amplitude_weight
        return float(np.log(singular[0] / singular[-1]) - weight * np.log(singular[-1]))

    def margins(self, x: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Margins to every limit at every sample, relative to the limit, shape (N, 8)."""
        q, v, a = self.trajectory(x).evaluate(times)
        tau = _nominal_torque(self.nominal, q, v, a)
        lo, hi = self.lower, self.upper
        span = hi - lo
        return np.hstack(
            [
                (q - lo) / span,
                (hi - q) / span,
                1.0 - np.abs(v) / self.max_velocity,
                1.0 - np.abs(tau) / self.max_torque,
            ]
        )

    def feasible(self, x: np.ndarray, times: np.ndarray) -> bool:
        """Whether ``x`` meets every limit at ``times``."""
        return bool(np.min(self.margins(x, times).ravel()) >= 0.0)

    def smooth_constraints(self, x: np.ndarray) -> np.ndarray:
        """Kreisselmeier-Steinhauser soft minimum of each limit's margins over the samples (8,).

        Smooth, never above the true minimum, and 8 constraints instead of 8 N for SLSQP's QP.
        """
        m = self.margins(x, self.samples)
        low = m.min(axis=0)
        return low - np.log(np.exp(-KS_RHO * (m - low)).sum(axis=0)) / KS_RHO

    def shrink_to_fit(self, x: np.ndarray, times: np.ndarray) -> np.ndarray | None:
        """Scale the motion towards its static posture until it meets the limits (or None)."""
        if self.feasible(x, times):
            return x
        if not self.feasible(_scaled(x, 0.0), times):
            return None
        low, high = 0.0, 1.0  # feasible, infeasible
        for _ in range(12):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if self.feasible(_scaled(x, mid), times) else (low, mid)
        return _scaled(x, low)


def _start_posture(problem: _DesignProblem, torque_fraction: float) -> np.ndarray:
    """The posture (2,) [rad] the design starts around, checked to meet the limits at rest.

    Among the interior postures of a grid over the (margin-) range of motion, the one that best
    trades gravity torque against distance from the range's centre.
    """
    lo, hi, nominal = problem.lower, problem.upper, problem.nominal
    axes = [np.linspace(lo[j], hi[j], 11)[1:-1] for j in (0, 1)]  # interior postures
    grid = np.stack(np.meshgrid(*axes), -1).reshape(-1, 2)
    gravity = np.array([nominal.gravity(g) for g in grid])
    centre = np.abs(2.0 * (grid - 0.5 * (lo + hi)) / (hi - lo))
    load = np.max(np.abs(gravity) / problem.max_torque, axis=1)
    posture = grid[np.argmin(load + 0.5 * np.max(centre, axis=1))]
    at_rest = np.concatenate([posture, np.zeros(4 * (problem.harmonics - 1))])
    if not problem.feasible(at_rest, problem.samples):
        raise ParameterError(
            f"no posture within the limits was found: the nominal model's gravity torque "
            f"{nominal.gravity(posture).round(2).tolist()} N m at q={posture.round(3).tolist()} "
            f"rad exceeds torque_fraction={torque_fraction} of the torque limit "
            f"{nominal.limits.effort.tolist()} N m"
        )
    return posture


def _optimise(
    problem: _DesignProblem, x0: np.ndarray, dense: np.ndarray, maxiter: int
) -> tuple[np.ndarray | None, bool]:
    """SLSQP from ``x0``, then shrunk to meet the limits on ``dense`` times.

    Returns:
        The design (the optimum, else ``x0`` shrunk; None if neither fits) and whether SLSQP
        converged and its optimum fitted.
    """
    result = minimize(
        problem.cost,
        x0,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": problem.smooth_constraints}],
        options={"maxiter": maxiter, "ftol": 1e-4},
    )
    fitted = problem.shrink_to_fit(result.x, dense)
    x = fitted if fitted is not None else problem.shrink_to_fit(x0, dense)
    return x, bool(result.success) and fitted is not None


def _describe(
    problem: _DesignProblem, x: np.ndarray, dense: np.ndarray, success: bool
) -> ExcitationDesign:
    """The design of free parameters ``x``, its peaks and range measured on ``dense`` times."""
    trajectory = problem.trajectory(x)
    q, v, a = trajectory.evaluate(dense)
    tau = _nominal_torque(problem.nominal, q, v, a)
    return ExcitationDesign(
        trajectory=trajectory,
        condition_number=problem.condition_number(x),
        peak_velocity=np.abs(v).max(axis=0),
        peak_torque=np.abs(tau).max(axis=0),
        angle_range=np.stack([q.min(axis=0), q.max(axis=0)], axis=1),
        success=success,
    )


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
    _check_design_arguments(
        velocity_fraction, torque_fraction, n_points, maxiter, starts, amplitude_weight
    )
    lim = nominal.limits
    lo, hi = lim.lower + rom_margin, lim.upper - rom_margin
    if np.any(lo >= hi):
        raise ParameterError(
            f"rom_margin={rom_margin!r} rad leaves no range of motion: "
            f"{lim.lower.tolist()} .. {lim.upper.tolist()} rad"
        )
    problem = _DesignProblem(
        nominal=nominal,
        base_frequency=base_frequency,
        harmonics=harmonics,
        amplitude_weight=amplitude_weight,
        lower=lo,
        upper=hi,
        max_velocity=velocity_fraction * lim.velocity,
        max_torque=torque_fraction * lim.effort,
        samples=np.arange(n_points) / (n_points * base_frequency),
        regressor=Regressor(nominal, coulomb_smoothing=0.1),
        scale=parameter_scale(nominal.parameters),
    )
    rng = np.random.default_rng(seed)
    posture = _start_posture(problem, torque_fraction)
    # The limits are imposed at n_points samples; between them the trajectory may overshoot a
    # little, so feasibility is checked on 1000 samples of the period.
    dense = np.linspace(0.0, 1.0 / base_frequency, 1000, endpoint=False)
    # Start small, at ~ a twentieth of the velocity limit, around the start posture.
    n = harmonics - 1
    spread = 0.05 * np.repeat(lim.velocity, n)
    best: tuple[float, np.ndarray, bool] | None = None
    for _ in range(starts):
        start = np.concatenate([posture, rng.normal(0.0, 1.0, 4 * n) * np.tile(spread, 2)])
        x0 = problem.shrink_to_fit(start, problem.samples)
        if x0 is None:  # cannot happen: the static posture meets the limits (checked above)
            raise ParameterError(f"the start posture {posture.tolist()} rad violates the limits")
        x, success = _optimise(problem, x0, dense, maxiter)
        if x is None:
            continue
        value = problem.cost(x)
        if best is None or value < best[0]:
            best = (value, x, success)
    if best is None:
        raise ParameterError(f"no start of the design met the limits (seed={seed})")
    _, x, success = best
    return _describe(problem, x, dense, success)
