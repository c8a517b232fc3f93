"""TD3 training of the PD adapter with torchrl (the paper's section 4 best: TD3, sparse reward).

One entry point, :func:`train_td3`, reads top to bottom: build the adapter task
(:func:`make_env`), the actor and twin critics (:func:`make_actor`, :func:`make_critic`), the loss
(``TD3Loss`` with target policy smoothing), the ``Collector``, the ``TensorDictReplayBuffer`` and
``SoftUpdate``; then collect one episode per batch, update, evaluate and checkpoint.

Reproducibility and resuming:

* every episode's subject, reference noise and disturbances come from an env seed that depends
  only on the run seed and the episode's index (:func:`controllers.evaluation.training_seed`);
  validation and evaluation use disjoint seed ranges, so their subjects are unseen in training;
* each batch starts from an env reset (``reset_at_each_iter``), so between batches the whole
  state of the run is: network, target and optimiser tensors, the replay buffer, torch's RNG and a
  few counters. :func:`train_td3` writes all of it to ``OUT/resume/`` every
  ``checkpoint_every`` batches (to a temporary folder, then renamed: a kill never leaves a
  half-written state). ``resume=True`` continues from there with the same results as an
  uninterrupted run (same thread count; tested to the bit on a tiny run); only transitions
  collected after the last checkpoint are collected again.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, GymWrapper, InitTracker, RewardScaling, TransformedEnv
from torchrl.modules import AdditiveGaussianModule, ValueOperator
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators
from tqdm import tqdm

from controllers.adapter import PDAdapter
from controllers.evaluation import training_seed, validation_metrics
from controllers.learning.networks import QNetwork, ScalePolicy
from controllers.learning.resume import (
    BUFFER_DIR,
    keep_best_policy,
    read_resume,
    restore_best_policy,
    save_trained_policy,
    write_resume,
)
from controllers.pd import PD
from exo_pin.exceptions import CheckpointError
from exo_pin.io import atomic_path
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.wrappers import PDAdapterWrapper

from .td3_config import TD3Config

__all__ = [
    "EpisodeSeeder",
    "HoldScale",
    "TD3Config",
    "make_actor",
    "make_critic",
    "make_env",
    "make_loss",
    "policy_architecture",
    "train_td3",
    "validate",
]


class HoldScale(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Holds each scale for ``repeat`` control steps; the rewards of those steps are summed.

    The PD torque is recomputed every control step by the wrapped
    :class:`~exo_pin.sim.wrappers.PDAdapterWrapper`; only the scale is held. The episode may end
    inside the repeat (the remaining steps are not run).
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], repeat: int) -> None:
        super().__init__(env)
        self.repeat = int(repeat)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class EpisodeSeeder(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Seeds every reset with ``training_seed(run_seed, n)`` for the ``n``-th episode.

    ``next_episode`` is part of the resume state: set it to continue the sequence.
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], run_seed: int) -> None:
        super().__init__(env)
        self.run_seed = run_seed
        self.next_episode = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        episode_seed = training_seed(self.run_seed, self.next_episode)
        self.next_episode += 1
        return self.env.reset(seed=episode_seed, options=options)


def make_env(config: TD3Config) -> tuple[TransformedEnv, EpisodeSeeder]:
    """The adapter task as a torchrl env (``GymWrapper`` + ``InitTracker``) and its seeder."""
    env_config = config.env_config()
    base = ExoLeaderFollowerEnv(env_config)
    limited = gym.wrappers.TimeLimit(base, max_episode_steps=env_config.max_episode_steps)
    adapter = PDAdapterWrapper(limited, bounds=config.bounds, kp=config.kp, kd=config.kd)
    held = HoldScale(adapter, config.action_repeat) if config.action_repeat > 1 else adapter
    seeder = EpisodeSeeder(held, config.seed)
    env = TransformedEnv(
        GymWrapper(seeder, device="cpu"),
        Compose(InitTracker(), RewardScaling(loc=0.0, scale=config.reward_multiplier)),
    )
    return env, seeder


def _torque_limit(config: TD3Config) -> tuple[float, float]:
    limit = config.env_config().device.torque_limit
    return float(limit[0]), float(limit[1])


def policy_architecture(config: TD3Config) -> dict[str, Any]:
    """What :func:`controllers.adapter.scale_policy_from_checkpoint` needs to rebuild the policy."""
    return {
        "kind": "mlp_scale",
        "preview_points": config.env_config().preview_points,
        "hidden": list(config.actor_hidden),
        "kp": list(config.kp),
        "kd": list(config.kd),
        "torque_limit": list(_torque_limit(config)),
        "hold_steps": config.action_repeat,
    }


def make_actor(config: TD3Config) -> TensorDictModule:
    """The deterministic policy :class:`~controllers.learning.networks.ScalePolicy` as a td-module."""
    policy = ScalePolicy(
        config.env_config().preview_points,
        config.bounds,
        config.actor_hidden,
        config.kp,
        config.kd,
        _torque_limit(config),
    )
    return TensorDictModule(policy, in_keys=["observation"], out_keys=["action"])


def make_critic(config: TD3Config) -> ValueOperator:
    """One critic ``Q(observation, action)`` (TD3Loss makes the twin)."""
    critic = QNetwork(
        config.env_config().preview_points,
        config.bounds,
        config.critic_hidden,
        config.kp,
        config.kd,
        _torque_limit(config),
    )
    return ValueOperator(critic, in_keys=["observation", "action"])


def make_loss(
    config: TD3Config, actor: TensorDictModule, critic: ValueOperator, action_spec: Any
) -> TD3Loss:
    """``TD3Loss`` with twin critics, target policy smoothing and TD(0) targets."""
    loss = TD3Loss(
        actor_network=actor,
        qvalue_network=critic,
        action_spec=action_spec,
        num_qvalue_nets=2,
        policy_noise=config.policy_noise,
        noise_clip=config.noise_clip,
        loss_function=config.critic_loss,
        delay_actor=True,
        delay_qvalue=True,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
    return loss


def validate(policy: ScalePolicy, config: TD3Config, episodes: int) -> dict[str, float]:
    """RMSE of the deterministic adapter on the validation episodes (unseen subjects) [deg]."""
    controller = PDAdapter(
        policy, config.bounds, config.kp, config.kd, name="td3", hold_steps=config.action_repeat
    )
    return validation_metrics(controller, config.env_config(), episodes)


def train_td3(
    config: TD3Config,
    out_dir: str | Path,
    resume: bool = False,
    *,
    stop_after_batches: int | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Train the TD3 PD adapter; write ``OUT/td3_<reward>.pt`` (+ ``.json``) and ``OUT/resume/``.

    The shipped weights are the policy with the best validation RMSE (summed over hip and knee)
    seen at the periodic evaluations.

    Args:
        config: Hyperparameters.
        out_dir: Output folder (created).
        resume: Continue the run whose state is in ``OUT/resume/`` (same ``config`` required).
        stop_after_batches: Stop after this many batches in this call, as a kill right after a
            checkpoint would (for tests); ``None`` runs to ``total_frames``.
        progress: Show a tqdm progress bar.
        command: The command line recorded in the checkpoint's JSON.

    Returns:
        The metrics written to the JSON sidecar.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    frames_per_batch = config.frames_per_batch
    total_batches = -(-config.total_frames // frames_per_batch)

    env, seeder = make_env(config)
    actor = make_actor(config)
    exploration = AdditiveGaussianModule(
        spec=env.action_spec,
        sigma_init=config.exploration_sigma,
        sigma_end=config.exploration_sigma,
        annealing_num_steps=1,
    )
    actor_explore = TensorDictSequential(actor, exploration)
    loss = make_loss(config, actor, make_critic(config), env.action_spec)
    target_updater = SoftUpdate(loss, tau=config.tau)
    optimizers = {
        "actor": torch.optim.Adam(loss.actor_network_params.values(True, True), config.lr_actor),
        "critic": torch.optim.Adam(loss.qvalue_network_params.values(True, True), config.lr_critic),
    }
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(config.buffer_size), batch_size=config.batch_size
    )

    counters: dict[str, Any] = {
        "config": config.as_dict(),
        "batches": 0,
        "frames": 0,
        "updates": 0,
        "next_episode": 0,
        "wall_time_s": 0.0,
        "best_rmse_sum_deg": None,
        "history": [],
    }
    if resume:
        counters, state = read_resume(out, config.as_dict())
        loss.load_state_dict(state["loss"])
        optimizers["actor"].load_state_dict(state["optim_actor"])
        optimizers["critic"].load_state_dict(state["optim_critic"])
        buffer.loads(Path(counters.pop("_folder")) / BUFFER_DIR)
        rng_state = state["torch_rng"]
    elif (out / "resume").exists():
        raise CheckpointError(
            f"{str(out / 'resume')!r} exists: pass resume=True (--resume) to continue that run, "
            "or choose another output folder"
        )
    remaining_batches = total_batches - counters["batches"]
    if stop_after_batches is not None:
        remaining_batches = min(remaining_batches, stop_after_batches)
    collector = Collector(
        env,
        actor_explore,
        frames_per_batch=frames_per_batch,
        total_frames=max(remaining_batches, 1) * frames_per_batch,
        init_random_frames=max(0, config.init_random_frames - counters["frames"]),
        reset_at_each_iter=True,
    )
    # The collector may reset the env while it is built: put the episode sequence and the RNG
    # where the run stands, so a resumed run draws what an uninterrupted one would.
    seeder.next_episode = counters["next_episode"]
    if resume:
        torch.set_rng_state(rng_state)

    pd_val = validation_metrics(PD(config.kp, config.kd), config.env_config(), config.eval_episodes)
    policy = cast(ScalePolicy, actor.module)
    updates_per_batch = max(1, int(round(config.updates_per_frame * frames_per_batch)))
    bar = tqdm(
        total=total_batches * frames_per_batch,
        initial=counters["frames"],
        unit="step",
        disable=not progress,
        desc=f"td3 {config.reward} seed {config.seed}",
    )
    t_start, cpu_start = time.perf_counter(), time.process_time()
    wall_before = counters["wall_time_s"]
    cpu_before = counters.get("cpu_time_s", 0.0)
    for batches_now, data in enumerate(collector, start=1):
        if remaining_batches <= 0:
            break
        buffer.extend(data.exclude("collector").reshape(-1))
        counters["frames"] += data.numel()
        counters["batches"] += 1
        counters["next_episode"] = seeder.next_episode
        stats = {"loss_qvalue": float("nan"), "loss_actor": float("nan")}
        if counters["frames"] >= config.init_random_frames:
            for _ in range(updates_per_batch):
                sample = buffer.sample()
                q_loss, _ = loss.value_loss(sample)
                optimizers["critic"].zero_grad()
                q_loss.backward()
                optimizers["critic"].step()
                counters["updates"] += 1
                stats["loss_qvalue"] = float(q_loss.detach())
                if counters["updates"] % config.policy_delay == 0:
                    a_loss, _ = loss.actor_loss(sample)
                    optimizers["actor"].zero_grad()
                    a_loss.backward()
                    optimizers["actor"].step()
                    target_updater.step()
                    stats["loss_actor"] = float(a_loss.detach())
        collector.update_policy_weights_()
        episode_return = float(data["next", "reward"].sum())
        bar.update(data.numel())
        entry: dict[str, Any] = {
            "batch": counters["batches"],
            "frames": counters["frames"],
            "train_return": episode_return,
            **stats,
        }
        if counters["batches"] % config.eval_every == 0 or counters["batches"] == total_batches:
            val = validate(policy, config, config.eval_episodes)
            with atomic_path(out / "last_policy.pt") as tmp:
                torch.save(policy.state_dict(), tmp)
            entry.update({f"val_{k}": v for k, v in val.items()})
            best = counters["best_rmse_sum_deg"]
            if val["rom_violations"] == 0 and (best is None or val["rmse_sum_deg"] < best):
                counters["best_rmse_sum_deg"] = val["rmse_sum_deg"]
                counters["best_batch"] = counters["batches"]
                keep_best_policy(out, policy)
            bar.set_postfix(
                val_rmse=f"{val['rmse_sum_deg']:.3f}", pd=f"{pd_val['rmse_sum_deg']:.3f}"
            )
        counters["history"].append(entry)
        with (out / "log.jsonl").open("a") as log:
            log.write(json.dumps(entry) + "\n")
        counters["wall_time_s"] = wall_before + time.perf_counter() - t_start
        counters["cpu_time_s"] = cpu_before + time.process_time() - cpu_start
        if (
            counters["batches"] % config.checkpoint_every == 0
            or counters["batches"] == total_batches
        ):
            write_resume(
                out,
                {
                    "loss": loss,
                    "optim_actor": optimizers["actor"],
                    "optim_critic": optimizers["critic"],
                },
                buffer,
                counters,
            )
        if batches_now >= remaining_batches:
            break
    collector.shutdown()
    bar.close()
    counters["wall_time_s"] = wall_before + time.perf_counter() - t_start
    counters["cpu_time_s"] = cpu_before + time.process_time() - cpu_start
    if counters["batches"] < total_batches:
        return {"finished": False, **_public_metrics(counters, pd_val, config)}
    # Final: the best validated policy (or the last one if none was validated without ROM exits).
    restore_best_policy(out, policy)
    final_val = validate(policy, config, config.eval_episodes)
    metrics = {"finished": True, **_public_metrics(counters, pd_val, config), "final": final_val}
    path = out / f"td3_{config.reward}.pt"
    save_trained_policy(path, policy, config, "td3", policy_architecture(config), command, metrics)
    return metrics


def _public_metrics(
    counters: dict[str, Any], pd_val: dict[str, float], config: TD3Config
) -> dict[str, Any]:
    return {
        "wall_time_s": round(float(counters["wall_time_s"]), 1),
        "cpu_time_s": round(float(counters.get("cpu_time_s", float("nan"))), 1),
        "frames": counters["frames"],
        "batches": counters["batches"],
        "updates": counters["updates"],
        "best_rmse_sum_deg": counters["best_rmse_sum_deg"],
        "best_batch": counters.get("best_batch"),
        "validation_pd": pd_val,
        "validation_episodes": config.eval_episodes,
        "threads": config.threads,
        "machine": {
            "cpu_count": __import__("os").cpu_count(),
            "platform": platform.platform(),
            "python": sys.version.split()[0],
            "torch": torch.__version__,
        },
        "history": counters["history"],
    }
