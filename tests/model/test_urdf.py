"""URDF generation (``exo urdf``, ``--check``) and editing through yourdfpy."""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import exo_pin
from exo_pin.exceptions import ModelError, ParameterError
from exo_pin.model.leg import DEFAULT_PARAMETERS, DEFAULT_URDF
from exo_pin.model.parameter_files import load_parameters
from exo_pin.model.parameters import DeviceParameters
from exo_pin.model.urdf_edit import edit_urdf
from exo_pin.model.urdf_gen import generate_urdf
from tools import cli
from tools import urdf as urdf_tool


# --- generation and --check ----------------------------------------------------------------------
def test_committed_urdf_is_current(capsys):
    assert urdf_tool.main(["--check"]) == 0
    assert "is up to date" in capsys.readouterr().out
    assert cli.main(["urdf", "--check"]) == 0


def test_check_fails_on_a_stale_copy(tmp_path, capsys):
    out = tmp_path / "leg.urdf"
    assert urdf_tool.main(["--output", str(out)]) == 0
    assert urdf_tool.main(["--check", "--output", str(out)]) == 0
    # a hand edit makes the file stale
    out.write_text(out.read_text().replace('<mass value="9"/>', '<mass value="9.5"/>', 1))
    capsys.readouterr()
    assert urdf_tool.main(["--check", "--output", str(out)]) == 1
    assert "stale" in capsys.readouterr().err
    # so does a parameters file that changed after generation
    params = tmp_path / "p.toml"
    shutil.copy(DEFAULT_PARAMETERS, params)
    assert urdf_tool.main(["--params", str(params), "--output", str(out)]) == 0
    params.write_text(params.read_text().replace("body_mass = 75.0", "body_mass = 80.0"))
    assert urdf_tool.main(["--check", "--params", str(params), "--output", str(out)]) == 1
    # and a committed URDF copied elsewhere is not what that command would write (its header)
    copy = tmp_path / "copy.urdf"
    shutil.copy(DEFAULT_URDF, copy)
    assert urdf_tool.main(["--check", "--output", str(copy)]) == 1
    assert urdf_tool.main(["--check", "--output", str(tmp_path / "missing.urdf")]) == 1


def test_generated_header_names_the_command(tmp_path):
    committed = DEFAULT_URDF.read_text()
    assert "GENERATED FILE: do not edit by hand." in committed
    assert "     Regenerate with: exo urdf\n" in committed
    assert "Parameters: urdf/default.toml" in committed
    params, out = tmp_path / "p.yaml", tmp_path / "o.urdf"
    params.write_text("subject: {body_mass: 60, height: 1.6}\n")
    assert urdf_tool.main(["--params", str(params), "-o", str(out)]) == 0
    text = out.read_text()
    # XML comments cannot contain "--": the exact command goes in a processing instruction
    assert f'<?exo-pin regenerate="exo urdf --params {params} --output {out}"?>\n' in text
    assert "Regenerate with: the command in the <?exo-pin regenerate ...?> line above" in text
    exo_pin.load_model(out)


def test_header_text_is_comment_safe():
    """A subject name or source with "--" (illegal in XML comments) still gives a valid URDF."""
    leg = exo_pin.default_subject().replace(name="trial --3-")
    text = generate_urdf(leg, source="a--b.toml", command="exo urdf -o x.urdf")
    assert "Regenerate with: exo urdf -o x.urdf\n" in text and "<?exo-pin" not in text
    assert "Subject: trial - -3- \n" in text and "a- -b.toml" in text
    exo_pin.load_model(text)
    with pytest.raises(ParameterError, match="cannot contain '\\?>'"):
        generate_urdf(leg, command="exo urdf ?>")


def test_bad_parameters_file_exits_2(tmp_path, capsys):
    params = tmp_path / "bad.toml"
    params.write_text("[subject]\nbody_mass = -1\nheight = 1.7\n")
    assert urdf_tool.main(["--params", str(params), "-o", str(tmp_path / "o.urdf")]) == 2
    assert "body_mass=-1.0" in capsys.readouterr().err
    assert not (tmp_path / "o.urdf").exists()


def test_generated_urdf_carries_device_limits_geometry_and_transmissions():
    leg = exo_pin.default_subject()
    device = DeviceParameters(
        max_torque=(20.0, 15.0),
        max_velocity=(5.0, 6.0),
        rom_lower=(-0.2, 0.1),
        rom_upper=(1.5, 2.0),
        damping=(0.3, 0.4),
        transmission_ratio=(5.5, 6.5),
    )
    text = generate_urdf(leg, device)
    assert generate_urdf(leg, device) == text  # deterministic
    root = ET.fromstring(text)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for i, name in enumerate(("hip_flexion", "knee_flexion")):
        limit = joints[name].find("limit")
        values = [float(limit.get(k)) for k in ("lower", "upper", "effort", "velocity")]
        expected = [device.rom_lower[i], device.rom_upper[i]]
        expected += [device.max_torque[i], device.max_velocity[i]]
        np.testing.assert_allclose(values, expected, rtol=1e-12)
        assert float(joints[name].find("dynamics").get("damping")) == device.damping[i]
    assert joints["hip_flexion"].find("axis").get("xyz") == "0 -1 0"
    assert joints["knee_flexion"].find("axis").get("xyz") == "0 1 0"
    for link, length in (("thigh", leg.l_t), ("shank", leg.l_s)):
        element = root.find(f"link[@name='{link}']")
        for tag in ("visual", "collision"):
            cylinder = element.find(f"{tag}/geometry/cylinder")
            assert float(cylinder.get("length")) == pytest.approx(length, rel=1e-12)
    ratios = {
        t.find("joint").get("name"): float(t.find("actuator/mechanicalReduction").text)
        for t in root.findall("transmission")
    }
    assert ratios == {"hip_flexion": 5.5, "knee_flexion": 6.5}
    model = exo_pin.load_model(text)
    assert model.device.transmission_ratio == (5.5, 6.5)
    assert model.device.damping == (0.3, 0.4)
    np.testing.assert_allclose(model.limits.effort, [20.0, 15.0])
    np.testing.assert_allclose(model.model.upperPositionLimit, [1.5, 2.0])
    np.testing.assert_allclose(model.model.effortLimit, [20.0, 15.0])
    np.testing.assert_allclose(model.model.velocityLimit, [5.0, 6.0])


def test_committed_urdf_is_the_default_parameters():
    params = load_parameters(DEFAULT_PARAMETERS)
    read = exo_pin.load_model().parameters
    for name in ("m_t", "m_s", "l_t", "l_s", "l_ct", "l_cs", "I_t", "I_s"):
        assert getattr(read, name) == pytest.approx(getattr(params.leg, name), rel=1e-11), name


# --- editing -------------------------------------------------------------------------------------
def test_edit_mass_and_length_reloads_in_pinocchio(assert_close):
    before = exo_pin.load_model()
    edited = edit_urdf(DEFAULT_URDF, m_s=7.25, l_t=0.5)
    assert "Edited with exo_pin.edit_urdf (yourdfpy)" in edited
    after = exo_pin.load_model(edited)
    p, old = after.parameters, before.parameters
    assert (p.m_s, p.l_t) == (7.25, 0.5)
    for name in ("m_t", "l_s", "l_ct", "l_cs", "I_t", "I_s"):
        assert getattr(p, name) == pytest.approx(getattr(old, name), rel=1e-12), name
    assert after.model.inertias[after.knee_id].mass == 7.25
    assert_close(after.model.jointPlacements[after.knee_id].translation, [0.0, 0.0, -0.5], atol=0.0)
    assert_close(after.points([0.0, 0.0])[2], [0.0, -0.5 - old.l_s], atol=1e-12)
    # the dynamics see the new values: the hanging leg's gravity stiffness about the hip
    eps = 1e-6
    stiffness = after.gravity([eps, 0.0])[0] / eps
    expected = exo_pin.GRAVITY * (p.m_t * p.l_ct + p.m_s * (p.l_t + p.l_cs))
    assert stiffness == pytest.approx(expected, rel=1e-6)
    # the drawn cylinder follows the length
    thigh = ET.fromstring(edited).find("link[@name='thigh']")
    assert float(thigh.find("visual/geometry/cylinder").get("length")) == 0.5


def test_edit_keeps_transmissions_limits_and_other_fields(assert_close):
    edited = edit_urdf(DEFAULT_URDF.read_text(), l_cs=0.3, I_t=0.2, l_s=0.45)
    root = ET.fromstring(edited)
    assert len(root.findall("transmission")) == 2
    model = exo_pin.load_model(edited)
    assert model.device.transmission_ratio == (4.90, 4.44)
    assert model.device.max_torque == (33.8, 30.6)
    assert_close(model.limits.upper, [math.radians(110.0), math.radians(135.0)], atol=1e-11)
    assert (model.parameters.l_cs, model.parameters.I_t, model.parameters.l_s) == (0.3, 0.2, 0.45)


def test_edit_errors_name_the_value(tmp_path):
    with pytest.raises(ParameterError, match=r"cannot edit 'mass'; editable fields"):
        edit_urdf(DEFAULT_URDF, mass=3.0)
    with pytest.raises(ParameterError, match=r"m_t=-2\.0 must be a finite number > 0"):
        edit_urdf(DEFAULT_URDF, m_t=-2.0)
    with pytest.raises(ParameterError, match="m_t=True"):
        edit_urdf(DEFAULT_URDF, m_t=True)
    with pytest.raises(ModelError, match=r"l_ct=0\.6 puts the thigh's centre of mass outside"):
        edit_urdf(DEFAULT_URDF, l_ct=0.6)
    with pytest.raises(ModelError, match="does not exist"):
        edit_urdf(tmp_path / "missing.urdf", m_t=3.0)
    with pytest.raises(ModelError, match="yourdfpy could not read"):
        edit_urdf("<robot name='x'><link", m_t=3.0)
