"""Parameters files: a subject and a device from TOML or YAML (``urdf/default.toml``'s format).

``[subject]`` holds either the leg's parameters (``m_t``, ``l_t``, ...) or ``body_mass`` and
``height`` (Winter's table); ``[device]`` overrides Table 1 (ranges of motion in degrees as
``hip_rom_deg`` / ``knee_rom_deg``). Files are UTF-8, bounded in size, and YAML without aliases
(:mod:`exo_pin.model.text_files`); every value is validated by :class:`LegParameters` /
:class:`DeviceParameters`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from exo_pin.exceptions import ParameterError
from exo_pin.model.limits import ROM_SPAN_MIN_DEG
from exo_pin.model.parameters import DeviceParameters, LegParameters, subject_from_anthropometry
from exo_pin.model.text_files import PARAMETERS_MAX_BYTES, load_yaml, read_text


@dataclass(frozen=True)
class ParameterFile:
    """A subject and a device read from a parameters file (TOML or YAML)."""

    leg: LegParameters
    device: DeviceParameters = field(default_factory=DeviceParameters)


_SUBJECT_KEYS = {f.name for f in fields(LegParameters)}
_DEVICE_KEYS = {f.name for f in fields(DeviceParameters)} - {"rom_lower", "rom_upper"}


def _device_from_mapping(table: Mapping[str, Any]) -> DeviceParameters:
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key in ("hip_rom_deg", "knee_rom_deg"):
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError) as exc:
                raise ParameterError(
                    f"device.{key}={value!r} must be [min, max] in degrees"
                ) from exc
            for end in (lo, hi):
                if not -360.0 <= end <= 360.0:
                    raise ParameterError(
                        f"device.{key}={value!r} deg: each end must lie in [-360, 360] deg"
                    )
            if 0.0 < hi - lo <= ROM_SPAN_MIN_DEG:
                raise ParameterError(
                    f"device.{key}={value!r} spans only {hi - lo:g} deg, too small for a gait "
                    f"joint (at least {ROM_SPAN_MIN_DEG:g} deg); the values are degrees: "
                    "written in radians?"
                )
            kwargs[key] = (math.radians(lo), math.radians(hi))
        elif key in _DEVICE_KEYS:
            kwargs[key] = value
        else:
            valid = sorted(_DEVICE_KEYS | {"hip_rom_deg", "knee_rom_deg"})
            raise ParameterError(f"unknown device key {key!r}; valid keys: {valid}")
    defaults = DeviceParameters()
    hip = kwargs.pop("hip_rom_deg", (defaults.rom_lower[0], defaults.rom_upper[0]))
    knee = kwargs.pop("knee_rom_deg", (defaults.rom_lower[1], defaults.rom_upper[1]))
    return DeviceParameters(rom_lower=(hip[0], knee[0]), rom_upper=(hip[1], knee[1]), **kwargs)


def parameters_from_mapping(data: Mapping[str, Any]) -> ParameterFile:
    """Build leg and device parameters from a parsed parameters file.

    The mapping has a ``[subject]`` table, either explicit (``m_t, m_s, l_t, l_s, l_ct, l_cs, I_t,
    I_s``, optional ``name``) or anthropometric (``body_mass`` [kg], ``height`` [m], optional
    ``name``), and an optional ``[device]`` table (``DeviceParameters`` fields; the range of motion
    as ``hip_rom_deg = [min, max]`` and ``knee_rom_deg`` in degrees).
    """
    unknown = set(data) - {"subject", "device"}
    if unknown:
        raise ParameterError(
            f"unknown top-level tables {sorted(unknown)}; expected 'subject', 'device'"
        )
    device = _device_from_mapping(data.get("device", {}))
    subject = dict(data.get("subject", {}))
    if not subject:
        raise ParameterError("the parameters file has no [subject] table")
    if "body_mass" in subject or "height" in subject:
        extra = set(subject) - {"body_mass", "height", "name"}
        if extra:
            raise ParameterError(
                "an anthropometric subject takes body_mass, height and name; "
                f"got also {sorted(extra)}"
            )
        if "body_mass" not in subject or "height" not in subject:
            raise ParameterError(
                "an anthropometric subject needs both body_mass [kg] and height [m]"
            )
        leg = subject_from_anthropometry(
            subject["body_mass"], subject["height"], device, name=subject.get("name")
        )
    else:
        extra = set(subject) - _SUBJECT_KEYS
        if extra:
            raise ParameterError(
                f"unknown subject keys {sorted(extra)}; valid: {sorted(_SUBJECT_KEYS)}"
            )
        missing = _SUBJECT_KEYS - {"name"} - set(subject)
        if missing:
            raise ParameterError(f"subject is missing {sorted(missing)}")
        leg = LegParameters(**subject)
    return ParameterFile(leg=leg, device=device)


def load_parameters(path: str | Path) -> ParameterFile:
    """Read a parameters file (``.toml``, ``.yaml``, ``.yml``); see ``parameters_from_mapping``.

    The file must be UTF-8 text of at most 1 MiB; YAML anchors and aliases are refused
    (:mod:`exo_pin.model.text_files`).
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"parameters file {str(path)!r} does not exist")
    text = read_text(path, ParameterError, "parameters file", PARAMETERS_MAX_BYTES)
    if path.suffix == ".toml":
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{path}: invalid TOML: {exc}") from exc
    elif path.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = load_yaml(text) or {}
        except yaml.YAMLError as exc:
            raise ParameterError(f"{path}: invalid YAML: {exc}") from exc
    else:
        raise ParameterError(
            f"{path}: unknown parameters format {path.suffix!r}; use .toml or .yaml"
        )
    if not isinstance(data, Mapping):
        raise ParameterError(
            f"{path}: expected a mapping at the top level, got {type(data).__name__}"
        )
    try:
        return parameters_from_mapping(data)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from exc
