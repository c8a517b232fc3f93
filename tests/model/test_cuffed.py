"""The cuffed leg: the person/device split, the planar cuff kinematics, the donning posture."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.model.cuffed import CuffedLeg, link_point, split_leg
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import DeviceParameters, _combine, default_subject


def test_split_adds_back_to_the_combined_leg() -> None:
    leg, device = default_subject(), DeviceParameters()
    exo, human = split_leg(leg, device)
    for seg, m_e, length in (
        ("t", device.exo_thigh_mass, leg.l_t),
        ("s", device.exo_shank_mass, leg.l_s),
    ):
        m_h = getattr(human, f"m_{seg}")
        c_h = getattr(human, f"l_c{seg}")
        i_h = getattr(human, f"I_{seg}")
        total, com, inertia = _combine(m_h, c_h, i_h, m_e, length)
        assert total == pytest.approx(getattr(leg, f"m_{seg}"), rel=1e-12)
        assert com == pytest.approx(getattr(leg, f"l_c{seg}"), rel=1e-12)
        assert inertia == pytest.approx(getattr(leg, f"I_{seg}"), rel=1e-12)
        assert getattr(exo, f"m_{seg}") == m_e


def test_split_refuses_massless_exo_links() -> None:
    device = DeviceParameters(exo_thigh_mass=0.0)
    with pytest.raises(ParameterError, match=r"exo_thigh_mass=0.0 kg: the cuffed wearer needs"):
        split_leg(default_subject(), device)


def test_cuff_points_follow_pinocchio_kinematics() -> None:
    leg = CuffedLeg(default_subject(), DeviceParameters(), misalignment=(0.02, 0.01))
    rng = np.random.default_rng(1)
    for _ in range(5):
        q_e, q_h = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        knee_e = leg.exo.points(q_e)[1] - leg.exo.points(q_e)[0]
        knee_h = leg.human.points(q_h)[1] - leg.human.points(q_h)[0]
        np.testing.assert_allclose(link_point(0, 0, q_e[0], 0, leg.exo_knee), knee_e, atol=1e-12)
        np.testing.assert_allclose(link_point(0, 0, q_h[0], 0, leg.human_knee), knee_h, atol=1e-12)


def test_donned_cuffs_coincide_and_misalignment_offsets_the_knee() -> None:
    leg = CuffedLeg(default_subject(), DeviceParameters(), misalignment=(0.02, -0.01))
    offsets = leg.cuff_offsets(np.zeros(2), np.array([leg.delta, leg.delta]))
    np.testing.assert_allclose(offsets, 0.0, atol=1e-15)
    human_knee = link_point(0, 0, leg.delta, 0, leg.human_knee)
    np.testing.assert_allclose(human_knee, (0.02, -(leg.exo_knee - 0.01)), atol=1e-15)
    # flexing the knee with misalignment stretches the cuffs for any human posture ...
    q_e = np.array([0.3, 1.0])
    rest = leg.rest_posture(q_e)
    assert np.linalg.norm(leg.cuff_offsets(q_e, rest)) > 1e-3
    # ... and the rest posture is the least-stretched one
    for dq in ([1e-3, 0], [0, 1e-3], [-1e-3, 0], [0, -1e-3]):
        worse = np.linalg.norm(leg.cuff_offsets(q_e, rest + np.array(dq)))
        assert worse > np.linalg.norm(leg.cuff_offsets(q_e, rest))
    aligned = CuffedLeg(default_subject(), DeviceParameters())
    np.testing.assert_array_equal(aligned.rest_posture(q_e), q_e)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"misalignment": (0.2, 0.0)}, r"misalignment anterior=0.2 m must be finite and within"),
        ({"misalignment": (0.0, math.nan)}, r"misalignment distal=nan m"),
        ({"thigh_cuff": 1.0}, r"thigh_cuff=1.0 must be a fraction of the segment in \(0, 1\)"),
        ({"armature": (-0.1, 0.0)}, r"armature=\(-0.1, 0.0\) must be two finite"),
    ],
)
def test_bad_cuffed_leg_parameters_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        CuffedLeg(default_subject(), DeviceParameters(), **kwargs)


def test_the_chains_are_pinocchio_models_with_the_split_masses() -> None:
    model = load_model()
    leg = CuffedLeg(model.parameters, model.device, armature=(0.05, 0.04))
    total = sum(leg.exo.model.inertias[i].mass + leg.human.model.inertias[i].mass for i in (1, 2))
    assert total == pytest.approx(model.parameters.m_t + model.parameters.m_s, rel=1e-10)
    np.testing.assert_array_equal(leg.exo.model.armature, [0.05, 0.04])
    assert leg.human.device.friction == (0.0, 0.0)


def test_least_strain_exo_is_the_inverse_of_the_rest_posture_and_leaves_misalignment_strain() -> (
    None
):
    leg = CuffedLeg(default_subject(), DeviceParameters(), misalignment=(0.02, 0.0))
    q_h = np.array([0.4, 1.0])
    q_e = leg.least_strain_exo(q_h)
    left = np.linalg.norm(leg.cuff_offsets(q_e, q_h))
    # a local minimum of the total stretch over the exo's angles ...
    for dq in ([1e-3, 0], [0, 1e-3], [-1e-3, 0], [0, -1e-3]):
        assert np.linalg.norm(leg.cuff_offsets(q_e + np.array(dq), q_h)) > left
    # ... not zero with a flexed knee (four offsets, two exo joints), zero at donning
    assert left > 1e-3
    donned = np.array([leg.delta, leg.delta])
    np.testing.assert_allclose(
        leg.cuff_offsets(leg.least_strain_exo(donned), donned), 0, atol=1e-12
    )
    # the strain grows with the misalignment: about linearly for small offsets
    small = CuffedLeg(default_subject(), DeviceParameters(), misalignment=(0.01, 0.0))
    f_small = small.kinematic_floor(q_h[None, :], 5000.0)
    f_big = leg.kinematic_floor(q_h[None, :], 5000.0)
    assert np.linalg.norm(f_big) == pytest.approx(2 * np.linalg.norm(f_small), rel=0.05)
    np.testing.assert_allclose(
        f_big[0], 5000.0 * np.linalg.norm(leg.cuff_offsets(q_e, q_h), axis=1)
    )
    aligned = CuffedLeg(default_subject(), DeviceParameters())
    np.testing.assert_array_equal(aligned.least_strain_exo(q_h), q_h)
    np.testing.assert_array_equal(aligned.kinematic_floor(q_h[None, :], 5000.0), 0.0)
