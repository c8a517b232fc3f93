"""Metrics that follow the person, transparency mode, and ``exo evaluate --wearer cuffs``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.evaluation import evaluate
from controllers.registry import make_controller
from controllers.transparent import Transparent
from exo_pin.exceptions import ParameterError
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv


@pytest.fixture(scope="module")
def cuffed_result() -> dict:
    return evaluate(
        ["pd"], n_subjects=2, episode_duration=0.6, cuffs=CuffConfig(misalignment_m=(0.02, 0.0))
    )


def test_cuffed_metrics_follow_the_human_joints(cuffed_result: dict) -> None:
    m = cuffed_result["controllers"]["pd"]
    rollouts = cuffed_result["rollouts"]["pd"]
    err = np.concatenate([r.q_des - r.extras["q_human"] for r in rollouts])
    human = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    assert m["rmse_basis"] == "human joints"
    assert m["rmse_deg"]["knee"] == pytest.approx(human[1], rel=1e-12)
    exo = np.degrees(np.sqrt(np.mean(np.concatenate([r.error for r in rollouts]) ** 2, axis=0)))
    assert m["exo_encoders"]["rmse_deg"]["hip"] == pytest.approx(exo[0], rel=1e-12)
    # misalignment: the person's knee is not where the encoders say
    assert m["exo_minus_human_rms_deg"]["knee"] > 0.1
    force = np.concatenate([r.extras["cuff_force_magnitude"] for r in rollouts])
    assert m["interaction_force_peak_n"]["shank"] == pytest.approx(force[:, 1].max())
    assert m["interaction_force_rms_n"]["thigh"] == pytest.approx(
        np.sqrt(np.mean(force[:, 0] ** 2))
    )
    assert m["work_on_wearer_j"]["positive"] > 0 > m["work_on_wearer_j"]["negative"]
    assert cuffed_result["config"]["wearer"] == "cuffs"
    json.dumps({k: v for k, v in m.items()})  # the JSON holds plain numbers


def test_rigid_metrics_are_unchanged_by_the_person_metrics() -> None:
    result = evaluate(["pd"], n_subjects=1, episode_duration=0.2)
    m = result["controllers"]["pd"]
    assert "rmse_basis" not in m and "interaction_force_rms_n" not in m
    assert "wearer" not in result["config"]


def test_transparent_cuts_the_interaction_force_of_a_wearer_moving_alone() -> None:
    """The limp wearer (no torque) swinging from rest: the exo's own weight is what the person
    would carry. Transparent carries it: far less cuff force than doing nothing."""
    cfg = EnvConfig.clean(cuffs=CuffConfig(), cuff_sensor=True, episode_duration=0.4)
    forces = {}
    for name, controller in (("zero", None), ("transparent", Transparent())):
        env = ExoLeaderFollowerEnv(cfg)
        obs, info = env.reset(seed=0)
        if controller is not None:
            controller.reset(env)
        trace = []
        for _ in range(cfg.max_episode_steps):
            act = np.zeros(2) if controller is None else controller(obs, info)
            obs, _, term, _, info = env.step(act)
            trace.append(info["cuff_force_magnitude"])
            if term:
                break
        forces[name] = np.sqrt(np.mean(np.square(trace), axis=0))
    assert np.all(forces["transparent"] < 0.3 * forces["zero"]), forces


def test_transparent_is_registered_and_checks_its_gains() -> None:
    assert make_controller("transparent").name == "transparent"
    assert make_controller("transparent:2").force_gain == 2.0  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match=r"'transparent:x': expected transparent:<cuff"):
        make_controller("transparent:x")
    with pytest.raises(ParameterError, match=r"inertia_fraction=1.0 must be in \[0, 1\)"):
        Transparent(inertia_fraction=1.0)


def test_interaction_weight_trades_reward_for_force() -> None:
    base = EnvConfig(cuffs=CuffConfig(), episode_duration=0.1)
    rewards = []
    for weight in (0.0, 0.01):
        env = ExoLeaderFollowerEnv(EnvConfig(**{**base.__dict__, "interaction_weight": weight}))
        env.reset(seed=0)
        *_, info = env.step(np.array([10.0, -10.0]))
        rewards.append(info)
    assert rewards[0]["reward_interaction"] == 0.0
    force = rewards[1]["cuff_force_magnitude"].sum()
    assert rewards[1]["reward_interaction"] == pytest.approx(-0.01 * force)
    assert rewards[1]["reward_tracking"] == rewards[0]["reward_tracking"]


@pytest.mark.parametrize("spec", ["td3_residual", "td3", "ppo_residual"])
def test_a_learned_adapter_ignores_the_cuff_sensor_it_was_not_trained_on(spec: str) -> None:
    """The load cells append 4 values after the layout; the policy reads the layout alone (it
    crashed on the 4 extra inputs): the same episode with and without the sensor, to the bit."""
    from controllers.evaluation import run_episode

    runs = []
    for sensor in (False, True):
        cfg = EnvConfig(
            cuffs=CuffConfig(misalignment_m=(0.02, 0.0)), cuff_sensor=sensor, episode_duration=0.3
        )
        env = ExoLeaderFollowerEnv(cfg)
        runs.append(run_episode(env, make_controller(spec), seed=3))
    assert runs[0].q.shape == (150, 2)
    np.testing.assert_array_equal(runs[0].tau_applied, runs[1].tau_applied)
    np.testing.assert_array_equal(runs[0].extras["q_human"], runs[1].extras["q_human"])
