"""Leg and device parameters: validation, anthropometry, parameter files, immutability."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

import exo_pin
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import DEFAULT_PARAMETERS
from exo_pin.model.parameter_files import load_parameters, parameters_from_mapping
from exo_pin.model.parameters import (
    WINTER_FOOT_AND_LEG,
    WINTER_THIGH,
    DeviceParameters,
    LegParameters,
    subject_from_anthropometry,
)

VALID = {
    "m_t": 9.0,
    "m_s": 5.0,
    "l_t": 0.43,
    "l_s": 0.43,
    "l_ct": 0.19,
    "l_cs": 0.25,
    "I_t": 0.17,
    "I_s": 0.16,
}


def leg(**changes: object) -> LegParameters:
    return LegParameters(**{**VALID, **changes})  # type: ignore[arg-type]


# --- LegParameters validation ---------------------------------------------------------------------
@pytest.mark.parametrize("field", sorted(VALID))
@pytest.mark.parametrize("value", [0.0, -1.5, math.nan, math.inf])
def test_non_positive_or_non_finite_values_name_field_and_value(field, value):
    with pytest.raises(ParameterError, match=rf"^{field}={re.escape(repr(float(value)))} must be"):
        leg(**{field: value})


@pytest.mark.parametrize("value", [True, "9.0", None, [1.0]])
def test_non_numbers_are_rejected(value):
    with pytest.raises(
        ParameterError, match=rf"m_t={re.escape(repr(value))} must be a real number"
    ):
        leg(m_t=value)


def test_com_outside_segment():
    with pytest.raises(ParameterError, match=r"l_ct=0\.5 puts the thigh's centre of mass outside"):
        leg(l_ct=0.5)
    with pytest.raises(ParameterError, match=r"l_cs=0\.44 .*shank.*expected 0 < l_cs <= l_s=0\.43"):
        leg(l_cs=0.44)
    assert leg(l_ct=0.43).l_ct == 0.43  # the end of the segment itself is allowed


def test_inertia_over_physical_bound():
    # thigh bound: m_t * max(l_ct, l_t - l_ct)^2 = 9 * 0.24^2 = 0.5184 kg m^2
    assert leg(I_t=0.5184).I_t == 0.5184
    with pytest.raises(ParameterError, match=r"I_t=0\.52 violates the physical bound .* 0\.5184"):
        leg(I_t=0.52)
    with pytest.raises(ParameterError, match=r"I_s=1\.0 violates the physical bound for the shank"):
        leg(I_s=1.0)


def test_values_are_stored_as_float():
    p = leg(m_t=9, l_t=np.float32(0.5))
    assert type(p.m_t) is float and type(p.l_t) is float
    with pytest.raises(ParameterError, match="name=3"):
        leg(name=3)


# --- DeviceParameters -----------------------------------------------------------------------------
def test_device_defaults_are_table_1():
    d = DeviceParameters()
    assert d.transmission_ratio == (4.90, 4.44)
    assert d.max_torque == (33.8, 30.6)
    assert d.max_velocity == (7.12, 7.86)
    assert [math.degrees(x) for x in d.rom_lower] == pytest.approx([-10.0, 0.0])
    assert [math.degrees(x) for x in d.rom_upper] == pytest.approx([110.0, 135.0])
    np.testing.assert_allclose(d.motor_torque_limit, [33.8 / 4.90, 30.6 / 4.44])


def test_rom_min_not_below_max():
    with pytest.raises(
        ParameterError, match=r"range of motion of the knee: min=1\.0 rad >= max=1\.0"
    ):
        DeviceParameters(rom_lower=(0.0, 1.0), rom_upper=(1.0, 1.0))
    with pytest.raises(
        ParameterError, match=r"range of motion of the hip: min=2\.0 rad >= max=1\.9"
    ):
        DeviceParameters(rom_lower=(2.0, 0.0), rom_upper=(1.9, 2.0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_torque": (33.8, 0.0)}, r"max_torque\[knee\]=0\.0 must be finite and > 0"),
        ({"max_velocity": (-1.0, 7.0)}, r"max_velocity\[hip\]=-1\.0 must be finite and > 0"),
        ({"transmission_ratio": (4.9,)}, r"transmission_ratio=\(4\.9,\) must have exactly 2"),
        ({"max_torque": "ab"}, r"max_torque='ab' must be a \(hip, knee\) pair"),
        ({"damping": (0.1, -0.2)}, r"damping\[knee\]=-0\.2 must be >= 0"),
        ({"friction": (-0.5, 0.2)}, r"friction\[hip\]=-0\.5 must be >= 0"),
        ({"rom_lower": (math.nan, 0.0)}, r"rom_lower\[hip\]=nan must be finite"),
        ({"exo_thigh_mass": -1.0}, r"exo_thigh_mass=-1\.0 must be a number >= 0"),
        ({"link_radius": 0.0}, r"link_radius=0\.0 must be finite and > 0"),
    ],
)
def test_invalid_device_values(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        DeviceParameters(**kwargs)


# --- immutability --------------------------------------------------------------------------------
def test_stored_inputs_are_frozen_and_copied():
    """Parameters cannot be changed in place; inputs and outputs are copies, not shared."""
    p = leg()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m_t = 1.0  # type: ignore[misc]
    torque = [30.0, 20.0]
    d = DeviceParameters(max_torque=torque)  # type: ignore[arg-type]
    torque[0] = 999.0
    assert d.max_torque == (30.0, 20.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.max_torque = (1.0, 1.0)  # type: ignore[misc]
    limit = d.torque_limit
    limit[0] = 999.0
    assert d.torque_limit[0] == 30.0 and d.lower is not d.lower
    as_dict = p.as_dict()
    as_dict["m_t"] = -1.0
    assert p.m_t == 9.0
    changed = p.replace(m_t=10.0)
    assert (changed.m_t, p.m_t) == (10.0, 9.0)
    with pytest.raises(ParameterError, match="m_t=-1.0"):
        p.replace(m_t=-1.0)


def test_model_keeps_its_own_copies():
    """A loaded model's parameters, device and limits are frozen or fresh each time."""
    model = exo_pin.load_model()
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.parameters.m_t = 1.0  # type: ignore[misc]
    limits = model.limits
    limits.upper[0] = 100.0
    assert model.limits.upper[0] == pytest.approx(math.radians(110.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.limits.upper = np.zeros(2)  # type: ignore[misc]


# --- anthropometry -------------------------------------------------------------------------------
def test_winter_rows():
    """Winter (2009) Table 4.1: thigh and 'foot and leg' fractions."""
    assert (WINTER_THIGH.mass, WINTER_THIGH.com, WINTER_THIGH.gyration) == (0.100, 0.433, 0.323)
    assert (WINTER_FOOT_AND_LEG.mass, WINTER_FOOT_AND_LEG.com) == (0.061, 0.606)
    assert WINTER_FOOT_AND_LEG.gyration == 0.416
    assert WINTER_THIGH.length == pytest.approx(0.530 - 0.285)
    assert WINTER_FOOT_AND_LEG.length == pytest.approx(0.285 - 0.039)


def test_anthropometric_subject_values():
    """75 kg, 1.75 m, exo links 1.5 and 1.0 kg: combined masses, COMs and inertias by hand."""
    p = subject_from_anthropometry(75.0, 1.75)
    l_t, l_s = 0.245 * 1.75, 0.246 * 1.75
    assert (p.l_t, p.l_s) == pytest.approx((l_t, l_s))
    assert (p.m_t, p.m_s) == pytest.approx((7.5 + 1.5, 4.575 + 1.0))
    # thigh: human COM at 0.433 l_t, exo bar's at l_t / 2
    com_t = (7.5 * 0.433 * l_t + 1.5 * l_t / 2) / 9.0
    assert p.l_ct == pytest.approx(com_t)
    inertia_t = (
        7.5 * (0.323 * l_t) ** 2
        + 7.5 * (0.433 * l_t - com_t) ** 2
        + 1.5 * l_t**2 / 12
        + 1.5 * (l_t / 2 - com_t) ** 2
    )
    assert p.I_t == pytest.approx(inertia_t)
    bare = subject_from_anthropometry(
        75.0, 1.75, DeviceParameters(exo_thigh_mass=0.0, exo_shank_mass=0.0)
    )
    assert (bare.m_s, bare.l_cs) == pytest.approx((4.575, 0.606 * l_s))
    assert bare.I_s == pytest.approx(4.575 * (0.416 * l_s) ** 2)
    assert exo_pin.default_subject().as_dict() == {**p.as_dict(), "name": "default (75 kg, 1.75 m)"}


def test_anthropometry_rejects_bad_body():
    with pytest.raises(ParameterError, match=r"body_mass=-70\.0"):
        subject_from_anthropometry(-70.0, 1.75)
    with pytest.raises(ParameterError, match=r"height=0\.0"):
        subject_from_anthropometry(70.0, 0.0)


# --- parameter files -----------------------------------------------------------------------------
TOML_EXPLICIT = """
[subject]
name = "explicit"
m_t = 9.0
m_s = 5.0
l_t = 0.43
l_s = 0.43
l_ct = 0.19
l_cs = 0.25
I_t = 0.17
I_s = 0.16

[device]
max_torque = [30.0, 25.0]
hip_rom_deg = [-5.0, 100.0]
damping = [0.1, 0.2]
"""

YAML_EXPLICIT = """
subject:
  name: explicit
  m_t: 9.0
  m_s: 5.0
  l_t: 0.43
  l_s: 0.43
  l_ct: 0.19
  l_cs: 0.25
  I_t: 0.17
  I_s: 0.16
device:
  max_torque: [30.0, 25.0]
  hip_rom_deg: [-5.0, 100.0]
  damping: [0.1, 0.2]
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("name", "text"), [("p.toml", TOML_EXPLICIT), ("p.yaml", YAML_EXPLICIT)])
def test_toml_and_yaml_files(tmp_path, name, text):
    params = load_parameters(write(tmp_path, name, text))
    assert params.leg == leg(name="explicit")
    assert params.device.max_torque == (30.0, 25.0)
    assert params.device.damping == (0.1, 0.2)
    assert params.device.rom_lower[0] == pytest.approx(math.radians(-5.0))
    assert params.device.rom_upper == pytest.approx((math.radians(100.0), math.radians(135.0)))
    assert params.device.max_velocity == DeviceParameters().max_velocity  # default kept


def test_yml_suffix_and_anthropometric_file(tmp_path):
    params = load_parameters(write(tmp_path, "a.yml", "subject: {body_mass: 60, height: 1.6}\n"))
    assert params.leg == subject_from_anthropometry(60.0, 1.6)


def test_default_parameters_file_is_the_default_subject():
    params = load_parameters(DEFAULT_PARAMETERS)
    assert params.leg == exo_pin.default_subject()
    assert params.device == DeviceParameters()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[subject]\nbody_mass = 70\nheight = 1.7\nweight = 3\n", r"got also \['weight'\]"),
        ("[subject]\nbody_mass = 70\n", "needs both body_mass"),
        ("[subject]\nm_t = 9.0\nmass = 1\n", r"unknown subject keys \['mass'\]"),
        ("[subject]\nm_t = 9.0\n", r"subject is missing \['I_s', 'I_t', 'l_cs'"),
        ("[subjects]\nbody_mass = 70\n", r"unknown top-level tables \['subjects'\]"),
        ("[device]\nmax_torque = [1, 2]\n", "no \\[subject\\] table"),
        (
            "[subject]\nbody_mass = 70\nheight = 1.7\n[device]\ntorque = 3\n",
            r"unknown device key 'torque'; valid keys: \[",
        ),
        (
            "[subject]\nbody_mass = 70\nheight = 1.7\n[device]\nknee_rom_deg = 3\n",
            r"device.knee_rom_deg=3 must be \[min, max\] in degrees",
        ),
        (
            "[subject]\nbody_mass = 70\nheight = 1.7\n[device]\nknee_rom_deg = [90, 10]\n",
            "range of motion of the knee: min=1.5707",
        ),
        ("[subject]\nbody_mass = -70\nheight = 1.7\n", r"body_mass=-70\.0"),
        ("[subject\n", "invalid TOML"),
    ],
)
def test_invalid_files_name_the_problem(tmp_path, text, message):
    path = write(tmp_path, "bad.toml", text)
    with pytest.raises(ParameterError, match=message) as info:
        load_parameters(path)
    assert str(path) in str(info.value)


def test_file_format_errors(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        load_parameters(tmp_path / "missing.toml")
    with pytest.raises(ParameterError, match=r"unknown parameters format '\.json'"):
        load_parameters(write(tmp_path, "p.json", "{}"))
    with pytest.raises(ParameterError, match="invalid YAML"):
        load_parameters(write(tmp_path, "p.yaml", "subject: [1, 2\n"))
    with pytest.raises(ParameterError, match="expected a mapping at the top level, got list"):
        load_parameters(write(tmp_path, "p.yaml", "- 1\n- 2\n"))
    assert parameters_from_mapping({"subject": VALID}).leg == leg()


def test_the_light_wearer_file_is_the_suite_corner_on_the_default_device():
    """urdf/subjects/45kg_1.50m.toml: the default file with only the subject's mass and height
    changed (the 45 kg / 1.50 m figures of docs/safe_adaptation.md come from it)."""
    root = Path(__file__).resolve().parents[2]
    light = load_parameters(root / "urdf" / "subjects" / "45kg_1.50m.toml")
    default = load_parameters(root / "urdf" / "default.toml")
    assert light.device == default.device
    expected = subject_from_anthropometry(45.0, 1.50, default.device, name=light.leg.name)
    assert light.leg == expected and light.leg.name == "45 kg, 1.50 m"
    assert light.leg.m_t < default.leg.m_t and light.leg.l_t < default.leg.l_t
