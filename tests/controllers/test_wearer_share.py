"""Computed torque with the wearer's share estimated online (``ctw``): the estimate, the torque
law, the smoothed acceleration, the registry and bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers import make_controller
from controllers.computed_torque import ComputedTorque
from controllers.wearer_share import (
    LEADER_PERIOD_STEPS,
    SOFT_LIMIT_KNEE,
    WINDOW_STEPS,
    WearerShareCT,
    soft_limit,
)
from exo_pin.exceptions import ParameterError
from exo_pin.model.parameters import FRICTION_SMOOTHING
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig


def _episode(fraction: float, duration: float = 2.2) -> tuple[WearerShareCT, list[np.ndarray]]:
    config = EnvConfig(
        human=HumanConfig(residual_fraction=fraction),
        disturbance=DisturbanceConfig.clean(),
        episode_duration=duration,
    )
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=2)
    ctw = WearerShareCT()
    ctw.reset(env)
    shares = []
    for _ in range(config.max_episode_steps):
        obs, _, term, _, info = env.step(ctw(obs, info))
        shares.append(ctw.share.copy())
        assert not term
    return ctw, shares


@pytest.mark.parametrize("fraction", [0.0, 0.3, 0.6])
def test_the_share_converges_to_the_oracle_wearers_fraction(fraction: float) -> None:
    """The oracle wearer gives ``f RNEA(q_d, v_d, a_d)`` of the true model (no passive springs
    by default, no disturbance): the estimate finds ``f`` at both joints within two strides,
    although the hip is saturated for part of them (the estimator uses the applied torque)."""
    ctw, shares = _episode(fraction)
    np.testing.assert_allclose(shares[-1], fraction, atol=0.02)
    assert np.all((np.array(shares) >= 0.0) & (np.array(shares) <= 1.0))
    assert shares[0].tolist() == [0.0, 0.0]  # starts as computed torque: no share yet


def test_the_first_step_is_computed_torque_and_later_ones_leave_the_share() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.4))
    obs, info = env.reset(seed=5)
    ctw, ct = WearerShareCT(soft_limit=None, feasible_peak=None), ComputedTorque()
    bent = WearerShareCT()
    for c in (ctw, ct, bent):
        c.reset(env)
    np.testing.assert_allclose(ctw(obs, info), ct(obs, info), rtol=1e-12)
    first = bent(obs, info)
    limit = np.asarray(env.config.device.torque_limit)
    np.testing.assert_allclose(first, soft_limit(ct(obs, info), limit, SOFT_LIMIT_KNEE))
    history = [obs[6 + 2 * env.config.preview_points :].astype(np.float64)]
    for k in range(1, 60):
        obs, _, _, _, info = env.step(ct(obs, info))
        history.append(obs[6 + 2 * env.config.preview_points :].astype(np.float64))
        tau = ctw(obs, info)
        # the law: (1 - s) RNEA(q_d, v_d, a_s) + friction(v_d) + PD, a_s the centred average
        a_s = np.asarray(info["a_des"])
        if k >= WINDOW_STEPS:  # v_des preview, (offset, joint) row-major
            ahead, behind = history[k][2:4], history[k - WINDOW_STEPS][0:2]
            a_s = (ahead - behind) / (2 * WINDOW_STEPS * env.config.control_dt)
        model = env.episode.model
        rnea = pin.rnea(model.model, model.model.createData(), info["q_des"], info["v_des"], a_s)
        dev = model.device
        friction = np.array(dev.damping) * info["v_des"] + np.array(dev.friction) * np.tanh(
            info["v_des"] / FRICTION_SMOOTHING
        )
        feedback = ctw.kp * (info["q_des"] - obs[0:2]) + ctw.kd * (info["v_des"] - obs[2:4])
        expected = (1.0 - ctw.share) * rnea + friction + feedback
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9)


def test_the_centred_average_is_the_reference_velocitys_difference_over_a_leader_period() -> None:
    """What the preview gives equals ``(v_d(k + 5) - v_d(k - 5)) / (10 dt)`` on the reference."""
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.4))
    obs, info = env.reset(seed=1)
    p = env.config.preview_points
    dt = env.config.control_dt
    ref = env.episode.reference
    for k in range(30):
        v = obs[6 + 2 * p : 6 + 2 * p + 4]
        np.testing.assert_allclose(v[0:2], ref.v[k], atol=1e-6)
        np.testing.assert_allclose(v[2:4], ref.v[k + LEADER_PERIOD_STEPS], atol=1e-6)
        obs, *_ = env.step(np.zeros(2))
    # the window's average is the spline's acceleration averaged over its 20 steps
    k = 40
    centred = (ref.v[k + 10] - ref.v[k - 10]) / (20 * dt)
    trapezoid = (ref.a[k - 10 : k + 10].sum(axis=0) + ref.a[k - 9 : k + 11].sum(axis=0)) / 40
    np.testing.assert_allclose(centred, trapezoid, rtol=1e-3, atol=1e-3)


def test_the_soft_limit_is_smooth_below_the_limit_and_exact_below_its_knee() -> None:
    limit = np.array([33.8, 25.0])
    x = np.linspace(-80.0, 80.0, 160001)[:, None] * np.ones(2)
    y = soft_limit(x, limit, 0.3)
    assert np.all(np.abs(y) < limit)  # the driver never clips
    inside = np.abs(x) <= 0.3 * limit
    np.testing.assert_array_equal(y[inside], x[inside])
    assert np.all(np.diff(y, axis=0) > 0)  # monotone: more asked, more given
    # continuous first and second derivatives, the knee included (finite differences)
    h = x[1, 0] - x[0, 0]
    d1 = np.diff(y, axis=0) / h
    d2 = np.diff(d1, axis=0) / h
    assert np.max(np.abs(np.diff(d1, axis=0))) < 1e-3
    assert np.max(np.abs(np.diff(d2, axis=0))) < 1e-2
    np.testing.assert_allclose(soft_limit(limit, limit, 0.3), (0.3 + 0.7 * np.tanh(1.0)) * limit)


def test_registry_and_bad_input() -> None:
    assert make_controller("ctw").name == "ctw"
    assert make_controller("ctw:0.2").name == "ctw:0.2"
    assert isinstance(make_controller("ctw"), WearerShareCT)
    with pytest.raises(ParameterError, match=r"time_constant=0.0 must be finite and > 0"):
        WearerShareCT(time_constant=0.0)
    with pytest.raises(ParameterError, match=r"cutoff_hz='fast' must be a number > 0"):
        WearerShareCT(cutoff_hz="fast")  # type: ignore[arg-type]
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2))
    env.reset(seed=0)
    with pytest.raises(ParameterError, match=r"must exceed the control period 0.002 s"):
        WearerShareCT(time_constant=0.001).reset(env)
    with pytest.raises(ParameterError, match=r"soft_limit=1.0 must be a fraction of the torque"):
        WearerShareCT(soft_limit=1.0)
    with pytest.raises(ParameterError, match=r"'ctw:heavy': expected ctw:<model error>"):
        make_controller("ctw:heavy")


def test_the_strap_lead_stretches_the_straps_by_what_the_person_needs() -> None:
    """``ctw_cuffs``: the PD reference leads by ``g (k J^T J)^-1 tau_s``, tau_s the person's
    inverse dynamics less the wearer's share; checked against the straps' own torque law: an exo
    ahead by the lead makes the aligned cuffs carry ``g tau_s`` to the person's joints (to first
    order: at a small gain; at gain 1 the lead is degrees and the straps' geometry bends it)."""
    from exo_pin.model.cuffed import CuffedLeg
    from exo_pin.sim.cuffs import CuffConfig, CuffGeometry, cuff_torques

    cuffs = CuffConfig(misalignment_m=(0.02, 0.0))
    config = EnvConfig(episode_duration=0.4, cuffs=cuffs)
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=3)
    full = WearerShareCT(strap_compliance=1.0)
    full.reset(env)
    for _ in range(30):  # past the averaging window
        tau = full(obs, info)
        obs, _, _, _, info = env.step(tau)
    full.step_feedforward(obs, info)  # this step's command terms
    q_d, v_d = np.asarray(info["q_des"]), np.asarray(info["v_des"])
    lead = full.strap_lead(q_d, v_d)
    model = env.episode.model
    leg = CuffedLeg(model.parameters, model.device, (0.0, 0.0), cuffs.thigh_cuff, cuffs.shank_cuff)
    person = leg.human.model
    need = pin.rnea(person, person.createData(), q_d, v_d, full._a_cmd)
    need = need - full.share * full._rnea_cmd
    # small-stretch law: the straps' torque on the person for the exo at q_d + lead, at rest
    small = 0.01 * lead  # the lead at gain 0.01
    _, on_person = cuff_torques(
        CuffGeometry.of([leg]), cuffs.stiffness, 0.0, (q_d + small)[None, :], np.zeros((1, 2)),
        q_d[None, :], np.zeros((1, 2)),
    )  # fmt: skip
    np.testing.assert_allclose(on_person[0], 0.01 * need, rtol=0.02)
    assert np.abs(lead).max() > 1e-3  # a lead that matters (a few tenths of a degree or more)
    half = WearerShareCT(strap_compliance=0.5)
    half.reset(env)
    half.share, half._a_cmd, half._rnea_cmd = full.share, full._a_cmd, full._rnea_cmd
    np.testing.assert_allclose(half.strap_lead(q_d, v_d), 0.5 * lead, rtol=1e-9)
    rigid = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2))
    rigid.reset(seed=0)
    with pytest.raises(ParameterError, match=r"strap_compliance=0.15 needs a cuffed wearer"):
        make_controller("ctw_cuffs").reset(rigid)
    with pytest.raises(
        ParameterError,
        match=r"strap_compliance=1.5 must be a share of the straps' stretch in \[0, 1\]",
    ):
        WearerShareCT(strap_compliance=1.5)
    with pytest.raises(ParameterError, match=r"'ctw_cuffs:high': expected ctw_cuffs:<gain"):
        make_controller("ctw_cuffs:high")
    assert make_controller("ctw_cuffs:0.3").name == "ctw_cuffs:0.3"


def test_the_feed_forward_is_scaled_to_a_feasible_peak_only_where_the_need_exceeds_it() -> None:
    from controllers.evaluation import run_episode
    from controllers.wearer_share import FEASIBLE_PEAK
    from exo_pin.model.parameters import subject_from_anthropometry

    heavy = EnvConfig(subject=subject_from_anthropometry(120.0, 1.95), episode_duration=2.2)
    env = ExoLeaderFollowerEnv(heavy)
    obs, info = env.reset(seed=0)
    ctw = WearerShareCT()
    ctw.reset(env)
    limit = np.asarray(heavy.device.torque_limit)
    peak = np.zeros(2)
    for _ in range(heavy.max_episode_steps):
        ff = ctw.step_feedforward(obs, info)
        peak = np.maximum(peak, np.abs(ff))
        tau = ctw.command(
            ff + ctw.kp * (info["q_des"] - obs[0:2]) + ctw.kd * (info["v_des"] - obs[2:4])
        )
        obs, _, term, trunc, info = env.step(tau)
        if term or trunc:
            break
    assert np.all(peak <= FEASIBLE_PEAK * limit + 1e-9)
    assert peak[0] > 0.99 * FEASIBLE_PEAK * limit[0]  # the hip's need is above it: scaled
    # a light wearer's need is below it: the command is the unscaled one, step for step
    light = EnvConfig(subject=subject_from_anthropometry(48.0, 1.52), episode_duration=1.1)
    ours = run_episode(ExoLeaderFollowerEnv(light), WearerShareCT(), 3)
    bare = run_episode(ExoLeaderFollowerEnv(light), WearerShareCT(feasible_peak=None), 3)
    np.testing.assert_array_equal(ours.tau_applied, bare.tau_applied)
    for bad in (0.0, -1.0, float("nan"), True, "2"):
        with pytest.raises(ParameterError, match=r"feasible_peak=.* must be a number of torque"):
            WearerShareCT(feasible_peak=bad)  # type: ignore[arg-type]
