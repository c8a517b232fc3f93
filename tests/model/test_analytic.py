"""The paper's eq. (4)-(6), printed and corrected, against Pinocchio; one test per erratum.

See docs/errata.md: every claim there names the test here that proves it.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.analytic import (
    KNEE_FLIP,
    AnalyticLeg,
    corrected_coriolis_matrix,
    corrected_gravity,
    corrected_mass_matrix,
    printed_coriolis_matrix,
    printed_gravity,
    printed_leader_trajectory,
    printed_mass_matrix,
    printed_matrices,
)
from exo_pin.model.parameters import GRAVITY, DeviceParameters
from exo_pin.model.urdf_gen import generate_urdf

N_STATES = 1000
TOL = 1e-9


# --- helpers -------------------------------------------------------------------------------------
class PinLeg:
    """Bare Pinocchio calls on a model (no exo_pin validation, so any URDF works)."""

    def __init__(self, model: pin.Model) -> None:
        self.model, self.data = model, model.createData()

    def mass(self, q: np.ndarray) -> np.ndarray:
        upper = np.triu(pin.crba(self.model, self.data, q))
        return upper + np.triu(upper, 1).T

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, q, v))

    def grav(self, q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def grav_jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravityDerivatives(self.model, self.data, q))


def paper_convention_leg(leg: exo_pin.LegParameters) -> PinLeg:
    """The same leg with the knee axis turned to the hip's (-y): the relative knee convention."""
    ours = generate_urdf(leg)
    flipped = ours.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 -1 0"/>')
    assert flipped.count('<axis xyz="0 -1 0"/>') == 2
    return PinLeg(pin.buildModelFromXML(flipped))


def states(rng: np.random.Generator, n: int = N_STATES) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random (q, v): angles over the whole circle [rad], velocities up to 10 rad/s."""
    return rng.uniform(-math.pi, math.pi, (n, 2)), rng.uniform(-10.0, 10.0, (n, 2))


def mdot(mass_matrix, q: np.ndarray, v: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """dM/dt along v by central finite differences."""
    return (mass_matrix(q + eps * v) - mass_matrix(q - eps * v)) / (2 * eps)


# --- corrected == Pinocchio ----------------------------------------------------------------------
def test_corrected_matrices_equal_pinocchio(subjects, rng, assert_close):
    """Corrected M, C, G equal CRBA, computeCoriolisMatrix, computeGeneralizedGravity to 1e-9."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        analytic = AnalyticLeg(leg)
        q, v = states(rng)
        M, C, G = analytic.mass_matrix(q), analytic.coriolis_matrix(q, v), analytic.gravity(q)
        for i in range(N_STATES):
            ctx = f"{leg.name}, q={q[i].tolist()}, v={v[i].tolist()}"
            assert_close(M[i], model.mass_matrix(q[i]), atol=TOL, what="M", context=ctx)
            assert_close(C[i], model.coriolis_matrix(q[i], v[i]), atol=TOL, what="C", context=ctx)
            assert_close(G[i], model.gravity(q[i]), atol=TOL, what="G", context=ctx)


def test_corrected_functions_equal_the_class_and_default_model(default_model, rng, assert_close):
    """The module functions are the class's; on the committed URDF, read-back parameters fit."""
    leg = default_model.parameters
    q, v = states(rng, 200)
    analytic = AnalyticLeg(leg)
    assert_close(corrected_mass_matrix(leg, q), analytic.mass_matrix(q), atol=0.0)
    assert_close(corrected_coriolis_matrix(leg, q, v), analytic.coriolis_matrix(q, v), atol=0.0)
    assert_close(corrected_gravity(leg, q), analytic.gravity(q), atol=0.0)
    for i in range(len(q)):
        assert_close(analytic.mass_matrix(q[i]), default_model.mass_matrix(q[i]), atol=TOL)
        assert_close(
            analytic.coriolis_matrix(q[i], v[i]),
            default_model.coriolis_matrix(q[i], v[i]),
            atol=TOL,
        )
        assert_close(analytic.gravity(q[i]), default_model.gravity(q[i]), atol=TOL)


def test_analytic_dynamics_and_energy_equal_pinocchio(subjects, rng, assert_close):
    """ABA, RNEA, nonlinear effects and energy of the closed form equal Pinocchio's."""
    for leg in subjects:
        model, analytic = exo_pin.load_model(leg), AnalyticLeg(leg)
        q, v = states(rng, 100)
        tau, a = rng.normal(0, 30, (100, 2)), rng.normal(0, 50, (100, 2))
        fd, rnea = analytic.forward_dynamics(q, v, tau), analytic.inverse_dynamics(q, v, a)
        nle, energy = analytic.nonlinear_effects(q, v), analytic.energy(q, v)
        for i in range(100):
            ctx = f"{leg.name}, q={q[i].tolist()}"
            assert_close(fd[i], model.forward_dynamics(q[i], v[i], tau[i]), atol=1e-8, context=ctx)
            assert_close(rnea[i], model.inverse_dynamics(q[i], v[i], a[i]), atol=TOL, context=ctx)
            assert_close(nle[i], model.nonlinear_effects(q[i], v[i]), atol=TOL, context=ctx)
            assert_close(energy[i], model.energy(q[i], v[i]), atol=TOL, context=ctx)
    assert isinstance(analytic.energy(q[0], v[0]), float)


def test_pinocchio_coriolis_is_the_christoffel_form(subjects, rng, assert_close):
    """Pinocchio's C equals C_kj = sum_i (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) v_i / 2.

    The derivatives of M are finite differences of Pinocchio's own CRBA, so this does not lean on
    our closed form. For 2 DOF the Christoffel C is the only C with C v right and dM/dt - 2C skew.
    """
    eps = 1e-6
    for leg in subjects:
        model = exo_pin.load_model(leg)
        q, v = states(rng, 50)
        for qi, vi in zip(q, v, strict=True):
            # d[i, k, j] = dM_kj / dq_i
            d = np.array(
                [
                    (model.mass_matrix(qi + eps * e) - model.mass_matrix(qi - eps * e)) / (2 * eps)
                    for e in np.eye(2)
                ]
            )
            christoffel = 0.5 * (
                np.einsum("ikj,i->kj", d, vi)
                + np.einsum("jki,i->kj", d, vi)
                - np.einsum("kij,i->kj", d, vi)
            )
            assert_close(model.coriolis_matrix(qi, vi), christoffel, atol=1e-7, context=str(qi))


def test_batches_and_validation(assert_close):
    """Batched calls equal per-state calls; bad inputs raise errors naming the value."""
    leg = exo_pin.default_subject()
    analytic = AnalyticLeg(leg)
    q = np.array([[0.1, 0.2], [0.5, 1.0], [-0.3, 2.0]])
    M = analytic.mass_matrix(q)
    assert M.shape == (3, 2, 2)
    for i in range(3):
        assert_close(M[i], analytic.mass_matrix(q[i]), atol=0.0)
    assert analytic.mass_matrix(q.reshape(3, 1, 2)).shape == (3, 1, 2, 2)
    with pytest.raises(ShapeError, match=r"shape \(3,\)"):
        analytic.mass_matrix([0.1, 0.2, 0.3])
    with pytest.raises(ShapeError, match="non-finite"):
        analytic.gravity([np.nan, 0.0])
    with pytest.raises(ShapeError, match="dtype"):
        analytic.gravity(["0.1", "0.2"])
    with pytest.raises(ParameterError, match="gravity='9.81'"):
        AnalyticLeg(leg, gravity="9.81")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="LegParameters"):
        AnalyticLeg({"m_t": 1.0})  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="needs v"):
        printed_coriolis_matrix(leg, [0.1, 0.2], use_velocities=True)


def test_gravity_constant_is_the_packages():
    """Analytic and Pinocchio share exo_pin.model.parameters.GRAVITY, along -z."""
    model = exo_pin.load_model()
    np.testing.assert_array_equal(model.model.gravity.linear, [0.0, 0.0, -GRAVITY])
    assert AnalyticLeg(exo_pin.default_subject()).g == GRAVITY


# --- errata --------------------------------------------------------------------------------------
def test_erratum_eq5_has_angles_where_velocities_are_meant(subjects, rng, assert_close):
    """Eq. (5) multiplies by theta, not theta-dot: as printed C ignores v, and is wrong at rest."""
    leg = subjects[0]
    ref = paper_convention_leg(leg)
    q = np.array([0.4, -0.9])  # paper convention: knee flexed
    zero = np.zeros(2)
    printed_at_rest = printed_coriolis_matrix(leg, q, zero)
    # Coriolis and centrifugal forces vanish at rest; the printed matrix does not.
    assert_close(ref.coriolis(q, zero), np.zeros((2, 2)), atol=0.0)
    assert np.abs(printed_at_rest).max() > 0.1
    # As printed, C does not depend on v at all (and has units N m, not N m s/rad).
    assert_close(printed_coriolis_matrix(leg, q, [5.0, -3.0]), printed_at_rest, atol=0.0)
    # With velocities in place of the angles, C v is right (paper-convention Pinocchio model).
    qs, vs = states(rng)
    for qi, vi in zip(qs, vs, strict=True):
        fixed = printed_coriolis_matrix(leg, qi, vi, use_velocities=True)
        assert_close(fixed @ vi, ref.coriolis(qi, vi) @ vi, atol=TOL, what="C v", context=str(qi))
    wrong = [
        np.abs(printed_coriolis_matrix(leg, qi, vi) @ vi - ref.coriolis(qi, vi) @ vi).max()
        for qi, vi in zip(qs, vs, strict=True)
    ]
    assert np.median(wrong) > 1.0


def test_erratum_eq5_is_not_the_christoffel_form(subjects, rng, assert_close):
    """Even with velocities, eq. (5) is another factorisation: dM/dt - 2C is not skew-symmetric.

    Its C v is right, but C differs from Pinocchio's (Christoffel) C, and the diagonal of
    dM/dt - 2C is ``(2 m_s l_t l_cs sin(theta_knee) theta_knee-dot, 0)``, not zero.
    """
    leg = subjects[0]
    ref = paper_convention_leg(leg)
    a = leg.m_s * leg.l_t * leg.l_cs
    qs, vs = states(rng, 200)
    for qi, vi in zip(qs, vs, strict=True):
        C = printed_coriolis_matrix(leg, qi, vi, use_velocities=True)
        N = mdot(lambda x: printed_mass_matrix(leg, x), qi, vi) - 2 * C
        assert_close(np.diag(N), [2 * a * math.sin(qi[1]) * vi[1], 0.0], atol=1e-7)
        assert_close(
            C - ref.coriolis(qi, vi),
            [[-a * math.sin(qi[1]) * vi[1], a * math.sin(qi[1]) * vi[0]], [0.0, 0.0]],
            atol=TOL,
        )
        # The Christoffel C in the paper's convention does give a skew dM/dt - 2C.
        ours = (
            KNEE_FLIP @ corrected_coriolis_matrix(leg, KNEE_FLIP @ qi, KNEE_FLIP @ vi) @ KNEE_FLIP
        )
        skew = mdot(lambda x: printed_mass_matrix(leg, x), qi, vi) - 2 * ours
        assert_close(skew + skew.T, np.zeros((2, 2)), atol=1e-7)
    # Not skew in general: pick a state with sin(theta_knee) v_knee far from zero.
    N = mdot(lambda x: printed_mass_matrix(leg, x), np.array([0.2, 1.0]), np.array([0.0, 3.0]))
    assert (
        abs(
            (N - 2 * printed_coriolis_matrix(leg, [0.2, 1.0], [0.0, 3.0], use_velocities=True))[
                0, 0
            ]
        )
        > 1.0
    )


def test_erratum_eq4_sign_of_off_diagonal_implies_relative_knee(subjects, rng, assert_close):
    """Printed M is exact for the relative knee (shank angle = hip + knee), not for knee flexion.

    It equals Pinocchio's CRBA of the leg whose knee axis is the hip's; in our convention (knee
    flexion positive) the off-diagonal changes sign and the diagonal stays.
    """
    for leg in subjects:
        ref = paper_convention_leg(leg)
        qs, _ = states(rng, 200)
        for q in qs:
            assert_close(printed_mass_matrix(leg, q), ref.mass(q), atol=TOL, context=str(q))
            theta = KNEE_FLIP @ q
            ours = corrected_mass_matrix(leg, q)
            assert_close(printed_mass_matrix(leg, theta), KNEE_FLIP @ ours @ KNEE_FLIP, atol=TOL)
            assert_close(np.diag(printed_mass_matrix(leg, q)), np.diag(ours), atol=TOL)
            assert_close(printed_mass_matrix(leg, q)[0, 1], -ours[0, 1], atol=TOL)
            if math.cos(q[1]) > 0:  # then the signs themselves differ, not only the formulas
                assert ours[0, 1] < 0 < printed_mass_matrix(leg, q)[0, 1]


def test_erratum_eq6_hip_term_has_cos_where_sin_belongs(subjects, assert_close):
    """Hanging down at rest is an equilibrium (G = 0); printed G wants m_s g l_cs at the hip."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        assert_close(model.gravity([0.0, 0.0]), [0.0, 0.0], atol=TOL)
        assert_close(
            model.forward_dynamics([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), [0.0, 0.0], atol=TOL
        )
        assert_close(
            printed_gravity(leg, [0.0, 0.0]), [leg.m_s * GRAVITY * leg.l_cs, 0.0], atol=TOL
        )


def test_erratum_eq6_hip_term_lacks_shank_mass_at_knee(subjects, rng, assert_close):
    """With cos -> sin, the printed hip row still misses exactly m_s g l_t sin(theta_hip)."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        qs, _ = states(rng, 300)
        for q in qs:
            hip, knee = q
            sin_fixed = leg.m_t * GRAVITY * leg.l_ct * math.sin(
                hip
            ) + leg.m_s * GRAVITY * leg.l_cs * math.sin(hip - knee)
            missing = model.gravity(q)[0] - sin_fixed
            assert_close(
                missing, leg.m_s * GRAVITY * leg.l_t * math.sin(hip), atol=TOL, context=str(q)
            )
            cos_error = printed_gravity(leg, q)[0] - sin_fixed
            assert_close(
                cos_error,
                leg.m_s * GRAVITY * leg.l_cs * (math.cos(hip - knee) - math.sin(hip - knee)),
                atol=TOL,
            )


def test_erratum_printed_m_and_g_use_different_knee_conventions(subjects, rng, assert_close):
    """Printed G's knee row is right for knee flexion (ours) and wrong for the relative knee.

    Printed M is right only for the relative knee (previous tests), so no one knee convention makes
    eq. (4) and eq. (6) both right: they are mutually inconsistent.
    """
    for leg in subjects:
        ours, ref = exo_pin.load_model(leg), paper_convention_leg(leg)
        qs, _ = states(rng, 300)
        knee_rows_ref = []
        for q in qs:
            assert_close(printed_gravity(leg, q)[1], ours.gravity(q)[1], atol=TOL, context=str(q))
            knee_rows_ref.append(abs(printed_gravity(leg, q)[1] - ref.grav(q)[1]))
            assert_close(
                ref.grav(q)[1], leg.m_s * GRAVITY * leg.l_cs * math.sin(q[0] + q[1]), atol=TOL
            )
        assert np.median(knee_rows_ref) > 0.1 * leg.m_s * GRAVITY * leg.l_cs
        q = np.array([0.3, 0.5])
        assert np.abs(printed_mass_matrix(leg, q) - ours.mass_matrix(q)).max() > 0.1


def test_erratum_printed_gravity_is_not_conservative(subjects, rng, assert_close):
    """Printed G is no potential's gradient (its Jacobian is not symmetric): energy is not kept.

    d G1 / d theta_knee - d G2 / d theta_hip = m_s g l_cs (sin + cos)(theta_hip - theta_knee); the
    true G's Jacobian (Pinocchio's gravity derivatives) is symmetric, it is V's Hessian.
    """
    eps = 1e-6
    for leg in subjects:
        ours = PinLeg(exo_pin.load_model(leg).model)
        for q in states(rng, 100)[0]:
            jac = np.column_stack(
                [
                    (printed_gravity(leg, q + eps * e) - printed_gravity(leg, q - eps * e))
                    / (2 * eps)
                    for e in np.eye(2)
                ]
            )
            rel = q[0] - q[1]
            expected = leg.m_s * GRAVITY * leg.l_cs * (math.sin(rel) + math.cos(rel))
            assert_close(jac[0, 1] - jac[1, 0], expected, atol=1e-6, context=str(q))
            dG = ours.grav_jacobian(q)
            assert_close(dG, dG.T, atol=TOL)


def test_printed_matrices_bundle(assert_close):
    """printed_matrices returns the three printed functions' values (v unused unless asked)."""
    leg, q, v = exo_pin.default_subject(), np.array([0.3, 0.8]), np.array([1.0, -2.0])
    out = printed_matrices(leg, q, v)
    assert_close(out.M, printed_mass_matrix(leg, q), atol=0.0)
    assert_close(out.C, printed_coriolis_matrix(leg, q), atol=0.0)
    assert_close(out.G, printed_gravity(leg, q), atol=0.0)
    fixed = printed_matrices(leg, q, v, use_velocities=True).C
    assert_close(fixed, printed_coriolis_matrix(leg, q, v, use_velocities=True), atol=0.0)


# --- eq. (8) -------------------------------------------------------------------------------------
def test_eq8_leader_is_2pi_periodic_and_min_max_normalised(assert_close):
    """Over one 2 pi s period, eq. (8) spans exactly hip [2.6, 4.9] rad and knee [0, 1.6] rad."""
    t = np.linspace(0.0, 2 * math.pi, 200001)
    theta = printed_leader_trajectory(t)
    assert theta.shape == (t.size, 2)
    assert_close(theta.min(axis=0), [2.6, 0.0], atol=1e-9)
    assert_close(theta.max(axis=0), [4.9, 1.6], atol=1e-9)
    assert_close(printed_leader_trajectory(t[:1000] + 2 * math.pi), theta[:1000], atol=1e-12)


def test_eq8_hip_lies_outside_the_range_of_motion():
    """Read literally (radians), the whole hip trajectory is above the hip's 110 deg limit.

    The knee stays inside [0, 135] deg, touching 0 at its minimum. No reading that shifts the hip by
    a multiple of 90 deg (either sign) fits it in [-10, 110] deg either; read as degrees, both
    joints would barely move (hip 2.6-4.9 deg, knee 0-1.6 deg).
    """
    device = DeviceParameters()
    theta = printed_leader_trajectory(np.linspace(0.0, 2 * math.pi, 20001))
    hip, knee = theta[:, 0], theta[:, 1]
    assert hip.min() > device.rom_upper[0]
    assert math.degrees(hip.min()) == pytest.approx(148.97, abs=0.01)
    assert math.degrees(hip.max()) == pytest.approx(280.75, abs=0.01)
    assert device.rom_lower[1] <= knee.min() and knee.max() < device.rom_upper[1]
    assert math.degrees(knee.max()) == pytest.approx(91.67, abs=0.01)
    for k in range(-4, 5):
        for sign in (1.0, -1.0):
            shifted = sign * hip + k * math.pi / 2
            inside = (shifted >= device.rom_lower[0]) & (shifted <= device.rom_upper[0])
            assert not inside.all(), (k, sign)


def test_eq8_velocity_is_within_table_1():
    """Eq. (8)'s peak speeds (1.85 hip, 2.00 knee rad/s) are under Table 1's 7.12 and 7.86 rad/s."""
    t = np.linspace(0.0, 2 * math.pi, 200001)
    speed = np.abs(np.gradient(printed_leader_trajectory(t), t, axis=0)).max(axis=0)
    assert speed == pytest.approx([1.845, 1.997], abs=2e-3)
    assert np.all(speed < DeviceParameters().velocity_limit)
