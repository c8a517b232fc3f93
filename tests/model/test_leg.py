"""Loading the leg into Pinocchio: sources, validation errors, read-back parameters, conventions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import exo_pin
from exo_pin.exceptions import ModelError, ShapeError
from exo_pin.model.leg import DEFAULT_URDF, as_joint_vector
from exo_pin.model.parameters import DeviceParameters
from exo_pin.model.urdf_gen import generate_urdf
from tools import cli, info

LEG_FIELDS = ("m_t", "m_s", "l_t", "l_s", "l_ct", "l_cs", "I_t", "I_s")


@pytest.fixture(scope="module")
def urdf_text() -> str:
    return generate_urdf(exo_pin.default_subject())


# --- sources -------------------------------------------------------------------------------------
def test_sources_give_the_same_dynamics(urdf_text, tmp_path, assert_close):
    path = tmp_path / "leg.urdf"
    path.write_text(urdf_text)
    models = [
        exo_pin.load_model(),
        exo_pin.load_model(DEFAULT_URDF),
        exo_pin.load_model(str(DEFAULT_URDF)),
        exo_pin.load_model(urdf_text),
        exo_pin.load_model(path),
        exo_pin.load_model(exo_pin.default_subject()),
    ]
    q, v, a = np.array([0.4, 1.1]), np.array([1.0, -2.0]), np.array([3.0, 4.0])
    for model in models[1:]:
        assert_close(
            model.inverse_dynamics(q, v, a), models[0].inverse_dynamics(q, v, a), atol=1e-9
        )
    assert models[0].source == str(DEFAULT_URDF)
    assert models[3].source == "<URDF text>"


@pytest.mark.parametrize("subject", range(6))
def test_parameters_read_back_equal_the_input(subjects, subject):
    leg = subjects[subject]
    read = exo_pin.load_model(leg).parameters
    for name in LEG_FIELDS:  # the URDF stores 12 significant digits
        assert getattr(read, name) == pytest.approx(getattr(leg, name), rel=1e-11, abs=0), name


def test_device_read_back_and_limits(assert_close):
    device = DeviceParameters(
        max_torque=(25.0, 20.0), rom_lower=(-0.1, 0.05), rom_upper=(1.6, 2.2), damping=(0.5, 0.25)
    )
    model = exo_pin.load_model(exo_pin.default_subject(), device)
    assert model.device.max_torque == (25.0, 20.0)
    assert model.device.damping == (0.5, 0.25)
    limits = model.limits
    assert_close(limits.lower, [-0.1, 0.05], atol=1e-12)
    assert_close(limits.upper, [1.6, 2.2], atol=1e-12)
    assert_close(limits.effort, [25.0, 20.0], atol=0.0)
    assert_close(limits.velocity, [7.12, 7.86], atol=0.0)
    default = exo_pin.load_model().limits
    assert_close(default.upper, [math.radians(110.0), math.radians(135.0)], atol=1e-11)


def test_conventions_by_kinematics(assert_close):
    """q = 0 hangs down; hip flexion swings the leg forward (+x); knee flexion swings it back."""
    model = exo_pin.load_model()
    p = model.parameters
    assert_close(model.points([0.0, 0.0]), [[0, 0], [0, -p.l_t], [0, -p.l_t - p.l_s]], atol=1e-12)
    assert_close(model.points([math.pi / 2, 0.0])[2], [p.l_t + p.l_s, 0.0], atol=1e-12)
    assert_close(model.points([0.0, math.pi / 2])[2], [-p.l_s, -p.l_t], atol=1e-12)
    # the shank's absolute angle is hip - knee
    hip, knee = 0.9, 0.4
    ankle = model.points([hip, knee])[2] - model.points([hip, knee])[1]
    assert_close(ankle, [p.l_s * math.sin(hip - knee), -p.l_s * math.cos(hip - knee)], atol=1e-12)
    # gravity pulls a flexed hip back down: positive torque needed to hold it
    assert model.gravity([0.5, 0.0])[0] > 0 and model.gravity([0.0, 0.5])[1] > 0


def test_summary_and_energy(default_model):
    text = default_model.summary()
    assert "hip: ROM [-10, 110] deg" in text and "knee: ROM [0, 135] deg" in text
    assert "m_t=9.000 kg" in text
    p = default_model.parameters
    hanging = -exo_pin.GRAVITY * (p.m_t * p.l_ct + p.m_s * (p.l_t + p.l_cs))
    assert default_model.energy([0.0, 0.0], [0.0, 0.0]) == pytest.approx(hanging, rel=1e-12)


# --- load errors ---------------------------------------------------------------------------------
def _swap(text: str, old: str, new: str, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


HIP_OPEN = '<joint name="hip_flexion" type="revolute">'
KNEE_OPEN = '<joint name="knee_flexion" type="revolute">'


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t[:-20], "malformed URDF"),
        (lambda t: _swap(t, "<robot", "<robut").replace("</robot>", "</robut>"), "root element"),
        (
            lambda t: _swap(t, 'name="hip_flexion" type', 'name="hip" type'),
            r"lacks the 'hip_flexion' joint; joints present: \['ankle_fixed', 'hip'",
        ),
        (
            lambda t: _swap(t, 'name="knee_flexion" type', 'name="knee" type'),
            "lacks the 'knee_flexion' joint",
        ),
        (
            lambda t: _swap(t, HIP_OPEN, '<joint name="hip_flexion" type="prismatic">'),
            "joint 'hip_flexion' has type 'prismatic'; expected 'revolute'",
        ),
        (
            lambda t: _swap(t, KNEE_OPEN, '<joint name="knee_flexion" type="continuous">'),
            "joint 'knee_flexion' has type 'continuous'; expected 'revolute'",
        ),
        (
            lambda t: _swap(
                t,
                '<joint name="ankle_fixed" type="fixed">',
                '<joint name="ankle_fixed" type="revolute">',
            ),
            r"extra actuated joints \['ankle_fixed'\]",
        ),
        (
            lambda t: _swap(t, '<axis xyz="0 1 0"/>', '<axis xyz="0 -1 0"/>'),
            r"'knee_flexion' axis \[0\.0, -1\.0, 0\.0\] .* must be \[0\.0, 1\.0, 0\.0\]",
        ),
        (
            lambda t: _swap(t, '<axis xyz="0 -1 0"/>', '<axis xyz="1 0 0"/>'),
            "'hip_flexion' axis",
        ),
        (
            lambda t: _swap(t, 'effort="33.8"', 'effort="lots"'),
            r"joint 'hip_flexion' <limit effort>='lots' is not a number",
        ),
        (
            lambda t: _swap(t, 'effort="33.8"', ""),
            r"<limit effort> missing or non-finite",
        ),
        (
            lambda t: _swap(t, 'lower="0"', 'lower="3"'),
            "range of motion of the knee: min=3.0 rad >= max",
        ),
        (
            lambda t: _swap(t, '<origin xyz="0 0 -0.42875"', '<origin xyz="0.05 0 -0.42875"'),
            r"the thigh's far end lies at \(x, z\) = \(0\.05, -0\.42875\)",
        ),
        (
            lambda t: _swap(t, '<origin xyz="0 0 -0.190436458333"', '<origin xyz="0 0 0.19"'),
            r"the thigh's centre of mass lies at \(x, z\) = \(0, 0\.19\)",
        ),
        (
            lambda t: _swap(t, '<mass value="9"/>', '<mass value="0"/>'),
            r"the thigh's m_t=0\.0 must be > 0 \[kg\]",
        ),
        (
            # ixx too, so the tensor stays a rigid body's (triangle inequality) and only the
            # planar bound I_t <= m_t max(l_ct, l_t - l_ct)^2 is broken
            lambda t: _swap(
                t,
                'ixx="0.167848127904" ixy="0" ixz="0" iyy="0.167848127904"',
                'ixx="9" ixy="0" ixz="0" iyy="9"',
            ),
            "the URDF's inertials are not a valid leg: I_t=9.0 violates the physical bound",
        ),
        (
            lambda t: _swap(t, '<link name="ankle"/>', '<link name="foot"/>').replace(
                '<child link="ankle"/>', '<child link="foot"/>'
            ),
            "lacks the 'ankle' link",
        ),
    ],
    ids=[
        "truncated",
        "root",
        "no-hip",
        "no-knee",
        "prismatic",
        "continuous",
        "extra-joint",
        "knee-axis",
        "hip-axis",
        "bad-limit",
        "no-effort",
        "rom",
        "knee-offset",
        "com-above",
        "zero-mass",
        "inertia-bound",
        "no-ankle",
    ],
)
def test_bad_urdf_raises_model_error(urdf_text, edit, message):
    with pytest.raises(ModelError, match=message):
        exo_pin.load_model(edit(urdf_text))


def test_bad_sources(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        exo_pin.load_model(tmp_path / "nope.urdf")
    with pytest.raises(ModelError, match=r"source=42 \(int\) must be None, a URDF path"):
        exo_pin.load_model(42)  # type: ignore[arg-type]


# --- input validation at the dynamics boundary ---------------------------------------------------
METHODS = {
    "forward_dynamics": 3,
    "inverse_dynamics": 3,
    "mass_matrix": 1,
    "coriolis_matrix": 2,
    "gravity": 1,
    "nonlinear_effects": 2,
    "energy": 2,
    "torque_regressor": 3,
    "points": 1,
}
BAD = [
    ([0.1, 0.2, 0.3], ShapeError, r"has shape \(3,\); expected \(2,\)"),
    ([[0.1, 0.2]], ShapeError, r"has shape \(1, 2\)"),
    (0.5, ShapeError, r"has shape \(\)"),
    ([np.nan, 0.0], ShapeError, "contains non-finite values"),
    ([np.inf, 0.0], ShapeError, "contains non-finite values"),
    (["0.1", "0.2"], ShapeError, "has dtype <U3; expected real numbers"),
    ([True, False], ShapeError, "has dtype bool"),
    ([1 + 2j, 0.0], ShapeError, "has dtype complex128"),
    ([None, 1.0], ShapeError, "has dtype object"),
]


@pytest.mark.parametrize("method", sorted(METHODS))
@pytest.mark.parametrize(("bad", "error", "message"), BAD)
def test_dynamics_inputs_are_validated(default_model, method, bad, error, message):
    good = [0.1, 0.2]
    n = METHODS[method]
    for position in range(n):
        args = [good] * n
        args[position] = bad
        with pytest.raises(error, match=message):
            getattr(default_model, method)(*args)


def test_accepted_inputs_are_copied(default_model):
    q = np.array([0.1, 0.2], dtype=np.float32)
    out = as_joint_vector("q", q)
    assert out.dtype == np.float64 and out is not q
    ints = as_joint_vector("q", [1, 2])
    assert ints.tolist() == [1.0, 2.0]
    assert default_model.gravity((0, 0)).shape == (2,)


# --- the info command ----------------------------------------------------------------------------
def test_exo_info_exit_code(capsys):
    assert info.main([]) == 0
    out = capsys.readouterr().out
    assert "dynamics check: max |aba(rnea(a)) - a| over 1000 random states" in out
    assert cli.main(["info"]) == 0


def test_exo_info_bad_urdf(tmp_path, capsys):
    bad = Path(tmp_path / "bad.urdf")
    bad.write_text("<robot>")
    assert info.main(["--urdf", str(bad)]) == 2
    assert "malformed URDF" in capsys.readouterr().err
