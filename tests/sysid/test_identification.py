"""Identification of a simulated subject the fit never sees: base parameters, friction, URDF."""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg

from exo_pin import IdentificationError, default_subject, load_model
from exo_pin.sysid.base_parameters import (
    AXIAL_NAMES,
    JointFriction,
    Regressor,
    base_parameter_map,
    base_parameters,
    leg_from_base,
    parameter_scale,
    perturbed_subject,
    with_lengths,
)
from exo_pin.sysid.device_log import CSV_COLUMNS, DeviceLog, SensorNoise
from exo_pin.sysid.excitation import design_excitation
from exo_pin.sysid.filtering import FilterSettings
from exo_pin.sysid.fourier import FourierTrajectory
from exo_pin.sysid.identification import identify, relative_rms, validate
from exo_pin.sysid.simulate import simulate_excitation

FRICTION = JointFriction((0.3, 0.2), (0.4, 0.3))


def assert_close(actual, expected, atol=0.0, rtol=0.0, what=""):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    ok = np.all(np.abs(actual - expected) <= atol + rtol * np.abs(expected))
    assert ok, f"{what}\n  actual   {actual.tolist()}\n  expected {expected.tolist()}"


@pytest.fixture(scope="module")
def nominal():
    return load_model(default_subject())


@pytest.fixture(scope="module")
def true_leg():
    leg = perturbed_subject(default_subject(), 0.15, seed=7)
    assert leg != default_subject()
    return leg


@pytest.fixture(scope="module")
def subject(true_leg):
    return load_model(true_leg)


@pytest.fixture(scope="module")
def designs(nominal):
    return (
        design_excitation(nominal, seed=0),
        design_excitation(nominal, seed=1, base_frequency=0.15),
    )


@pytest.fixture(scope="module")
def runs(designs, subject, nominal):
    fit = simulate_excitation(
        designs[0].trajectory, subject, nominal=nominal, friction=FRICTION, duration=20.0, seed=11
    )
    check = simulate_excitation(
        designs[1].trajectory, subject, nominal=nominal, friction=FRICTION, duration=14.0, seed=12
    )
    return fit, check


@pytest.fixture(scope="module")
def result(runs, nominal):
    return identify(runs[0].log, nominal)


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-1.5, 1.5, (n, 2)),
        rng.uniform(-4, 4, (n, 2)),
        rng.uniform(-20, 20, (n, 2)),
    )


# --- base parameters -------------------------------------------------------------------------


def test_stacked_regressor_has_rank_six(nominal):
    q, v, a = random_states(60)
    Y = np.vstack([nominal.torque_regressor(q[i], v[i], a[i]) for i in range(60)])
    _, R, _ = scipy.linalg.qr(Y, pivoting=True)
    diag = np.abs(np.diag(R))
    assert np.sum(diag > 1e-9 * diag[0]) == 6, diag


@pytest.mark.parametrize("lateral", [False, True])
def test_base_regressor_reproduces_full_regressor(nominal, lateral):
    rng = np.random.default_rng(3)
    theta = rng.normal(size=20)
    if not lateral:
        theta[[1, 11]] = 0.0  # centres of mass on the segment axes
    q, v, a = random_states(20, seed=4)
    Y = np.vstack([nominal.torque_regressor(q[i], v[i], a[i]) for i in range(20)])
    base = Regressor(nominal, lateral=lateral, friction=False)(q, v, a)
    beta = base_parameter_map(nominal.parameters.l_t, lateral) @ theta
    assert_close(base @ beta, Y @ theta, atol=1e-9, what="Y_base E theta vs Y theta")


def test_base_parameters_match_the_analytic_formulas(true_leg):
    p = true_leg
    expected = [
        p.I_t + p.m_t * p.l_ct**2 + p.m_s * p.l_t**2,
        p.m_t * p.l_ct + p.m_s * p.l_t,
        p.I_s + p.m_s * p.l_cs**2,
        p.m_s * p.l_cs,
    ]
    assert_close(base_parameters(p), expected, rtol=1e-12)


def test_regressor_with_friction_equals_rnea_plus_friction(subject, true_leg):
    q, v, a = random_states(30, seed=5)
    Y = Regressor(subject)(q, v, a)
    x = np.concatenate([base_parameters(true_leg), FRICTION.viscous, FRICTION.coulomb])
    rnea = np.array([subject.inverse_dynamics(q[i], v[i], a[i]) for i in range(30)])
    assert_close(Y @ x, (rnea + FRICTION.torque(v)).ravel(), atol=1e-9)


def test_leg_from_base_round_trip_and_same_dynamics(true_leg):
    beta = base_parameters(true_leg)
    back = leg_from_base(beta, true_leg.l_t, true_leg.l_s, prior=true_leg)
    for name in ("m_t", "m_s", "l_ct", "l_cs", "I_t", "I_s"):
        assert_close(getattr(back, name), getattr(true_leg, name), rtol=1e-9, what=name)
    other = leg_from_base(beta, true_leg.l_t, true_leg.l_s, prior=default_subject())
    assert_close(base_parameters(other), beta, rtol=1e-9, what="another mass split")
    q, v, a = random_states(10, seed=6)
    m1, m2 = load_model(true_leg), load_model(other)
    for i in range(10):
        assert_close(
            m2.inverse_dynamics(q[i], v[i], a[i]),
            m1.inverse_dynamics(q[i], v[i], a[i]),
            atol=1e-9,
            what="the mass split does not change the torques",
        )


def test_leg_from_base_rejects_non_physical_values(true_leg):
    beta = base_parameters(true_leg)
    with pytest.raises(IdentificationError, match=r"MZ_shank=-0\.1 .* must be > 0"):
        leg_from_base(np.array([beta[0], beta[1], beta[2], -0.1]), 0.43, 0.43, true_leg)
    with pytest.raises(IdentificationError, match="no mass split gives a valid leg"):
        leg_from_base(np.array([beta[0], beta[1], 1e-3, beta[3]]), 0.43, 0.43, true_leg)


def test_with_lengths_scales_validly():
    leg = with_lengths(default_subject(), 0.40, 0.45)
    assert (leg.l_t, leg.l_s) == (0.40, 0.45)
    assert leg.m_t == default_subject().m_t


# --- excitation --------------------------------------------------------------------------------


def test_fourier_trajectory_is_rest_to_rest_and_consistent():
    rng = np.random.default_rng(0)
    traj = FourierTrajectory.from_free(0.2, np.concatenate([[0.3, 0.9], rng.normal(0, 0.3, 16)]), 5)
    q, v, a = traj.evaluate([0.0, traj.period])
    assert_close(v, 0.0, atol=1e-12, what="v at the period's ends")
    assert_close(a, 0.0, atol=1e-12, what="a at the period's ends")
    assert_close(q[0], q[1], atol=1e-12, what="periodic")
    t = np.linspace(0.3, 4.0, 50)
    h = 1e-5
    qp, vp, _ = traj.evaluate(t + h)
    qm, vm, _ = traj.evaluate(t - h)
    _, v0, a0 = traj.evaluate(t)
    assert_close((qp - qm) / (2 * h), v0, atol=1e-6, what="dq/dt = v")
    assert_close((vp - vm) / (2 * h), a0, atol=1e-5, what="dv/dt = a")
    with pytest.raises(ValueError):
        traj.offset[0] = 1.0  # stored arrays are frozen


def test_design_respects_the_limits_and_beats_a_plain_sine(designs, nominal):
    design = designs[0]
    lim = nominal.limits
    t = np.linspace(0.0, design.trajectory.period, 1000)
    q, v, a = design.trajectory.evaluate(t)
    margin = math.radians(5.0) - 1e-3
    assert np.all(q >= lim.lower + margin) and np.all(q <= lim.upper - margin)
    assert np.all(np.abs(v) <= 0.8 * lim.velocity + 1e-3)
    tau = np.array([nominal.inverse_dynamics(q[i], v[i], a[i]) for i in range(len(t))])
    assert np.all(np.abs(tau) <= 0.7 * lim.effort + 0.05), np.abs(tau).max(axis=0)
    sine = FourierTrajectory(0.2, [0.3, 0.9], [[0.5], [0.5]], [[0.0], [0.0]])
    ts = np.linspace(0, 5, 80, endpoint=False)
    scale = parameter_scale(nominal.parameters)
    cond_sine = np.linalg.cond(
        Regressor(nominal, coulomb_smoothing=0.1)(*sine.evaluate(ts)) * scale
    )
    assert design.condition_number < 0.2 * cond_sine, (design.condition_number, cond_sine)


def test_simulated_log_is_what_the_device_records(runs, subject):
    run = runs[0]
    log = run.log
    assert len(log) == 10000 and log.sample_rate == pytest.approx(500.0)
    counts = log.q / (2 * math.pi / 2**14)
    assert_close(counts, np.round(counts), atol=1e-6, what="quantised encoder")
    assert 0.5e-4 < np.std(log.q - run.q) < 2.5e-4
    assert np.std(log.tau - run.tau) == pytest.approx(0.05, rel=0.05)
    a = np.array(
        [
            subject.forward_dynamics(run.q[i], run.v[i], run.tau[i] - FRICTION.torque(run.v[i]))
            for i in range(0, len(log), 500)
        ]
    )
    assert_close(a, run.a[::500], atol=1e-9, what="recorded true accelerations")
    assert run.saturated < 0.01  # brief saturation is physical; the log holds the applied torque
    assert np.all(run.tracking_rmse < 0.02)


def test_sensor_noise_validates():
    with pytest.raises(ValueError, match="counts_per_rev"):
        SensorNoise(counts_per_rev=-1)
    with pytest.raises(ValueError, match="encoder_std"):
        SensorNoise(encoder_std=-1e-3)


# --- identification ----------------------------------------------------------------------------


def test_validation_torque_error_is_at_most_two_percent(result, runs):
    check = validate(result, runs[1].log)
    assert np.all(check.rel_rms <= 0.02), check.rel_rms


def test_identified_model_matches_the_true_torques_on_true_states(result, runs, subject):
    run = runs[1]
    step = slice(0, len(run.q), 5)
    q, v, a = run.q[step], run.v[step], run.a[step]
    true = np.array([subject.inverse_dynamics(q[i], v[i], a[i]) for i in range(len(q))])
    true += FRICTION.torque(v)
    assert np.all(relative_rms(result.predict_torque(q, v, a), true).rel_rms <= 0.02)


def test_identified_parameters_are_close_to_the_truth(result, true_leg, nominal):
    truth = base_parameters(true_leg)
    identified = np.array([result.base[n] for n in AXIAL_NAMES])
    assert_close(identified, truth, rtol=0.01, what="base parameters")
    prior_error = np.linalg.norm((base_parameters(nominal.parameters) - truth) / truth)
    error = np.linalg.norm((identified - truth) / truth)
    assert error < 0.1 * prior_error, f"no better than the prior: {error} vs {prior_error}"
    assert_close(result.friction.viscous, FRICTION.viscous, atol=0.03, what="viscous")
    assert_close(result.friction.coulomb, FRICTION.coulomb, atol=0.03, what="Coulomb")
    assert result.condition_number < 100 and not result.constrained


def test_regenerated_urdf_loads_with_the_identified_dynamics(result, nominal, tmp_path):
    path = tmp_path / "identified.urdf"
    path.write_text(result.urdf(nominal.device))
    model = load_model(path)
    assert_close(base_parameters(model.parameters), list(result.base.values()), rtol=1e-9)
    assert_close(model.device.damping, result.friction.viscous, rtol=1e-9, what="damping")
    assert_close(model.model.friction, result.friction.coulomb, rtol=1e-9, what="friction")
    assert_close(model.limits.effort, nominal.limits.effort, what="limits carried over")
    assert_close(model.limits.lower, nominal.limits.lower)
    q, v, a = random_states(5, seed=8)
    rnea = np.array([model.inverse_dynamics(q[i], v[i], a[i]) for i in range(5)])
    assert_close(rnea + result.friction.torque(v), result.predict_torque(q, v, a), atol=1e-9)


def test_lateral_moments_are_fitted_near_zero_and_reported(runs, nominal, true_leg):
    res = identify(runs[0].log, nominal, lateral=True)
    assert res.names[4:6] == ("MX_thigh", "MX_shank")
    mx, mz = res.estimate[4:6], res.estimate[[1, 3]]
    assert np.all(np.abs(mx) < 0.01 * mz), mx  # the subject's centres of mass are on the axes
    assert "lateral moments" in res.notes[-1] and "dropped" in res.notes[-1]
    assert_close(list(res.base.values()), base_parameters(true_leg), rtol=0.01)


def test_filter_settings_are_validated(runs, nominal):
    with pytest.raises(ValueError, match="polyorder=2"):
        FilterSettings(polyorder=2)
    with pytest.raises(ValueError, match="cutoff=-1"):
        FilterSettings(cutoff=-1.0)
    with pytest.raises(IdentificationError, match=r"cutoff=300.0 Hz must be in \(0, 250\) Hz"):
        identify(runs[0].log, nominal, settings=FilterSettings(cutoff=300.0))


def test_regenerated_urdf_is_an_env_subject(result, nominal, tmp_path):
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    path = tmp_path / "identified.urdf"
    path.write_text(result.urdf(nominal.device))
    env = ExoLeaderFollowerEnv(EnvConfig.clean(subject=str(path)))
    env.reset(seed=0)
    assert_close(
        base_parameters(env.episode.model.parameters), list(result.base.values()), rtol=1e-9
    )
    assert_close(env.episode.model.device.damping, result.friction.viscous, rtol=1e-9)
    obs, *_ = env.step(np.zeros(2))
    assert np.all(np.isfinite(obs))


def test_negative_friction_estimate_gives_a_constrained_physical_fit(runs, nominal):
    run = runs[0]
    tau = run.log.tau.copy()
    tau[:, 0] -= 0.405 * np.tanh(run.v[:, 0] / FRICTION.smoothing)  # hip Coulomb ~ -0.005 N m
    res = identify(DeviceLog(run.log.time, run.log.q, tau), nominal)
    assert res.constrained and "negative friction" in res.notes[0]
    assert min(res.friction.coulomb) >= 0.0 and res.friction.coulomb[0] < 0.01
    assert validate(res, runs[1].log).rel_rms[1] <= 0.02


def test_data_no_physical_leg_explains_raise(runs, nominal):
    run = runs[0]
    tau = run.log.tau.copy()
    tau[:, 0] -= 1.0 * np.tanh(run.v[:, 0] / FRICTION.smoothing)  # hip "pushes" with the motion
    with pytest.raises(IdentificationError, match="no physical leg explains the data"):
        identify(DeviceLog(run.log.time, run.log.q, tau), nominal)


def test_too_few_samples_raise(runs, nominal):
    with pytest.raises(IdentificationError, match=r"too few samples: .* N=400 samples"):
        identify(runs[0].log.slice(0, 400), nominal)


def test_a_knee_held_constant_raises(subject, nominal):
    hip_only = FourierTrajectory(
        0.2, [0.3, 0.9], [[0.5, -0.3, -0.2], [0, 0, 0]], [[0.3, 0.2, -0.7 / 3], [0, 0, 0]]
    )
    run = simulate_excitation(hip_only, subject, nominal=nominal, friction=FRICTION, duration=8.0)
    with pytest.raises(IdentificationError, match=r"the knee is not excited: its angle spans"):
        identify(run.log, nominal)


def test_a_trajectory_that_does_not_rotate_the_shank_raises(subject, nominal):
    # Hip and knee move together: the shank translates without rotating, its inertia is unseen.
    together = FourierTrajectory(0.2, [0.3, 0.8], [[0.5], [0.5]], [[0.0], [0.0]])
    run = simulate_excitation(together, subject, nominal=nominal, friction=FRICTION, duration=10.0)
    with pytest.raises(IdentificationError, match=r"condition number .* exceeds 100"):
        identify(run.log, nominal)


# --- the device log ----------------------------------------------------------------------------


def test_log_csv_round_trip_and_copy(runs, tmp_path):
    log = runs[0].log.slice(0, 600)
    path = tmp_path / "log.csv"
    log.to_csv(path)
    assert path.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    back = DeviceLog.from_csv(path)
    assert_close(back.q, log.q, atol=1e-8)
    assert_close(back.tau, log.tau, rtol=1e-8)
    q = np.zeros((3, 2))
    stored = DeviceLog([0.0, 0.002, 0.004], q, q)
    q[0, 0] = 1.0
    assert stored.q[0, 0] == 0.0, "inputs are copied"


HEADER = ",".join(CSV_COLUMNS)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty log"),
        ("time,hip,knee,a,b\n0,0,0,0,0\n", r":1: header 'time,hip,knee,a,b'; expected time_s"),
        (f"{HEADER}\n0,0.1,0.2,1.0\n", r":2: 4 fields .* expected 5"),
        (f"{HEADER}\n0,0.1,abc,1,2\n", r":2: knee_rad='abc' is not a number"),
        (f"{HEADER}\n0,0.1,0.2,nan,2\n", r":2: hip_torque_nm='nan' is not finite"),
        (f"{HEADER}\n0,45.0,0.2,1,2\n", r":2: hip_rad=45.0 exceeds 2 pi; .* degrees"),
        (f"{HEADER}\n0,0,0,0,0\n0.002,0,0,0,0\n0.002,0,0,0,0\n", r"strictly increasing; sample 2"),
        (f"{HEADER}\n0,0,0,0,0\n0.002,0,0,0,0\n0.004,0,0,0,0\n0.0065,0,0,0,0\n", "not uniform"),
    ],
)
def test_bad_log_files_raise_clear_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(IdentificationError, match=match):
        DeviceLog.from_csv(path)


def test_missing_log_file_raises(tmp_path):
    with pytest.raises(IdentificationError, match="does not exist"):
        DeviceLog.from_csv(tmp_path / "nope.csv")


def test_log_shape_errors():
    with pytest.raises(IdentificationError, match=r"q has shape \(3,\); expected \(3, 2\)"):
        DeviceLog([0, 1, 2], [0, 0, 0], np.zeros((3, 2)))


# --- command line ------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_simulated_then_real_log(tmp_path, capsys):
    from tools import identify as cli

    out, csv = tmp_path / "id.urdf", tmp_path / "run.csv"
    argv = ["--seed", "2", "--duration", "15", "--output", str(out), "--save-log", str(csv)]
    assert cli.main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert max(report["validation_rel_rms"]) <= 0.02
    assert load_model(out).parameters.l_t == pytest.approx(default_subject().l_t)
    assert (
        cli.main(["--log", str(csv), "--prior", str(out), "--output", str(tmp_path / "b.urdf")])
        == 0
    )
    text = capsys.readouterr().out
    assert "validation on" in text and "ZZ_hip" in text
    (tmp_path / "bad.csv").write_text("time_s,hip\n")
    assert cli.main(["--log", str(tmp_path / "bad.csv")]) == 2
    assert "header 'time_s,hip'" in capsys.readouterr().err


def test_identify_is_a_registered_subcommand():
    from tools.cli import SUBCOMMANDS

    assert SUBCOMMANDS["identify"][0] == "tools.identify"


def test_pinocchio_reads_the_coulomb_friction(result):
    model = pin.buildModelFromXML(result.urdf())
    assert_close(model.friction, result.friction.coulomb, rtol=1e-9)


# --- the identified model in the computed-torque controller -----------------------------------


@pytest.mark.parametrize("clean", [True, False], ids=["clean", "default-scenario"])
def test_computed_torque_with_the_identified_model_tracks_like_the_true_model(
    result, true_leg, clean
):
    from controllers.model_tracking import tracking_rmse
    from exo_pin.model.parameters import DeviceParameters

    device = DeviceParameters(damping=FRICTION.viscous)
    rmse_true = tracking_rmse(load_model(true_leg, device), true_leg, device, clean=clean)
    rmse_identified = tracking_rmse(result.model(device), true_leg, device, clean=clean)
    assert np.all(rmse_identified <= 1.10 * rmse_true), (rmse_identified, rmse_true)
    # and the criterion can fail: a model 30 % too heavy misses it
    heavy = load_model(
        true_leg.replace(
            m_t=1.3 * true_leg.m_t,
            m_s=1.3 * true_leg.m_s,
            I_t=1.3 * true_leg.I_t,
            I_s=1.3 * true_leg.I_s,
        ),
        device,
    )
    rmse_heavy = tracking_rmse(heavy, true_leg, device, clean=clean)
    assert np.any(rmse_heavy > 1.10 * rmse_true), (rmse_heavy, rmse_true)
