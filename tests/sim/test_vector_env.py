"""The batched environment: same trajectories as the single env, both dynamics backends."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import exo_pin
from exo_pin.exceptions import ParameterError
from exo_pin.model.batched import BatchedDynamics
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv


def test_batched_analytic_dynamics_equals_pinocchio_aba() -> None:
    rng = np.random.default_rng(0)
    device = exo_pin.DeviceParameters()
    dist = SubjectDistribution()
    models = [exo_pin.load_model(dist.sample(rng, device)) for _ in range(8)]
    dyn = BatchedDynamics(models)
    for _ in range(100):
        q = rng.uniform(-2, 2, (8, 2))
        v = rng.uniform(-8, 8, (8, 2))
        tau = rng.uniform(-40, 40, (8, 2))
        got = dyn.accelerations(q, v, tau)
        want = np.array(
            [pin.aba(m.model, m.data, q[i], v[i], tau[i]) for i, m in enumerate(models)]
        )
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_pinocchio_backend_equals_analytic_and_rejects_mixed_subjects() -> None:
    model = exo_pin.load_model()
    rng = np.random.default_rng(1)
    q, v, tau = rng.uniform(-1, 1, (3, 16, 2))
    a = BatchedDynamics([model] * 16, "analytic").accelerations(q, v, tau)
    b = BatchedDynamics([model] * 16, "pinocchio", num_threads=2).accelerations(q, v, tau)
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    other = exo_pin.load_model(exo_pin.subject_from_anthropometry(60.0, 1.6))
    with pytest.raises(ParameterError, match="same subject"):
        BatchedDynamics([model, other], "pinocchio")


@pytest.mark.parametrize(
    "config",
    [
        EnvConfig(subjects=SubjectDistribution(), angle_noise_std=1e-3, reward_mode="sparse"),
        EnvConfig(encoder_resolution=2**14),
    ],
)
def test_vector_env_matches_single_env(config: EnvConfig) -> None:
    n, steps, seed = 4, 300, 11
    rng = np.random.default_rng(2)
    actions = rng.uniform(-20, 20, (steps, n, 2))
    vec = ExoLeaderFollowerVectorEnv(n, config)
    obs_v, _ = vec.reset(seed=seed)
    singles = [ExoLeaderFollowerEnv(config) for _ in range(n)]
    obs_s = np.array([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_allclose(obs_v, obs_s, rtol=1e-6, atol=1e-6)
    for t in range(steps):
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(actions[t])
        for i, env in enumerate(singles):
            obs, rew, term, _, info = env.step(actions[t, i])
            np.testing.assert_allclose(info_v["q"][i], info["q"], atol=1e-8)
            np.testing.assert_allclose(obs_v[i], obs, rtol=1e-5, atol=1e-5)
            assert rew_v[i] == pytest.approx(rew, rel=1e-6, abs=1e-6)
            assert term_v[i] == term
        if term_v.any():
            break


def test_vector_env_terminates_truncates_and_autoresets() -> None:
    cfg = EnvConfig.clean(episode_duration=0.1)
    vec = ExoLeaderFollowerVectorEnv(2, cfg)
    vec.reset(seed=0)
    push = np.array([[0.0, 30.6], [0.0, 0.0]])
    finished = None
    for t in range(cfg.max_episode_steps):
        obs, rew, term, trunc, info = vec.step(push)
        if term[0] or trunc[0]:
            finished = t
            break
    assert finished == cfg.max_episode_steps - 1 and trunc.all()
    obs, rew, term, trunc, info = vec.step(push)
    np.testing.assert_array_equal(rew, 0.0)
    np.testing.assert_array_equal(info["step"], 0)


def test_friction_is_simulated_and_vector_env_agrees(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Viscous and Coulomb joint friction from the URDF slow a free swing, identically in both."""
    device = exo_pin.DeviceParameters(damping=(0.3, 0.2), friction=(0.8, 0.6))
    urdf = tmp_path / "friction.urdf"
    urdf.write_text(exo_pin.generate_urdf(exo_pin.default_subject(), device))
    model = exo_pin.load_model(urdf)
    assert model.device.friction == (0.8, 0.6) and model.device.damping == (0.3, 0.2)
    with_friction = EnvConfig.clean(subject=str(urdf))
    frictionless = EnvConfig.clean()
    speeds = {}
    for name, cfg in (("friction", with_friction), ("none", frictionless)):
        env = ExoLeaderFollowerEnv(cfg)
        vec = ExoLeaderFollowerVectorEnv(1, cfg)
        env.reset(seed=0)
        vec.reset(seed=0)
        total = 0.0
        for _ in range(200):
            *_, info = env.step(np.array([0.0, 0.0]))
            *_, info_v = vec.step(np.zeros((1, 2)))
            np.testing.assert_allclose(info_v["q"][0], info["q"], atol=1e-9)
            total += float(np.abs(info["v"]).sum())
        speeds[name] = total
    assert speeds["friction"] < 0.95 * speeds["none"]
