"""Leg and device parameters: the paper's symbols, validated and frozen.

The leg is the planar two-link model of the paper (Fig. 1b): a thigh of mass ``m_t`` [kg], length
``l_t`` [m], centre of mass at ``l_ct`` [m] from the hip and inertia ``I_t`` [kg m^2] about its
centre of mass, and a shank (foot lumped in) with ``m_s``, ``l_s``, ``l_cs`` (from the knee) and
``I_s``. These are the *combined* human segment plus exoskeleton link, as the dynamics see them.

The device is Table 1 of the paper: transmission ratios, maximum output torque and velocity, and
the range of motion of each joint. Joint order is always (hip, knee); angles are in radians.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError
from exo_pin.model.inertia import link_inertia
from exo_pin.model.limits import (
    BODY_MASS_KG,
    EXO_LINK_MASS_KG,
    HEIGHT_M,
    LINK_RADIUS_M,
    SEGMENT_LENGTH_M,
    SEGMENT_MASS_MAX_KG,
    check_range,
    check_rom,
)

#: Standard gravity [m/s^2].
GRAVITY = 9.81
#: Velocity scale of the smooth sign of Coulomb friction, ``tanh(v / FRICTION_SMOOTHING)`` [rad/s].
FRICTION_SMOOTHING = 0.01


def _check_positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ParameterError(f"{name}={value!r} must be a real number")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(f"{name}={value!r} must be finite and > 0")
    return value


def _check_pair(name: str, value: Any, positive: bool = True) -> tuple[float, float]:
    try:
        pair = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name}={value!r} must be a (hip, knee) pair of numbers") from exc
    if len(pair) != 2:
        raise ParameterError(f"{name}={value!r} must have exactly 2 entries (hip, knee)")
    for joint, v in zip(JOINTS, pair, strict=True):
        if not math.isfinite(v) or (positive and v <= 0.0):
            need = "finite and > 0" if positive else "finite"
            raise ParameterError(f"{name}[{joint}]={v!r} must be {need}")
    return (pair[0], pair[1])


@dataclass(frozen=True)
class LegParameters:
    """Planar two-link leg (thigh and shank), the paper's eq. (4)-(6) symbols.

    Attributes:
        m_t: Thigh mass [kg].
        m_s: Shank mass, foot lumped in [kg].
        l_t: Thigh length, hip to knee [m].
        l_s: Shank length, knee to ankle [m].
        l_ct: Distance from the hip to the thigh's centre of mass [m], in [0, l_t].
        l_cs: Distance from the knee to the shank's centre of mass [m], in [0, l_s].
        I_t: Thigh inertia about its centre of mass, flexion axis [kg m^2].
        I_s: Shank inertia about its centre of mass, flexion axis [kg m^2].
        name: A label for reports.

    Raises:
        ParameterError: a value is non-positive or non-finite, a mass or length is outside the
            plausible range of :mod:`exo_pin.model.limits`, a centre of mass lies outside its
            segment, or an inertia is outside ``(0, m * r_max^2]`` where ``r_max`` is the distance
            from the centre of mass to the farther end of the segment (all the mass lying within the
            circle around the centre of mass that reaches the segment's ends).
    """

    m_t: float
    m_s: float
    l_t: float
    l_s: float
    l_ct: float
    l_cs: float
    I_t: float
    I_s: float
    name: str = "subject"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "name":
                object.__setattr__(self, f.name, _check_positive(f.name, getattr(self, f.name)))
        if not isinstance(self.name, str):
            raise ParameterError(f"name={self.name!r} must be a string")
        for seg, mass, length in (("thigh", "m_t", "l_t"), ("shank", "m_s", "l_s")):
            check_range(
                mass, getattr(self, mass), (0.0, SEGMENT_MASS_MAX_KG), "kg", f"{seg} mass; grams?"
            )
            check_range(
                length, getattr(self, length), SEGMENT_LENGTH_M, "m", f"{seg} length; cm or mm?"
            )
        for seg, com, length, mass, inertia in (
            ("thigh", "l_ct", "l_t", "m_t", "I_t"),
            ("shank", "l_cs", "l_s", "m_s", "I_s"),
        ):
            c, ln = getattr(self, com), getattr(self, length)
            if c > ln:
                raise ParameterError(
                    f"{com}={c!r} puts the {seg}'s centre of mass outside the segment: "
                    f"expected 0 < {com} <= {length}={ln!r}"
                )
            bound = getattr(self, mass) * max(c, ln - c) ** 2
            value = getattr(self, inertia)
            if value > bound:
                raise ParameterError(
                    f"{inertia}={value!r} violates the physical bound for the {seg}: expected "
                    f"0 < {inertia} <= {mass} * max({com}, {length} - {com})^2 = {bound:.6g} kg m^2"
                )

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dictionary (a copy)."""
        return asdict(self)

    def replace(self, **changes: Any) -> LegParameters:
        """Return a validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def dynamic_parameters(self) -> np.ndarray:
        """Pinocchio's 20 inertial parameters (10 per link, hip link first).

        Each block is ``[m, m c_x, m c_y, m c_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` in the joint frame,
        inertia about the joint origin, as ``pin.Inertia.toDynamicParameters`` orders them, for the
        URDF this package generates (links along -z, flexion about y).
        """
        return np.concatenate(
            [
                link_inertia(self.m_t, self.l_ct, self.I_t, self.l_t).toDynamicParameters(),
                link_inertia(self.m_s, self.l_cs, self.I_s, self.l_s).toDynamicParameters(),
            ]
        )


@dataclass(frozen=True)
class DeviceParameters:
    """The exoskeleton's actuation and safety limits (the paper's Table 1), joint order (hip, knee).

    Attributes:
        transmission_ratio: Gear ratio of each joint's transmission [-].
        max_torque: Maximum output torque at the joint [N m].
        max_velocity: Maximum joint angular velocity [rad/s].
        rom_lower: Lower end of the range of motion [rad].
        rom_upper: Upper end of the range of motion [rad].
        damping: Viscous joint friction [N m s/rad] (0: none).
        friction: Coulomb joint friction level [N m] (0: none), simulated as the smooth
            ``friction * tanh(v / FRICTION_SMOOTHING)`` opposing the motion.
        exo_thigh_mass: Mass of the exoskeleton's thigh link, a uniform bar along the thigh [kg].
        exo_shank_mass: Mass of the exoskeleton's shank link, a uniform bar along the shank [kg].
        link_radius: Radius of the cylinders drawn for each link [m] (visual and collision only).

    Raises:
        ParameterError: a value is of the wrong type, non-finite or negative, a range of motion
            has ``min >= max`` or an end outside [-180, 180] deg, or an exo link mass or the link
            radius is outside the plausible range of :mod:`exo_pin.model.limits`.
    """

    transmission_ratio: tuple[float, float] = (4.90, 4.44)
    max_torque: tuple[float, float] = (33.8, 30.6)
    max_velocity: tuple[float, float] = (7.12, 7.86)
    rom_lower: tuple[float, float] = (math.radians(-10.0), 0.0)
    rom_upper: tuple[float, float] = (math.radians(110.0), math.radians(135.0))
    damping: tuple[float, float] = (0.0, 0.0)
    friction: tuple[float, float] = (0.0, 0.0)
    exo_thigh_mass: float = 1.5
    exo_shank_mass: float = 1.0
    link_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("transmission_ratio", "max_torque", "max_velocity"):
            object.__setattr__(self, name, _check_pair(name, getattr(self, name)))
        for name in ("rom_lower", "rom_upper"):
            object.__setattr__(self, name, _check_pair(name, getattr(self, name), positive=False))
        for name in ("damping", "friction"):
            pair = _check_pair(name, getattr(self, name), positive=False)
            for joint, d in zip(JOINTS, pair, strict=True):
                if d < 0:
                    raise ParameterError(f"{name}[{joint}]={d!r} must be >= 0")
            object.__setattr__(self, name, pair)
        for joint, lo, hi in zip(JOINTS, self.rom_lower, self.rom_upper, strict=True):
            check_rom("rom_lower", joint, lo)
            check_rom("rom_upper", joint, hi)
            if lo >= hi:
                raise ParameterError(
                    f"range of motion of the {joint}: min={lo!r} rad >= max={hi!r} rad; "
                    "expected min < max"
                )
        for name in ("exo_thigh_mass", "exo_shank_mass"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
                raise ParameterError(f"{name}={value!r} must be a number >= 0 [kg]")
            check_range(name, float(value), EXO_LINK_MASS_KG, "kg", "one exoskeleton link; grams?")
            object.__setattr__(self, name, float(value))
        radius = _check_positive("link_radius", self.link_radius)
        check_range("link_radius", radius, LINK_RADIUS_M, "m", "a drawn cylinder's radius")
        object.__setattr__(self, "link_radius", radius)

    @property
    def torque_limit(self) -> np.ndarray:
        """Maximum joint torque as an array (hip, knee) [N m] (a fresh copy)."""
        return np.array(self.max_torque)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Maximum joint velocity as an array (hip, knee) [rad/s] (a fresh copy)."""
        return np.array(self.max_velocity)

    @property
    def lower(self) -> np.ndarray:
        """Lower range-of-motion limit (hip, knee) [rad] (a fresh copy)."""
        return np.array(self.rom_lower)

    @property
    def upper(self) -> np.ndarray:
        """Upper range-of-motion limit (hip, knee) [rad] (a fresh copy)."""
        return np.array(self.rom_upper)

    @property
    def motor_torque_limit(self) -> np.ndarray:
        """Maximum torque at the motor, before the transmission (hip, knee) [N m]."""
        return self.torque_limit / np.array(self.transmission_ratio)

    def as_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dictionary (a copy)."""
        return asdict(self)


@dataclass(frozen=True)
class SegmentFractions:
    """One row of an anthropometric table (fractions of body mass and of height).

    Attributes:
        mass: Segment mass / body mass [-].
        length: Segment length / body height [-].
        com: Distance from the proximal joint to the centre of mass / segment length [-].
        gyration: Radius of gyration about the centre of mass / segment length [-].
    """

    mass: float
    length: float
    com: float
    gyration: float


#: Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009), Table 4.1.
#: Thigh: greater trochanter to femoral condyles (0.530 H - 0.285 H). "Foot and leg": femoral
#: condyles to medial malleolus (0.285 H - 0.039 H), with the foot lumped into the shank.
WINTER_THIGH = SegmentFractions(mass=0.100, length=0.245, com=0.433, gyration=0.323)
WINTER_FOOT_AND_LEG = SegmentFractions(mass=0.061, length=0.246, com=0.606, gyration=0.416)


def _combine(
    mass: float, com: float, inertia: float, exo_mass: float, length: float
) -> tuple[float, float, float]:
    """Add a uniform bar of ``exo_mass`` along a segment; return (mass, com, inertia about com)."""
    total = mass + exo_mass
    c = (mass * com + exo_mass * length / 2.0) / total
    inertia_c = (
        inertia
        + mass * (com - c) ** 2
        + exo_mass * length**2 / 12.0
        + exo_mass * (length / 2.0 - c) ** 2
    )
    return total, c, inertia_c


def subject_from_anthropometry(
    body_mass: float,
    height: float,
    device: DeviceParameters | None = None,
    *,
    thigh: SegmentFractions = WINTER_THIGH,
    shank: SegmentFractions = WINTER_FOOT_AND_LEG,
    name: str | None = None,
) -> LegParameters:
    """Build a leg from body mass and height with an anthropometric table, plus the exo's links.

    Args:
        body_mass: The person's body mass [kg].
        height: The person's standing height [m].
        device: Device whose link masses are added (uniform bars); default ``DeviceParameters()``.
        thigh: Thigh row of the table (default Winter's).
        shank: Shank row, foot lumped in (default Winter's "foot and leg").
        name: Label of the subject; default ``"anthropometric {body_mass} kg {height} m"``.

    Returns:
        The combined human + exoskeleton leg.

    Raises:
        ParameterError: ``body_mass`` outside 20-250 kg or ``height`` outside 1.0-2.5 m
            (:mod:`exo_pin.model.limits`), or not a positive finite number.
    """
    body_mass = check_range(
        "body_mass", _check_positive("body_mass", body_mass), BODY_MASS_KG, "kg", "grams?"
    )
    height = check_range(
        "height", _check_positive("height", height), HEIGHT_M, "m", "centimetres or millimetres?"
    )
    device = device if device is not None else DeviceParameters()
    segments = []
    for row, exo_mass in ((thigh, device.exo_thigh_mass), (shank, device.exo_shank_mass)):
        length = row.length * height
        mass = row.mass * body_mass
        inertia = mass * (row.gyration * length) ** 2
        segments.append((length, *_combine(mass, row.com * length, inertia, exo_mass, length)))
    (l_t, m_t, l_ct, I_t), (l_s, m_s, l_cs, I_s) = segments
    return LegParameters(
        m_t=m_t,
        m_s=m_s,
        l_t=l_t,
        l_s=l_s,
        l_ct=l_ct,
        l_cs=l_cs,
        I_t=I_t,
        I_s=I_s,
        name=name or f"anthropometric {body_mass:g} kg {height:g} m",
    )


def subject_from_example_robot_data(
    side: str = "right", device: DeviceParameters | None = None, *, add_exo: bool = True
) -> LegParameters:
    """Take the leg of ``example-robot-data``'s full-body ``human`` model, reduced to the plane.

    The model's legs point along -y, flexion is about z, forward is +x. The thigh is the
    ``{side}_hip_Y`` body; the shank is the ``{side}_knee_Z`` body with the foot (``{side}_ankle_X``
    body) lumped in by Pinocchio's spatial-inertia algebra. Each segment is projected on the
    sagittal plane: the centre of mass's distance along the segment is ``-c_y``; its small forward
    offset ``c_x`` is dropped from the lever and its ``m c_x^2`` moved into the inertia about the
    centre of mass, so the inertia about the proximal joint is unchanged (the gravity torque's zero
    shifts by ``atan(c_x / c_y)``, about 5 deg for the thigh). Segment lengths are the knee and
    ankle joint placements.

    Args:
        side: ``"left"`` or ``"right"``.
        device: Device whose link masses are added when ``add_exo``; default ``DeviceParameters()``.
        add_exo: Add the exoskeleton's link masses (uniform bars) to the human segments.

    Returns:
        The leg parameters.
    """
    if side not in ("left", "right"):
        raise ParameterError(f"side={side!r} must be 'left' or 'right'")
    import example_robot_data

    model = example_robot_data.load("human").model
    knee = model.getJointId(f"{side}_knee_Z")
    ankle = model.getJointId(f"{side}_ankle_Z")
    foot = model.getJointId(f"{side}_ankle_X")
    thigh_inertia = model.inertias[model.getJointId(f"{side}_hip_Y")]
    shank_inertia = model.inertias[knee] + model.jointPlacements[ankle].act(model.inertias[foot])
    l_t = float(-model.jointPlacements[knee].translation[1])
    l_s = float(-model.jointPlacements[ankle].translation[1])
    device = device if device is not None else DeviceParameters()
    out = []
    for inertia, length, exo_mass in (
        (thigh_inertia, l_t, device.exo_thigh_mass),
        (shank_inertia, l_s, device.exo_shank_mass),
    ):
        mass = float(inertia.mass)
        com = float(-inertia.lever[1])
        i_c = float(inertia.inertia[2, 2]) + mass * float(inertia.lever[0]) ** 2
        out.append(_combine(mass, com, i_c, exo_mass if add_exo else 0.0, length))
    (m_t, l_ct, I_t), (m_s, l_cs, I_s) = out
    return LegParameters(
        m_t=m_t,
        m_s=m_s,
        l_t=l_t,
        l_s=l_s,
        l_ct=l_ct,
        l_cs=l_cs,
        I_t=I_t,
        I_s=I_s,
        name=f"example-robot-data human ({side} leg)",
    )


#: The default subject: 75 kg, 1.75 m, Winter's table, with the default device's links.
def default_subject() -> LegParameters:
    """Return the default subject (75 kg, 1.75 m, Winter's table, default exoskeleton links)."""
    return subject_from_anthropometry(75.0, 1.75, name="default (75 kg, 1.75 m)")
