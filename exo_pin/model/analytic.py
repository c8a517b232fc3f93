"""The paper's hand-derived leg dynamics, eq. (4)-(6): exactly as printed, and corrected.

Two versions live here, so tests can set each beside Pinocchio (``docs/errata.md``):

* ``printed_*``: eq. (4)-(6) letter for letter, including their errors. The printed ``M`` implies
  the *relative* knee convention of robot-arm textbooks: the knee angle is measured in the same
  rotational sense as the hip, so the shank's absolute angle is ``theta_hip + theta_knee`` and a
  flexed knee has ``theta_knee < 0``. Map our coordinates to it with :data:`KNEE_FLIP`
  (``theta = KNEE_FLIP @ q``); matrices transform as
  ``M_paper(theta) = KNEE_FLIP @ M(q) @ KNEE_FLIP``.
* :class:`AnalyticLeg` (and the ``corrected_*`` functions): the same Lagrangian model derived
  again for this package's conventions: hip flexion positive, knee flexion positive, the shank's
  absolute angle from the downward vertical is ``q_hip - q_knee``, ``q = 0`` is the leg hanging
  straight down, gravity ``GRAVITY`` along ``-z``. With ``a = m_s l_t l_cs``,
  ``b = m_s l_cs^2 + I_s`` and ``phi = q_hip - q_knee``::

      M = [[m_t l_ct^2 + I_t + m_s l_t^2 + b + 2 a cos(q_knee),  -(b + a cos(q_knee))],
           [-(b + a cos(q_knee)),                                  b                 ]]
      C = a sin(q_knee) [[-v_knee, v_knee - v_hip],
                         [ v_hip,  0             ]]
      G = [(m_t l_ct + m_s l_t) g sin(q_hip) + m_s g l_cs sin(phi),  -m_s g l_cs sin(phi)]

  ``C`` is the Christoffel-symbol matrix, ``C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)
  v_i``, which is what Pinocchio's ``computeCoriolisMatrix`` returns for this model. For two degrees
  of freedom it is the only factorisation of the Coriolis torque with ``dM/dt - 2C`` skew: any other
  differs by a skew matrix ``w [[0, 1], [-1, 0]]`` with ``w [[0, 1], [-1, 0]] v = 0`` for all ``v``,
  so ``w = 0``.

All functions take ``q``, ``v`` with shape ``(2,)`` or a batch ``(..., 2)`` (joint order hip, knee)
and return matching batches: ``(..., 2, 2)`` matrices, ``(..., 2)`` vectors.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.parameters import GRAVITY, LegParameters

#: ``theta_paper = KNEE_FLIP @ q``: the printed ``M``'s knee angle is minus our knee flexion.
KNEE_FLIP = np.diag([1.0, -1.0])
KNEE_FLIP.setflags(write=False)


def _states(name: str, value: object) -> np.ndarray:
    """Return ``value`` as a float64 array of shape ``(..., 2)``, or raise :class:`ShapeError`."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise ShapeError(
            f"{name}={value!r} has dtype {raw.dtype}; expected real numbers (hip, knee)"
        )
    arr = np.array(raw, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ShapeError(f"{name} has shape {arr.shape}; expected (2,) or (..., 2) (hip, knee)")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} contains non-finite values: {arr.tolist()}")
    return arr


def _gravity(value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ParameterError(f"gravity={value!r} must be a finite number [m/s^2]")
    return float(value)


def _check_leg(leg: object) -> LegParameters:
    if not isinstance(leg, LegParameters):
        raise ParameterError(f"leg={leg!r} must be LegParameters, got {type(leg).__name__}")
    return leg


def _matrix(m11: np.ndarray, m12: np.ndarray, m21: np.ndarray, m22: np.ndarray) -> np.ndarray:
    shape = np.broadcast_shapes(*(np.shape(x) for x in (m11, m12, m21, m22)))
    out = np.empty((*shape, 2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = m11, m12, m21, m22
    return out


# --- eq. (4)-(6) exactly as printed ---------------------------------------------------------------
class PrintedMatrices(NamedTuple):
    """The paper's ``M`` [kg m^2], ``C`` [N m s/rad, as meant] and ``G`` [N m], as printed."""

    M: np.ndarray
    C: np.ndarray
    G: np.ndarray


def printed_mass_matrix(leg: LegParameters, theta: object) -> np.ndarray:
    """Eq. (4) as printed (off-diagonal ``+m_s (l_cs^2 + l_t l_cs cos(theta_knee)) + I_s``).

    Args:
        leg: Leg parameters (the paper's symbols).
        theta: Joint angles (hip, knee) [rad], shape ``(2,)`` or ``(..., 2)``.

    Returns:
        ``M`` [kg m^2], shape ``(..., 2, 2)``.
    """
    p, th = _check_leg(leg), _states("theta", theta)
    c = np.cos(th[..., 1])
    m12 = p.m_s * (p.l_cs**2 + p.l_t * p.l_cs * c) + p.I_s
    m11 = (
        p.m_t * p.l_ct**2 + p.m_s * (p.l_t**2 + p.l_cs**2 + 2 * p.l_t * p.l_cs * c) + p.I_t + p.I_s
    )
    return _matrix(m11, m12, m12, np.full_like(c, p.m_s * p.l_cs**2 + p.I_s))


def printed_coriolis_matrix(
    leg: LegParameters, theta: object, v: object | None = None, *, use_velocities: bool = False
) -> np.ndarray:
    """Eq. (5) as printed: its entries multiply ``sin(theta_knee)`` by joint *angles*.

    Args:
        leg: Leg parameters.
        theta: Joint angles (hip, knee) [rad].
        v: Joint velocities [rad/s]; used only when ``use_velocities`` (eq. (5) as printed has
            none).
        use_velocities: Replace the printed ``theta_knee``, ``theta_hip`` factors by the velocities
            (the first erratum fixed, nothing else).

    Returns:
        ``[[-2 a s th_k, -a s th_k], [a s th_h, 0]]`` with ``a = m_s l_t l_cs``,
        ``s = sin(theta_knee)`` and ``th`` the angles (or velocities), shape ``(..., 2, 2)``.
    """
    p, th = _check_leg(leg), _states("theta", theta)
    if use_velocities:
        if v is None:
            raise ShapeError("use_velocities=True needs v (hip, knee) [rad/s]")
        factor = _states("v", v)
    else:
        factor = th
    h = p.m_s * p.l_t * p.l_cs * np.sin(th[..., 1])
    h, fh, fk = np.broadcast_arrays(h, factor[..., 0], factor[..., 1])
    return _matrix(-2 * h * fk, -h * fk, h * fh, np.zeros_like(h))


def printed_gravity(leg: LegParameters, theta: object, gravity: float = GRAVITY) -> np.ndarray:
    """Eq. (6) as printed, hip row ``m_t g l_ct s(th_h) + m_s g l_cs c(th_h - th_k)``.

    The knee row is ``-m_s g l_cs s(th_h - th_k)``.

    Args:
        leg: Leg parameters.
        theta: Joint angles (hip, knee) [rad].
        gravity: Gravitational acceleration ``g`` [m/s^2].

    Returns:
        ``G`` [N m], shape ``(..., 2)``.
    """
    p, th, g = _check_leg(leg), _states("theta", theta), _gravity(gravity)
    rel = th[..., 0] - th[..., 1]
    hip = p.m_t * g * p.l_ct * np.sin(th[..., 0]) + p.m_s * g * p.l_cs * np.cos(rel)
    return np.stack([hip, -p.m_s * g * p.l_cs * np.sin(rel)], axis=-1)


def printed_matrices(
    leg: LegParameters,
    theta: object,
    v: object | None = None,
    *,
    gravity: float = GRAVITY,
    use_velocities: bool = False,
) -> PrintedMatrices:
    """Eq. (4), (5), (6) exactly as printed (see the ``printed_*`` functions).

    The printed ``M`` implies the relative knee convention (``theta = KNEE_FLIP @ q``); the printed
    ``G``'s knee row implies ours (``docs/errata.md``). ``v`` is ignored unless ``use_velocities``.
    """
    return PrintedMatrices(
        printed_mass_matrix(leg, theta),
        printed_coriolis_matrix(leg, theta, v, use_velocities=use_velocities),
        printed_gravity(leg, theta, gravity),
    )


# --- corrected, for our conventions -------------------------------------------------------------
class LegCoefficients(NamedTuple):
    """The five constants of the planar closed form (:attr:`AnalyticLeg.coefficients`).

    Attributes:
        m11_0: ``M11_0 = m_t l_ct^2 + I_t + m_s l_t^2 + b``, ``M11`` at a right-angle knee
            [kg m^2].
        a: ``m_s l_t l_cs`` [kg m^2].
        b: ``m_s l_cs^2 + I_s`` [kg m^2].
        g_ht: ``g h_t = g (m_t l_ct + m_s l_t)`` [N m].
        g_hs: ``g h_s = g m_s l_cs`` [N m].
    """

    m11_0: float
    a: float
    b: float
    g_ht: float
    g_hs: float


class AnalyticLeg:
    """Closed-form dynamics of the two-link leg in this package's conventions (module docstring).

    Args:
        leg: Leg parameters (combined human and exoskeleton segments).
        gravity: Gravitational acceleration ``g`` [m/s^2], along ``-z``.

    Attributes:
        leg: The parameters (frozen).
        g: Gravitational acceleration [m/s^2].
    """

    def __init__(self, leg: LegParameters, gravity: float = GRAVITY) -> None:
        self.leg = _check_leg(leg)
        self.g = _gravity(gravity)
        p = self.leg
        self._a = p.m_s * p.l_t * p.l_cs
        self._b = p.m_s * p.l_cs**2 + p.I_s
        self._m11 = p.m_t * p.l_ct**2 + p.I_t + p.m_s * p.l_t**2 + self._b
        self._hip_moment = p.m_t * p.l_ct + p.m_s * p.l_t
        self._shank_moment = p.m_s * p.l_cs

    @property
    def coefficients(self) -> LegCoefficients:
        """The five constants of the closed form: ``(M11_0, a, b, g h_t, g h_s)``.

        ``M11 = M11_0 + 2 a cos(q_knee)``, ``M12 = -(b + a cos(q_knee))``, ``M22 = b``;
        ``G = (g h_t sin(q_hip) + g h_s sin(q_hip - q_knee), -g h_s sin(q_hip - q_knee))`` with
        ``a = m_s l_t l_cs``, ``b = m_s l_cs^2 + I_s``, ``h_t = m_t l_ct + m_s l_t``,
        ``h_s = m_s l_cs`` (:mod:`exo_pin.model.batched` vectorises the same closed form).
        """
        return LegCoefficients(
            m11_0=self._m11,
            a=self._a,
            b=self._b,
            g_ht=self.g * self._hip_moment,
            g_hs=self.g * self._shank_moment,
        )

    def mass_matrix(self, q: object) -> np.ndarray:
        """Joint-space inertia ``M(q)`` [kg m^2], shape ``(..., 2, 2)``."""
        c = np.cos(_states("q", q)[..., 1])
        m12 = -(self._b + self._a * c)
        return _matrix(self._m11 + 2 * self._a * c, m12, m12, np.full_like(c, self._b))

    def coriolis_matrix(self, q: object, v: object) -> np.ndarray:
        """Christoffel Coriolis matrix ``C(q, v)`` [N m s/rad], shape ``(..., 2, 2)``."""
        q, v = _states("q", q), _states("v", v)
        h = self._a * np.sin(q[..., 1])
        h, vh, vk = np.broadcast_arrays(h, v[..., 0], v[..., 1])
        return _matrix(-h * vk, h * (vk - vh), h * vh, np.zeros_like(h))

    def gravity(self, q: object) -> np.ndarray:
        """Generalised gravity torque ``G(q) = dV/dq`` [N m], shape ``(..., 2)``."""
        q = _states("q", q)
        shank = self._shank_moment * self.g * np.sin(q[..., 0] - q[..., 1])
        return np.stack([self._hip_moment * self.g * np.sin(q[..., 0]) + shank, -shank], axis=-1)

    def nonlinear_effects(self, q: object, v: object) -> np.ndarray:
        """``C(q, v) v + G(q)`` [N m]."""
        v = _states("v", v)
        return np.einsum("...ij,...j->...i", self.coriolis_matrix(q, v), v) + self.gravity(q)

    def inverse_dynamics(self, q: object, v: object, a: object) -> np.ndarray:
        """Joint torques ``M a + C v + G`` [N m] for accelerations ``a`` [rad/s^2]."""
        a = _states("a", a)
        return np.einsum("...ij,...j->...i", self.mass_matrix(q), a) + self.nonlinear_effects(q, v)

    def forward_dynamics(self, q: object, v: object, tau: object) -> np.ndarray:
        """Joint accelerations ``M^-1 (tau - C v - G)`` [rad/s^2] for torques ``tau`` [N m]."""
        rhs = _states("tau", tau) - self.nonlinear_effects(q, v)
        return np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0]

    def potential_energy(self, q: object) -> np.ndarray | float:
        """Gravitational potential energy [J], zero with all mass at the hip's height."""
        q = _states("q", q)
        out = -self.g * (
            self._hip_moment * np.cos(q[..., 0])
            + self._shank_moment * np.cos(q[..., 0] - q[..., 1])
        )
        return float(out) if out.ndim == 0 else out

    def kinetic_energy(self, q: object, v: object) -> np.ndarray | float:
        """Kinetic energy ``v^T M v / 2`` [J]."""
        v = _states("v", v)
        out = 0.5 * np.einsum("...i,...ij,...j->...", v, self.mass_matrix(q), v)
        return float(out) if out.ndim == 0 else out

    def energy(self, q: object, v: object) -> np.ndarray | float:
        """Total mechanical energy, kinetic plus potential [J] (Pinocchio's reference)."""
        return self.kinetic_energy(q, v) + self.potential_energy(q)


def corrected_mass_matrix(leg: LegParameters, q: object) -> np.ndarray:
    """Corrected eq. (4) in our conventions: :meth:`AnalyticLeg.mass_matrix`."""
    return AnalyticLeg(leg).mass_matrix(q)


def corrected_coriolis_matrix(leg: LegParameters, q: object, v: object) -> np.ndarray:
    """Corrected eq. (5), our conventions, Christoffel form: :meth:`AnalyticLeg.coriolis_matrix`."""
    return AnalyticLeg(leg).coriolis_matrix(q, v)


def corrected_gravity(leg: LegParameters, q: object, gravity: float = GRAVITY) -> np.ndarray:
    """Corrected eq. (6) in our conventions: :meth:`AnalyticLeg.gravity`."""
    return AnalyticLeg(leg, gravity).gravity(q)


# --- eq. (8): the synthetic leader trajectory as printed ----------------------------------------
def _leader_raw(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (
        0.5 * np.cos(t) + 0.2 * np.sin(3 * t),
        0.3 * np.cos(3 * t) - 0.5 * np.sin(2 * t),
    )


@functools.cache
def _leader_extremes() -> tuple[tuple[float, float], ...]:
    """Min and max of eq. (8)'s two raw signals over their common period ``2 pi`` [s]."""
    from scipy.optimize import minimize_scalar

    t = np.linspace(0.0, 2 * np.pi, 4001)
    step = t[1] - t[0]
    out = []
    for k in (0, 1):
        raw = _leader_raw(t)[k]
        ends = []
        for sign, i in ((1.0, int(np.argmin(raw))), (-1.0, int(np.argmax(raw)))):
            res = minimize_scalar(
                lambda s, sign=sign, k=k: sign * float(_leader_raw(np.array(s))[k]),
                bounds=(t[i] - step, t[i] + step),
                method="bounded",
                options={"xatol": 1e-12},
            )
            ends.append(sign * float(res.fun))
        out.append((ends[0], ends[1]))
    return tuple(out)


def printed_leader_trajectory(t: object) -> np.ndarray:
    """Eq. (8) as printed, read literally: radians, min-max normalised over one period.

    ``hip = N(0.5 cos t + 0.2 sin 3t) * 2.3 + 2.6``, ``knee = N(0.3 cos 3t - 0.5 sin 2t) * 1.6``,
    with ``N(x) = (x - min x) / (max x - min x)`` over the signals' common period ``2 pi`` [s] (so
    ``N`` maps to ``[0, 1]`` and does not depend on the sampled window). See ``docs/errata.md``:
    read this way the hip lies in ``[2.6, 4.9]`` rad, outside the hip's range of motion.

    Args:
        t: Time [s], any shape.

    Returns:
        Angles (hip, knee) [rad], shape ``t.shape + (2,)``.
    """
    t = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise ShapeError(f"t contains non-finite values: {t.tolist()}")
    (h_lo, h_hi), (k_lo, k_hi) = _leader_extremes()
    hip, knee = _leader_raw(t)
    return np.stack(
        [(hip - h_lo) / (h_hi - h_lo) * 2.3 + 2.6, (knee - k_lo) / (k_hi - k_lo) * 1.6], axis=-1
    )


__all__ = [
    "KNEE_FLIP",
    "AnalyticLeg",
    "PrintedMatrices",
    "corrected_coriolis_matrix",
    "corrected_gravity",
    "corrected_mass_matrix",
    "printed_coriolis_matrix",
    "printed_gravity",
    "printed_leader_trajectory",
    "printed_mass_matrix",
    "printed_matrices",
]
