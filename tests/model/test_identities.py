"""Rigid-body identities, as Pinocchio's own tests check them, on the exoskeleton leg model."""

from __future__ import annotations

import math

import numpy as np
import pytest

import exo_pin
from exo_pin.model.integrate import rk4_step, semi_implicit_euler_step

DT = 1.0 / 2000.0  # physics step [s] (2 kHz)
DURATION = 10.0  # [s]
#: Energy drift allowed for RK4 at 2 kHz over 10 s, zero torque, no damping [J].
RK4_ENERGY_TOL = 1e-6


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` random (q [rad], v [rad/s], a [rad/s^2]) over the whole circle and beyond Table 1."""
    return (
        rng.uniform(-math.pi, math.pi, (n, 2)),
        rng.uniform(-10.0, 10.0, (n, 2)),
        rng.normal(0.0, 50.0, (n, 2)),
    )


def test_assert_close_prints_both_values(assert_close):
    """The comparison helper's failure message carries actual, expected and the difference."""
    assert_close([1.0, 2.0], [1.0, 2.0 + 1e-12], atol=1e-9)
    with pytest.raises(AssertionError) as info:
        assert_close([1.0, 2.5], [1.0, 2.0], atol=1e-9, what="tau", context="q=[0, 0]")
    message = str(info.value)
    assert "tau differs" in message and "q=[0, 0]" in message
    assert "2.5" in message and "2." in message and "max |diff|=5.000e-01" in message


def test_aba_inverts_rnea(subjects, rng, assert_close):
    """aba(q, v, rnea(q, v, a)) == a, and rnea(q, v, aba(q, v, tau)) == tau."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        q, v, a = random_states(rng, 300)
        for i in range(len(q)):
            tau = model.inverse_dynamics(q[i], v[i], a[i])
            assert_close(model.forward_dynamics(q[i], v[i], tau), a[i], atol=1e-8, rtol=1e-10)
            back = model.inverse_dynamics(q[i], v[i], model.forward_dynamics(q[i], v[i], a[i]))
            assert_close(back, a[i], atol=1e-9, rtol=1e-10, what="rnea(aba(tau))")


def test_rnea_is_m_a_plus_c_v_plus_g(subjects, rng, assert_close):
    """RNEA equals CRBA a + Coriolis v + gravity, and nonLinearEffects equals C v + G."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        q, v, a = random_states(rng, 200)
        for i in range(len(q)):
            C, G = model.coriolis_matrix(q[i], v[i]), model.gravity(q[i])
            expected = model.mass_matrix(q[i]) @ a[i] + C @ v[i] + G
            assert_close(model.inverse_dynamics(q[i], v[i], a[i]), expected, atol=1e-9)
            assert_close(model.nonlinear_effects(q[i], v[i]), C @ v[i] + G, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite(subjects, rng, assert_close):
    """CRBA's M is symmetric (Pinocchio's upper triangle, mirrored) and positive definite."""
    import pinocchio as pin

    for leg in subjects:
        model = exo_pin.load_model(leg)
        for q in random_states(rng, 300)[0]:
            M = model.mass_matrix(q)
            assert_close(M, M.T, atol=0.0)
            raw = np.array(pin.crba(model.model, model.data, q))
            assert_close(np.triu(M), np.triu(raw), atol=0.0)
            eig = np.linalg.eigvalsh(M)
            assert eig.min() > 0.0, (leg.name, q, eig)
            np.linalg.cholesky(M)


def test_mdot_minus_two_c_is_skew_symmetric(subjects, rng, assert_close):
    """N = dM/dt - 2 C(q, v) is skew-symmetric; dM/dt by central differences along v."""
    eps = 1e-6
    for leg in subjects:
        model = exo_pin.load_model(leg)
        q, v, _ = random_states(rng, 300)
        for i in range(len(q)):
            mdot = (model.mass_matrix(q[i] + eps * v[i]) - model.mass_matrix(q[i] - eps * v[i])) / (
                2 * eps
            )
            N = mdot - 2 * model.coriolis_matrix(q[i], v[i])
            assert_close(N + N.T, np.zeros((2, 2)), atol=1e-7, context=f"q={q[i]}, v={v[i]}")


def test_power_balance(subjects, rng, assert_close):
    """dE/dt = v . tau along the motion (no damping), by central differences of the energy."""
    h = 1e-5
    for leg in subjects:
        model = exo_pin.load_model(leg)
        q, v, _ = random_states(rng, 100)
        tau = rng.normal(0.0, 20.0, q.shape)
        for i in range(len(q)):
            a = model.forward_dynamics(q[i], v[i], tau[i])
            # second-order Taylor expansion of the state, forwards and backwards in time
            e_plus = model.energy(q[i] + h * v[i] + 0.5 * h * h * a, v[i] + h * a)
            e_minus = model.energy(q[i] - h * v[i] + 0.5 * h * h * a, v[i] - h * a)
            assert_close((e_plus - e_minus) / (2 * h), v[i] @ tau[i], atol=1e-5, rtol=1e-6)


def simulate_energy_drift(step, model: exo_pin.ExoLegModel, q0, v0) -> float:
    """Largest |E(t) - E(0)| [J] over 10 s at 2 kHz with zero torque, checked every step."""
    q, v, tau = np.array(q0, float), np.array(v0, float), np.zeros(2)
    e0, worst = model.energy(q, v), 0.0
    for _ in range(round(DURATION / DT)):
        q, v = step(model.model, model.data, q, v, tau, DT)
        worst = max(worst, abs(model.energy(q, v) - e0))
    return worst


@pytest.mark.parametrize(
    ("q0", "v0"),
    [((1.0, 1.5), (3.0, -4.0)), ((1.5, 2.0), (6.0, -7.0)), ((0.3, 0.2), (0.0, 0.0))],
    ids=["swing", "violent", "small"],
)
def test_rk4_conserves_energy(default_model, q0, v0):
    """Zero torque, no damping: RK4 at 2 kHz keeps E within 1e-6 J over 10 s (E ~ -52 to 37 J)."""
    assert default_model.device.damping == (0.0, 0.0)
    drift = simulate_energy_drift(rk4_step, default_model, q0, v0)
    assert drift < RK4_ENERGY_TOL, f"RK4 energy drift {drift:.3e} J"


def test_semi_implicit_euler_drifts_far_more(default_model):
    """Semi-implicit Euler (1 ABA a step) drifts ~1 J on the same swing: why RK4 is the default."""
    q0, v0 = (1.0, 1.5), (3.0, -4.0)
    euler = simulate_energy_drift(semi_implicit_euler_step, default_model, q0, v0)
    rk4 = simulate_energy_drift(rk4_step, default_model, q0, v0)
    assert euler > 1e-2 and euler > 1e4 * rk4, (euler, rk4)


def test_regressor_times_dynamic_parameters_is_rnea(subjects, rng, assert_close):
    """Y(q, v, a) @ pi = rnea(q, v, a), for the model's pi and LegParameters.dynamic_parameters."""
    for leg in subjects:
        model = exo_pin.load_model(leg)
        theta_model, theta_leg = model.dynamic_parameters(), leg.dynamic_parameters()
        assert theta_model.shape == theta_leg.shape == (20,)
        assert_close(theta_model, theta_leg, atol=1e-12, rtol=1e-11, what="dynamic parameters")
        q, v, a = random_states(rng, 200)
        for i in range(len(q)):
            Y = model.torque_regressor(q[i], v[i], a[i])
            assert Y.shape == (2, 20)
            tau = model.inverse_dynamics(q[i], v[i], a[i])
            assert_close(Y @ theta_model, tau, atol=1e-9, what="Y @ model pi")
            # the URDF stores 12 significant digits, hence a relative tolerance for the leg's pi
            assert_close(Y @ theta_leg, tau, atol=1e-9, rtol=1e-10, what="Y @ leg pi")


def test_dynamic_parameters_layout(assert_close):
    """Each link's block is [m, m c, I about the joint]: m c_z = -m l_c, Iyy = I + m l_c^2."""
    leg = exo_pin.default_subject()
    theta = leg.dynamic_parameters()
    for block, (m, lc, inertia) in zip(
        (theta[:10], theta[10:]),
        ((leg.m_t, leg.l_ct, leg.I_t), (leg.m_s, leg.l_cs, leg.I_s)),
        strict=True,
    ):
        assert_close(block[:4], [m, 0.0, 0.0, -m * lc], atol=1e-12)
        assert_close(block[6], inertia + m * lc**2, atol=1e-12, what="Iyy about the joint")
