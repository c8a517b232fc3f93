"""The wearer's torque and the disturbances (tau_human + tau_dist of eq. 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_pin import ParameterError, load_model
from exo_pin.gait.reference import ReferenceConfig, build_reference
from exo_pin.sim.wearer import (
    DisturbanceConfig,
    HumanConfig,
    HumanTorque,
    disturbance_torques,
    push_onsets,
)

DT = 0.002


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def reference():
    return build_reference(ReferenceConfig(), 2.2, 0.0, None)


def test_clean_configs_give_exact_zeros(model, reference):
    human = HumanTorque(model, reference, HumanConfig.clean())
    rng = np.random.default_rng(0)
    for k in (0, 17, reference.n_steps - 1):
        q, v = rng.normal(size=2), rng.normal(size=2)
        np.testing.assert_array_equal(human.torque(k, q, v), [0.0, 0.0])
    np.testing.assert_array_equal(human.residual, 0.0)
    state = rng.bit_generator.state
    tau = disturbance_torques(DisturbanceConfig.clean(), 5000, DT, rng)
    assert tau.shape == (5000, 2)
    np.testing.assert_array_equal(tau, 0.0)
    assert rng.bit_generator.state == state  # a clean configuration draws nothing
    assert DisturbanceConfig.clean().is_clean and not DisturbanceConfig.default_scenario().is_clean


def test_residual_is_fraction_of_rnea(model, reference):
    human = HumanTorque(model, reference, HumanConfig(residual_fraction=0.3))
    assert human.residual.shape == (reference.n_steps, 2)
    for k in (0, 123, 700, reference.n_steps - 1):
        rnea = model.inverse_dynamics(reference.q[k], reference.v[k], reference.a[k])
        np.testing.assert_allclose(human.residual[k], 0.3 * rnea, rtol=1e-12, atol=1e-12)
        # With no passive terms, the torque at the desired state is the residual itself.
        np.testing.assert_allclose(human.torque(k, reference.q[k], reference.v[k]), 0.3 * rnea)
    np.testing.assert_allclose(human.residual, 0.3 * reference.inverse_dynamics(model))
    assert np.abs(human.residual).max() > 1.0  # not trivially zero
    with pytest.raises(ValueError, match="read-only"):
        human.residual[0, 0] = 1.0


def test_stiffness_and_damping_oppose_deviation_and_motion(model, reference):
    config = HumanConfig(
        residual_fraction=0.0, stiffness=(4.0, 2.0), rest_angle=(0.2, 0.3), damping=(0.5, 0.25)
    )
    human = HumanTorque(model, reference, config)
    rest = np.array([0.2, 0.3])
    # Deviation above rest -> negative torque, below -> positive: -K (q - rest).
    np.testing.assert_allclose(human.torque(5, rest + [0.1, 0.2], np.zeros(2)), [-0.4, -0.4])
    np.testing.assert_allclose(human.torque(5, rest - [0.1, 0.2], np.zeros(2)), [0.4, 0.4])
    np.testing.assert_allclose(human.torque(5, rest, np.zeros(2)), [0.0, 0.0])
    # Motion -> torque against it: -D v.
    np.testing.assert_allclose(human.torque(5, rest, np.array([2.0, -4.0])), [-1.0, 1.0])
    # Batched states broadcast.
    q = rest + np.array([[0.1, 0.0], [0.0, -0.1]])
    np.testing.assert_allclose(human.passive(q, np.zeros((2, 2))), [[-0.4, 0.0], [0.0, 0.2]])


def test_default_scenario_is_valid_and_mild():
    human, dist = HumanConfig.default_scenario(), DisturbanceConfig.default_scenario()
    assert 0.0 < human.residual_fraction < 1.0
    assert all(k > 0 for k in human.stiffness) and all(d > 0 for d in human.damping)
    assert 0.0 < math.degrees(human.rest_angle[0]) < 45.0
    assert max(dist.push_magnitude) < 33.8 and dist.push_rate > 0.0


def test_disturbances_are_seeded():
    config = DisturbanceConfig.default_scenario()
    a = disturbance_torques(config, 5000, DT, np.random.default_rng(11))
    b = disturbance_torques(config, 5000, DT, np.random.default_rng(11))
    c = disturbance_torques(config, 5000, DT, np.random.default_rng(12))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


@pytest.mark.parametrize("correlation_time", [0.0, 0.05])
def test_noise_statistics(correlation_time):
    config = DisturbanceConfig(noise_std=(2.0, 0.5), noise_correlation_time=correlation_time)
    tau = disturbance_torques(config, 100_000, DT, np.random.default_rng(1))
    np.testing.assert_allclose(tau.std(axis=0), [2.0, 0.5], rtol=0.05)
    np.testing.assert_allclose(tau.mean(axis=0), 0.0, atol=0.1)
    lag = 10
    rho = np.corrcoef(tau[:-lag, 0], tau[lag:, 0])[0, 1]
    expected = math.exp(-lag * DT / correlation_time) if correlation_time else 0.0
    assert rho == pytest.approx(expected, abs=0.05)


def test_push_rate_and_shape():
    rate, duration, horizon = 0.2, 0.02, 2000.0
    config = DisturbanceConfig(push_rate=rate, push_magnitude=(8.0, 4.0), push_duration=duration)
    n_steps = round(horizon / DT)
    onsets, signs = push_onsets(config, n_steps, DT, np.random.default_rng(5))
    expected = rate * horizon  # 400, Poisson std 20
    assert abs(len(onsets) - expected) < 0.15 * expected
    assert np.all(np.diff(onsets) >= 0) and set(np.unique(signs)) == {-1.0, 1.0}
    tau = disturbance_torques(config, n_steps, DT, np.random.default_rng(5))
    # Each push is a half-sine of `duration` at the onset drawn from the same generator.
    active = np.abs(tau[:, 0]) > 0.0
    rising = np.flatnonzero(active[1:] & ~active[:-1]) + 1
    assert abs(len(rising) - len(onsets)) <= 0.02 * len(onsets)  # pushes rarely overlap
    start = int(onsets[0])
    width = round(duration / DT)
    pulse = signs[0] * np.sin(np.pi * (np.arange(width) + 0.5) / width)
    np.testing.assert_allclose(tau[start : start + width], np.outer(pulse, [8.0, 4.0]))
    # The knee's push is half the hip's, same sign: one push on the leg.
    np.testing.assert_allclose(tau[:, 1], 0.5 * tau[:, 0])


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (
            lambda: HumanConfig(residual_fraction=1.5),
            r"residual_fraction=1.5 must be finite and in \[0",
        ),
        (lambda: HumanConfig(stiffness=(-1.0, 0.0)), r"stiffness\[hip\]=-1.0 must be >= 0"),
        (lambda: HumanConfig(damping=(0.0, float("nan"))), r"damping\[knee\]=nan must be finite"),
        (
            lambda: HumanConfig(rest_angle=(0.1, 0.2, 0.3)),
            r"rest_angle=\(0.1, 0.2, 0.3\) must have exactly 2",
        ),
        (lambda: DisturbanceConfig(noise_std=(1.0, -2.0)), r"noise_std\[knee\]=-2.0 must be >= 0"),
        (lambda: DisturbanceConfig(push_rate=-0.5), r"push_rate=-0.5 must be finite and in \[0"),
        (lambda: DisturbanceConfig(push_duration=0.0), r"push_duration=0.0 s must be > 0"),
        (lambda: DisturbanceConfig(noise_correlation_time=-1), r"noise_correlation_time=-1"),
        (
            lambda: DisturbanceConfig(push_magnitude="big"),
            r"push_magnitude='big' must be a \(hip, knee\)",
        ),
    ],
)
def test_invalid_configs_name_the_value(factory, match):
    with pytest.raises(ParameterError, match=match):
        factory()


def test_invalid_disturbance_call():
    with pytest.raises(ParameterError, match=r"control_dt=0.0 s must be > 0"):
        disturbance_torques(DisturbanceConfig(), 10, 0.0, np.random.default_rng(0))
    with pytest.raises(Exception, match=r"n_steps=-3 must be an integer >= 0"):
        disturbance_torques(DisturbanceConfig(), -3, DT, np.random.default_rng(0))
