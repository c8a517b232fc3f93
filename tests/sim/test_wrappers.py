"""The adapter task: tau = a * tau_PD from the observation (paper, section 3.2)."""

from __future__ import annotations

import numpy as np
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wrappers import PDAdapterVectorWrapper, PDAdapterWrapper


def test_adapter_applies_scaled_pd_of_the_observation() -> None:
    env = PDAdapterWrapper(ExoLeaderFollowerEnv(EnvConfig.clean()), bounds=(-0.1, 2.0))
    assert env.action_space.low.tolist() == pytest.approx([-0.1, -0.1])
    assert env.action_space.high.tolist() == pytest.approx([2.0, 2.0])
    obs, info = env.reset(seed=0)
    for _ in range(20):
        obs, *_, info = env.step(np.array([1.0, 1.0]))
    q, v = obs[0:2].astype(float), obs[2:4].astype(float)
    q_des, v_des = info["preview_q_des"][0], info["preview_v_des"][0]
    expected_pd = 100.0 * (q_des - q) + 50.0 * (v_des - v)
    _, _, _, _, info = env.step(np.array([0.5, 2.0]))
    np.testing.assert_allclose(info["tau_pd"], expected_pd, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(info["tau_cmd"], [0.5, 2.0] * expected_pd, rtol=1e-5, atol=1e-4)
    _, _, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(info["tau_applied"], 0.0)


def test_adapter_rejects_scales_outside_bounds_and_bad_bounds() -> None:
    env = PDAdapterWrapper(ExoLeaderFollowerEnv(EnvConfig.clean()), bounds=(0.0, 2.0))
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="outside the bounds"):
        env.step(np.array([-0.5, 1.0]))
    with pytest.raises(ParameterError, match="low < high"):
        PDAdapterWrapper(ExoLeaderFollowerEnv(EnvConfig.clean()), bounds=(2.0, 0.0))
    with pytest.raises(ParameterError, match="action_mode='torque'"):
        PDAdapterWrapper(ExoLeaderFollowerEnv(EnvConfig.clean(action_mode="normalized")))


def test_vector_adapter_matches_single_adapter() -> None:
    cfg = EnvConfig(subjects=SubjectDistribution())
    n = 3
    vec = PDAdapterVectorWrapper(ExoLeaderFollowerVectorEnv(n, cfg))
    singles = [PDAdapterWrapper(ExoLeaderFollowerEnv(cfg)) for _ in range(n)]
    vec.reset(seed=5)
    for i, env in enumerate(singles):
        env.reset(seed=5 + i)
    scales = np.random.default_rng(0).uniform(-0.1, 2.0, (100, n, 2))
    for t in range(100):
        _, rew_v, *_, info_v = vec.step(scales[t])
        for i, env in enumerate(singles):
            _, rew, *_, info = env.step(scales[t, i])
            np.testing.assert_allclose(info_v["q"][i], info["q"], atol=1e-6)
            assert rew_v[i] == pytest.approx(rew, abs=1e-5)
