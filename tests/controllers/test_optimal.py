"""The torque-limited floor and the preview MPC (controllers.optimal)."""

from __future__ import annotations

import math
from dataclasses import replace

import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

from controllers.computed_torque import ComputedTorque
from controllers.evaluation import evaluate_controller, evaluation_config
from controllers.optimal.floor import FloorConfig, FloorController, episode_key, solve_floor
from controllers.optimal.mpc import PreviewMPC
from controllers.optimal.problem import PassiveTorque, TrackingProblem
from controllers.pd import PD
from controllers.registry import make_controller
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import load_model
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig

SEED = 2_000_000_000


def _config(duration: float, **kw: object):
    return evaluation_config("gait", episode_duration=duration, **kw)


def test_crocoddyl_wheel_misreads_pinocchio_4_models() -> None:
    """Why the knots call the project's Pinocchio: Crocoddyl's own forward dynamics disagree
    with ABA on the same model (the wheel is built against Pinocchio 3). If this starts failing
    the wheels agree again and Crocoddyl's C++ dynamics could be used (faster)."""
    model = load_model().model
    state = crocoddyl.StateMultibody(model)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, crocoddyl.ActuationModelFull(state), crocoddyl.CostModelSum(state, 2)
    )
    data = dam.createData()
    x, tau = np.array([0.3, 0.5, 0.0, 0.0]), np.zeros(2)
    dam.calc(data, x, tau)
    expected = pin.aba(model, model.createData(), x[:2], x[2:], tau)
    assert np.max(np.abs(np.array(data.xout) - expected)) > 1.0


def test_knot_matches_the_env_step() -> None:
    """A plan's knots and the env agree to 1e-8 on the same torques (no disturbance)."""
    cfg = _config(0.1, disturbance=DisturbanceConfig.clean())
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=SEED)
    ep = env.episode
    h = ep.human
    n = cfg.max_episode_steps
    tp = TrackingProblem(
        ep.model.model,
        ep.model.device,
        PassiveTorque.of(ep.model.device, h.stiffness, h.rest_angle, h.damping),
        ep.reference.q[: n + 1],
        ep.reference.v[: n + 1],
        h.residual[:n],
        cfg.control_dt,
        x0=np.concatenate([ep.q0, ep.v0]),
    )
    rng = np.random.default_rng(0)
    torques = rng.uniform(-20, 20, (n, 2))
    xs, _ = tp.rollout(lambda i, x: torques[i])
    for k in range(n):
        _, _, _, _, info = env.step(torques[k])
        np.testing.assert_allclose(np.r_[info["q"], info["v"]], xs[k + 1], atol=1e-8)


def test_knot_derivatives_match_finite_differences() -> None:
    cfg = _config(0.1, disturbance=DisturbanceConfig.clean())
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=SEED)
    ep = env.episode
    tp = TrackingProblem(
        ep.model.model,
        ep.model.device,
        PassiveTorque.of(ep.model.device, (3.0, 2.0), (0.2, 0.3), (0.5, 0.3)),
        ep.reference.q[:3],
        ep.reference.v[:3],
        np.ones((2, 2)),
        0.002,
    )
    knot, data = tp.knots[0], tp.problem.runningDatas[0]
    x, u = np.array([0.4, 0.6, 1.0, -2.0]), np.array([5.0, -3.0])
    knot.calcDiff(data, x, u)
    fx, fu = np.array(data.Fx), np.array(data.Fu)
    eps = 1e-6

    def step(x_: np.ndarray, u_: np.ndarray) -> np.ndarray:
        knot.calc(data, x_, u_)
        return np.array(data.xnext)

    fd_x = np.array([(step(x + eps * e, u) - step(x - eps * e, u)) / (2 * eps) for e in np.eye(4)])
    fd_u = np.array([(step(x, u + eps * e) - step(x, u - eps * e)) / (2 * eps) for e in np.eye(2)])
    # RK4 of the dynamics linearised at the start state: the exact Jacobian up to the change of
    # the linearisation over the knot (about 1 % of the dt * A entries here)
    np.testing.assert_allclose(fx, fd_x.T, atol=1e-3)
    np.testing.assert_allclose(fu, fd_u.T, rtol=1e-2, atol=1e-8)


def test_reachable_reference_is_tracked_closely() -> None:
    """A reference needing less than the torque limit (no wearer, a device whose limit is 1.2x
    the peak inverse dynamics): the floor tracks it to a small tolerance."""
    base = _config(0.4, human=HumanConfig.clean(), disturbance=DisturbanceConfig.clean())
    env = ExoLeaderFollowerEnv(base)
    env.reset(seed=SEED)
    n = base.max_episode_steps
    need = env.episode.reference.inverse_dynamics(env.episode.model)[:n]
    limit = 1.2 * np.abs(need).max(axis=0)
    device = replace(base.device, max_torque=(float(limit[0]), float(limit[1])))
    env = ExoLeaderFollowerEnv(replace(base, device=device))
    env.reset(seed=SEED)
    ep = env.episode
    assert np.all(np.abs(need) < ep.model.device.torque_limit)  # the premise
    sol = solve_floor(ep, FloorConfig(max_iterations=40))
    assert max(sol.planned_rmse_deg) < 0.05
    assert np.all(np.abs(sol.us) <= ep.model.device.torque_limit + 1e-9)


def test_twice_the_limit_saturates_where_inverse_dynamics_exceeds_it() -> None:
    """With the device's torque limits halved, the floor's torque is at the limit where the
    inverse dynamics of the reference exceeds it."""
    base = _config(0.4, human=HumanConfig.clean(), disturbance=DisturbanceConfig.clean())
    env = ExoLeaderFollowerEnv(base)
    env.reset(seed=SEED)
    need = env.episode.reference.inverse_dynamics(env.episode.model)[: base.max_episode_steps]
    limit = 0.5 * np.abs(need).max(axis=0)  # the peak needs twice the limit
    device = replace(base.device, max_torque=(float(limit[0]), float(limit[1])))
    cfg = replace(base, device=device)
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=SEED)
    sol = solve_floor(env.episode, FloorConfig(knot_steps=1, max_iterations=40))
    over = np.abs(need) > limit * 1.25  # well over (at the crossings the optimum anticipates)
    # at the limit, on the side the inverse dynamics asks for
    at_limit = (np.abs(sol.us) >= limit * 0.99) & (np.sign(sol.us) == np.sign(need))
    for j in range(2):
        assert over[:, j].any()
        assert np.mean(at_limit[over[:, j], j]) > 0.7, f"joint {j}"
        # it also saturates ahead of the peaks (anticipation), but less often elsewhere
        assert np.mean(at_limit[~over[:, j], j]) < np.mean(at_limit[over[:, j], j])
    assert max(sol.planned_rmse_deg) > 0.1  # the limit costs tracking


@pytest.mark.slow
def test_floor_is_not_above_pd_or_computed_torque() -> None:
    cfg = _config(1.0)
    seeds = [SEED, SEED + 1]
    floor = evaluate_controller(FloorController(FloorConfig(max_iterations=40)), cfg, seeds)
    for other in (PD(), ComputedTorque()):
        res = evaluate_controller(other, cfg, seeds)
        for r_floor, r_other in zip(
            floor["episode_rmse_deg"], res["episode_rmse_deg"], strict=True
        ):
            assert r_floor["hip"] + r_floor["knee"] < r_other["hip"] + r_other["knee"]


def test_floor_cache_round_trip(tmp_path) -> None:
    cfg = _config(0.1)
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=SEED)
    c = FloorController(FloorConfig(max_iterations=5, screen_iterations=2), cache_dir=tmp_path)
    c.reset(env)
    first = c.solution
    key = episode_key(env.episode, c.config)
    assert (tmp_path / f"{key}.npz").is_file()
    c.reset(env)
    assert c.solve_times[-1] == 0.0
    np.testing.assert_array_equal(c.solution.us, first.us)
    np.testing.assert_array_equal(c.solution.gains, first.gains)
    assert c.solution.costs == first.costs


def test_floor_config_is_validated() -> None:
    with pytest.raises(ParameterError, match="guesses"):
        FloorConfig(guesses=("lucky",))
    with pytest.raises(ParameterError, match="disturbance"):
        FloorConfig(disturbance="maybe")
    with pytest.raises(ParameterError, match="knot_steps"):
        FloorConfig(knot_steps=0)
    with pytest.raises(ParameterError, match="floor:x"):
        make_controller("floor:x")
    assert FloorConfig().disturbance == "known"  # the floor is the oracle by default
    unknown = make_controller("floor:unknown")
    assert isinstance(unknown, FloorController) and unknown.config.disturbance == "unknown"


def test_mpc_tracks_and_stays_in_limits() -> None:
    cfg = _config(0.4)
    mpc = PreviewMPC(deadline=10.0)  # timing is the benchmark's, not the test's
    res = evaluate_controller(mpc, cfg, [SEED])
    assert res["rom_violations"] == 0
    assert res["rmse_deg"]["hip"] + res["rmse_deg"]["knee"] < 2.0
    tau = res["rollouts"][0].tau_cmd
    assert np.all(np.abs(tau) <= cfg.device.torque_limit + 1e-9)
    report = mpc.compute_report()
    assert report["replans"] == math.ceil(cfg.max_episode_steps / 10)
    assert report["deadline_misses"] == 0


def test_mpc_line_search_is_capped_and_tracks_as_the_full_one() -> None:
    """Four step lengths instead of Crocoddyl's ten bound a replan's backtracking (the p99's
    cause, docs/optimal_control.md) without changing what the MPC tracks."""
    cfg = _config(0.4)
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=SEED)
    capped, full = PreviewMPC(deadline=10.0), PreviewMPC(deadline=10.0, line_search_steps=10)
    capped.reset(env)
    full.reset(env)
    assert list(capped._solver.alphas) == [1.0, 0.5, 0.25, 0.125]  # noqa: SLF001
    # Crocoddyl's own default: 1 down to 2^-9
    assert list(full._solver.alphas) == [0.5**i for i in range(10)]  # noqa: SLF001
    sums = []
    for mpc in (capped, full):
        r = evaluate_controller(mpc, cfg, [SEED])["rmse_deg"]
        sums.append(r["hip"] + r["knee"])
    assert sums[0] == pytest.approx(sums[1], rel=0.02)
    with pytest.raises(ParameterError, match=r"line_search_steps=0 must be an integer >= 1"):
        PreviewMPC(line_search_steps=0)


def test_mpc_keeps_the_previous_plan_on_a_deadline_miss() -> None:
    cfg = _config(0.1)
    mpc = PreviewMPC(deadline=1e-9)  # every replan misses
    res = evaluate_controller(mpc, cfg, [SEED])
    report = mpc.compute_report()
    assert report["deadline_misses"] == report["replans"] == 5
    # no plan was ever accepted: the initial plan (zero torque, zero gains) is applied
    np.testing.assert_array_equal(res["rollouts"][0].tau_cmd, 0.0)


def test_mpc_refuses_a_non_causal_horizon() -> None:
    env = ExoLeaderFollowerEnv(_config(0.1))
    env.reset(seed=SEED)
    with pytest.raises(ParameterError, match="steps ahead"):
        PreviewMPC(horizon=0.6).reset(env)
    with pytest.raises(ParameterError, match="multiple of knot_steps"):
        PreviewMPC(knot_steps=4, replan_steps=10)
    with pytest.raises(ParameterError, match="wearer"):
        PreviewMPC(wearer="psychic")
    assert make_controller("mpc:none").name == "mpc:none"


def test_evaluate_floor_flag_adds_a_floor_entry(tmp_path) -> None:
    import json

    from tools.evaluate import main

    out = tmp_path / "eval.json"
    argv = ["--controllers", "pd", "--floor", "--subjects", "1", "--duration", "0.2"]
    assert main([*argv, "--json", str(out), "--floor-cache", str(tmp_path / "cache")]) == 0
    data = json.loads(out.read_text())
    assert set(data["controllers"]) == {"pd", "floor"}
    floor, pd = data["controllers"]["floor"], data["controllers"]["pd"]
    assert set(floor) == set(pd)
    assert sum(floor["rmse_deg"].values()) < sum(pd["rmse_deg"].values())
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
