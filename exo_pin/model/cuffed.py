"""The wearer's leg and the exoskeleton as two chains coupled by cuffs (Pinocchio, two models).

The rigid model (:mod:`exo_pin.model.leg`) lumps the person's segment and the device's link into
one body per segment. Here they are separate: the **exoskeleton chain** (the device's own links,
uniform bars of ``DeviceParameters.exo_thigh_mass`` / ``exo_shank_mass`` along the segment, as
:func:`~exo_pin.model.parameters.subject_from_anthropometry` adds them) and the **human chain**
(the rest of each combined segment, :func:`split_leg`), each a planar two-joint Pinocchio model
hung from the same hip. The human knee axis may sit ``misalignment = (anterior, distal)`` [m]
from the exoskeleton's (in the exo thigh's frame at the donning posture ``q = 0``); the human
thigh runs hip to human knee, so it is ``sqrt((l_t + distal)^2 + anterior^2)`` long and lies at
``delta = atan2(anterior, l_t + distal)`` from the exo thigh when donned.

A cuff joins a point of an exo link to the point of the human segment that coincided with it at
donning (exo at ``q = 0``, human at ``(delta, delta)``: thigh through the human knee, shank
parallel to the exo shank). Points are planar: a point ``(f, d)`` of a link (``f`` forward, ``d``
down the link) with absolute angle ``theta`` and origin ``O`` lies at
``O + (f cos theta + d sin theta, f sin theta - d cos theta)`` (x forward, z up); the shank's
absolute angle is ``hip - knee``. The generalised force of a force ``F`` at a thigh point ``P`` is
``P_x F_z - P_z F_x`` on the hip; at a shank point ``P = K + S`` it adds ``S_z F_x - S_x F_z`` on
the knee. The cuffs' spring-damper law is :mod:`exo_pin.sim.cuffs`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import DeviceParameters, LegParameters

#: Largest knee-axis misalignment accepted per direction [m] (a few centimetres; Schiele and van
#: der Helm 2006 report up to about 10 cm of joint-axis offset in worn orthoses).
MAX_MISALIGNMENT_M = 0.1
#: Smallest exoskeleton link mass the cuffed model accepts [kg] (a massless link has no dynamics).
MIN_EXO_LINK_MASS_KG = 0.05


def split_leg(leg: LegParameters, device: DeviceParameters) -> tuple[LegParameters, LegParameters]:
    """Split a combined leg into the exoskeleton's links and the person's segments.

    The exact inverse of how the subjects are built: each exo link is a uniform bar of the
    device's link mass along the whole segment (centre of mass at mid-length, inertia
    ``m l^2 / 12``); the person's segment is the rest (mass, centre of mass and inertia about it,
    by the parallel-axis theorem), so the two add back to ``leg`` exactly.

    Args:
        leg: The combined (person + device) leg.
        device: The device whose link masses are split off.

    Returns:
        ``(exo, human)`` leg parameters with the same segment lengths.

    Raises:
        ParameterError: a device link lighter than :data:`MIN_EXO_LINK_MASS_KG`, or a remainder that
            is not a valid segment (the device heavier than the combined segment).
    """
    exo_masses = (device.exo_thigh_mass, device.exo_shank_mass)
    for name, mass in zip(("exo_thigh_mass", "exo_shank_mass"), exo_masses, strict=True):
        if mass < MIN_EXO_LINK_MASS_KG:
            raise ParameterError(
                f"{name}={mass!r} kg: the cuffed wearer needs exoskeleton links of at least "
                f"{MIN_EXO_LINK_MASS_KG} kg (a massless link has no dynamics of its own)"
            )
    parts = []
    for seg, m, length, com, inertia, m_e in (
        ("thigh", leg.m_t, leg.l_t, leg.l_ct, leg.I_t, exo_masses[0]),
        ("shank", leg.m_s, leg.l_s, leg.l_cs, leg.I_s, exo_masses[1]),
    ):
        m_h = m - m_e
        if m_h <= 0.0:
            raise ParameterError(
                f"the {seg}'s combined mass {m!r} kg is not more than the exoskeleton link's "
                f"{m_e!r} kg; expected a person's segment on top of the device"
            )
        c_h = (m * com - m_e * length / 2.0) / m_h
        i_h = inertia - m_e * length**2 / 12.0 - m_e * (length / 2.0 - com) ** 2
        i_h -= m_h * (c_h - com) ** 2
        parts.append((m_h, c_h, i_h))
    (m_ht, c_ht, i_ht), (m_hs, c_hs, i_hs) = parts
    exo = LegParameters(
        m_t=exo_masses[0],
        m_s=exo_masses[1],
        l_t=leg.l_t,
        l_s=leg.l_s,
        l_ct=leg.l_t / 2.0,
        l_cs=leg.l_s / 2.0,
        I_t=exo_masses[0] * leg.l_t**2 / 12.0,
        I_s=exo_masses[1] * leg.l_s**2 / 12.0,
        name=f"{leg.name}: exoskeleton links",
    )
    try:
        human = leg.replace(
            m_t=m_ht, m_s=m_hs, l_ct=c_ht, l_cs=c_hs, I_t=i_ht, I_s=i_hs,
            name=f"{leg.name}: person",
        )  # fmt: skip
    except ParameterError as exc:
        raise ParameterError(
            f"the person's part of {leg.name!r} after removing the device's links is not a valid "
            f"segment: {exc}"
        ) from exc
    return exo, human


def link_point(ox: float, oz: float, theta: float, f: float, d: float) -> tuple[float, float]:
    """World position (x, z) [m] of the point ``(f, d)`` of a link at ``theta`` [rad] from ``O``."""
    c, s = math.cos(theta), math.sin(theta)
    return ox + f * c + d * s, oz + f * s - d * c


def least_squares_angles(
    residual: Callable[[np.ndarray], np.ndarray], start: np.ndarray, iterations: int, tol: float
) -> np.ndarray:
    """Gauss-Newton on ``residual(q)`` over two angles [rad] from ``start`` (forward-difference
    Jacobian), until a step is below ``tol`` or after ``iterations`` steps."""
    q = np.array(start, dtype=np.float64)
    eps = 1e-7
    for _ in range(iterations):
        r = residual(q)
        jac = np.empty((r.size, 2))
        for j in range(2):
            dq = np.zeros(2)
            dq[j] = eps
            jac[:, j] = (residual(q + dq) - r) / eps
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        q = q + step
        if np.max(np.abs(step)) < tol:
            break
    return q


@dataclass(frozen=True)
class Attachments:
    """Cuff attachment points in their links' frames, ``(f, d)`` [m] (see the module docstring).

    Attributes:
        exo_thigh: On the exo thigh, from the hip.
        exo_shank: On the exo shank, from the exo knee.
        human_thigh: On the human thigh, from the hip.
        human_shank: On the human shank, from the human knee.
    """

    exo_thigh: tuple[float, float]
    exo_shank: tuple[float, float]
    human_thigh: tuple[float, float]
    human_shank: tuple[float, float]


class CuffedLeg:
    """The exoskeleton chain and the human chain of one subject, and where the cuffs join them.

    Args:
        leg: The combined leg (what the rigid model simulates).
        device: The device (limits, friction and link masses).
        misalignment: Human knee axis minus the exo's, (anterior, distal) [m], each within
            :data:`MAX_MISALIGNMENT_M`.
        thigh_cuff: Distance of the thigh cuff from the hip, as a fraction of the thigh, in (0, 1).
        shank_cuff: Distance of the shank cuff from the knee, as a fraction of the shank, in (0, 1).
        armature: The actuators' reflected inertia at the exo joints (hip, knee) [kg m^2], >= 0
            (Pinocchio's ``model.armature`` of the exo chain).

    Attributes:
        exo: The exoskeleton's links (device friction at its joints).
        human: The person's segments (no device friction), thigh hip to human knee.
        delta: Angle of the human thigh from the exo thigh at donning [rad].
        attachments: The cuff points (:class:`Attachments`).
        exo_knee: Distance hip to exo knee [m]; ``human_knee``: hip to human knee [m].

    Raises:
        ParameterError: a misalignment or cuff position out of range (named), or a split that
            fails (:func:`split_leg`).
    """

    def __init__(
        self,
        leg: LegParameters,
        device: DeviceParameters,
        misalignment: tuple[float, float] = (0.0, 0.0),
        thigh_cuff: float = 0.5,
        shank_cuff: float = 0.5,
        armature: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        anterior, distal = (float(x) for x in misalignment)
        for name, value in (("anterior", anterior), ("distal", distal)):
            if not (math.isfinite(value) and abs(value) <= MAX_MISALIGNMENT_M):
                raise ParameterError(
                    f"misalignment {name}={value!r} m must be finite and within "
                    f"+-{MAX_MISALIGNMENT_M} m (a few centimetres)"
                )
        for name, frac in (("thigh_cuff", thigh_cuff), ("shank_cuff", shank_cuff)):
            if not (math.isfinite(frac) and 0.0 < frac < 1.0):
                raise ParameterError(f"{name}={frac!r} must be a fraction of the segment in (0, 1)")
        arm = np.array(armature, dtype=np.float64)
        if arm.shape != (2,) or not np.all(np.isfinite(arm)) or np.any(arm < 0) or arm.max() > 1:
            raise ParameterError(
                f"armature={armature!r} must be two finite reflected inertias in [0, 1] kg m^2"
            )
        exo_p, human_p = split_leg(leg, device)
        l_h = math.hypot(leg.l_t + distal, anterior)
        self.delta = math.atan2(anterior, leg.l_t + distal)
        human_p = human_p.replace(l_t=l_h, l_ct=min(human_p.l_ct, l_h))
        self.exo = load_model(exo_p, device)
        self.exo.model.armature[:] = arm
        self.exo.data = self.exo.model.createData()
        self.human = load_model(human_p, replace(device, damping=(0.0, 0.0), friction=(0.0, 0.0)))
        self.leg = leg
        self.misalignment = (anterior, distal)
        self.exo_knee = leg.l_t
        self.human_knee = l_h
        c_t, c_s = thigh_cuff * leg.l_t, shank_cuff * leg.l_s
        sd = math.sin(self.delta)
        self.attachments = Attachments(
            exo_thigh=(0.0, c_t),
            exo_shank=(0.0, c_s),
            human_thigh=(-c_t * sd, c_t * math.cos(self.delta)),
            human_shank=(-anterior, c_s - distal),
        )

    def points(
        self, q_exo: np.ndarray, q_human: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cuff points (x, z) [m]: exo thigh, exo shank, human thigh, human shank (each (2,))."""
        att = self.attachments
        e0, e1 = float(q_exo[0]), float(q_exo[1])
        h0, h1 = float(q_human[0]), float(q_human[1])
        ke = link_point(0.0, 0.0, e0, 0.0, self.exo_knee)
        kh = link_point(0.0, 0.0, h0, 0.0, self.human_knee)
        return (
            np.array(link_point(0.0, 0.0, e0, *att.exo_thigh)),
            np.array(link_point(*ke, e0 - e1, *att.exo_shank)),
            np.array(link_point(0.0, 0.0, h0, *att.human_thigh)),
            np.array(link_point(*kh, h0 - h1, *att.human_shank)),
        )

    def cuff_offsets(self, q_exo: np.ndarray, q_human: np.ndarray) -> np.ndarray:
        """Human point minus exo point of each cuff (thigh, shank) [m], shape (2, 2) (x, z)."""
        et, es, ht, hs = self.points(q_exo, q_human)
        return np.array([ht - et, hs - es])

    def rest_posture(self, q_exo: np.ndarray, iterations: int = 20) -> np.ndarray:
        """The human angles [rad] that leave the cuffs least stretched for exo angles ``q_exo``.

        Gauss-Newton on the four cuff offsets from ``q_exo + (delta, delta)``; with no
        misalignment it is ``q_exo`` exactly. Used as the episode's initial human posture.
        """
        q_exo = np.asarray(q_exo, dtype=np.float64)
        if self.misalignment == (0.0, 0.0):
            return q_exo.copy()
        return least_squares_angles(
            lambda qh: self.cuff_offsets(q_exo, qh).ravel(), q_exo + self.delta, iterations, 1e-13
        )

    def least_strain_exo(
        self, q_human: np.ndarray, q_start: np.ndarray | None = None, iterations: int = 30
    ) -> np.ndarray:
        """The exo angles [rad] that leave the cuffs least stretched for human angles ``q_human``.

        The inverse of :meth:`rest_posture`: Gauss-Newton on the four cuff offsets over the exo's
        two angles, from ``q_start`` (default ``q_human - (delta, delta)``, the donning relation).
        With no misalignment it is ``q_human`` exactly. With misalignment the four offsets
        cannot all vanish with two exo joints: what is left at this posture is the least
        stretch any two-joint exo can leave a person moving at ``q_human`` (the kinematic
        floor of transparency, :meth:`kinematic_floor`).
        """
        q_human = np.asarray(q_human, dtype=np.float64)
        if self.misalignment == (0.0, 0.0):
            return q_human.copy()
        start = q_human - self.delta if q_start is None else np.array(q_start, dtype=np.float64)
        return least_squares_angles(
            lambda qe: self.cuff_offsets(qe, q_human).ravel(), start, iterations, 1e-12
        )

    def kinematic_floor(self, q_human: np.ndarray, stiffness: float) -> np.ndarray:
        """Per posture of a human trajectory ``q_human`` (N, 2) [rad], the cuff force magnitudes
        (thigh, shank) [N] of springs of ``stiffness`` [N/m] with the exo at
        :meth:`least_strain_exo` (the least total strap energy): what any two-joint exo leaves on
        a person who moves as ``q_human``, before its own dynamics. Shape (N, 2)."""
        q_human = np.asarray(q_human, dtype=np.float64)
        out = np.empty((len(q_human), 2))
        qe = None
        for i, qh in enumerate(q_human):
            qe = self.least_strain_exo(qh, qe)  # warm start from the previous posture
            out[i] = stiffness * np.linalg.norm(self.cuff_offsets(qe, qh), axis=1)
        return out

    def chain_energy(
        self, q_exo: np.ndarray, v_exo: np.ndarray, q_human: np.ndarray, v_human: np.ndarray
    ) -> float:
        """Kinetic plus gravitational energy of both chains [J]: ``v^T M(q) v / 2`` with
        Pinocchio's CRBA (the actuators' reflected inertia, ``model.armature``, included) plus
        ``computePotentialEnergy``."""
        total = 0.0
        for chain, q, v in ((self.exo, q_exo, v_exo), (self.human, q_human, v_human)):
            q = np.asarray(q, dtype=np.float64)
            v = np.asarray(v, dtype=np.float64)
            mass = pin.crba(chain.model, chain.data, q)
            mass = np.triu(mass) + np.triu(mass, 1).T
            total += 0.5 * float(v @ mass @ v)
            total += float(pin.computePotentialEnergy(chain.model, chain.data, q))
        return total
