"""The identifiable model of the leg: base parameters, friction, and the way back to a leg.

The joint torque is linear in the 20 inertial parameters ``theta`` of Pinocchio's
``computeJointTorqueRegressor`` (10 per link, about each joint's origin) plus joint friction::

    tau = Y(q, v, a) theta + Fv v + Fc tanh(v / v_s)

For this planar 2R leg (flexion axes along y, gravity along -z) only these combinations of
``theta`` act on the joints: the *base parameters*. This is the analytic base set of a planar 2R;
a QR decomposition with column pivoting of the regressor stacked over random states has rank 6,
and ``Y theta == Y_base (E theta)`` for any ``theta`` (both checked in the tests)::

    ZZ_hip   = Iyy_1 + l_t^2 m_2   = I_t + m_t l_ct^2 + m_s l_t^2   [kg m^2]
    MZ_thigh = -mc_z1 + l_t m_2    = m_t l_ct + m_s l_t            [kg m]
    ZZ_knee  = Iyy_2               = I_s + m_s l_cs^2              [kg m^2]
    MZ_shank = -mc_z2              = m_s l_cs                      [kg m]
    MX_thigh = mc_x1, MX_shank = mc_x2   (0 for a centre of mass on the segment's axis)

The four axial ones are what :class:`~exo_pin.LegParameters` (and the URDF generator) can
represent; the two lateral moments are optional. The segment lengths ``l_t``, ``l_s`` are
kinematics, measured on the subject.

Back to a leg: with the lengths known, the four axial combinations leave the two masses free (every
valid split gives the same joint torques). :func:`leg_from_base` takes the split closest to a
prior's masses among those that give a valid leg (positive masses, centres of mass on the segments,
inertias within their bounds), or raises :class:`~exo_pin.IdentificationError`;
:func:`constrained_leg_fit` fits a valid leg directly when the estimate has none.
:func:`with_lengths` and :func:`perturbed_subject` make the nominal and the (unseen) true subjects
of the identification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from exo_pin.exceptions import IdentificationError, ParameterError
from exo_pin.model.leg import ExoLegModel
from exo_pin.model.parameters import FRICTION_SMOOTHING, LegParameters

#: Base parameters a leg with centres of mass on its segments has (kg m^2, kg m, kg m^2, kg m).
AXIAL_NAMES = ("ZZ_hip", "MZ_thigh", "ZZ_knee", "MZ_shank")
#: Lateral (forward) first moments of thigh and shank [kg m].
LATERAL_NAMES = ("MX_thigh", "MX_shank")
#: Viscous [N m s/rad] and Coulomb [N m] friction of each joint.
FRICTION_NAMES = ("Fv_hip", "Fv_knee", "Fc_hip", "Fc_knee")
#: Base parameter -> (index in Pinocchio's 20 parameters, sign) of its regressor column.
_COLUMNS = {
    "ZZ_hip": (6, 1.0),
    "MZ_thigh": (3, -1.0),
    "ZZ_knee": (16, 1.0),
    "MZ_shank": (13, -1.0),
    "MX_thigh": (1, 1.0),
    "MX_shank": (11, 1.0),
}
#: Lateral moment that matters, relative to the axial one (a centre of mass ~6 deg off the axis).
LATERAL_SCALE = 0.1
#: Friction sizes that matter: viscous [N m s/rad] and Coulomb [N m] (columns' scale).
FRICTION_SCALE = (1.0, 1.0)


def base_parameter_names(lateral: bool = False) -> tuple[str, ...]:
    """Names of the base parameters, in fit order."""
    return AXIAL_NAMES + (LATERAL_NAMES if lateral else ())


def base_parameter_map(l_t: float, lateral: bool = False) -> np.ndarray:
    """Matrix ``E`` (nb x 20) with ``beta = E theta`` for a thigh of length ``l_t`` [m]."""
    E = np.zeros((len(base_parameter_names(lateral)), 20))
    for row, name in enumerate(base_parameter_names(lateral)):
        index, sign = _COLUMNS[name]
        E[row, index] = sign
    E[0, 10] = l_t**2  # ZZ_hip: + l_t^2 m_2
    E[1, 10] = l_t  # MZ_thigh: + l_t m_2
    return E


def base_parameters(leg: LegParameters, lateral: bool = False) -> np.ndarray:
    """The base parameters of a leg (see the module docstring)."""
    return base_parameter_map(leg.l_t, lateral) @ leg.dynamic_parameters()


def parameter_scale(
    prior: LegParameters, *, lateral: bool = False, friction: bool = True
) -> np.ndarray:
    """Typical size of each fitted parameter: the prior's base parameters and ``FRICTION_SCALE``.

    The regressor's columns are multiplied by these before its condition number is taken, so the
    number measures how well the parameters are determined *relative to their size* (a column of
    near-zero excitation then shows up, which normalising columns by their norm would hide). The
    lateral moments, zero for a centre of mass on the segment, take ``LATERAL_SCALE`` times the
    axial moment of the same segment.
    """
    beta = base_parameters(prior)
    scale = list(beta) + ([LATERAL_SCALE * beta[1], LATERAL_SCALE * beta[3]] if lateral else [])
    if friction:
        scale += [FRICTION_SCALE[0]] * 2 + [FRICTION_SCALE[1]] * 2
    return np.array(scale)


@dataclass(frozen=True)
class JointFriction:
    """Joint friction ``Fv v + Fc tanh(v / smoothing)``, joint order (hip, knee).

    Attributes:
        viscous: Viscous coefficients ``Fv`` [N m s/rad], >= 0.
        coulomb: Coulomb levels ``Fc`` [N m], >= 0.
        smoothing: Velocity ``v_s`` of the smooth sign [rad/s].
    """

    viscous: tuple[float, float] = (0.0, 0.0)
    coulomb: tuple[float, float] = (0.0, 0.0)
    smoothing: float = FRICTION_SMOOTHING

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb"):
            pair = tuple(float(x) for x in getattr(self, name))
            if len(pair) != 2 or not all(0.0 <= x < math.inf for x in pair):
                raise ParameterError(f"{name}={pair!r} must be two finite numbers >= 0")
            object.__setattr__(self, name, pair)
        if not 0.0 < self.smoothing < math.inf:
            raise ParameterError(f"smoothing={self.smoothing!r} must be > 0 [rad/s]")

    def torque(self, v: np.ndarray) -> np.ndarray:
        """Friction torque [N m] at joint velocities ``v`` [rad/s] (any shape ending in 2)."""
        return np.asarray(self.viscous) * v + np.asarray(self.coulomb) * np.tanh(v / self.smoothing)


class Regressor:
    """Stacked base-parameter and friction regressor of a leg's kinematics.

    Args:
        kinematics: A model whose joint placements (``l_t``) are the subject's; its inertial
            parameters are not used.
        lateral: Include the lateral first moments ``MX_thigh``, ``MX_shank``.
        friction: Append the viscous and Coulomb columns (``FRICTION_NAMES``).
        coulomb_smoothing: ``v_s`` of the Coulomb columns' ``tanh(v / v_s)`` [rad/s].
    """

    def __init__(
        self,
        kinematics: ExoLegModel,
        *,
        lateral: bool = False,
        friction: bool = True,
        coulomb_smoothing: float = 0.01,
    ) -> None:
        self.model, self.data = kinematics.model, kinematics.model.createData()
        self.names = base_parameter_names(lateral) + (FRICTION_NAMES if friction else ())
        cols = [_COLUMNS[name] for name in base_parameter_names(lateral)]
        self._index = np.array([c[0] for c in cols])
        self._sign = np.array([c[1] for c in cols])
        self.friction = friction
        self.coulomb_smoothing = coulomb_smoothing

    def __call__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Rows ``(hip, knee)`` per sample for ``(N, 2)`` arrays: shape ``(2 N, len(names))``."""
        n = len(q)
        Y = np.empty((n, 2, 20))
        for i in range(n):
            Y[i] = pin.computeJointTorqueRegressor(self.model, self.data, q[i], v[i], a[i])
        blocks = [Y[:, :, self._index] * self._sign]
        if self.friction:
            F = np.zeros((n, 2, 4))
            F[:, [0, 1], [0, 1]] = v
            F[:, [0, 1], [2, 3]] = np.tanh(v / self.coulomb_smoothing)
            blocks.append(F)
        return np.concatenate(blocks, axis=2).reshape(2 * n, -1)


def _leg_values(
    beta: np.ndarray, l_t: float, m_t: np.ndarray, m_s: np.ndarray
) -> dict[str, np.ndarray]:
    """Physical parameters for masses ``m_t``, ``m_s`` (arrays) that reproduce axial ``beta``."""
    zz_hip, mz_thigh, zz_knee, mz_shank = beta[:4]
    l_cs = mz_shank / m_s
    l_ct = (mz_thigh - m_s * l_t) / m_t
    return {
        "m_t": m_t,
        "m_s": m_s,
        "l_ct": l_ct,
        "l_cs": l_cs,
        "I_t": zz_hip - m_s * l_t**2 - m_t * l_ct**2,
        "I_s": zz_knee - m_s * l_cs**2,
    }


def _valid(values: dict[str, np.ndarray], l_t: float, l_s: float) -> np.ndarray:
    """LegParameters' rules (strictly inside by a relative 1e-9), elementwise."""
    ok = np.ones(np.shape(values["m_t"]), dtype=bool)
    for m, c, inertia, length in (("m_t", "l_ct", "I_t", l_t), ("m_s", "l_cs", "I_s", l_s)):
        com, i = values[c], values[inertia]
        bound = values[m] * np.maximum(com, length - com) ** 2
        ok &= (com > 0) & (com <= length * (1 - 1e-9)) & (i > 0) & (i <= bound * (1 - 1e-9))
    return ok


def split_masses(
    beta: np.ndarray, l_t: float, l_s: float, prior: LegParameters, name: str = "identified"
) -> tuple[LegParameters | None, str]:
    """The valid leg with axial base parameters ``beta`` closest to ``prior``'s masses, if any.

    As :func:`leg_from_base`, without raising.

    Returns:
        The leg and ``""``, or None and why no mass split gives a valid leg (the parameter that
        fails is named).
    """
    for value, label, meaning in zip(
        beta[:4],
        AXIAL_NAMES,
        (
            "inertia about the hip",
            "first moment of the leg about the hip",
            "inertia of the shank about the knee",
            "first moment of the shank about the knee",
        ),
        strict=True,
    ):
        if not value > 0:
            return None, f"non-physical estimate: {label}={value:.6g} (the {meaning}) must be > 0"
    grid = np.exp(np.linspace(math.log(1 / 20), math.log(20), 401))
    m_t, m_s = np.meshgrid(prior.m_t * grid, prior.m_s * grid, indexing="ij")
    values = _leg_values(beta, l_t, m_t, m_s)
    ok = _valid(values, l_t, l_s)
    if not ok.any():
        return None, (
            f"non-physical estimate: no mass split gives a valid leg for base parameters "
            f"{dict(zip(AXIAL_NAMES, np.round(beta[:4], 6).tolist(), strict=True))} with "
            f"l_t={l_t:.4g} m, l_s={l_s:.4g} m (centres of mass off the segments or inertias "
            "beyond their bounds for every mass)"
        )
    distance = np.where(ok, np.log(m_t / prior.m_t) ** 2 + np.log(m_s / prior.m_s) ** 2, np.inf)
    best = np.unravel_index(np.argmin(distance), distance.shape)
    picked = {key: float(val[best]) for key, val in values.items()}
    return LegParameters(l_t=l_t, l_s=l_s, name=name, **picked), ""


def leg_from_base(
    beta: np.ndarray, l_t: float, l_s: float, prior: LegParameters, name: str = "identified"
) -> LegParameters:
    """A valid leg with axial base parameters ``beta`` and lengths ``l_t``, ``l_s`` [m].

    The masses are not identifiable; this takes the split closest to ``prior``'s masses (in log
    ratio, on a grid from 1/20 to 20 times them) among those giving a valid leg. Every valid split
    has the same joint torques.

    Raises:
        IdentificationError: no split gives a valid leg (the parameter that fails is named).
    """
    leg, reason = split_masses(beta, l_t, l_s, prior, name)
    if leg is None:
        raise IdentificationError(reason)
    return leg


def with_lengths(leg: LegParameters, l_t: float, l_s: float) -> LegParameters:
    """``leg`` scaled to measured segment lengths ``l_t``, ``l_s`` [m].

    Masses are kept, centres of mass move in proportion to the lengths and inertias scale with the
    length squared, so the result is valid whenever ``leg`` is. Used to make a nominal model (and
    prior) with the subject's measured kinematics.
    """
    rt, rs = l_t / leg.l_t, l_s / leg.l_s
    return leg.replace(
        l_t=l_t,
        l_s=l_s,
        l_ct=leg.l_ct * rt,
        l_cs=leg.l_cs * rs,
        I_t=leg.I_t * rt**2,
        I_s=leg.I_s * rs**2,
        name=f"{leg.name} (l_t={l_t:.4g} m, l_s={l_s:.4g} m)",
    )


def perturbed_subject(leg: LegParameters, fraction: float = 0.15, seed: int = 0) -> LegParameters:
    """A subject unknown to the identification: ``leg`` with its inertial parameters perturbed.

    Each of ``m_t, m_s, l_ct, l_cs, I_t, I_s`` is multiplied by ``1 + U(-fraction, fraction)``;
    the segment lengths, which are measured, are kept. Draws are repeated until the leg is valid.

    Raises:
        ParameterError: ``fraction`` is not in [0, 0.9].
    """
    if not 0.0 <= fraction <= 0.9:
        raise ParameterError(f"fraction={fraction!r} must be in [0, 0.9]")
    rng = np.random.default_rng(seed)
    names = ("m_t", "m_s", "l_ct", "l_cs", "I_t", "I_s")
    for _ in range(100):
        factors = 1.0 + rng.uniform(-fraction, fraction, len(names))
        changes = {n: getattr(leg, n) * f for n, f in zip(names, factors, strict=True)}
        try:
            return leg.replace(name=f"{leg.name} perturbed {fraction:g} (seed {seed})", **changes)
        except ParameterError:
            continue
    raise ParameterError(f"no valid perturbation of {leg.name!r} by {fraction} in 100 draws")


def constrained_leg_fit(
    A: np.ndarray, y: np.ndarray, l_t: float, l_s: float, prior: LegParameters, n_friction: int
) -> tuple[LegParameters, np.ndarray]:
    """Least squares over physical parameters, bounded so that every iterate is a valid leg.

    Minimises ``||A [beta(leg), phi] - y||`` over the leg (lengths ``l_t``, ``l_s`` fixed) and
    ``n_friction`` friction coefficients ``phi >= 0``, with ``A``'s first four columns those of
    the axial base parameters. Variables: log masses, ``l_c = u l`` with ``u`` in (0, 1], and
    ``I = s m max(l_c, l - l_c)^2`` with ``s`` in (0, 1); a faint pull towards ``prior``'s masses
    picks one of the equivalent mass splits.

    Returns:
        The leg and the friction coefficients.
    """

    def unpack(x: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
        m_t, m_s, u_t, u_s, s_t, s_s = np.exp(x[0]), np.exp(x[1]), *x[2:6]
        l_ct, l_cs = u_t * l_t, u_s * l_s
        values = {
            "m_t": m_t,
            "m_s": m_s,
            "l_ct": l_ct,
            "l_cs": l_cs,
            "I_t": s_t * m_t * max(l_ct, l_t - l_ct) ** 2,
            "I_s": s_s * m_s * max(l_cs, l_s - l_cs) ** 2,
        }
        return values, x[6:]

    def residual(x: np.ndarray) -> np.ndarray:
        v, phi = unpack(x)
        beta = [
            v["I_t"] + v["m_t"] * v["l_ct"] ** 2 + v["m_s"] * l_t**2,
            v["m_t"] * v["l_ct"] + v["m_s"] * l_t,
            v["I_s"] + v["m_s"] * v["l_cs"] ** 2,
            v["m_s"] * v["l_cs"],
        ]
        prior_pull = 1e-3 * (x[:2] - np.log([prior.m_t, prior.m_s]))
        return np.concatenate([A[:, :4] @ beta + A[:, 4:] @ phi - y, prior_pull])

    def fraction(c: float, length: float) -> float:
        return min(max(c / length, 1e-3), 1 - 1e-6)

    u0 = (fraction(prior.l_ct, l_t), fraction(prior.l_cs, l_s))
    s0 = [
        min(max(i / (m * max(c, ln - c) ** 2), 1e-3), 0.999)
        for i, m, c, ln in (
            (prior.I_t, prior.m_t, u0[0] * l_t, l_t),
            (prior.I_s, prior.m_s, u0[1] * l_s, l_s),
        )
    ]
    x0 = np.array([math.log(prior.m_t), math.log(prior.m_s), *u0, *s0] + [0.0] * n_friction)
    lower = [math.log(prior.m_t / 50), math.log(prior.m_s / 50), 1e-3, 1e-3, 1e-4, 1e-4]
    upper = [math.log(prior.m_t * 50), math.log(prior.m_s * 50), 1 - 1e-6, 1 - 1e-6, 0.999, 0.999]
    fit = least_squares(
        residual,
        x0,
        bounds=(lower + [0.0] * n_friction, upper + [np.inf] * n_friction),
        x_scale="jac",
    )
    values, phi = unpack(fit.x)
    return LegParameters(l_t=l_t, l_s=l_s, name="identified (constrained fit)", **values), phi
