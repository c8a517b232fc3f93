"""Plausibility limits: what no person or exoskeleton has is refused, naming the value and range.

The physical checks of :class:`~exo_pin.model.parameters.LegParameters` (positive, finite, centre
of mass on the segment, inertia within its bound) accept a leg 175 m long or a body of 75 t; these
limits catch such unit mistakes (a height in centimetres, a mass in grams, a range of motion in
degrees where radians are expected) before they reach a URDF or an evaluation. They are wide on
purpose: every adult and every test rig in this project sits well inside them (see
``docs/model.md``, "Plausibility limits").

Each constant below documents its reason; the table is in ``docs/model.md``.
"""

from __future__ import annotations

import math

from exo_pin.exceptions import ParameterError

#: Body mass of an anthropometric subject [kg].
BODY_MASS_KG = (20.0, 250.0)
#: Height of an anthropometric subject [m].
HEIGHT_M = (1.0, 2.5)
#: Largest segment (human segment plus exo link) mass [kg].
SEGMENT_MASS_MAX_KG = 100.0
#: Segment length, hip to knee or knee to ankle [m].
SEGMENT_LENGTH_M = (0.01, 1.5)
#: Each end of a joint's range of motion [rad] (-360 to 360 deg: one turn either way).
ROM_RAD = (-2.0 * math.pi, 2.0 * math.pi)
#: A parameters file's ``hip_rom_deg`` / ``knee_rom_deg`` spanning no more than this [deg] was
#: most likely written in radians (2 pi: the span of any range given in radians).
ROM_SPAN_MIN_DEG = 2.0 * math.pi
#: Mass of one exoskeleton link [kg].
EXO_LINK_MASS_KG = (0.0, 30.0)
#: Radius of the drawn link cylinders [m].
LINK_RADIUS_M = (0.001, 0.5)
#: Largest coordinate in a URDF origin [m].
URDF_COORDINATE_MAX_M = 10.0
#: A URDF joint limit beyond this [rad] (one turn) is most likely written in degrees.
URDF_DEGREES_SUSPECT_RAD = 2.0 * math.pi


def check_range(name: str, value: float, bounds: tuple[float, float], unit: str, why: str) -> float:
    """Return ``value`` if it lies in ``bounds`` (inclusive), else raise :class:`ParameterError`.

    Args:
        name: The parameter's name, as the user wrote it.
        value: Its value (finite; the caller has checked the type).
        bounds: ``(low, high)`` accepted, inclusive.
        unit: Unit of ``value`` and ``bounds``, e.g. ``"kg"``.
        why: A hint naming the likely mistake, e.g. ``"a mass in grams?"``.
    """
    low, high = bounds
    if not low <= value <= high:
        raise ParameterError(
            f"{name}={value!r} {unit} is outside the plausible range [{low:g}, {high:g}] {unit}"
            f" ({why})"
        )
    return value


def check_rom(name: str, joint: str, value: float) -> float:
    """Check one end of a range of motion [rad] against ``ROM_RAD`` (message in rad and deg)."""
    if not ROM_RAD[0] <= value <= ROM_RAD[1]:
        raise ParameterError(
            f"{name}[{joint}]={value!r} rad ({math.degrees(value):.6g} deg) is outside the "
            f"plausible range [-360, 360] deg of a joint's range of motion (degrees where "
            "radians are expected?)"
        )
    return value
