"""The safe-adaptation task: training loop and deployed adapter agree, the bound holds, no steps."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.signal import sosfilt

from controllers.adapter import AdapterConfig, PDAdapter
from controllers.evaluation import run_episode
from controllers.learning.config import TaskConfig
from controllers.learning.ppo_config import SAFE_PPO, PPOConfig
from controllers.learning.safe_task import (
    ConditionMixture,
    HighPass,
    SafeAdapterWrapper,
    admissible,
    mixture_configs,
    safe_env,
)
from controllers.learning.td3_config import SAFE_TASK, TD3Config
from controllers.stability import LoopModel, episode_bound, stability_bound
from controllers.suite import SPLITS
from controllers.wearer_share import STRAP_COMPLIANCE
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import subject_from_anthropometry
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv

LIGHT = subject_from_anthropometry(48.0, 1.52)


def _wrapped(
    config: EnvConfig, weight: float = 0.0, relative: bool = True, high: float = 1.0
) -> SafeAdapterWrapper:
    env = gym.wrappers.TimeLimit(
        ExoLeaderFollowerEnv(config), max_episode_steps=config.max_episode_steps
    )
    return SafeAdapterWrapper(
        env, (0.3, high), (100.0, 100.0), (50.0, 50.0), 10, weight, relative=relative
    )


class _Recorder(gym.Wrapper):  # type: ignore[type-arg]
    """Keeps the applied torque of every control step."""

    def __init__(self, env: gym.Env) -> None:  # type: ignore[type-arg]
        super().__init__(env)
        self.taus: list[np.ndarray] = []

    def step(self, action: np.ndarray):  # type: ignore[no-untyped-def]
        out = self.env.step(action)
        self.taus.append(np.array(out[4]["tau_applied"]))
        return out


def _schedule(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.uniform(0.3, 1.0, 2) for _ in range(n)]


@pytest.mark.parametrize(
    ("relative", "gravity", "residual", "feedforward", "share"),
    [(False, False, False, False, False), (True, False, False, False, False),
     (False, True, False, False, False), (False, False, True, False, False),
     (False, True, True, False, False), (False, False, True, True, False),
     (False, False, True, True, True)],
)  # fmt: skip
def test_the_training_wrapper_and_the_deployed_adapter_apply_the_same_torque(
    relative: bool, gravity: bool, residual: bool, feedforward: bool, share: bool
) -> None:
    config = EnvConfig(subject=LIGHT, episode_duration=0.6)
    high = 1.0 if relative else 2.0
    decisions = [u * high for u in _schedule(40)]
    bounds = (0.3, high)
    if residual:  # residuals of -30 % to +30 % of the torque limit
        decisions = [(u - 0.65) / 0.35 * 0.3 for u in _schedule(40)]
        bounds = (-0.3, 0.3)
    env = gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(config), config.max_episode_steps)
    recorder = _Recorder(env)
    wrapper = SafeAdapterWrapper(
        recorder, bounds, (100.0, 100.0), (50.0, 50.0), 10, 0.0, relative, gravity, residual,
        feedforward, share,
    )  # fmt: skip
    wrapper.reset(seed=11)
    trained = []
    for u in decisions:
        _, _, term, trunc, info = wrapper.step(u)
        trained.append(info["scale"])
        if term or trunc:
            break
    it = iter(decisions)
    safe = AdapterConfig.safe(
        relative, gravity=gravity, residual=residual, feedforward=feedforward, wearer_share=share
    )
    adapter = PDAdapter(lambda obs: next(it), bounds, hold_steps=10, config=safe)
    ro = run_episode(ExoLeaderFollowerEnv(config), adapter, 11)
    # the deployed adapter's scale at the last step of each decision is the wrapper's, and so
    # is the torque it applies at every step
    np.testing.assert_allclose(ro.scale[9::10][: len(trained)], np.array(trained), rtol=1e-12)
    n = len(recorder.taus)
    np.testing.assert_allclose(ro.tau_applied[:n], np.array(recorder.taus), rtol=1e-9, atol=1e-9)


def test_the_model_aware_base_adds_the_wearers_gravity_unscaled() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    obs, _ = env.reset(seed=0)
    plain = PDAdapter(lambda o: np.array([1.2, 0.8]), (0.3, 2.0), config=AdapterConfig.safe())
    model = PDAdapter(
        lambda o: np.array([1.2, 0.8]), (0.3, 2.0), config=AdapterConfig.safe(gravity=True)
    )
    plain.reset(env)
    model.reset(env)
    expected = plain(obs, {}) + env.episode.model.gravity(obs[0:2])
    np.testing.assert_allclose(model(obs, {}), expected, rtol=1e-12)
    assert np.abs(env.episode.model.gravity(obs[0:2])).max() > 1.0  # a term that matters
    with pytest.raises(ParameterError, match="gravity=True needs stability_model='episode'"):
        AdapterConfig(gravity=True)
    expected = "base='pdg' needs safety='bound', 'fraction' or 'residual'"
    with pytest.raises(ParameterError, match=expected):
        TaskConfig(bounds=(0.0, 2.0), base="pdg")


def test_the_feedforward_base_adds_computed_torques_feedforward_unscaled() -> None:
    from controllers.computed_torque import ComputedTorque

    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    obs, info = env.reset(seed=0)
    decide = lambda o: np.array([0.2, -0.1])  # noqa: E731
    safe = AdapterConfig.safe(residual=True)
    plain = PDAdapter(decide, (-0.3, 0.3), config=safe)
    model = PDAdapter(
        decide, (-0.3, 0.3), config=AdapterConfig.safe(residual=True, feedforward=True)
    )
    ct = ComputedTorque()
    for c in (plain, model, ct):
        c.reset(env)
    for _ in range(5):  # computed torque is PD plus the feed-forward: the base adds the latter
        feedback = ct.kp * (info["q_des"] - obs[0:2]) + ct.kd * (info["v_des"] - obs[2:4])
        ff = ct(obs, info) - feedback
        np.testing.assert_allclose(model(obs, info), plain(obs, info) + ff, rtol=1e-12)
        obs, _, _, _, info = env.step(np.zeros(2))
    assert np.abs(ff).max() > 1.0  # a term that matters
    with pytest.raises(ParameterError, match="the model-aware base needs the desired trajectory"):
        model(obs, {})
    with pytest.raises(ParameterError, match="feedforward=True needs stability_model='episode'"):
        AdapterConfig(feedforward=True)
    with pytest.raises(ParameterError, match="gravity=False"):
        AdapterConfig.safe(gravity=True, feedforward=True)
    assert AdapterConfig.for_task("residual", "ct") == AdapterConfig.safe(
        residual=True, feedforward=True
    )
    assert AdapterConfig.for_task("residual", "ctw").wearer_share
    with pytest.raises(ParameterError, match="wearer_share=True needs feedforward=True"):
        AdapterConfig.safe(residual=True, wearer_share=True)


def test_a_scale_above_the_bound_gets_the_bound() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    adapter = PDAdapter(lambda obs: np.array([2.0, 0.5]), (0.3, 2.0), config=AdapterConfig.safe())
    ro = run_episode(env, adapter, 0)
    bound = stability_bound(load_model(LIGHT), LoopModel.simulator(), margin=0.2).per_joint
    np.testing.assert_allclose(ro.scale[:, 0], bound[0])  # asked 2, got the bound
    np.testing.assert_allclose(ro.scale[:, 1], 0.5)  # below it: what it asked


def test_the_scale_is_a_fraction_of_the_episode_wearers_bound() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    adapter = PDAdapter(
        lambda obs: np.array([1.0, 0.5]), (0.3, 1.0), config=AdapterConfig.safe(relative=True)
    )
    ro = run_episode(env, adapter, 0)
    bound = stability_bound(load_model(LIGHT), LoopModel.simulator(), margin=0.2).per_joint
    assert bound[0] < 1.5  # the 48 kg wearer's bound is low: the paper's 2 is unstable here
    np.testing.assert_allclose(ro.scale[:, 0], bound[0])  # the policy's 1 is the bound itself
    np.testing.assert_allclose(ro.scale[:, 1], 0.5 * bound[1])
    env.reset(seed=0)
    np.testing.assert_allclose(episode_bound(env, (100.0, 100.0), (50.0, 50.0)), bound)


def test_the_scale_never_steps_and_stays_inside_the_bound() -> None:
    swings = iter([np.array([0.3, 1.0]), np.array([1.0, 0.3])] * 100)
    adapter = PDAdapter(
        lambda obs: next(swings),
        (0.3, 1.0),
        hold_steps=10,
        config=AdapterConfig.safe(relative=True),
    )
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=1.0))
    ro = run_episode(env, adapter, 0)
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    alpha = 1.0 - np.exp(-2.0 * np.pi * 3.0 * 0.002)
    # each step moves at most alpha of the decisions' range: no step from the adapter
    assert np.abs(np.diff(ro.scale, axis=0)).max() <= alpha * 0.7 * bound.max() + 1e-12
    assert np.all(ro.scale >= 0.3 * bound - 1e-12) and np.all(ro.scale <= bound + 1e-12)
    # decisions swinging 0.7 of the bound every 20 ms (a 25 Hz square wave) leave a ripple
    # of under 3 % of the swing: the filter's (3 / 25)^2 at the fundamental
    late = ro.scale[250:]
    assert np.ptp(late[:, 0]) < 0.03 * 0.7 * bound[0]
    # held, the same decisions jump by 0.7 of the bound
    swings = iter([np.array([0.3, 1.0]), np.array([1.0, 0.3])] * 100)
    config = AdapterConfig(
        stability_bound=True,
        stability_loop="simulator",
        stability_model="episode",
        scale_relative=True,
    )
    held = run_episode(
        env, PDAdapter(lambda obs: next(swings), (0.3, 1.0), hold_steps=10, config=config), 0
    )
    assert np.abs(np.diff(held.scale, axis=0)).max() == pytest.approx(0.7 * bound.max())


def test_a_constant_decision_is_reached() -> None:
    adapter = PDAdapter(
        lambda obs: np.array([0.9, 0.4]),
        (0.3, 1.0),
        hold_steps=10,
        config=AdapterConfig.safe(relative=True),
    )
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    ro = run_episode(env, adapter, 0)
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    np.testing.assert_allclose(ro.scale, np.tile([0.9, 0.4] * bound, (len(ro), 1)), rtol=1e-12)


def test_the_high_pass_is_the_butterworth_filter() -> None:
    hp = HighPass(25.0, 0.002)
    x = np.random.default_rng(0).normal(size=(400, 2))
    y = np.array([hp(row) for row in x])
    np.testing.assert_allclose(y, sosfilt(hp.sos, x, axis=0), atol=1e-12)
    hp.reset()
    np.testing.assert_allclose(hp(x[0]), y[0])


def test_the_penalty_is_the_high_passed_torque_power() -> None:
    config = EnvConfig(subject=LIGHT, episode_duration=0.2)
    plain = _wrapped(config, 0.0)
    inner = _Recorder(
        gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(config), config.max_episode_steps)
    )
    weighted = SafeAdapterWrapper(
        inner, (0.3, 1.0), (100.0, 100.0), (50.0, 50.0), 10, 2.0, relative=True
    )
    plain.reset(seed=5)
    weighted.reset(seed=5)
    total = 0.0
    for u in _schedule(5):
        _, r0, *_ = plain.step(u)
        _, r1, _, _, info = weighted.step(u)
        assert r1 == pytest.approx(r0 - info["smoothness_penalty"])
        total += info["smoothness_penalty"]
    hp = HighPass(25.0, config.control_dt)
    expected = 2.0 * sum(float(h @ h) for h in (hp(t) for t in inner.taus))
    assert len(inner.taus) == 50
    assert total == pytest.approx(expected, rel=1e-12)
    assert total > 0.0


def test_the_mixture_draws_the_training_conditions_by_seed() -> None:
    task = TD3Config(**SAFE_TASK).task
    names = [name for name, _ in mixture_configs(task)]
    assert tuple(names) == SPLITS["train"]
    mix = ConditionMixture(mixture_configs(task))
    drawn = []
    for seed in range(40):
        _, info = mix.reset(seed=seed)
        drawn.append(info["condition"])
        assert mix.unwrapped.config.reward_mode == "sparse"
    assert set(drawn) == set(names)  # 40 draws cover the ten conditions
    mix.reset(seed=7)
    first = mix.condition
    mix.reset(seed=8)
    mix.reset(seed=7)
    assert mix.condition == first


def test_the_mixture_tracks_the_persons_joints_when_told() -> None:
    """``task.tracking_joints="person"`` reaches every condition's env (the cuffed ones track
    the person's joints); the default stays the device's, and a bad name is refused."""
    task = TD3Config(**SAFE_TASK).task
    assert {cfg.tracking_joints for _, cfg in mixture_configs(task)} == {"device"}
    person = replace(task, tracking_joints="person")
    configs = mixture_configs(person)
    assert {cfg.tracking_joints for _, cfg in configs} == {"person"}
    assert all(cfg.cuffs is None for _, cfg in configs)  # the suite's training split
    for conditions in ("train_cuffs", "cuffs"):
        configs = mixture_configs(replace(person, conditions=conditions))
        cuffed = [name for name, cfg in configs if cfg.cuffs is not None]
        assert cuffed == ["cuffs_1cm", "cuffs_3cm"]  # cuffs_misaligned (2 cm) stays held out
        assert len(configs) == (12 if conditions == "train_cuffs" else 2)
    with pytest.raises(ParameterError, match=r"tracking_joints='exo' must be one of"):
        TaskConfig(bounds=(0.0, 2.0), tracking_joints="exo")


def test_the_interaction_weight_reaches_every_conditions_reward_and_is_left_out_at_zero() -> None:
    """``task.interaction_weight``: the cuff-force term of every condition's reward (and of the
    task's own env); a run without it keeps its record, and a bad weight is refused."""
    task = TD3Config(**SAFE_TASK).task
    assert {cfg.interaction_weight for _, cfg in mixture_configs(task)} == {0.0}
    assert "interaction_weight" not in TD3Config(**SAFE_TASK).as_dict()
    weighted = replace(task, conditions="cuffs", interaction_weight=0.005)
    assert {cfg.interaction_weight for _, cfg in mixture_configs(weighted)} == {0.005}
    own = replace(task, conditions="", interaction_weight=0.005)
    assert own.env_config().interaction_weight == 0.005
    record = TD3Config(**{**SAFE_TASK, "task.interaction_weight": 0.005}).as_dict()
    assert record["interaction_weight"] == 0.005
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(ParameterError, match=r"interaction_weight=.* must be a finite number"):
            TaskConfig(bounds=(0.0, 2.0), interaction_weight=bad)


def test_bad_safe_task_settings_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"safety='maybe' must be one of"):
        TaskConfig(bounds=(0.3, 1.0), safety="maybe")
    with pytest.raises(ParameterError, match=r"bounds=\(-0.1, 2.0\): .* must not be negative"):
        TaskConfig(bounds=(-0.1, 2.0), safety="bound")
    with pytest.raises(ParameterError, match=r"with safety='fraction' the action is a fraction"):
        TaskConfig(bounds=(0.3, 2.0), safety="fraction")
    expected = r"smoothness_weight=1.0 needs safety='bound', 'fraction' or 'residual'"
    with pytest.raises(ParameterError, match=expected):
        TaskConfig(bounds=(0.0, 2.0), smoothness_weight=1.0)
    with pytest.raises(ParameterError, match=r"smoothness_weight=-1.0 must be a number >= 0"):
        TaskConfig(bounds=(0.3, 1.0), safety="bound", smoothness_weight=-1.0)
    with pytest.raises(ParameterError, match=r"conditions='all' must be one of"):
        TaskConfig(bounds=(0.0, 2.0), conditions="all")
    with pytest.raises(ParameterError, match=r"the conditions set each episode's wearer"):
        TaskConfig(bounds=(0.0, 2.0), conditions="train", scenario="intent_mild")
    with pytest.raises(ParameterError, match=r"a condition set or a decision every action_repeat"):
        PPOConfig(**{"task.conditions": "train"})
    with pytest.raises(ParameterError, match=r"action_repeat=10: the paper's PPO task decides"):
        PPOConfig(**{"collector.action_repeat": 10})
    with pytest.raises(ParameterError, match=r"action_repeat=7 must divide the 2200 control"):
        PPOConfig(**{**SAFE_PPO, "collector.action_repeat": 7})
    with pytest.raises(ParameterError, match=r"rollout_steps=275 must divide the 220 decisions"):
        PPOConfig(**{**SAFE_PPO, "collector.rollout_steps": 275})
    with pytest.raises(ParameterError, match=r"scale_relative=True needs stability_bound"):
        AdapterConfig(scale_relative=True)
    with pytest.raises(ParameterError, match=r"stability_model='truth': expected 'episode'"):
        AdapterConfig(stability_model="truth")


def test_old_records_are_unchanged_by_the_new_fields() -> None:
    record = TD3Config().as_dict()
    assert not {"safety", "smoothness_weight", "conditions"} & set(record)
    safe = TD3Config(**SAFE_TASK).as_dict()
    assert safe["safety"] == "bound" and safe["conditions"] == "train"
    assert TD3Config.from_dict(json.loads(json.dumps(safe))) == TD3Config(**SAFE_TASK)


def test_a_safe_validation_is_kept_only_if_pd_like_and_better_than_pd() -> None:
    pd = {
        "hf_fraction_hip": 1e-4,
        "hf_fraction_knee": 4e-4,
        "chatter_events": 0,
        "rmse_sum_deg": 4.0,
    }
    ok = {
        "hf_fraction_hip": 2e-4,
        "hf_fraction_knee": 8e-4,
        "chatter_events": 0,
        "rmse_sum_deg": 3.0,
    }
    assert admissible(ok, pd)
    assert not admissible({**ok, "rmse_sum_deg": 4.0}, pd)  # smooth, but no better than PD
    assert not admissible({**ok, "hf_fraction_hip": 2.1e-4}, pd)
    assert not admissible(
        {"hf_fraction_hip": 1e-5, "hf_fraction_knee": 1e-5, "chatter_events": 1}, pd
    )
    # the paper's task has no HF figures: every validation may be kept, as before
    assert admissible({"rmse_sum_deg": 1.0}, {"rmse_sum_deg": 2.0})
    assert admissible({"rmse_sum_deg": 3.0}, {"rmse_sum_deg": 2.0})


def test_with_a_cuff_force_budget_a_validation_over_it_is_not_kept() -> None:
    """``evaluation.cuff_force_budget``: a validation whose cuff force exceeds the budget times
    PD's is not kept; without the budget, or without cuffed episodes, the force is not asked."""
    pd = {"hf_fraction_hip": 1e-4, "hf_fraction_knee": 4e-4, "chatter_events": 0}
    pd = {**pd, "rmse_sum_deg": 4.0, "cuff_force_rms_n": 80.0}
    ok = {**pd, "rmse_sum_deg": 3.0, "cuff_force_rms_n": 88.0}  # 1.1x PD's
    assert admissible(ok, pd, 1.1)
    assert not admissible({**ok, "cuff_force_rms_n": 88.5}, pd, 1.1)
    assert admissible({**ok, "cuff_force_rms_n": 200.0}, pd)  # no budget asked
    rigid = {k: v for k, v in ok.items() if k != "cuff_force_rms_n"}
    assert admissible(rigid, {k: v for k, v in pd.items() if k != "cuff_force_rms_n"}, 1.1)
    # the validation reports the force on its cuffed episodes only, as each cuff's RMS summed
    from controllers import PD
    from controllers.evaluation import evaluate_controller, validation_seed
    from controllers.learning.safe_task import mixture_validation

    task = replace(TD3Config(**SAFE_TASK).task, conditions="cuffs", episode_duration=0.4)
    val = mixture_validation(PD(), task, 2)
    forces = [
        evaluate_controller(PD(), cfg, [validation_seed(i)])["rollouts"][0].extras
        for i, (_, cfg) in enumerate(mixture_configs(task))
    ]
    pooled = np.concatenate([f["cuff_force_magnitude"] for f in forces])
    expected = np.sqrt(np.mean(pooled**2, axis=0)).sum()
    assert val["cuff_force_rms_n"] == pytest.approx(expected, rel=1e-12)
    assert expected > 10.0  # the straps carry tens of newtons
    assert "cuff_force_rms_n" not in mixture_validation(PD(), replace(task, conditions="train"), 1)
    with pytest.raises(ParameterError, match=r"cuff_force_budget=-1.0 must be a finite number"):
        TD3Config(**{"evaluation.cuff_force_budget": -1.0})
    assert "cuff_force_budget" not in TD3Config().as_dict()
    kept = TD3Config(**{"evaluation.cuff_force_budget": 1.1}).as_dict()
    assert kept["cuff_force_budget"] == 1.1


def test_the_shipped_safe_adapters_run_as_trained() -> None:
    from controllers.registry import SHIPPED_SAFE, make_controller, td3_adapter

    for spec, reward in (("td3_safe", "sparse"), ("td3_safe:dense", "dense")):
        adapter = make_controller(spec)
        assert isinstance(adapter, PDAdapter) and adapter.name == spec
        assert adapter.config == AdapterConfig.safe() and adapter.hold_steps == 10
        assert adapter.bounds == (0.3, 2.0)
        record = json.loads(SHIPPED_SAFE[reward].with_suffix(".json").read_text())
        assert record["config"]["safety"] == "bound" and record["config"]["reward"] == reward
        assert record["config"]["conditions"] == "train"
    # td3:PATH of a safe checkpoint is the same adapter; another safety option is refused
    assert td3_adapter(SHIPPED_SAFE["sparse"]).config == AdapterConfig.safe()
    with pytest.raises(ParameterError, match="was trained on the safe task"):
        td3_adapter(SHIPPED_SAFE["sparse"], AdapterConfig(stability_bound=True))
    with pytest.raises(ParameterError, match=r"'td3_safe:fast': expected td3_safe"):
        make_controller("td3_safe:fast")
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.4))
    ro = run_episode(env, make_controller("td3_safe"), 0)
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    assert np.all(ro.scale <= bound + 1e-9) and np.all(ro.scale >= 0.3 - 1e-9)


def test_exo_train_td3_safe_starts_from_the_preset_and_set_overrides_it(tmp_path, capsys) -> None:
    from tools.train import main

    out = tmp_path / "run"
    argv = ["td3", "--safe", "--steps", "230", "--out", str(out), "--no-progress"]
    assert main([*argv, "--set", "task.smoothness_weight=0.5", "--set", "eval_episodes=2"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[text.index("{\n") :])
    assert summary["checkpoint"].endswith("td3_safe_sparse.pt")
    record = json.loads((out / "td3_safe_sparse.json").read_text())
    config = record["config"]
    assert config["smoothness_weight"] == 0.5 and config["eval_episodes"] == 2  # --set wins
    assert config["safety"] == "bound" and config["bounds"] == [0.3, 2.0]  # the preset
    assert config["conditions"] == "train" and config["exploration_sigma"] == 0.08
    for key in ("hf_fraction_hip", "hf_fraction_knee", "chatter_events"):
        assert key in record["metrics"]["validation_pd"]


def test_in_cuffs_the_bound_is_the_exoskeleton_chains_and_the_safe_adapter_does_not_chatter() -> (
    None
):
    from controllers.evaluation import evaluation_config, evaluation_seed
    from controllers.registry import make_controller
    from controllers.smoothness import chatter_events
    from exo_pin.sim.cuffs import CuffConfig

    config = evaluation_config(episode_duration=1.5, cuffs=CuffConfig(misalignment_m=(0.02, 0.0)))
    env = ExoLeaderFollowerEnv(config)
    env.reset(seed=evaluation_seed(0, 0))
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    exo = stability_bound(env.episode.cuffed.exo, LoopModel.simulator(), margin=0.2).per_joint
    rigid = stability_bound(env.episode.model, LoopModel.simulator(), margin=0.2).per_joint
    np.testing.assert_allclose(bound, exo)
    assert bound.max() < 0.8 * min(rigid)  # the light exo links and armature alone
    ro = run_episode(env, make_controller("td3_safe"), evaluation_seed(0, 0))
    assert np.all(ro.scale <= bound + 1e-9)
    # with the rigid leg's bound (1.70 here) the same adapter chattered at the knee in cuffs
    assert int(np.sum(chatter_events(ro.tau_applied, config.control_dt))) == 0


def test_a_residual_never_exceeds_its_bound_nor_steps() -> None:
    """Issue 17: the residual adapter's added torque stays within its fraction of the limit and
    changes at most at the filter's proven rate, however the decisions jump; PD runs at
    min(1, b)."""
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.6))
    flip = iter(np.tile([[0.3, -0.3], [-0.3, 0.3]], (100, 1)))  # bang-bang every decision
    adapter = PDAdapter(
        lambda o: next(flip), (-0.3, 0.3), hold_steps=10, config=AdapterConfig.safe(residual=True)
    )
    ro = run_episode(env, adapter, 4)
    limit = np.asarray(env.config.device.torque_limit)
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    np.testing.assert_allclose(ro.scale, np.broadcast_to(np.minimum(1.0, bound), ro.scale.shape))
    residual = []
    obs, _ = env.reset(seed=4)
    adapter.reset(env)
    flip = iter(np.tile([[0.3, -0.3], [-0.3, 0.3]], (100, 1)))
    for k in range(300):
        obs, *_ = env.step(adapter(obs, {"step": k}))
        residual.append(adapter.last_residual)
    r = np.array(residual)
    assert np.all(np.abs(r) <= 0.3 * limit + 1e-12)
    assert np.abs(r).max() > 0.1 * limit.min()  # it does act
    # the filter's step response rises at most (2 pi f_c / e) x the jump per second
    from controllers.adapter import RESIDUAL_CUTOFF_HZ

    jump = 0.6 * limit
    rate = np.abs(np.diff(r, axis=0)) / env.config.control_dt
    assert np.all(rate <= 2 * np.pi * RESIDUAL_CUTOFF_HZ / np.e * jump + 1e-9)
    with pytest.raises(ParameterError, match=r"a residual is a fraction of the torque limit"):
        PDAdapter(lambda o: o, (0.3, 2.0), config=AdapterConfig.safe(residual=True))
    with pytest.raises(ParameterError, match=r"residual=True needs stability_bound=True"):
        AdapterConfig(residual=True)
    with pytest.raises(ParameterError, match=r"with safety='residual' the action is a residual"):
        TaskConfig(bounds=(0.3, 2.0), safety="residual")


def test_the_shipped_residual_adapter_is_the_residual_preset_and_runs_as_trained() -> None:
    from controllers.learning.td3_config import RESIDUAL_TASK
    from controllers.registry import SHIPPED_RESIDUAL, make_controller

    record = json.loads(SHIPPED_RESIDUAL.with_suffix(".json").read_text())
    # exo train td3 --residual --pipelined --seed 0 --steps 66000 trains exactly the shipped
    # configuration
    preset = TD3Config(
        **{
            **RESIDUAL_TASK,
            "seed": 0,
            "collector.total_frames": 66_000,
            "collector.pipelined": True,
        }
    )
    assert preset.differing_fields(record["config"]) == []
    adapter = make_controller("td3_residual")
    assert isinstance(adapter, PDAdapter) and adapter.name == "td3_residual"
    assert adapter.config == AdapterConfig.safe(residual=True) and adapter.hold_steps == 10
    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.4))
    obs, _ = env.reset(seed=2)
    adapter.reset(env)
    limit = np.asarray(env.config.device.torque_limit)
    for k in range(200):
        obs, *_ = env.step(adapter(obs, {"step": k}))
        assert np.all(np.abs(adapter.last_residual) <= 0.45 * limit + 1e-9)
    with pytest.raises(ParameterError, match=r"'td3_residual:x': expected td3_residual"):
        make_controller("td3_residual:x")


def _check_recipe(checkpoint: Path, fields: dict[str, object]) -> None:
    """The shipped checkpoint's record is the residual preset with ``fields`` (seed 0 unless
    ``fields`` says, pipelined, its length, the noises scaled to a 20 % range)."""
    from controllers.learning.td3_config import RESIDUAL_TASK

    record = json.loads(checkpoint.with_suffix(".json").read_text())
    preset = TD3Config(
        **{
            **RESIDUAL_TASK,
            "seed": 0,
            "collector.total_frames": record["config"]["total_frames"],
            "collector.pipelined": True,
            "collector.exploration_sigma": 0.06,
            "optim.policy_noise": 0.12,
            "optim.noise_clip": 0.3,
            **fields,
        }
    )
    assert preset.differing_fields(record["config"]) == []


def _check_bent_within(adapter: PDAdapter, config: EnvConfig, fraction: float) -> None:
    """300 steps: the command stays below the limit (bent, never clipped) and the residual within
    ``fraction`` of it, and the policy's residual is there."""
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=2)
    adapter.reset(env)
    limit = np.asarray(env.config.device.torque_limit)
    residuals = []
    for _ in range(300):
        tau = adapter(obs, info)
        assert np.all(np.abs(tau) < limit)
        residuals.append(adapter.last_residual)
        obs, _, _, _, info = env.step(tau)
    assert np.all(np.abs(residuals) <= fraction * limit + 1e-9)
    assert np.abs(residuals).max() > 0.5


def test_the_shipped_model_aware_residual_adapter() -> None:
    from controllers.registry import SHIPPED_RESIDUAL_CTW, make_controller

    # the residual adapter's recipe over ctw's base, within 20 % of the limit
    _check_recipe(SHIPPED_RESIDUAL_CTW, {"task.base": "ctw_est", "task.bounds": (-0.2, 0.2)})
    adapter = make_controller("td3_ctw")
    assert isinstance(adapter, PDAdapter) and adapter.name == "td3_ctw"
    assert adapter.config == AdapterConfig.for_task("residual", "ctw_est")
    heavy = subject_from_anthropometry(110.0, 1.9)
    _check_bent_within(adapter, EnvConfig(subject=heavy, episode_duration=0.6), 0.2)
    with pytest.raises(ParameterError, match=r"'td3_ctw:x': expected td3_ctw .* or td3_ctw:<model"):
        make_controller("td3_ctw:x")
    with pytest.raises(ParameterError, match=r"nominal model file 'no.urdf' does not exist"):
        make_controller("td3_ctw:no.urdf")
    with pytest.raises(ParameterError, match=r"nominal is a str; expected None, ExoLegModel"):
        PDAdapter(lambda o: np.zeros(2), (-0.2, 0.2), config=adapter.config, nominal="leg")
    with pytest.raises(ParameterError, match=r"nominal needs config.stability_model='episode'"):
        PDAdapter(lambda o: np.zeros(2), nominal=heavy)
    from exo_pin.sim.cuffs import CuffConfig

    fixed = PDAdapter(lambda o: np.zeros(2), (-0.2, 0.2), config=adapter.config, nominal=heavy)
    cuffed = ExoLeaderFollowerEnv(EnvConfig(subject=heavy, cuffs=CuffConfig()))
    cuffed.reset(seed=0)
    with pytest.raises(ParameterError, match=r"with cuffs the bound is the exoskeleton chain"):
        fixed.reset(cuffed)


def test_the_shipped_adapter_for_cuffed_wearers() -> None:
    from controllers.registry import SHIPPED_RESIDUAL_CUFFS, make_controller
    from exo_pin.sim.cuffs import CuffConfig

    # td3_ctw's recipe over the strap-leading base at a lead of 0.4, on the training split plus
    # cuffs at 1 and 3 cm, the person's joints in the reward; seed 2, the best validation of
    # seeds 0-2
    fields = {
        "seed": 2,
        "evaluation.eval_episodes": 12,
        "task.base": "ctw_cuffs_est",
        "task.bounds": (-0.2, 0.2),
        "task.conditions": "train_cuffs",
        "task.tracking_joints": "person",
        "task.strap_lead": 0.4,
    }
    _check_recipe(SHIPPED_RESIDUAL_CUFFS, fields)
    adapter = make_controller("td3_cuffs")
    assert isinstance(adapter, PDAdapter) and adapter.name == "td3_cuffs"
    assert adapter.config == AdapterConfig.for_task("residual", "ctw_cuffs_est", 0.4)
    assert adapter.config.strap_lead == 0.4  # the loader runs the record's lead
    for cuffs in (CuffConfig(misalignment_m=(0.02, 0.0)), None):
        _check_bent_within(adapter, EnvConfig(episode_duration=0.6, cuffs=cuffs), 0.2)
    with pytest.raises(ParameterError, match=r"'td3_cuffs:x': expected td3_cuffs \(the shipped"):
        make_controller("td3_cuffs:x")


def test_exo_train_td3_residual_starts_from_the_residual_preset(tmp_path, capsys) -> None:
    from tools.train import main

    out = tmp_path / "run"
    argv = ["td3", "--residual", "--steps", "230", "--out", str(out), "--no-progress"]
    assert main([*argv, "--set", "eval_episodes=2"]) == 0
    text = capsys.readouterr().out
    assert json.loads(text[text.index("{\n") :])["checkpoint"].endswith("td3_residual_sparse.pt")
    config = json.loads((out / "td3_residual_sparse.json").read_text())["config"]
    assert config["safety"] == "residual" and config["bounds"] == [-0.45, 0.45]
    assert config["exploration_sigma"] == 0.06 and config["conditions"] == "train"
    assert config["command"].startswith("exo train td3 --reward sparse --seed 0 --residual")
    with pytest.raises(SystemExit):
        main(["td3", "--safe", "--residual", "--out", str(tmp_path / "x")])


def test_told_a_delay_the_safe_adapters_bound_is_the_delayed_loops() -> None:
    """``exo evaluate --latency`` (``Delayed``) and the runtime tell a controller its measurement
    delay; the safe adapters' certified bound is then the delayed loop's (the scale adapter's
    clip, the residual adapter's PD scale), through any wrapper."""
    from controllers.delayed import Delayed
    from controllers.guard import GuardedController
    from controllers.registry import make_controller

    env = ExoLeaderFollowerEnv(EnvConfig(subject=LIGHT, episode_duration=0.2))
    env.reset(seed=0)
    gains = ((100.0, 100.0), (50.0, 50.0))
    free, delayed = episode_bound(env, *gains), episode_bound(env, *gains, delay_steps=1)
    loop = stability_bound(
        load_model(env.episode.model.parameters),
        LoopModel(dt=0.002, kp=gains[0], kd=gains[1], delay_steps=1),
        0.2,
    )
    np.testing.assert_allclose(delayed, loop.per_joint)
    assert np.all(delayed < 0.6 * free)
    scale = make_controller("td3_safe")
    Delayed(scale, 1).reset(env)
    np.testing.assert_allclose(scale.scale_high, np.minimum(2.0, delayed))  # type: ignore[attr-defined]
    residual = make_controller("td3_residual")
    GuardedController(residual).set_measurement_delay(1)
    residual.reset(env)
    np.testing.assert_allclose(residual.scale_high, delayed)  # type: ignore[attr-defined]
    undelayed = make_controller("td3_safe")
    undelayed.reset(env)
    np.testing.assert_allclose(undelayed.scale_high, np.minimum(2.0, free))  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match=r"measurement delay steps=-1 must be an integer >= 0"):
        scale.set_measurement_delay(-1)
    # a delay the certificate does not cover is refused by the adapter that needs it, not by PD
    late = make_controller("td3_safe")
    late.set_measurement_delay(25)
    with pytest.raises(ParameterError, match=r"td3_safe: no certified stability bound for a loop"):
        late.reset(env)
    pd = make_controller("pd")
    pd.set_measurement_delay(25)
    pd.reset(env)


def test_the_ctw_base_is_ctw_at_zero_residual_and_its_total_is_bent_below_the_limit() -> None:
    from controllers.wearer_share import WearerShareCT

    heavy = subject_from_anthropometry(110.0, 1.9)  # certified bound above 1: PD unscaled
    config = EnvConfig(subject=heavy, episode_duration=0.6)
    limit = np.asarray(config.device.torque_limit)
    base = AdapterConfig.for_task("residual", "ctw")
    ctw = run_episode(ExoLeaderFollowerEnv(config), WearerShareCT(), 3)
    zero = PDAdapter(lambda o: np.zeros(2), (-0.45, 0.45), hold_steps=10, config=base)
    ro = run_episode(ExoLeaderFollowerEnv(config), zero, 3)
    # equal but for the PD term's reference: the adapter reads it from the float32 observation's
    # preview, ctw from the step's info (float64), 1e-7 rad apart
    np.testing.assert_allclose(ro.tau_applied, ctw.tau_applied, rtol=0.0, atol=1e-4)
    assert np.abs(ctw.tau_applied).max() > 1.0
    # a residual at its bound on top: the total is bent as ctw's own command, never clipped
    push = PDAdapter(lambda o: np.full(2, 0.45), (-0.45, 0.45), hold_steps=10, config=base)
    pushed = run_episode(ExoLeaderFollowerEnv(config), push, 3)
    peak = np.abs(pushed.tau_applied).max(axis=0)
    assert np.all(peak > 0.5 * limit)  # the bend is where the command is
    assert np.all(peak < limit)


def test_the_ctw_cuffs_est_base_leads_the_straps_in_cuffs_and_is_ctw_est_without() -> None:
    """``task.base="ctw_cuffs_est"``: at zero residual the adapter is ``ctw_cuffs`` on a cuffed
    wearer and ``ctw`` on the rigid leg, and the training wrapper applies the same torque."""
    from controllers.registry import make_controller
    from controllers.wearer_share import WearerShareCT
    from exo_pin.sim.cuffs import CuffConfig

    base = AdapterConfig.for_task("residual", "ctw_cuffs_est")
    assert base.strap_lead == STRAP_COMPLIANCE and base.base_inputs and base.wearer_share
    assert AdapterConfig.for_task("residual", "ctw_est").strap_lead == 0.0
    heavy = subject_from_anthropometry(110.0, 1.9)  # certified bound above 1: PD unscaled
    cuffed = EnvConfig(
        subject=heavy, episode_duration=0.6, cuffs=CuffConfig(misalignment_m=(0.02, 0.0))
    )
    rigid = EnvConfig(subject=heavy, episode_duration=0.6)

    def zero() -> PDAdapter:
        return PDAdapter(lambda o: np.zeros(2), (-0.2, 0.2), hold_steps=10, config=base)

    lead = run_episode(ExoLeaderFollowerEnv(cuffed), make_controller("ctw_cuffs"), 3)
    plain = run_episode(ExoLeaderFollowerEnv(cuffed), WearerShareCT(), 3)
    ro = run_episode(ExoLeaderFollowerEnv(cuffed), zero(), 3)
    # (the adapter's PD reads its reference from the float32 preview: 1e-4 N m apart)
    np.testing.assert_allclose(ro.tau_applied, lead.tau_applied, rtol=0.0, atol=2e-4)
    assert np.abs(lead.tau_applied - plain.tau_applied).max() > 0.5  # the lead is there
    ro = run_episode(ExoLeaderFollowerEnv(rigid), zero(), 3)
    ctw = run_episode(ExoLeaderFollowerEnv(rigid), WearerShareCT(), 3)
    np.testing.assert_allclose(ro.tau_applied, ctw.tau_applied, rtol=0.0, atol=2e-4)
    # the wrapper trains on the torque the adapter applies
    env = gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(cuffed), cuffed.max_episode_steps)
    recorder = _Recorder(env)
    wrapper = SafeAdapterWrapper(
        recorder, (-0.2, 0.2), (100.0, 100.0), (50.0, 50.0), 10, 0.0, residual=True,
        feedforward=True, wearer_share=True, base_inputs=True, strap_lead=STRAP_COMPLIANCE,
    )  # fmt: skip
    wrapper.reset(seed=3)
    for _ in range(30):
        *_, term, trunc, _ = wrapper.step(np.zeros(2, dtype=np.float32))
        if term or trunc:
            break
    k = len(recorder.taus)
    np.testing.assert_allclose(np.array(recorder.taus), lead.tau_applied[:k], rtol=0.0, atol=2e-4)
    with pytest.raises(ParameterError, match=r"strap_lead=0.15 needs wearer_share=True"):
        AdapterConfig.safe(residual=True, feedforward=True, strap_lead=STRAP_COMPLIANCE)
    with pytest.raises(ParameterError, match=r"strap_lead=0.15 needs wearer_share=True"):
        SafeAdapterWrapper(
            env, (-0.2, 0.2), (100.0, 100.0), (50.0, 50.0), 10, 0.0, residual=True,
            feedforward=True, strap_lead=STRAP_COMPLIANCE,
        )  # fmt: skip


def test_task_strap_lead_sets_the_bases_lead_and_is_recorded_only_off_its_default() -> None:
    """``task.strap_lead``: the share of the straps' stretch ``ctw_cuffs_est`` leads by. At zero
    residual the adapter is ``ctw_cuffs`` at that gain; the record keeps it only when it is not
    ``ctw_cuffs``'s default, and every loader runs the gain the record names."""
    from controllers.registry import make_controller
    from exo_pin.sim.cuffs import CuffConfig

    cuffs = {"base": "ctw_cuffs_est", "safety": "residual", "bounds": (-0.2, 0.2)}
    default, led = TD3Config(**cuffs), TD3Config(**cuffs, strap_lead=0.3)
    assert "strap_lead" not in default.as_dict()  # td3_cuffs's record reads unchanged
    assert led.as_dict()["strap_lead"] == 0.3 and TD3Config.from_dict(led.as_dict()) == led
    assert led.differing_fields(default.as_dict()) == ["strap_lead"]
    base = AdapterConfig.for_task("residual", "ctw_cuffs_est", 0.3)
    assert base.strap_lead == 0.3
    assert AdapterConfig.for_task("residual", "ctw_cuffs_est", None).strap_lead == STRAP_COMPLIANCE
    assert AdapterConfig.for_task("residual", "ctw_est", 0.3).strap_lead == 0.0
    assert safe_env(led.task, 10).strap_lead == 0.3
    heavy = subject_from_anthropometry(110.0, 1.9)  # certified bound above 1: PD unscaled
    cuffed = EnvConfig(
        subject=heavy, episode_duration=0.6, cuffs=CuffConfig(misalignment_m=(0.02, 0.0))
    )
    zero = PDAdapter(lambda o: np.zeros(2), (-0.2, 0.2), hold_steps=10, config=base)
    ro = run_episode(ExoLeaderFollowerEnv(cuffed), zero, 3)
    at = run_episode(ExoLeaderFollowerEnv(cuffed), make_controller("ctw_cuffs:0.3"), 3)
    usual = run_episode(ExoLeaderFollowerEnv(cuffed), make_controller("ctw_cuffs"), 3)
    np.testing.assert_allclose(ro.tau_applied, at.tau_applied, rtol=0.0, atol=2e-4)
    assert np.abs(at.tau_applied - usual.tau_applied).max() > 0.5  # the gain is the one asked
    for bad in (-0.1, 1.5, float("nan"), True):
        with pytest.raises(ParameterError, match=r"strap_lead=.* must be a share of the straps"):
            TD3Config(**cuffs, strap_lead=bad)
    with pytest.raises(ParameterError, match=r"strap_lead=0 leads nothing: .* 'ctw_est'"):
        TD3Config(**cuffs, strap_lead=0.0)
    with pytest.raises(ParameterError, match=r"strap_lead=0.3 needs a base that leads the straps"):
        TD3Config(base="ctw_est", safety="residual", bounds=(-0.2, 0.2), strap_lead=0.3)
    with pytest.raises(ParameterError, match=r"strap_lead=1.5 must be a share of the straps"):
        AdapterConfig.safe(residual=True, feedforward=True, wearer_share=True, strap_lead=1.5)


def test_the_ctw_est_base_gives_the_policy_the_share_estimators_state_in_training_and_use() -> None:
    """``task.base="ctw_est"``: the wrapper's observation and the deployed adapter's policy
    input both end with the estimator's share and bias, and a policy reading them applies the
    same torque in both."""
    from controllers.learning.td3_config import RESIDUAL_TASK

    config = EnvConfig(subject=LIGHT, episode_duration=0.6)
    n = 6 + 4 * config.preview_points

    def decide(obs: np.ndarray) -> np.ndarray:  # a residual from the share and bias inputs
        extra = np.asarray(obs[n:], dtype=np.float64)
        assert extra.shape == (4,)
        return np.clip(0.3 * extra[0:2] - 0.2 * extra[2:4] - 0.05, -0.2, 0.2)

    env = gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(config), config.max_episode_steps)
    recorder = _Recorder(env)
    wrapper = SafeAdapterWrapper(
        recorder, (-0.2, 0.2), (100.0, 100.0), (50.0, 50.0), 10, 0.0, residual=True,
        feedforward=True, wearer_share=True, base_inputs=True,
    )  # fmt: skip
    assert wrapper.observation_space.shape == (n + 4,)
    obs, _ = wrapper.reset(seed=11)
    assert obs.shape == (n + 4,) and np.all(obs[n:] == 0.0)  # a fresh estimator
    shares = []
    for _ in range(30):
        obs, _, term, trunc, _ = wrapper.step(decide(obs).astype(np.float32))
        assert wrapper.observation_space.contains(obs)
        shares.append(obs[n : n + 2])
        if term or trunc:
            break
    assert np.ptp(np.array(shares), axis=0).min() > 0.01  # the share moves: the inputs live
    safe = AdapterConfig.for_task("residual", "ctw_est")
    assert safe.base_inputs and safe.wearer_share
    adapter = PDAdapter(decide, (-0.2, 0.2), hold_steps=10, config=safe)
    ro = run_episode(ExoLeaderFollowerEnv(config), adapter, 11)
    k = len(recorder.taus)
    # (the wrapper hands the inputs as float32, the adapter as float64: 1e-4 N m apart)
    np.testing.assert_allclose(ro.tau_applied[:k], np.array(recorder.taus), rtol=0.0, atol=2e-4)
    # the preset trains it; PPO's policy does not read the inputs and refuses the base
    preset = TD3Config(**{**RESIDUAL_TASK, "task.base": "ctw_est"})
    assert preset.task.base == "ctw_est"
    with pytest.raises(ParameterError, match=r"base='ctw_est' adds the share estimator's state"):
        PPOConfig(**{**SAFE_PPO, "task.base": "ctw_est"})
    with pytest.raises(ParameterError, match=r"base_inputs=True needs wearer_share=True"):
        AdapterConfig.safe(residual=True, feedforward=True, base_inputs=True)
