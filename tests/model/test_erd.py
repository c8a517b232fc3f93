"""The analytic model on robots nobody here wrote: example-robot-data's double pendulum and human.

Mapping the double pendulum (``double_pendulum.urdf``) to the paper's leg (docs/model.md):

* Both joints are revolute about ``+x``; the links point *up* (``+z``) at ``q = 0``; gravity is
  ``-z``. Its sagittal plane is (y, z); ours is (x, z), so its ``y`` plays our ``x``.
* Zero configuration and knee sense: its angles are absolute-relative in one rotational sense, so
  ``q_hip = q1 + pi`` (pointing up is hanging down turned by half a turn) and ``q_knee = -q2``
  (our knee flexion is the opposite sense). Velocities and torques map with ``T = diag(1, -1)``:
  ``M_erd = T M T``, ``C_erd = T C T``, ``G_erd = T G``.
* Parameters: ``m`` from each link's inertial; ``l_t`` = joint2's placement along the link (its
  ``z``, 0.1 m); ``l_ct``, ``l_cs`` = the COMs' ``z``; ``I`` = ``Ixx`` about the COM (plus
  ``m c_y^2``). The ``x`` offsets of the COMs and of joint2 (0.0086, -0.0050, 0.023 m) lie along
  the rotation axis and do not change the planar dynamics; neither do products of inertia.
  ``l_s`` (not in the dynamics) is the far end of link2's mesh, 0.22 m.
* Link1's COM sits 2.17e-6 m off the link's line (``c_y``), which the paper's model cannot
  represent; it adds ``m1 g c_y1 cos(q1)`` to G (5.7e-6 N m at most). Link2's is 1.9e-10 m.
"""

from __future__ import annotations

import math

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin.exceptions import ParameterError
from exo_pin.model.analytic import KNEE_FLIP, AnalyticLeg

T = KNEE_FLIP


@pytest.fixture(scope="module")
def pendulum():
    """example-robot-data's double pendulum, checked to be laid out as the mapping assumes."""
    robot = example_robot_data.load("double_pendulum")
    model = robot.model
    assert model.nq == model.nv == 2
    for jid in (1, 2):
        assert model.joints[jid].shortname() == "JointModelRX"
        np.testing.assert_array_equal(model.jointPlacements[jid].rotation, np.eye(3))
    assert model.parents[2] == 1
    assert model.jointPlacements[2].translation[1] == 0.0  # joint2 on link1's line (x: on axis)
    np.testing.assert_array_equal(model.gravity.linear, [0.0, 0.0, -exo_pin.GRAVITY])
    return robot


def pendulum_leg(robot) -> tuple[exo_pin.LegParameters, np.ndarray]:
    """The mapped leg parameters, and each link's (m, c_y) off-line COM offset."""
    import trimesh

    model = robot.model
    link1, link2 = model.inertias[1], model.inertias[2]
    mesh = next(g for g in robot.visual_model.geometryObjects if g.parentJoint == 2).meshPath
    l_s = float(trimesh.load(mesh).bounds[1, 2])
    leg = exo_pin.LegParameters(
        m_t=float(link1.mass),
        m_s=float(link2.mass),
        l_t=float(model.jointPlacements[2].translation[2]),
        l_s=l_s,
        l_ct=float(link1.lever[2]),
        l_cs=float(link2.lever[2]),
        I_t=float(link1.inertia[0, 0] + link1.mass * link1.lever[1] ** 2),
        I_s=float(link2.inertia[0, 0] + link2.mass * link2.lever[1] ** 2),
        name="example-robot-data double_pendulum",
    )
    offsets = np.array([[link1.mass, link1.lever[1]], [link2.mass, link2.lever[1]]])
    return leg, offsets


def to_ours(q: np.ndarray) -> np.ndarray:
    """Double-pendulum angles (q1, q2) [rad] to ours: hip = q1 + pi, knee = -q2."""
    return np.array([q[0] + math.pi, -q[1]])


def test_double_pendulum_parameters(pendulum, assert_close):
    """The values read from the URDF (independent of the mapping code's arithmetic)."""
    leg, offsets = pendulum_leg(pendulum)
    assert_close(
        [leg.m_t, leg.m_s, leg.l_t, leg.l_ct, leg.l_cs],
        [0.26703, 0.33238, 0.1, 0.036012, 0.10088],
        atol=1e-12,
    )
    assert_close([leg.I_t, leg.I_s], [0.00040827, 0.0011753], atol=1e-11)
    assert leg.l_s == pytest.approx(0.22, abs=1e-6)
    assert_close(offsets[:, 1], [2.1727e-06, 1.9371e-10], atol=1e-15)


def test_analytic_matches_pinocchio_on_double_pendulum(pendulum, rng, assert_close):
    """Mapped analytic M, C, G equal Pinocchio's on the double pendulum to 1e-9 (1,000 states).

    G includes the off-line COM term; without it, G differs by at most sum m g |c_y| (5.7e-6 N m).
    """
    model = pendulum.model
    data = model.createData()
    leg, offsets = pendulum_leg(pendulum)
    analytic = AnalyticLeg(leg, gravity=-model.gravity.linear[2])
    g = exo_pin.GRAVITY
    bound = g * float(np.abs(offsets[:, 0] * offsets[:, 1]).sum())
    worst_plain = 0.0
    for _ in range(1000):
        q, v = rng.uniform(-math.pi, math.pi, 2), rng.uniform(-10.0, 10.0, 2)
        ctx = f"q={q.tolist()}, v={v.tolist()}"
        M = np.triu(pin.crba(model, data, q))
        M = M + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, v)
        G = pin.computeGeneralizedGravity(model, data, q)
        assert_close(T @ analytic.mass_matrix(to_ours(q)) @ T, M, atol=1e-9, what="M", context=ctx)
        assert_close(
            T @ analytic.coriolis_matrix(to_ours(q), T @ v) @ T, C, atol=1e-9, what="C", context=ctx
        )
        plain = T @ analytic.gravity(to_ours(q))
        off_line = np.array(
            [
                offsets[0, 0] * g * offsets[0, 1] * math.cos(q[0])
                + offsets[1, 0] * g * offsets[1, 1] * math.cos(q[0] + q[1]),
                offsets[1, 0] * g * offsets[1, 1] * math.cos(q[0] + q[1]),
            ]
        )
        assert_close(plain + off_line, G, atol=1e-9, what="G", context=ctx)
        worst_plain = max(worst_plain, float(np.abs(plain - G).max()))
    assert worst_plain <= bound * (1 + 1e-9)
    assert worst_plain > 0.5 * bound  # the off-line term is real, not numerical noise


def test_double_pendulum_upright_is_our_hanging_pose(pendulum, assert_close):
    """Pointing straight down (q1 = pi) is an equilibrium, as our q = 0 is, up to the COM offset."""
    model = pendulum.model
    G = pin.computeGeneralizedGravity(model, model.createData(), np.array([math.pi, 0.0]))
    assert_close(G, [0.0, 0.0], atol=1e-5)
    leg, _ = pendulum_leg(pendulum)
    assert_close(
        AnalyticLeg(leg).gravity(to_ours(np.array([math.pi, 0.0]))), [0.0, 0.0], atol=1e-12
    )


# --- the human model -----------------------------------------------------------------------------
def test_subject_from_example_robot_data_is_plausible(assert_close):
    """The human's right leg: masses, lengths, COMs and gyration radii in anthropometric ranges."""
    human = example_robot_data.load("human").model
    body_mass = sum(float(i.mass) for i in human.inertias)
    bare = exo_pin.subject_from_example_robot_data(add_exo=False)
    assert bare.m_t / body_mass == pytest.approx(0.10, abs=0.03)  # Winter: 0.100
    assert bare.m_s / body_mass == pytest.approx(0.061, abs=0.015)  # Winter: 0.061
    assert 0.3 < bare.l_t < 0.55 and 0.3 < bare.l_s < 0.55
    assert 0.35 < bare.l_ct / bare.l_t < 0.5  # Winter: 0.433
    assert 0.45 < bare.l_cs / bare.l_s < 0.65  # Winter: 0.606 (foot lumped in)
    for inertia, mass, length in ((bare.I_t, bare.m_t, bare.l_t), (bare.I_s, bare.m_s, bare.l_s)):
        assert 0.2 < math.sqrt(inertia / mass) / length < 0.45  # Winter: 0.323, 0.416
    # The shank's COM is the mass-weighted COM of the knee and foot bodies (forward kinematics).
    data = human.createData()
    pin.forwardKinematics(human, data, pin.neutral(human))
    knee, foot = human.getJointId("right_knee_Z"), human.getJointId("right_ankle_X")
    world = sum(
        human.inertias[j].mass * data.oMi[j].act(human.inertias[j].lever) for j in (knee, foot)
    )
    local = data.oMi[knee].actInv(world / (human.inertias[knee].mass + human.inertias[foot].mass))
    assert_close(bare.l_cs, -local[1], atol=1e-12)  # the leg points along the knee frame's -y
    assert_close(bare.m_s, human.inertias[knee].mass + human.inertias[foot].mass, atol=1e-12)


def test_subject_from_example_robot_data_adds_exo_and_is_symmetric(assert_close):
    """add_exo adds exactly the device's link masses; left and right legs are the same."""
    device = exo_pin.DeviceParameters(exo_thigh_mass=2.0, exo_shank_mass=1.25)
    bare = exo_pin.subject_from_example_robot_data(add_exo=False)
    worn = exo_pin.subject_from_example_robot_data(device=device)
    assert_close([worn.m_t - bare.m_t, worn.m_s - bare.m_s], [2.0, 1.25], atol=1e-12)
    assert (worn.l_t, worn.l_s) == (bare.l_t, bare.l_s)
    left = exo_pin.subject_from_example_robot_data("left", add_exo=False)
    assert_close(
        [left.m_t, left.m_s, left.l_t, left.l_s, left.l_ct, left.l_cs, left.I_t, left.I_s],
        [bare.m_t, bare.m_s, bare.l_t, bare.l_s, bare.l_ct, bare.l_cs, bare.I_t, bare.I_s],
        atol=1e-12,
    )
    model = exo_pin.load_model(worn)
    assert_close(model.gravity([0.0, 0.0]), [0.0, 0.0], atol=1e-12)
    with pytest.raises(ParameterError, match="side='middle'"):
        exo_pin.subject_from_example_robot_data("middle")
