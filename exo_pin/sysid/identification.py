"""Identify a subject's leg from a device log: filtering, least squares, physical consistency.

Data. States are estimated from the encoder angles by :mod:`exo_pin.sysid.filtering`.

Fit. Weighted least squares of the base parameters and friction of
:mod:`exo_pin.sysid.base_parameters` (rows weighted by each joint's residual level from a first
ordinary fit). Before it, each joint must move enough, and the weighted regressor with its
columns scaled by the parameters' typical sizes must be well conditioned; otherwise
:class:`~exo_pin.IdentificationError` names what is missing.

Physical consistency. The estimate is mapped to a valid leg by
:func:`~exo_pin.sysid.base_parameters.split_masses` (as ``leg_from_base``). If no mass split is
valid, or a friction coefficient is negative, a constrained nonlinear least-squares fit over the
physical parameters is run instead (bounded so that every iterate is a valid leg), and an
:class:`~exo_pin.IdentificationError` is raised if the best valid leg explains the data clearly
worse than the unconstrained fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import IdentificationError
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.model.parameters import DeviceParameters, LegParameters
from exo_pin.model.urdf_gen import generate_urdf
from exo_pin.sysid.base_parameters import (
    AXIAL_NAMES,
    FRICTION_NAMES,
    LATERAL_NAMES,
    JointFriction,
    Regressor,
    base_parameter_names,
    base_parameters,
    constrained_leg_fit,
    parameter_scale,
    split_masses,
)
from exo_pin.sysid.checks import check_torques
from exo_pin.sysid.device_log import DeviceLog
from exo_pin.sysid.filtering import (
    FilterSettings,
    States,
    check_excitation,
    check_length,
    estimate_states,
    lowpass,
)

#: Largest condition number accepted for the weighted regressor with its columns scaled by
#: :func:`parameter_scale` (the designed trajectories give 20-60).
MAX_CONDITION = 100.0
#: A constrained (physical) fit may have at most this relative excess of residual RMS.
MAX_CONSTRAINED_EXCESS = 0.25


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found.

    Attributes:
        names: Fitted parameters: base parameters then friction (``FRICTION_NAMES``).
        estimate: Unconstrained weighted least-squares estimate of ``names`` [SI].
        std_error: Its standard errors [SI].
        condition_number: Condition number of the weighted regressor, columns scaled by
            :func:`~exo_pin.sysid.base_parameters.parameter_scale` [-].
        leg: The identified leg (valid ``LegParameters``; the mass split is a choice, see
            :func:`leg_from_base`).
        friction: The identified joint friction.
        constrained: Whether the unconstrained estimate was non-physical and a constrained fit
            gave ``leg`` and ``friction``.
        residual_rms: RMS torque residual of ``leg`` + ``friction`` on the fitted data (hip, knee)
            [N m].
        torque_rms: RMS of the (filtered) fitted torques (hip, knee) [N m].
        n_samples: Samples used in the fit.
        notes: Remarks for the report (constrained fit, dropped lateral moments).
    """

    names: tuple[str, ...]
    estimate: np.ndarray
    std_error: np.ndarray
    condition_number: float
    leg: LegParameters
    friction: JointFriction
    constrained: bool
    residual_rms: np.ndarray
    torque_rms: np.ndarray
    n_samples: int
    notes: tuple[str, ...] = field(default=())

    @property
    def base(self) -> dict[str, float]:
        """Axial base parameters of the identified leg (what the exported model uses)."""
        return dict(zip(AXIAL_NAMES, base_parameters(self.leg).tolist(), strict=True))

    def model(self, device: DeviceParameters | None = None) -> ExoLegModel:
        """The identified leg as a model (``device`` limits; viscous friction as URDF damping)."""
        return load_model(self.urdf(device))

    def predict_torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint torques (N, 2) [N m] of the identified leg and friction at states (N, 2)."""
        m = load_model(self.leg)
        rigid = np.array([pin.rnea(m.model, m.data, q[i], v[i], a[i]) for i in range(len(q))])
        return rigid.reshape(-1, 2) + self.friction.torque(np.asarray(v))

    def urdf(
        self,
        device: DeviceParameters | None = None,
        *,
        command: str = "exo identify",
        source: str = "system identification",
    ) -> str:
        """URDF text of the identified leg, loadable by :func:`exo_pin.load_model`.

        The device's limits and transmission are kept; its ``damping`` becomes the identified
        viscous friction and each joint's ``<dynamics friction>`` the Coulomb level [N m].
        """
        device = replace(
            device or DeviceParameters(),
            damping=self.friction.viscous,
            friction=self.friction.coulomb,
        )
        return generate_urdf(self.leg, device, source=source, command=command)

    def summary(self) -> str:
        """A human-readable report."""
        p = self.leg
        lines = [
            f"identified from {self.n_samples} samples, condition number "
            f"{self.condition_number:.1f}" + (" (constrained fit)" if self.constrained else "")
        ]
        for name, value, err in zip(self.names, self.estimate, self.std_error, strict=True):
            lines.append(f"  {name:9s} = {value:+.5f} +- {err:.5f}")
        lines += [
            f"  leg: m_t={p.m_t:.3f} kg m_s={p.m_s:.3f} kg l_ct={p.l_ct:.4f} m l_cs={p.l_cs:.4f} m "
            f"I_t={p.I_t:.4f} kg m^2 I_s={p.I_s:.4f} kg m^2 (l_t={p.l_t:.4f} m, l_s={p.l_s:.4f} m "
            "measured; masses split by the prior)",
            "  friction: viscous (hip, knee) = ({:.4f}, {:.4f}) N m s/rad, Coulomb = "
            "({:.4f}, {:.4f}) N m".format(*self.friction.viscous, *self.friction.coulomb),
            "  fit residual RMS "
            + ", ".join(
                f"{j} {r:.4f} N m ({100 * r / t:.2f} %)"
                for j, r, t in zip(JOINTS, self.residual_rms, self.torque_rms, strict=True)
            ),
        ]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])


class _WeightedFit(NamedTuple):
    """The weighted least-squares fit of :func:`identify`.

    Attributes:
        A: Weighted regressor (2 N, P): rows scaled by each joint's inverse residual level.
        b: Weighted torques (2 N,).
        theta: Estimate (P,) [SI].
        std_error: Its standard errors (P,) [SI].
        condition: Condition number of ``A`` with its columns scaled [-].
        residual_variance: ``|A theta - b|^2 / dof``.
        dof: Degrees of freedom of the residual.
    """

    A: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    std_error: np.ndarray
    condition: float
    residual_variance: float
    dof: int


def _fit_data(
    log: DeviceLog, regressor: Regressor, settings: FilterSettings
) -> tuple[np.ndarray, States, float]:
    """The regressor stacked over the trimmed log (2 N, P), the trimmed states, the rate [Hz].

    The regressor's columns go through the torques' low-pass (parallel filtering).

    Raises:
        IdentificationError: too few samples, or a joint not excited.
    """
    rate, n_trim = check_length(log, settings)
    states = estimate_states(log, settings, trim=False)
    keep = slice(n_trim, len(log) - n_trim)
    per_sample = regressor(states.q, states.v, states.a).reshape(len(log), 2, -1)
    Y = lowpass(per_sample, rate, settings)[keep].reshape(-1, len(regressor.names))
    states = States(*(getattr(states, k)[keep] for k in ("time", "q", "v", "a", "tau")))
    check_excitation(states)
    return Y, states, rate


def _weighted_fit(
    Y: np.ndarray,
    y: np.ndarray,
    scale: np.ndarray,
    names: tuple[str, ...],
    correlation: float,
) -> _WeightedFit:
    """Ordinary fit, rows weighted by each joint's residual level, weighted fit.

    Args:
        Y: Stacked regressor (2 N, P), rows alternating hip, knee.
        y: Stacked torques (2 N,) [N m].
        scale: Typical sizes of the parameters (P,), to scale the columns for the condition number.
        names: The parameters' names (for the error message).
        correlation: Samples over which the low-passed residuals are correlated (the standard
            errors are inflated by its square root when above 1).

    Raises:
        IdentificationError: the scaled weighted regressor is ill-conditioned (the least
            determined parameters are named).
    """
    joint = np.tile([0, 1], len(y) // 2)
    theta = np.linalg.lstsq(Y, y, rcond=None)[0]
    sigma = np.array([np.std((Y @ theta - y)[joint == j]) for j in (0, 1)])
    w = 1.0 / np.maximum(sigma, 1e-9)[joint]
    A, b = Y * w[:, None], y * w
    _, singular, vt = np.linalg.svd(A * scale, full_matrices=False)
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    if condition > MAX_CONDITION:
        weak = [names[i] for i in np.argsort(-np.abs(vt[-1]))[:3]]
        raise IdentificationError(
            f"the data do not excite every parameter: condition number {condition:.3g} of the "
            f"scaled regressor exceeds {MAX_CONDITION:g}; the least determined combination "
            f"involves {weak}; use a richer trajectory (exo_pin.design_excitation)"
        )
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    dof = max(len(b) - len(theta), 1)
    s2 = float(np.sum((A @ theta - b) ** 2)) / dof
    # The low-passed residuals are correlated over ~ rate / (2 cutoff) samples: inflate the
    # white-noise standard errors by the square root of that (an approximation).
    std = np.sqrt(np.diag(s2 * np.linalg.inv(A.T @ A)) * max(1.0, correlation))
    return _WeightedFit(A, b, theta, std, condition, s2, dof)


def _negative_friction(phi: np.ndarray) -> str:
    """Why the friction estimate ``phi`` is non-physical, or ``""`` if every coefficient is >= 0."""
    if not np.any(phi < 0):
        return ""
    bad = [f"{n}={x:.4g}" for n, x in zip(FRICTION_NAMES, phi, strict=True) if x < 0]
    return f"non-physical estimate: negative friction {bad}"


def identify(
    log: DeviceLog,
    nominal: ExoLegModel,
    *,
    prior: LegParameters | None = None,
    settings: FilterSettings | None = None,
    lateral: bool = False,
    friction: bool = True,
) -> IdentificationResult:
    """Identify the leg and its joint friction from a device log.

    Args:
        log: Encoder angles and joint torques at a constant rate.
        nominal: Gives the kinematics (the measured lengths ``l_t``, ``l_s``); its inertial
            parameters are never fitted to, only used as ``prior`` when ``prior`` is None.
        prior: Masses used to split the unidentifiable masses, and the constrained fit's start.
        settings: Filtering and differentiation.
        lateral: Also fit the lateral first moments ``MX_thigh``, ``MX_shank`` (reported, then
            dropped: the leg model has its centres of mass on the segments).
        friction: Fit viscous and Coulomb friction per joint.

    Returns:
        The result, with a valid ``leg``.

    Raises:
        IdentificationError: too few samples, a log sampled slower than ``MIN_SAMPLE_RATE``, a
            torque column that is zero throughout, a joint not excited, an ill-conditioned
            regressor (the poorly determined parameters are named), or data that no physical leg
            explains. A result far from the prior is returned: check it with
            :func:`far_from_prior` before using it.
    """
    prior = prior if prior is not None else nominal.parameters
    l_t, l_s = nominal.parameters.l_t, nominal.parameters.l_s
    settings = settings or FilterSettings()
    check_torques(log)
    regressor = Regressor(nominal, lateral=lateral, friction=friction)
    Y, states, rate = _fit_data(log, regressor, settings)
    y = states.tau.reshape(-1)
    scale = parameter_scale(prior, lateral=lateral, friction=friction)
    fit = _weighted_fit(Y, y, scale, regressor.names, rate / (2 * settings.cutoff))
    theta, nb = fit.theta, len(base_parameter_names(lateral))
    phi = theta[nb:]
    A_axial = np.delete(fit.A, np.s_[4:nb], axis=1)  # the lateral moments dropped
    notes: list[str] = []
    # The unconstrained estimate as a valid leg, when it is physical; else a constrained fit.
    leg: LegParameters | None = None
    reason = _negative_friction(phi)
    if not reason:
        leg, reason = split_masses(theta[:4], l_t, l_s, prior)
    constrained = leg is None
    if leg is None:
        notes.append(f"{reason}; used a constrained fit over physical parameters")
        # ||A x - b|| = ||R x - Q^T b|| + const with A = QR: fit the small triangular system.
        Q, R = np.linalg.qr(A_axial)
        leg, phi = constrained_leg_fit(R, Q.T @ fit.b, l_t, l_s, prior, len(phi))
    if lateral:
        notes.append(
            "lateral moments "
            + ", ".join(
                f"{n}={x:.4g} kg m" for n, x in zip(LATERAL_NAMES, theta[4:nb], strict=True)
            )
            + " dropped: the leg model has its centres of mass on the segments"
        )
    physical = np.concatenate([base_parameters(leg), phi])
    s2, dof, b = fit.residual_variance, fit.dof, fit.b
    excess = math.sqrt(np.mean((A_axial @ physical - b) ** 2) / (s2 * dof / len(b))) - 1.0
    if excess > MAX_CONSTRAINED_EXCESS:
        raise IdentificationError(
            f"no physical leg explains the data: the best valid leg's weighted residual is "
            f"{100 * excess:.0f} % above the unconstrained fit's (limit "
            f"{100 * MAX_CONSTRAINED_EXCESS:.0f} %); {'; '.join(notes)}"
        )
    fitted = np.delete(Y, np.s_[4:nb], axis=1) @ physical
    residual = (fitted - y).reshape(-1, 2)
    fric = (
        JointFriction(tuple(phi[:2]), tuple(phi[2:]), regressor.coulomb_smoothing)
        if friction
        else JointFriction()
    )
    return IdentificationResult(
        names=regressor.names,
        estimate=theta,
        std_error=fit.std_error,
        condition_number=fit.condition,
        leg=leg,
        friction=fric,
        constrained=constrained,
        residual_rms=np.sqrt(np.mean(residual**2, axis=0)),
        torque_rms=np.sqrt(np.mean(states.tau**2, axis=0)),
        n_samples=len(states.q),
        notes=tuple(notes),
    )


@dataclass(frozen=True)
class Validation:
    """Torque prediction error of an identified model on a log.

    Attributes:
        rel_rms: Relative RMS error per joint, ``rms(pred - meas) / rms(meas)`` (hip, knee) [-].
        rel_rms_total: Over both joints, ``||pred - meas|| / ||meas||`` [-].
        rms: RMS error per joint [N m].
    """

    rel_rms: np.ndarray
    rel_rms_total: float
    rms: np.ndarray


def relative_rms(predicted: np.ndarray, measured: np.ndarray) -> Validation:
    """Compare predicted and measured torques, arrays (N, 2) [N m]."""
    err = np.asarray(predicted) - np.asarray(measured)
    rms = np.sqrt(np.mean(err**2, axis=0))
    return Validation(
        rms / np.sqrt(np.mean(np.asarray(measured) ** 2, axis=0)),
        float(np.linalg.norm(err) / np.linalg.norm(measured)),
        rms,
    )


def validate(
    result: IdentificationResult, log: DeviceLog, settings: FilterSettings | None = None
) -> Validation:
    """Predict the torques of ``log`` from its filtered encoder angles; compare with its torques.

    Predicted and logged torques go through the same zero-phase low-pass, as in the fit.
    """
    settings = settings or FilterSettings()
    rate, n_trim = check_length(log, settings)
    states = estimate_states(log, settings, trim=False)
    predicted = lowpass(result.predict_torque(states.q, states.v, states.a), rate, settings)
    keep = slice(n_trim, len(log) - n_trim)
    return relative_rms(predicted[keep], states.tau[keep])
