"""Checks of a URDF's numbers before Pinocchio reads it: origins, inertials, limits in radians.

urdfdom reads ``nan`` as 0 and overflows on ``1e300``; these checks run on the XML first and
raise :class:`~exo_pin.exceptions.ModelError` naming the element and the value (limits in
:mod:`exo_pin.model.limits`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from exo_pin.exceptions import ModelError
from exo_pin.model.limits import URDF_COORDINATE_MAX_M, URDF_DEGREES_SUSPECT_RAD


def parse_float(what: str, text: str | None, default: str) -> float:
    try:
        return float(text if text is not None else default)
    except ValueError as exc:
        raise ModelError(f"{what}={text!r} is not a number") from exc


def _numbers(what: str, text: str | None, count: int) -> list[float]:
    """``count`` finite numbers from an attribute such as ``xyz="0 0 -0.4"`` (absent: zeros)."""
    if text is None:
        return [0.0] * count
    values = [parse_float(what, item, "nan") for item in text.split()]
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ModelError(f"{what}={text!r} must be {count} finite numbers")
    return values


def check_origins(root: ET.Element) -> None:
    """Every ``<origin xyz>`` finite and within ``URDF_COORDINATE_MAX_M`` of its frame."""
    for element in root.iter():
        origin = element.find("origin")
        if origin is None or element.tag not in ("joint", "inertial", "visual", "collision"):
            continue
        owner = f"<{element.tag} name={element.get('name')!r}>" if element.get("name") else ""
        what = f"{owner or f'<{element.tag}>'} <origin xyz>"
        xyz = _numbers(what, origin.get("xyz"), 3)
        _numbers(f"{owner or f'<{element.tag}>'} <origin rpy>", origin.get("rpy"), 3)
        if max(abs(v) for v in xyz) > URDF_COORDINATE_MAX_M:
            raise ModelError(
                f"{what}={origin.get('xyz')!r} m: a coordinate beyond {URDF_COORDINATE_MAX_M:g} m "
                "is not a leg (lengths are in metres)"
            )


def check_inertials(root: ET.Element) -> None:
    """Every link's mass finite and >= 0, its inertia tensor positive definite and physical.

    A rigid body's principal moments obey the triangle inequality (each at most the sum of the
    other two); a tensor that breaks it, or is not positive definite, has no body.
    """
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name")
        mass_el = inertial.find("mass")
        mass = parse_float(
            f"link {name!r} <mass value>", None if mass_el is None else mass_el.get("value"), "nan"
        )
        if not math.isfinite(mass) or mass < 0.0:
            raise ModelError(f"link {name!r} <mass value>={mass!r} must be finite and >= 0 [kg]")
        el = inertial.find("inertia")
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        raw = {
            k: parse_float(f"link {name!r} <inertia {k}>", None if el is None else el.get(k), "0")
            for k in keys
        }
        if not all(math.isfinite(v) for v in raw.values()):
            raise ModelError(f"link {name!r} <inertia> {raw} must be finite [kg m^2]")
        tensor = np.array(
            [
                [raw["ixx"], raw["ixy"], raw["ixz"]],
                [raw["ixy"], raw["iyy"], raw["iyz"]],
                [raw["ixz"], raw["iyz"], raw["izz"]],
            ]
        )
        moments = np.linalg.eigvalsh(tensor)
        scale = max(float(np.abs(moments).max()), 1e-300)
        if moments[0] <= -1e-12 * scale or (mass > 0.0 and moments[0] <= 0.0 < moments[-1]):
            raise ModelError(
                f"link {name!r} <inertia> {raw} is not positive definite (principal moments "
                f"{np.round(moments, 9).tolist()} kg m^2); a body's inertia has all moments > 0"
            )
        if moments[2] > (moments[0] + moments[1]) * (1.0 + 1e-9):
            raise ModelError(
                f"link {name!r} <inertia> {raw} violates the triangle inequality: the largest "
                f"principal moment {moments[2]:.6g} exceeds the sum of the other two "
                f"{moments[0] + moments[1]:.6g} kg m^2 (no rigid body has such an inertia)"
            )


def check_limits_are_radians(
    joints: tuple[str, ...], lower: list[float], upper: list[float]
) -> None:
    """Refuse a joint limit beyond one turn (``URDF_DEGREES_SUSPECT_RAD``): surely degrees."""
    for i, name in enumerate(joints):
        for key, value in (("lower", lower[i]), ("upper", upper[i])):
            if abs(value) > URDF_DEGREES_SUSPECT_RAD:
                raise ModelError(
                    f"joint {name!r} <limit {key}>={value!r} rad ({math.degrees(value):.6g} deg) "
                    f"is beyond one turn (|limit| <= 2 pi = {URDF_DEGREES_SUSPECT_RAD:.4g} rad): "
                    f"URDF limits are in radians; written in degrees? {value:g} deg = "
                    f"{math.radians(value):.6g} rad"
                )
