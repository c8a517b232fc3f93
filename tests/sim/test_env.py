"""The leader-follower environment: Gymnasium contract, limits and penalties, determinism."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import exo_pin
from exo_pin.conventions import ObservationLayout
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.env import ExoLeaderFollowerEnv


def test_env_checker_passes_with_warnings_as_errors() -> None:
    env = gym.make(
        "ExoLeaderFollower-v0",
        config=EnvConfig(episode_duration=0.2, action_mode="normalized"),
        render_mode="rgb_array",
    ).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)


def test_env_checker_on_torque_actions_warns_only_about_normalisation() -> None:
    """Torque actions in N m are the documented default; the checker's only objection is that
    their bounds are not [-1, 1] (its advice for learning, which action_mode='normalized' takes)."""
    env = gym.make(
        "ExoLeaderFollower-v0", config=EnvConfig(episode_duration=0.2), render_mode="rgb_array"
    ).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "symmetric and normalized" in messages[0], messages


def test_normalized_actions_scale_by_the_torque_limit() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean(action_mode="normalized"))
    env.reset(seed=0)
    *_, info = env.step(np.array([0.5, -1.0]))
    np.testing.assert_allclose(info["tau_applied"], [0.5 * 33.8, -30.6])


def test_registered_on_import_with_time_limit() -> None:
    assert exo_pin.ENV_ID == "ExoLeaderFollower-v0"
    env = gym.make("ExoLeaderFollower-v0")
    assert env.spec is not None and env.spec.max_episode_steps == EnvConfig().max_episode_steps
    assert isinstance(env.unwrapped, ExoLeaderFollowerEnv)


def test_torchrl_check_env_specs() -> None:
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("ExoLeaderFollower-v0")
    check_env_specs(env, seed=0)


def _rollout(env: ExoLeaderFollowerEnv, actions: np.ndarray, seed: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return np.array(out)


def test_same_seed_same_actions_identical_observations() -> None:
    cfg = EnvConfig(subjects=SubjectDistribution(), angle_noise_std=1e-3, encoder_resolution=2**14)
    actions = np.random.default_rng(1).uniform(-10, 10, (200, 2))
    a = _rollout(ExoLeaderFollowerEnv(cfg), actions, seed=7)
    b = _rollout(ExoLeaderFollowerEnv(cfg), actions, seed=7)
    c = _rollout(ExoLeaderFollowerEnv(cfg), actions, seed=8)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_action_is_saturated_at_device_torque_and_reported() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0)
    *_, info = env.step(np.array([100.0, -100.0]))
    np.testing.assert_allclose(info["tau_cmd"], [100.0, -100.0])
    np.testing.assert_allclose(info["tau_applied"], [33.8, -30.6])


@pytest.mark.parametrize(
    ("action", "error"),
    [(np.zeros(3), "shape"), (np.array([np.nan, 0.0]), "non-finite")],
)
def test_bad_action_raises(action: np.ndarray, error: str) -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0)
    with pytest.raises(ShapeError, match=error):
        env.step(action)


def test_velocity_limit_clips_and_penalises_then_rom_exit_terminates() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0)
    v_max = env.episode.model.device.velocity_limit[1]
    clipped_reward = None
    for _ in range(2000):
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 30.6]))
        assert abs(info["v"][1]) <= v_max + 1e-12
        if info["velocity_clip"][1] and clipped_reward is None:
            clipped_reward = reward
            np.testing.assert_allclose(abs(info["v"][1]), v_max)
        if terminated:
            break
    assert clipped_reward is not None and clipped_reward <= -100.0
    assert terminated and not truncated and info["rom_exit"]
    assert reward <= -1000.0
    assert info["q"][1] > env.episode.model.device.rom_upper[1]


def test_dense_and_sparse_rewards() -> None:
    dense = ExoLeaderFollowerEnv(EnvConfig.clean(reward_mode="dense"))
    sparse = ExoLeaderFollowerEnv(EnvConfig.clean(reward_mode="sparse"))
    dense.reset(seed=0)
    sparse.reset(seed=0)
    rd, rs = [], []
    for _ in range(60):
        rd.append(dense.step(np.zeros(2))[1])
        rs.append(sparse.step(np.zeros(2))[1])
    rd, rs = np.array(rd), np.array(rs)
    assert np.all(rd < 0)
    nonzero = np.flatnonzero(rs)
    assert len(nonzero) == 6 and np.all(np.diff(nonzero) == 10)
    # a sparse reward is 10x the dense reward of the same step
    np.testing.assert_allclose(rs[nonzero], 10 * rd[nonzero])


def test_observation_components_match_info() -> None:
    cfg = EnvConfig(preview_points=4, preview_horizon=0.06)
    env = ExoLeaderFollowerEnv(cfg)
    obs, info = env.reset(seed=0)
    obs, *_, info = env.step(np.array([1.0, 2.0]))
    sl = ObservationLayout(4).slices
    np.testing.assert_allclose(obs[sl["q"]], info["q"], rtol=1e-6)
    np.testing.assert_allclose(obs[sl["q_des"]].reshape(4, 2), info["preview_q_des"], rtol=1e-6)
    np.testing.assert_allclose(obs[sl["v_des"]].reshape(4, 2), info["preview_v_des"], rtol=1e-6)
    np.testing.assert_allclose(info["preview_q_des"][0], info["q_des"])
    np.testing.assert_allclose(info["a_des"], env.episode.reference.a[1])
    ref = env.episode.reference
    np.testing.assert_allclose(info["preview_q_des"][-1], ref.q[1 + 30])
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)


def test_encoder_quantisation() -> None:
    res = 2**12
    env = ExoLeaderFollowerEnv(EnvConfig(encoder_resolution=res))
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, *_, info = env.step(np.array([3.0, -2.0]))
    counts = obs[:2].astype(np.float64) / (2 * np.pi / res)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)
    assert np.all(np.abs(obs[:2] - info["q"]) <= np.pi / res + 1e-6)


def test_clean_config_has_no_human_or_disturbance_torque() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0)
    for _ in range(20):
        *_, info = env.step(np.array([1.0, 1.0]))
        np.testing.assert_array_equal(info["tau_human"], 0.0)
        np.testing.assert_array_equal(info["tau_dist"], 0.0)


def test_zero_torque_free_fall_matches_pinocchio_integration() -> None:
    """The env's float RK4 equals exo_pin.model.integrate.rk4_step (same substeps, same ABA)."""
    from exo_pin.model.integrate import rk4_step

    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0)
    model = env.episode.model
    q, v = env.episode.q0.copy(), env.episode.v0.copy()
    for _ in range(50):
        *_, info = env.step(np.zeros(2))
        for _ in range(4):
            q, v = rk4_step(model.model, model.data, q, v, np.zeros(2), env.config.physics_dt)
        if np.any(info["velocity_clip"]) or info["rom_exit"]:
            break
    np.testing.assert_allclose(info["q"], q, atol=1e-12)
    np.testing.assert_allclose(info["v"], v, atol=1e-10)


def test_specific_subject_via_reset_options(tmp_path) -> None:  # type: ignore[no-untyped-def]
    heavy = exo_pin.subject_from_anthropometry(110.0, 1.95)
    env = ExoLeaderFollowerEnv(EnvConfig.clean())
    env.reset(seed=0, options={"subject": heavy})
    assert env.episode.model.parameters.m_t == pytest.approx(heavy.m_t)
    urdf = tmp_path / "heavy.urdf"
    urdf.write_text(exo_pin.generate_urdf(heavy))
    env2 = ExoLeaderFollowerEnv(EnvConfig.clean(subject=str(urdf)))
    env2.reset(seed=0)
    assert env2.episode.model.parameters.m_s == pytest.approx(heavy.m_s)


def test_randomised_subjects_differ_between_episodes() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(subjects=SubjectDistribution()))
    env.reset(seed=0)
    first = env.episode.model.parameters
    env.reset()
    assert env.episode.model.parameters.m_t != first.m_t


def test_render_draws_the_leg() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean(), render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(100):
        env.step(np.array([-20.0, 20.0]))
    image = env.render()
    assert image is not None and image.shape == (320, 320, 3) and image.dtype == np.uint8
    from exo_pin.sim.render import ACTUAL_COLOUR, DESIRED_COLOUR

    assert np.all(image == ACTUAL_COLOUR, axis=-1).sum() > 500
    assert np.all(image == DESIRED_COLOUR, axis=-1).sum() > 10


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("reward_mode", "medium", "reward_mode"),
        ("physics_substeps", 0, "physics_substeps"),
        ("episode_duration", -1.0, "episode_duration"),
        ("encoder_resolution", 1, "encoder_resolution"),
    ],
)
def test_bad_config_raises(field: str, value: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        EnvConfig(**{field: value})


def test_stepping_past_the_episode_raises() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig.clean(episode_duration=0.01))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2))
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.zeros(2))
