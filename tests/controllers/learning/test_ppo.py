"""The PPO adapter: scaled Beta policy, frame stacking, training, checkpoints, controller."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

from controllers.evaluation import evaluate_controller, validation_seed
from controllers.learning.beta import EDGE, ScaledBeta
from controllers.learning.checkpoint import load_checkpoint, save_checkpoint
from controllers.learning.ppo import FrameStackVectorWrapper, PPOConfig, train_ppo
from controllers.learning.ppo_policy import (
    BetaActorNet,
    PPOAdapter,
    StackedMeanPolicy,
    architecture,
    ppo_policy_from_checkpoint,
)
from controllers.registry import make_controller
from exo_pin import (
    EnvConfig,
    ExoLeaderFollowerEnv,
    ExoLeaderFollowerVectorEnv,
    PDAdapterVectorWrapper,
    PDAdapterWrapper,
)
from exo_pin.exceptions import CheckpointError, ParameterError
from tools.train_ppo import main as train_main

# --- the scaled Beta distribution -----------------------------------------------------------------
EXTREMES = [1e-3, 0.5, 1.0, 1.0 + 1e-6, 3.0, 1e3, 1e6]


@pytest.mark.parametrize("bounds", [(0.0, 2.0), (-0.1, 2.0)])
def test_samples_lie_in_bounds_at_extreme_parameters(bounds: tuple[float, float]) -> None:
    torch.manual_seed(0)
    a, b = torch.meshgrid(torch.tensor(EXTREMES), torch.tensor(EXTREMES), indexing="ij")
    dist = ScaledBeta(a.reshape(-1, 1).expand(-1, 2), b.reshape(-1, 1).expand(-1, 2), *bounds)
    samples = dist.sample((20_000,))
    lo, hi = bounds
    assert samples.shape == (20_000, len(EXTREMES) ** 2, 2)
    assert float(samples.min()) >= lo and float(samples.max()) <= hi
    # kept strictly inside, where the log density is finite
    assert float(samples.min()) > lo and float(samples.max()) < hi
    assert torch.all(torch.isfinite(dist.log_prob(samples)))
    # a concentrated distribution puts its samples at the matching end
    near_high = ScaledBeta(torch.full((2,), 1e6), torch.ones(2), lo, hi).sample((1000,))
    assert float(near_high.min()) > hi - 1e-3


def test_log_prob_entropy_and_mean_match_scipy() -> None:
    alpha = torch.tensor([[1.5, 4.0], [2.0, 1.0]], dtype=torch.float64)
    beta = torch.tensor([[3.0, 1.2], [2.0, 7.0]], dtype=torch.float64)
    lo, hi = 0.0, 2.0
    dist = ScaledBeta(alpha, beta, lo, hi)
    assert dist.batch_shape == (2,) and dist.event_shape == (2,)
    value = torch.tensor([[0.3, 1.7], [1.0, 0.05]], dtype=torch.float64)
    ref = stats.beta(alpha.numpy(), beta.numpy(), loc=lo, scale=hi - lo)
    np.testing.assert_allclose(dist.log_prob(value).numpy(), ref.logpdf(value.numpy()).sum(-1))
    np.testing.assert_allclose(dist.entropy().numpy(), ref.entropy().sum(-1))
    np.testing.assert_allclose(dist.mean.numpy(), ref.mean())
    np.testing.assert_allclose(dist.variance.numpy(), ref.var())
    np.testing.assert_allclose(dist.deterministic_sample.numpy(), ref.mean())
    mode = lo + (hi - lo) * (alpha - 1) / (alpha + beta - 2)
    np.testing.assert_allclose(dist.mode.numpy(), mode.numpy())


def test_rsample_has_gradients_and_edges_are_finite() -> None:
    alpha = torch.tensor([2.0, 3.0], requires_grad=True)
    dist = ScaledBeta(alpha, torch.tensor([2.0, 5.0]), 0.0, 2.0)
    dist.rsample((64,)).sum().backward()
    assert alpha.grad is not None and torch.all(alpha.grad != 0)
    edges = torch.tensor([[0.0, 2.0]])
    assert torch.all(torch.isfinite(dist.log_prob(edges)))
    inside = torch.tensor([[2.0 * EDGE, 2.0 * (1 - EDGE)]])
    torch.testing.assert_close(dist.log_prob(edges), dist.log_prob(inside))


def test_bad_bounds_are_rejected() -> None:
    with pytest.raises(ParameterError, match="low < high"):
        ScaledBeta(torch.ones(2), torch.ones(2), 2.0, 0.0)
    with pytest.raises(ParameterError, match="action"):
        ScaledBeta(torch.tensor(1.0), torch.tensor(1.0), 0.0, 2.0)


# --- frame stacking -------------------------------------------------------------------------------
def test_frame_stack_matches_gymnasium_through_autoreset() -> None:
    config = EnvConfig.clean(episode_duration=0.02)  # 10 control steps: autoreset is exercised
    frames, n, seed = 4, 3, 7
    venv = FrameStackVectorWrapper(
        PDAdapterVectorWrapper(ExoLeaderFollowerVectorEnv(n, config), bounds=(0.0, 2.0)), frames
    )
    singles = [
        gym.wrappers.FrameStackObservation(
            PDAdapterWrapper(
                gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(config), config.max_episode_steps),
                bounds=(0.0, 2.0),
            ),
            frames,
            padding_type="reset",
        )
        for _ in range(n)
    ]
    rng = np.random.default_rng(0)
    stacked, _ = venv.reset(seed=seed)
    assert stacked.shape == (n, frames, 30) and venv.observation_space.contains(stacked)
    expected = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    pending = [False] * n
    for _ in range(25):
        np.testing.assert_allclose(stacked, np.stack(expected), atol=1e-6)
        action = rng.uniform(0.0, 2.0, (n, 2))
        stacked, _, term, trunc, _ = venv.step(action)
        for i, env in enumerate(singles):
            if pending[i]:  # the vector env's NEXT_STEP autoreset
                expected[i] = env.reset()[0]
                pending[i] = False
            else:
                expected[i], _, t_i, u_i, _ = env.step(action[i])
                pending[i] = t_i or u_i
                assert (t_i, u_i) == (bool(term[i]), bool(trunc[i]))


def test_stacked_mean_policy_pads_with_the_first_observation() -> None:
    torch.manual_seed(1)
    actor = BetaActorNet(architecture(6, frames=5), (0.0, 2.0))
    policy = StackedMeanPolicy(actor, 5)
    obs = [torch.randn(30) for _ in range(7)]
    with torch.no_grad():
        out = [policy(o) for o in obs]
        first = actor.mean_scale(obs[0].expand(5, 30))
        sixth = actor.mean_scale(torch.stack(obs[1:6]))
        torch.testing.assert_close(out[0], first)
        torch.testing.assert_close(out[5], sixth)
        policy.reset_history()
        torch.testing.assert_close(policy(obs[0]), first)
    assert float(torch.stack(out).min()) >= 0.0 and float(torch.stack(out).max()) <= 2.0


def test_initial_policy_is_the_pd_controller_on_average() -> None:
    torch.manual_seed(0)
    actor = BetaActorNet(architecture(6), (0.0, 2.0), initial_concentration=3.0)
    with torch.no_grad():
        dist = actor.distribution(torch.randn(16, 50, 30))
    torch.testing.assert_close(dist.mean, torch.ones(16, 2), atol=0.05, rtol=0.0)
    expected_std = 2.0 * math.sqrt(9.0 / (36.0 * 7.0))  # Beta(3, 3) on [0, 2]
    torch.testing.assert_close(
        dist.variance.sqrt(), torch.full((16, 2), expected_std), atol=0.02, rtol=0.0
    )


def test_config_validation() -> None:
    with pytest.raises(ParameterError, match="rollout_steps=300 must divide the 2200"):
        PPOConfig(rollout_steps=300)
    with pytest.raises(ParameterError, match="reward="):
        PPOConfig(reward="shaped")
    with pytest.raises(ParameterError, match="unknown PPOConfig fields"):
        PPOConfig.from_dict({"learning_rate": 1.0})
    cfg = PPOConfig(seed=3, bounds=(0.0, 1.5))
    assert PPOConfig.from_dict(cfg.as_dict()) == cfg


# --- training -------------------------------------------------------------------------------------
#: A small but real run: the paper's layout with a narrower TCN and fewer frames, short episodes.
SMALL = {
    "reward": "dense",
    "num_envs": 8,
    "rollout_steps": 125,
    "episode_duration": 0.5,
    "frames": 10,
    "channels": (8, 8, 8, 8),
    "dilations": (1, 1, 2, 2),
    "lr": 3e-3,
    "epochs": 8,
    "minibatch_size": 250,
    "eval_every": 8,
    "eval_episodes": 2,
}
#: Tiny: for resume and CLI checks (not for learning).
TINY = {
    **SMALL,
    "num_envs": 2,
    "rollout_steps": 25,
    "episode_duration": 0.1,
    "frames": 4,
    "channels": (4, 4),
    "dilations": (1, 2),
    "epochs": 2,
    "minibatch_size": 32,
    "eval_every": 2,
    "eval_episodes": 1,
    "total_frames": 200,
}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("ppo_small")
    config = PPOConfig(seed=0, total_frames=32_000, **SMALL)
    metrics = train_ppo(config, out, progress=False, command="pytest")
    return out, metrics


@pytest.mark.slow
def test_short_run_improves_the_return(small_run: tuple[Path, dict[str, Any]]) -> None:
    _, metrics = small_run
    history = [h for h in metrics["history"] if "val_return_mean" in h]
    first, last = history[0], history[-1]
    assert first["iteration"] == 0  # the untrained policy, before any update
    assert metrics["iterations"] == 32 and metrics["frames"] == 32_000
    # deterministic validation on the same unseen subjects: at least 5 % less tracking error
    assert last["val_return_mean"] > first["val_return_mean"] + 0.05 * abs(
        first["val_return_mean"]
    ), [h["val_return_mean"] for h in history]
    assert last["val_rmse_sum_deg"] < first["val_rmse_sum_deg"]
    assert metrics["final"]["rom_violations"] == 0


@pytest.mark.slow
def test_checkpoint_drives_the_evaluation_controller(
    small_run: tuple[Path, dict[str, Any]],
) -> None:
    out, metrics = small_run
    path = out / "ppo.pt"
    controller = make_controller(f"ppo:{path}")
    assert isinstance(controller, PPOAdapter) and controller.name == "ppo:ppo"
    config = PPOConfig(seed=0, total_frames=32_000, **SMALL).env_config()
    result = evaluate_controller(controller, config, [validation_seed(0), validation_seed(1)])
    # the checkpoint holds the best validated policy: re-evaluating it gives the same RMSE
    assert result["rmse_deg"]["hip"] + result["rmse_deg"]["knee"] == pytest.approx(
        metrics["final"]["rmse_sum_deg"], rel=1e-9
    )
    rollout = result["rollouts"][0]
    assert np.all((rollout.scale >= 0.0) & (rollout.scale <= 2.0))
    with pytest.raises(CheckpointError, match=r"trained with scale bounds \[0.0, 2.0\]"):
        load_checkpoint(path, bounds=(-0.1, 2.0))
    policy, meta = ppo_policy_from_checkpoint(path)
    assert meta["config"]["algorithm"] == "ppo" and policy.frames == 10


def test_checkpoint_of_another_kind_is_rejected(tmp_path: Path) -> None:
    path = save_checkpoint(
        tmp_path / "x.pt",
        {"w": torch.zeros(2)},
        {"policy": {"kind": "mlp_scale"}, "bounds": [0.0, 2.0]},
        {},
    )
    with pytest.raises(CheckpointError, match="not a PPO"):
        ppo_policy_from_checkpoint(path)


def test_missing_shipped_checkpoint_names_the_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import controllers.learning.ppo_policy as ppo_policy

    monkeypatch.setattr(ppo_policy, "SHIPPED_PPO", tmp_path / "none.pt")
    with pytest.raises(CheckpointError, match="exo train ppo"):
        make_controller("ppo")


@pytest.mark.slow
def test_resume_gives_the_uninterrupted_run(tmp_path: Path) -> None:
    sets = [
        f"--set={k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"
        for k, v in TINY.items()
        if k not in ("reward", "total_frames")
    ]
    argv = ["--reward", "dense", "--seed", "4", "--steps", "400", *sets, "--no-progress"]
    assert train_main([*argv, "--out", str(tmp_path / "full")]) == 0
    config = PPOConfig(**{**TINY, "seed": 4, "total_frames": 400})
    partial = train_ppo(config, tmp_path / "cut", stop_after_episodes=1, progress=False)
    assert partial["finished"] is False and partial["episodes"] == 1
    with pytest.raises(CheckpointError, match="resume"):
        train_ppo(config, tmp_path / "cut", progress=False)
    with pytest.raises(CheckpointError, match="fields differ: \\['lr'\\]"):
        train_ppo(replace(config, lr=1e-4), tmp_path / "cut", resume=True, progress=False)
    resumed = train_ppo(config, tmp_path / "cut", resume=True, progress=False)
    assert resumed["finished"] and resumed["episodes"] == 4  # 400 steps of 2 x 50
    full = load_checkpoint(tmp_path / "full" / "ppo.pt")
    cut = load_checkpoint(tmp_path / "cut" / "ppo.pt")
    assert full.state_dict.keys() == cut.state_dict.keys()
    for name, tensor in full.state_dict.items():
        assert torch.equal(tensor, cut.state_dict[name]), name
    assert full.config["command"].startswith("exo train ppo --reward dense --seed 4")


def test_shipped_checkpoint_loads_and_acts() -> None:
    controller = make_controller("ppo")
    assert isinstance(controller, PPOAdapter) and controller.bounds == (0.0, 2.0)
    env = ExoLeaderFollowerEnv(EnvConfig())
    obs, info = env.reset(seed=validation_seed(0))
    controller.reset(env)
    for _ in range(3):
        torque = controller(obs, info)
        assert controller.last_scale is not None
        assert np.all((controller.last_scale >= 0.0) & (controller.last_scale <= 2.0))
        obs, _, _, _, info = env.step(torque)


# --- the safe task -------------------------------------------------------------------------------
SAFE_TINY = {
    "task.safety": "bound",
    "task.bounds": (0.3, 2.0),
    "task.smoothness_weight": 1.0,
    "task.episode_duration": 0.4,
    "collector.action_repeat": 10,
    "collector.rollout_steps": 20,
    "collector.num_envs": 2,
    "optim.reward_multiplier": 0.01,
    "frames": 4,
    "channels": (4, 4),
    "dilations": (1, 2),
    "epochs": 1,
    "minibatch_size": 20,
    "eval_episodes": 1,
}


def test_the_safe_training_env_and_the_deployed_adapter_decide_alike() -> None:
    """The frames the policy reads at each decision, and so its decisions and the applied torque,
    are the same in the training env (stacked decisions of SafeAdapterWrapper) and in the
    deployed adapter (a history of the observations at its decision steps)."""
    from controllers.adapter import AdapterConfig
    from controllers.evaluation import run_episode
    from controllers.learning.ppo import make_env, policy_architecture

    config = PPOConfig(**SAFE_TINY)
    torch.manual_seed(3)
    net = BetaActorNet(policy_architecture(config), config.task.bounds, 3.0)
    for p in net.parameters():  # a policy far from the constant initial one
        p.data.add_(0.3 * torch.randn_like(p))
    net.eval()
    env = make_env(config)
    seed = 17
    obs, _ = env.reset(seed=[seed, seed + 1])
    trained = []
    for _ in range(config.steps_per_episode):
        with torch.no_grad():
            u = net.mean_scale(torch.from_numpy(obs[0]).float()).numpy().astype(np.float64)
        trained.append(u)
        obs, _, term, trunc, _ = env.step(np.stack([u, u]))
        if term[0] or trunc[0]:
            break
    seen = []

    class Recording(StackedMeanPolicy):
        def forward(self, o: torch.Tensor) -> torch.Tensor:
            out = super().forward(o)
            seen.append(out.numpy().astype(np.float64))
            return out

    safe = AdapterConfig.for_task(config.task.safety, config.task.base)
    adapter = PPOAdapter(Recording(net, 4), hold_steps=10, config=safe)
    rollout = run_episode(ExoLeaderFollowerEnv(config.env_config()), adapter, seed)
    assert len(seen) == len(trained) == 20
    np.testing.assert_allclose(np.array(seen), np.array(trained), rtol=1e-6, atol=1e-6)
    assert len(set(np.round(np.array(trained)[:, 0], 4))) > 5  # the decisions do change
    assert np.all(rollout.scale >= 0.3 - 1e-9)


def test_exo_train_ppo_safe_writes_a_safe_checkpoint_that_runs_as_trained(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from controllers.adapter import AdapterConfig
    from controllers.stability import episode_bound

    sets = [
        f"--set={k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"
        for k, v in SAFE_TINY.items()
        if k.split(".")[-1] not in ("safety", "bounds", "smoothness_weight", "action_repeat")
    ]
    out = tmp_path / "run"
    argv = ["--safe", "--steps", "40", "--out", str(out), "--no-progress", *sets]
    assert train_main([*argv, "--set", "rollout_steps=20"]) == 0
    text = capsys.readouterr().out
    summary = json.loads(text[text.index("{\n") :])
    assert summary["checkpoint"].endswith("ppo_safe_sparse.pt")
    record = json.loads((out / "ppo_safe_sparse.json").read_text())
    cfg = record["config"]
    assert cfg["safety"] == "bound" and cfg["conditions"] == "train"  # the preset
    assert cfg["action_repeat"] == 10 and cfg["reward_multiplier"] == 0.01
    assert cfg["policy"]["hold_steps"] == 10
    assert "hf_fraction_hip" in record["metrics"]["validation_pd"]
    adapter = make_controller(f"ppo:{out / 'ppo_safe_sparse.pt'}")
    assert isinstance(adapter, PPOAdapter) and adapter.hold_steps == 10
    assert adapter.config == AdapterConfig.safe()
    assert adapter.bounds == pytest.approx((0.3, 2.0))
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.4))
    from controllers.evaluation import run_episode

    rollout = run_episode(env, adapter, 5)
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    assert np.all(rollout.scale <= bound + 1e-9) and np.all(rollout.scale >= 0.3 - 1e-9)
    # the paper's PPO record is unchanged by the new fields
    assert "action_repeat" not in PPOConfig().as_dict()
    assert (
        "hold_steps"
        not in json.loads(Path("controllers/checkpoints/ppo.json").read_text())["config"]["policy"]
    )


def test_the_shipped_ppo_safe_adapter_is_the_safe_preset_and_runs_as_trained() -> None:
    from controllers.adapter import AdapterConfig
    from controllers.learning.ppo_config import SAFE_PPO
    from controllers.learning.ppo_policy import SHIPPED_PPO_SAFE

    record = json.loads(SHIPPED_PPO_SAFE.with_suffix(".json").read_text())
    # exo train ppo --safe --seed 0 --steps 198000 trains exactly the shipped configuration
    preset = PPOConfig(**{**SAFE_PPO, "seed": 0, "collector.total_frames": 198_000})
    assert preset.differing_fields(record["config"]) == []
    adapter = make_controller("ppo_safe")
    assert isinstance(adapter, PPOAdapter) and adapter.name == "ppo_safe"
    assert adapter.config == AdapterConfig.safe() and adapter.hold_steps == 10
    # better than PD on the validation, with PD-like torque (the model-selection rule)
    metrics = record["metrics"]
    final, pd = metrics["final"], metrics["validation_pd"]
    assert final["rmse_sum_deg"] < 0.85 * pd["rmse_sum_deg"] and final["chatter_events"] == 0
    assert final["hf_fraction_hip"] <= 2 * pd["hf_fraction_hip"]
    with pytest.raises(ParameterError, match=r"'ppo_safe:x': expected ppo_safe"):
        make_controller("ppo_safe:x")


def test_the_shipped_ppo_residual_adapter_runs_as_trained() -> None:
    from controllers.adapter import AdapterConfig
    from controllers.learning.ppo_config import RESIDUAL_PPO
    from controllers.learning.ppo_policy import SHIPPED_PPO_RESIDUAL

    record = json.loads(SHIPPED_PPO_RESIDUAL.with_suffix(".json").read_text())
    preset = PPOConfig(**{**RESIDUAL_PPO, "seed": 0, "collector.total_frames": 198_000})
    assert preset.differing_fields(record["config"]) == []
    adapter = make_controller("ppo_residual")
    assert isinstance(adapter, PPOAdapter) and adapter.name == "ppo_residual"
    assert adapter.config == AdapterConfig.safe(residual=True) and adapter.hold_steps == 10
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.4))
    obs, _ = env.reset(seed=1)
    adapter.reset(env)
    limit = np.asarray(env.config.device.torque_limit)
    for k in range(200):
        obs, *_ = env.step(adapter(obs, {"step": k}))
        assert np.all(np.abs(adapter.last_residual) <= 0.3 * limit + 1e-9)
    final, pd = record["metrics"]["final"], record["metrics"]["validation_pd"]
    assert final["rmse_sum_deg"] < 0.7 * pd["rmse_sum_deg"] and final["chatter_events"] == 0
    with pytest.raises(ParameterError, match=r"'ppo_residual:x': expected ppo_residual"):
        make_controller("ppo_residual:x")
