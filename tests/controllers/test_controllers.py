"""Controllers on one interface: PD is eq. (7), computed torque's feed-forward and tracking."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import torch

from controllers import PD, ComputedTorque, PDAdapter, make_controller, register_controller
from controllers.base import Controller
from controllers.evaluation import evaluate_controller, run_episode
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from tests.conftest import assert_close


@pytest.fixture
def env() -> ExoLeaderFollowerEnv:
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2, initial_angle_noise=0.05))
    env.reset(seed=3)
    return env


def _state(env: ExoLeaderFollowerEnv, steps: int = 7) -> tuple[np.ndarray, dict]:
    obs, info = env.reset(seed=3)
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.array([3.0, -2.0]))
    return obs, info


def test_pd_equals_eq7(env: ExoLeaderFollowerEnv) -> None:
    obs, info = _state(env)
    for kp, kd in (((100.0, 100.0), (50.0, 50.0)), ((80.0, 30.0), (5.0, 2.0))):
        pd = PD(kp, kd)
        pd.reset(env)
        q, v = obs[0:2].astype(float), obs[2:4].astype(float)
        p = env.config.preview_points
        q_des, v_des = obs[6:8].astype(float), obs[6 + 2 * p : 8 + 2 * p].astype(float)
        expected = np.array(kp) * (q_des - q) + np.array(kd) * (v_des - v)
        assert_close(pd(obs, info), expected, atol=1e-12, what="PD torque")
        # the observation's first preview sample is the current desired sample of info
        assert_close(q_des, info["q_des"], atol=1e-6, what="q_des")
    assert pd.last_scale is None


def test_controllers_need_reset_and_the_right_observation() -> None:
    pd = PD()
    with pytest.raises(RuntimeError, match="reset"):
        pd(np.zeros(30, dtype=np.float32), {})
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2))
    env.reset(seed=0)
    pd.reset(env)
    with pytest.raises(ShapeError, match=r"expected \(30,\)"):
        pd(np.zeros(10), {})
    with pytest.raises(ParameterError, match="kp"):
        PD(kp=(100.0, -1.0))


def test_computed_torque_feedforward_is_rnea_and_scales_with_model_error(env) -> None:
    obs, info = _state(env)
    true = env.episode.model
    ct = ComputedTorque()
    ct.reset(env)
    wrong = ComputedTorque(model_error=0.2)
    wrong.reset(env)
    q, v, a = info["q_des"], info["v_des"], info["a_des"]
    rnea = np.asarray(pin.rnea(true.model, true.model.createData(), q, v, a))
    damping = np.asarray(true.device.damping) * v
    assert_close(ct.feedforward(q, v, a), rnea + damping, atol=1e-10, what="feed-forward")
    # masses and inertias x1.2 with the same centres of mass: RNEA is linear in them
    assert_close(wrong.feedforward(q, v, a), 1.2 * rnea + damping, atol=1e-9, what="x1.2")
    feedback = ct.kp * (q - obs[0:2]) + ct.kd * (v - obs[2:4])
    assert_close(ct(obs, info), rnea + damping + feedback, atol=1e-9, what="CT torque")
    assert ct.name == "ct" and wrong.name == "ct:0.2"
    with pytest.raises(ParameterError, match="model_error"):
        ComputedTorque(model_error=-1.0)
    with pytest.raises(ParameterError, match="nominal"):
        ComputedTorque(nominal="urdf")  # type: ignore[arg-type]


def test_computed_torque_with_a_fixed_nominal_model_ignores_the_subject(env) -> None:
    nominal = env.episode.model
    ct = ComputedTorque(nominal=nominal.parameters, model_error=0.5)
    ct.reset(env)
    assert ct.model is not nominal
    assert_close(ct.model.parameters.m_t, 1.5 * nominal.parameters.m_t, atol=1e-12, what="m_t")


def _feasible_clean() -> EnvConfig:
    # 2.2 s stride, no wearer, no disturbance: inverse dynamics stays within the torque limits
    return EnvConfig.clean(reference=ReferenceConfig(cycle_duration=2.2), episode_duration=2.2)


def test_computed_torque_tracks_a_feasible_reference_much_better_than_pd() -> None:
    config = _feasible_clean()
    pd = evaluate_controller(PD(), config, [0])
    ct = evaluate_controller(ComputedTorque(), config, [0])
    wrong = evaluate_controller(ComputedTorque(model_error=0.2), config, [0])
    assert ct["saturation_fraction"]["hip"] == 0.0, "reference must be feasible for the test"
    for joint in ("hip", "knee"):
        assert ct["rmse_deg"][joint] < 0.2 * pd["rmse_deg"][joint], (ct["rmse_deg"], pd["rmse_deg"])
        assert wrong["rmse_deg"][joint] > 1.5 * ct["rmse_deg"][joint], (wrong, ct["rmse_deg"])


class _Half(torch.nn.Module):
    bounds = (-0.1, 2.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.full((2,), 0.5) + 0.0 * obs[:2]


def test_adapter_scales_the_pd_torque_and_holds_the_scale(env) -> None:
    obs, info = _state(env)
    pd = PD()
    pd.reset(env)
    adapter = PDAdapter(_Half(), name="half")
    adapter.reset(env)
    assert_close(adapter(obs, info), 0.5 * pd(obs, info), atol=1e-9, what="0.5 tau_PD")
    assert_close(adapter.last_scale, [0.5, 0.5], atol=1e-7, what="last_scale")
    calls = []

    def policy(o: np.ndarray) -> np.ndarray:
        calls.append(1)
        return np.array([1.0 + len(calls), 0.0]) * 0.5

    held = PDAdapter(policy, bounds=(-0.1, 3.0), hold_steps=3)
    held.reset(env)
    scales = [held(obs, info) is not None and held.last_scale[0] for _ in range(7)]
    assert scales == [1.0, 1.0, 1.0, 1.5, 1.5, 1.5, 2.0]
    held.reset(env)
    held(obs, info)
    assert held.last_scale[0] == 2.5, "reset restarts the hold cycle"


@pytest.mark.parametrize("scale", [[2.5, 1.0], [1.0, -0.2], [np.nan, 1.0], [1.0, np.inf]])
def test_adapter_rejects_a_scale_outside_its_bounds(env, scale: list[float]) -> None:
    obs, info = _state(env)
    adapter = PDAdapter(lambda o: np.array(scale), bounds=(-0.1, 2.0), name="bad")
    adapter.reset(env)
    with pytest.raises(ParameterError, match=r"outside the bounds \[-0.1, 2.0\]"):
        adapter(obs, info)
    edge = PDAdapter(lambda o: np.array([-0.1, 2.0 + 1e-6]), bounds=(-0.1, 2.0), name="edge")
    edge.reset(env)
    assert edge(obs, info).shape == (2,)  # within the tolerance of the bounds
    with pytest.raises(ParameterError, match="bounds"):
        PDAdapter(_Half(), bounds=(0.0, 2.0))


def test_all_controllers_run_in_the_same_loop() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.1))
    for spec in ("pd", "ct", "ct:0.2", "const:1.5/0.5"):
        rollout = run_episode(env, make_controller(spec), seed=1)
        assert len(rollout) == 50
        assert rollout.meta["controller"] == make_controller(spec).name
        finite = np.isfinite(rollout.scale).all()
        assert finite == spec.startswith("const")


def test_make_controller_specs_and_registration() -> None:
    assert isinstance(make_controller("pd"), PD)
    ct = make_controller("ct:-0.1")
    assert isinstance(ct, ComputedTorque) and ct.model_error == pytest.approx(-0.1)
    with pytest.raises(ParameterError, match=r"unknown controller 'lqr'.*'ct'.*'pd'"):
        make_controller("lqr")
    with pytest.raises(ParameterError, match="ct:<model error>"):
        make_controller("ct:heavy")
    with pytest.raises(ParameterError, match="no argument"):
        make_controller("pd:1")

    class Zero(Controller):
        name = "zero"

        def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
            return np.zeros(2)

    seen = []
    register_controller("zero_test", lambda arg: seen.append(arg) or Zero())
    assert isinstance(make_controller("zero_test:abc"), Zero)
    assert seen == ["abc"]


def test_numpy_snapshot_equals_the_torch_policy() -> None:
    from controllers.learning.networks import NumpyScalePolicy, ScalePolicy

    torch.manual_seed(1)
    policy = ScalePolicy(6, (-0.1, 2.0), (16, 16))
    fast = NumpyScalePolicy(policy)
    scale = torch.tensor([1.0, 1.0, 5.0, 5.0, 2000.0, 2000.0] + [1.0] * 12 + [5.0] * 12)
    obs = torch.randn(50, 30) * scale
    with torch.no_grad():
        expected = policy(obs).double().numpy()
    got = np.array([fast(o) for o in obs.double().numpy()])
    assert_close(got, expected, atol=1e-5, what="NumPy vs torch scale")
    adapter = PDAdapter(policy)
    assert_close(adapter.scale(obs[0].numpy()), expected[0], atol=1e-5, what="adapter scale")
    # inputs after the observation (the ctw_est base's) pass through to the network in both
    wider = ScalePolicy(6, (-0.2, 0.2), (16, 16), extra_inputs=4)
    extra = torch.cat([obs, torch.rand(50, 4) * 2.0 - 1.0], dim=-1)
    with torch.no_grad():
        expected = wider(extra).double().numpy()
        moved = wider(torch.cat([obs, torch.zeros(50, 4)], dim=-1)).double().numpy()
    got = np.array([NumpyScalePolicy(wider)(o) for o in extra.double().numpy()[:5]])
    assert_close(got, expected[:5], atol=1e-5, what="NumPy vs torch with extra inputs")
    assert np.abs(moved - expected).max() > 1e-3  # the extra inputs are read
    with pytest.raises(ParameterError, match=r"extra_inputs=-1 must be an integer >= 0"):
        ScalePolicy(6, (-0.2, 0.2), extra_inputs=-1)


def test_computed_torque_compensates_the_device_friction() -> None:
    from exo_pin.model.parameters import FRICTION_SMOOTHING, DeviceParameters, default_subject

    device = DeviceParameters(damping=(0.4, 0.2), friction=(1.0, 0.5))
    env = ExoLeaderFollowerEnv(EnvConfig(subject=default_subject(), device=device))
    _, info = env.reset(seed=0)
    ct = ComputedTorque()
    ct.reset(env)
    q, v, a = info["q_des"], info["v_des"] + 0.003, info["a_des"]
    model = env.episode.model
    expected = (
        np.asarray(pin.rnea(model.model, model.model.createData(), q, v, a))
        + np.array([0.4, 0.2]) * v
        + np.array([1.0, 0.5]) * np.tanh(v / FRICTION_SMOOTHING)
    )
    assert_close(ct.feedforward(q, v, a), expected, atol=1e-9, what="friction feed-forward")
