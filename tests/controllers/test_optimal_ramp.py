"""The MPC's ramp knots (continuous torque), its wearer estimate and its replan continuity."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from controllers.evaluation import evaluate_controller, evaluation_config
from controllers.optimal.mpc import PreviewMPC
from controllers.optimal.problem import PassiveTorque, TrackingProblem, TrackingWeights
from controllers.optimal.ramp import RampKnotModel
from controllers.optimal.wearer_estimate import WearerEstimate
from controllers.pd import PD
from controllers.registry import make_controller
from exo_pin.exceptions import ParameterError
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.wearer import DisturbanceConfig

SEED = 2_000_000_000


def _problems(dt: float, rate_weight: float = 0.3) -> tuple[TrackingProblem, TrackingProblem]:
    """The same two-knot problem on zero-order-hold and on ramp knots."""
    env = ExoLeaderFollowerEnv(evaluation_config("gait", episode_duration=0.1))
    env.reset(seed=SEED)
    ep = env.episode
    dev, model = ep.model.device, ep.model.model
    passive = PassiveTorque.of(dev, (3.0, 2.0), (0.2, 0.3), (0.5, 0.3))
    weights = TrackingWeights()
    args = (model, dev, passive, ep.reference.q[:3], ep.reference.v[:3], np.ones((2, 2)), dt)
    zoh = TrackingProblem(*args, weights)
    factory = functools.partial(
        RampKnotModel, model, passive, dev, weights, rate_weight=rate_weight
    )
    ramp = TrackingProblem(*args, weights, x0=np.zeros(6), knot_factory=factory)
    return zoh, ramp


def test_a_flat_ramp_is_the_zero_order_hold_knot() -> None:
    """With the torque at the knot's end equal to its start, the ramp knot steps exactly as the
    held-torque knot, and its state carries the torque on."""
    zoh, ramp = _problems(0.02)
    x, u = np.array([0.4, 0.6, 1.0, -2.0]), np.array([5.0, -3.0])
    dz, dr = zoh.problem.runningDatas[0], ramp.problem.runningDatas[0]
    zoh.knots[0].calc(dz, x, u)
    ramp.knots[0].calc(dr, np.r_[x, u], u)
    np.testing.assert_allclose(np.array(dr.xnext)[:4], np.array(dz.xnext), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.array(dr.xnext)[4:], u)
    # no slope: no rate cost, the same cost
    assert dr.cost == pytest.approx(dz.cost, rel=1e-12)
    ramp.knots[0].calc(dr, np.r_[x, u - 1.0], u)
    assert dr.cost > dz.cost  # a slope costs


def test_ramp_knot_derivatives_match_finite_differences() -> None:
    _, ramp = _problems(0.002)
    knot, data = ramp.knots[0], ramp.problem.runningDatas[0]
    x, u = np.array([0.4, 0.6, 1.0, -2.0, 3.0, -4.0]), np.array([5.0, -3.0])
    knot.calcDiff(data, x, u)
    fx, fu = np.array(data.Fx), np.array(data.Fu)
    lx, lu = np.array(data.Lx), np.array(data.Lu)
    eps = 1e-6

    def step(x_: np.ndarray, u_: np.ndarray) -> tuple[np.ndarray, float]:
        knot.calc(data, x_, u_)
        return np.array(data.xnext), float(data.cost)

    def fd(i: int) -> tuple[np.ndarray, np.ndarray]:
        cols = [
            [(step(x + eps * e, u)[i] - step(x - eps * e, u)[i]) / (2 * eps) for e in np.eye(6)],
            [(step(x, u + eps * e)[i] - step(x, u - eps * e)[i]) / (2 * eps) for e in np.eye(2)],
        ]
        return np.array(cols[0]), np.array(cols[1])

    fd_x, fd_u = fd(0)
    # RK4 of the dynamics linearised at the start state (as the held-torque knot's)
    np.testing.assert_allclose(fx, fd_x.T, atol=1e-3)
    np.testing.assert_allclose(fu, fd_u.T, rtol=1e-2, atol=1e-8)
    np.testing.assert_array_equal(fu[4:], np.eye(2))  # the next torque is the control
    gx, gu = fd(1)
    np.testing.assert_allclose(lx, gx, rtol=1e-6, atol=1e-6)  # the costs' gradients are exact
    np.testing.assert_allclose(lu, gu, rtol=1e-6, atol=1e-6)


def _replan_steps(controller: PreviewMPC) -> tuple[np.ndarray, float]:
    cfg = evaluation_config("gait", episode_duration=0.4)
    res = evaluate_controller(controller, cfg, [SEED])
    tau = res["rollouts"][0].tau_cmd
    jumps = np.abs(np.diff(tau, axis=0))
    k = np.arange(1, tau.shape[0])
    rmse = res["rmse_deg"]["hip"] + res["rmse_deg"]["knee"]
    return jumps[k % controller.replan_steps == 0].max(axis=0), rmse


def test_replans_do_not_step_the_torque() -> None:
    """A new plan starts at the torque applied now: at a replan the command moves by less than
    3 N m (measured: 1.6 / 0.6 N m); the zero-order-hold version steps by tens of N m."""
    ramp, ramp_rmse = _replan_steps(PreviewMPC(deadline=10.0))
    zoh, _ = _replan_steps(PreviewMPC(deadline=10.0, rate_weight=None))
    assert np.all(ramp < 3.0), ramp
    assert np.max(zoh) > 10.0, zoh  # the premise: without the ramp it does step
    pd = evaluate_controller(PD(), evaluation_config("gait", episode_duration=0.4), [SEED])
    assert ramp_rmse < 0.4 * (pd["rmse_deg"]["hip"] + pd["rmse_deg"]["knee"])  # and it tracks


def test_share_estimate_finds_the_wearers_share() -> None:
    """Default wearer (residual 30 % of the inverse dynamics), no torque disturbance: the
    estimated share converges to 0.3 on both joints within 1.5 s."""
    cfg = evaluation_config("gait", episode_duration=1.5, disturbance=DisturbanceConfig.clean())
    mpc = PreviewMPC(deadline=10.0)
    evaluate_controller(mpc, cfg, [SEED])
    np.testing.assert_allclose(mpc._wearer.share, 0.3, atol=0.02)


def test_wearer_estimate_and_rate_weight_are_validated() -> None:
    env = ExoLeaderFollowerEnv(evaluation_config("gait", episode_duration=0.1))
    env.reset(seed=SEED)
    ref, model = env.episode.reference, env.episode.model
    args = (model.model, PassiveTorque.of(model.device), ref.q, ref.v, ref.a, ref.control_dt)
    with pytest.raises(ParameterError, match="true_torque"):
        WearerEstimate("oracle", *args)
    with pytest.raises(ParameterError, match="share_time"):
        WearerEstimate("share", *args, share_time=0.0)
    with pytest.raises(ParameterError, match="rate_weight"):
        PreviewMPC(rate_weight=-1.0)
    assert make_controller("mpc:observer").name == "mpc:observer"
    zoh = make_controller("mpc:zoh")
    assert isinstance(zoh, PreviewMPC) and zoh.rate_weight is None
    oracle = make_controller("mpc:oracle")
    assert isinstance(oracle, PreviewMPC) and oracle.wearer == "oracle"
