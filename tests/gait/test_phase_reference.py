"""The phase-mode reference: the leader half a stride earlier, causal, safe through stops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.gait.leader import leader_motion
from exo_pin.gait.phase_reference import HOLD_POSE, desired_from_phase
from exo_pin.gait.reference import ReferenceConfig, build_reference
from exo_pin.gait.smoothing import affine_rescale, soft_saturate
from exo_pin.model.parameters import DeviceParameters
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv

PREVIEW = 0.102


def test_default_delay_is_the_papers_fixed_one():
    assert ReferenceConfig().delay == "fixed"
    with pytest.raises(ParameterError, match="delay='later'"):
        ReferenceConfig(delay="later")
    with pytest.raises(ParameterError, match="estimator='kalman'"):
        ReferenceConfig(estimator="kalman")
    with pytest.raises(ParameterError, match="knee_sign=2"):
        ReferenceConfig(knee_sign=2)
    with pytest.raises(ParameterError, match="columns=\\('hip',\\) must be two"):
        ReferenceConfig(columns=("hip",))  # type: ignore[arg-type]


def test_phase_mode_needs_the_affine_map():
    config = ReferenceConfig(delay="phase", feasibility="soft")
    with pytest.raises(ParameterError, match="feasibility='soft' with delay='phase'"):
        build_reference(config, 2.0, PREVIEW, None)


def test_phase_mode_equals_fixed_on_the_steady_cycle():
    fixed = build_reference(ReferenceConfig(), 8.0, PREVIEW, None)
    phase = build_reference(ReferenceConfig(delay="phase"), 8.0, PREVIEW, None)
    assert np.degrees(np.abs(fixed.q - phase.q)).max() < 0.1
    assert np.abs(fixed.v - phase.v).max() < 0.02


def test_phase_mode_is_the_walk_half_a_stride_earlier():
    ref = build_reference(
        ReferenceConfig(source="walk:steady:0", delay="phase"), 10.0, PREVIEW, None
    )
    walk = ref.walk
    period = float(walk.period[0])
    assert abs(period - 1.1) > 0.03  # not the initial guess
    t = ref.time[ref.time >= 1.0]
    lagged = walk.angles_at(t - period / 2)
    device = DeviceParameters()
    margin = math.radians(3.0)
    q, _, _ = affine_rescale(
        lagged, lagged, lagged, walk.angles.min(axis=0), walk.angles.max(axis=0),
        device.lower + margin, device.upper - margin,
    )  # fmt: skip
    q, _, _ = soft_saturate(q, q, q, device.lower, device.upper, margin / 4)
    assert np.degrees(np.abs(ref.q[ref.time >= 1.0] - q)).max() < 0.3
    assert ref.delay == pytest.approx(period / 2, abs=2e-3)


def test_derivatives_are_consistent_and_limits_hold_through_stop_and_go():
    device = DeviceParameters()
    for seed in (0, 1):
        ref = build_reference(
            ReferenceConfig(source=f"walk:stop_and_go:{seed}", delay="phase"), 16.0, PREVIEW, None
        )
        dt = ref.control_dt
        inner = slice(2, -2)
        # central differences (O(dt^2)); the fixed mode's own residuals are 1.2e-3 and 0.4
        assert np.abs(np.gradient(ref.q, dt, axis=0) - ref.v)[inner].max() < 3e-3
        assert np.abs(np.gradient(ref.v, dt, axis=0) - ref.a)[inner].max() < 2.0
        assert np.all(ref.q >= device.lower) and np.all(ref.q <= device.upper)
        assert np.all(np.abs(ref.v) <= device.velocity_limit)
        # the hold posture is reached while the leader stands
        (t_rest,), t_go = ref.walk.stops, ref.walk.starts[1]
        held = (ref.time > t_rest + 1.5) & (ref.time < t_go)
        assert held.any()
        np.testing.assert_allclose(ref.q[held], np.broadcast_to(HOLD_POSE, ref.q[held].shape),
                                   atol=1e-9)  # fmt: skip


def test_causal_future_samples_do_not_change_known_values():
    """An entry k is fixed once the controller can preview it (step k - preview_steps)."""
    config = ReferenceConfig(delay="phase")
    motion = leader_motion("gait", 1.1, 6)
    h, dt = 1 / config.imu_rate, 1 / config.control_rate
    j = np.arange(-150, 400)
    imu_time = j * h
    imu_q = motion(imu_time)
    n, device = 3000, DeviceParameters()
    initial = (imu_q.min(axis=0), imu_q.max(axis=0))
    base = desired_from_phase(config, imu_time, imu_q, int(j[0]), n, PREVIEW,
                              device=device, initial_range=initial)  # fmt: skip
    preview_steps = round(PREVIEW / dt)
    for m in (250, 300, 333):
        perturbed = imu_q.copy()
        perturbed[m:] += 0.05
        out = desired_from_phase(config, imu_time, perturbed, int(j[0]), n, PREVIEW,
                                 device=device, initial_range=initial)  # fmt: skip
        arrival = round(imu_time[m] / dt)  # no latency: sample m arrives at its step
        known = np.arange(n) - preview_steps < arrival
        for got, want in zip(out[:3], base[:3], strict=True):
            np.testing.assert_array_equal(got[known], want[known])
        changed = np.any(out[0] != base[0], axis=1)
        assert changed.any()
        assert np.flatnonzero(changed)[0] - preview_steps >= arrival


def test_env_draws_one_walk_per_episode_from_its_seed():
    config = EnvConfig.clean(
        reference=ReferenceConfig(source="walk:accelerating", delay="phase"), episode_duration=2.0
    )
    env = ExoLeaderFollowerEnv(config)
    env.reset(seed=1)
    first = env.episode.reference
    env.reset(seed=2)
    second = env.episode.reference
    env.reset(seed=1)
    again = env.episode.reference
    assert first.walk.seed == again.walk.seed != second.walk.seed
    np.testing.assert_array_equal(first.q, again.q)
