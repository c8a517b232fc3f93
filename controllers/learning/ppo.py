"""PPO training of the PD adapter with torchrl (the paper's section 4: TCN + Beta policy).

:func:`train_ppo` reads top to bottom: build the batched adapter task (:func:`make_env`: the
vector env, :class:`~exo_pin.sim.wrappers.PDAdapterVectorWrapper` with the PPO bounds ``[0, 2]``,
and :class:`FrameStackVectorWrapper` for the last 50 frames), the Beta actor and the critic
(:func:`make_actor`, :func:`make_critic`), torchrl's ``ClipPPOLoss`` and ``GAE``; then per
iteration collect ``rollout_steps`` steps of every sub-env (:func:`collect`), compute the
advantages with ``GAE``, and run ``epochs`` passes of minibatch updates of the loss.

Episodes are synchronised: every ``steps_per_episode / rollout_steps`` iterations all sub-envs
are reset with seeds that depend only on the run seed and the episode's index
(:func:`controllers.evaluation.training_seed`), so between those boundaries the whole state of
the run is the network and optimiser tensors, torch's RNG and a few counters. The resume state
is written there (``OUT/resume/``, temporary folder then rename); ``resume=True`` continues with
the same results as an uninterrupted run (same thread count; tested on a tiny run).

A sub-env that leaves the range of motion mid-episode is reset by the vector env on the next
step (``AutoresetMode.NEXT_STEP``); that step's "transition" (the final observation to the new
episode's first, action ignored) is kept for the advantage recursion's shape but masked out of
the loss.
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from controllers.evaluation import training_seed, validation_metrics
from controllers.learning.beta import ScaledBeta
from controllers.learning.ppo_config import PPOConfig
from controllers.learning.ppo_policy import (
    BetaActorNet,
    CriticNet,
    PPOAdapter,
    StackedMeanPolicy,
    architecture,
)
from controllers.learning.ppo_rollout import (
    LOG_PROB_KEY,
    FrameStackVectorWrapper,
    RolloutState,
    collect,
)
from controllers.learning.resume import (
    keep_best_policy,
    read_resume,
    restore_best_policy,
    save_trained_policy,
    write_resume,
)
from controllers.pd import PD
from exo_pin.exceptions import CheckpointError
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wrappers import PDAdapterVectorWrapper

__all__ = [
    "FrameStackVectorWrapper",
    "PPOConfig",
    "RolloutState",
    "collect",
    "make_actor",
    "make_critic",
    "make_env",
    "make_loss",
    "policy_architecture",
    "train_ppo",
    "validate",
]


# --- factories ----------------------------------------------------------------------------------
def make_env(config: PPOConfig) -> FrameStackVectorWrapper:
    """The batched adapter task with stacked frames (``num_envs`` sub-envs)."""
    base = ExoLeaderFollowerVectorEnv(config.num_envs, config.env_config())
    adapter = PDAdapterVectorWrapper(base, bounds=config.bounds, kp=config.kp, kd=config.kd)
    return FrameStackVectorWrapper(adapter, config.frames)


def policy_architecture(config: PPOConfig) -> dict[str, Any]:
    """What :func:`controllers.learning.ppo_policy.ppo_policy_from_checkpoint` needs to rebuild it."""
    env_config = config.env_config()
    return architecture(
        env_config.preview_points,
        config.frames,
        config.channels,
        config.dilations,
        config.kernel_size,
        config.kp,
        config.kd,
        tuple(float(x) for x in env_config.device.torque_limit),
    )


def make_actor(config: PPOConfig) -> ProbabilisticActor:
    """The Beta policy as a torchrl ``ProbabilisticActor`` (``observation`` -> ``action``)."""
    net = BetaActorNet(policy_architecture(config), config.bounds, config.initial_concentration)
    module = TensorDictModule(
        net, in_keys=["observation"], out_keys=["concentration1", "concentration0"]
    )
    lo, hi = config.bounds
    return ProbabilisticActor(
        module,
        in_keys=["concentration1", "concentration0"],
        distribution_class=ScaledBeta,
        distribution_kwargs={"low": lo, "high": hi},
        return_log_prob=True,
        log_prob_key=LOG_PROB_KEY,
        default_interaction_type=ExplorationType.RANDOM,
    )


def make_critic(config: PPOConfig) -> ValueOperator:
    """The state-value network (``observation`` -> ``state_value``)."""
    return ValueOperator(CriticNet(policy_architecture(config)), in_keys=["observation"])


def make_loss(
    config: PPOConfig, actor: ProbabilisticActor, critic: ValueOperator
) -> tuple[ClipPPOLoss, GAE]:
    """``ClipPPOLoss`` (normalised advantages, entropy bonus) and its ``GAE`` estimator."""
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=config.clip_epsilon,
        entropy_bonus=config.entropy_coeff > 0,
        entropy_coeff=config.entropy_coeff,
        critic_coeff=config.critic_coeff,
        loss_critic_type=config.critic_loss,
        normalize_advantage=True,
    )
    loss.set_keys(sample_log_prob=LOG_PROB_KEY)
    gae = GAE(gamma=config.gamma, lmbda=config.lmbda, value_network=critic, average_gae=False)
    return loss, gae


def validate(actor: ProbabilisticActor, config: PPOConfig, episodes: int) -> dict[str, float]:
    """RMSE of the deterministic (Beta mean) adapter on the validation episodes [deg]."""
    net: BetaActorNet = actor.module[0].module
    controller = PPOAdapter(StackedMeanPolicy(net, config.frames), name="ppo")
    metrics = validation_metrics(controller, config.env_config(), episodes)
    net.train()
    return metrics


# --- training -------------------------------------------------------------------------------------
def train_ppo(
    config: PPOConfig,
    out_dir: str | Path,
    resume: bool = False,
    *,
    stop_after_episodes: int | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Train the PPO PD adapter; write ``OUT/ppo.pt`` (+ ``.json``) and ``OUT/resume/``.

    The shipped weights are the policy with the best validation RMSE (summed over hip and knee,
    no range-of-motion exit) seen at the periodic validations (the last one if none qualified).

    Args:
        config: Hyperparameters.
        out_dir: Output folder (created).
        resume: Continue the run whose state is in ``OUT/resume/`` (same ``config`` required).
        stop_after_episodes: Stop after this many synchronised episodes in this call, as a kill
            right after a checkpoint would (for tests); ``None`` runs to ``total_frames``.
        progress: Show a tqdm progress bar.
        command: The command line recorded in the checkpoint's JSON.

    Returns:
        The metrics written to the JSON sidecar (``finished`` false if stopped early).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    env = make_env(config)
    actor, critic = make_actor(config), make_critic(config)
    loss, gae = make_loss(config, actor, critic)
    optimizer = torch.optim.Adam(loss.parameters(), lr=config.lr)
    net: BetaActorNet = actor.module[0].module
    counters: dict[str, Any] = {
        "config": config.as_dict(),
        "episodes": 0,
        "iterations": 0,
        "frames": 0,
        "updates": 0,
        "wall_time_s": 0.0,
        "best_rmse_sum_deg": None,
        "history": [],
    }
    if resume:
        counters, saved = read_resume(out, config.as_dict())
        counters.pop("_folder")
        loss.load_state_dict(saved["loss"])
        optimizer.load_state_dict(saved["optimizer"])
        torch.set_rng_state(saved["torch_rng"])
    elif (out / "resume").exists():
        raise CheckpointError(
            f"{str(out / 'resume')!r} exists: pass resume=True (--resume) to continue that run, "
            "or choose another output folder"
        )
    total_episodes = config.episodes
    stop_at = total_episodes
    if stop_after_episodes is not None:
        stop_at = min(total_episodes, counters["episodes"] + stop_after_episodes)
    pd_val = validation_metrics(PD(config.kp, config.kd), config.env_config(), config.eval_episodes)
    if not counters["history"]:  # the untrained policy, the baseline of the learning curve
        initial = validate(actor, config, config.eval_episodes)
        counters["history"].append(
            {"iteration": 0, "frames": 0, **{f"val_{k}": v for k, v in initial.items()}}
        )
    per_iteration = config.num_envs * config.rollout_steps
    bar = tqdm(
        total=total_episodes * config.iterations_per_episode * per_iteration,
        initial=counters["frames"],
        unit="step",
        disable=not progress,
        desc=f"ppo {config.reward} seed {config.seed}",
    )
    t_start, wall_before = time.perf_counter(), counters["wall_time_s"]
    while counters["episodes"] < stop_at:
        episode = counters["episodes"]
        seeds = [
            training_seed(config.seed, episode * config.num_envs + i)
            for i in range(config.num_envs)
        ]
        obs, _ = env.reset(seed=seeds)
        state = RolloutState(obs, np.zeros(config.num_envs, dtype=bool))
        for _ in range(config.iterations_per_episode):
            data, state = collect(env, actor, state, config.rollout_steps)
            with torch.no_grad():
                gae(data)
            flat = data[data["valid"]]
            target, value = flat["value_target"], flat["state_value"]
            explained = 1.0 - float((target - value).var() / target.var().clamp_min(1e-12))
            stats = _update(config, loss, optimizer, flat)
            counters["updates"] += stats.pop("updates")
            counters["iterations"] += 1
            counters["frames"] += per_iteration
            bar.update(per_iteration)
            entry: dict[str, Any] = {
                "iteration": counters["iterations"],
                "frames": counters["frames"],
                "train_reward_per_step": float(data["next", "reward"].mean()),
                "mean_scale": data["action"].mean((0, 1)).tolist(),
                "value_explained_variance": explained,
                **stats,
            }
            last = counters["episodes"] + 1 == total_episodes and _ == (
                config.iterations_per_episode - 1
            )
            if counters["iterations"] % config.eval_every == 0 or last:
                val = validate(actor, config, config.eval_episodes)
                entry.update({f"val_{k}": v for k, v in val.items()})
                best = counters["best_rmse_sum_deg"]
                if val["rom_violations"] == 0 and (best is None or val["rmse_sum_deg"] < best):
                    counters["best_rmse_sum_deg"] = val["rmse_sum_deg"]
                    counters["best_iteration"] = counters["iterations"]
                    keep_best_policy(out, net)
                bar.set_postfix(
                    val_rmse=f"{val['rmse_sum_deg']:.3f}", pd=f"{pd_val['rmse_sum_deg']:.3f}"
                )
            counters["history"].append(entry)
        counters["episodes"] += 1
        counters["wall_time_s"] = wall_before + time.perf_counter() - t_start
        if counters["episodes"] % config.checkpoint_every == 0 or counters["episodes"] == stop_at:
            write_resume(out, {"loss": loss, "optimizer": optimizer}, None, counters)
    bar.close()
    counters["wall_time_s"] = wall_before + time.perf_counter() - t_start
    if counters["episodes"] < total_episodes:
        return {"finished": False, **_public_metrics(counters, pd_val, config)}
    restore_best_policy(out, net)
    final_val = validate(actor, config, config.eval_episodes)
    metrics = {"finished": True, **_public_metrics(counters, pd_val, config), "final": final_val}
    save_trained_policy(
        out / "ppo.pt", net, config, "ppo", policy_architecture(config), command, metrics
    )
    return metrics


def _update(
    config: PPOConfig, loss: ClipPPOLoss, optimizer: torch.optim.Optimizer, flat: TensorDict
) -> dict[str, Any]:
    """``epochs`` passes of minibatch gradient steps of ``ClipPPOLoss`` over ``flat``."""
    sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "entropy": 0.0}
    steps = 0
    params = list(loss.parameters())
    for _ in range(config.epochs):
        order = torch.randperm(flat.shape[0])
        for start in range(0, flat.shape[0], config.minibatch_size):
            batch = flat[order[start : start + config.minibatch_size]]
            terms = loss(batch)
            total = terms["loss_objective"] + terms["loss_critic"]
            if "loss_entropy" in terms.keys():  # noqa: SIM118 (a TensorDict)
                total = total + terms["loss_entropy"]
            optimizer.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, config.max_grad_norm)
            optimizer.step()
            steps += 1
            for key in sums:
                if key in terms.keys():  # noqa: SIM118
                    sums[key] += float(terms[key].detach())
    return {**{k: v / max(steps, 1) for k, v in sums.items()}, "updates": steps}


def _public_metrics(
    counters: dict[str, Any], pd_val: dict[str, float], config: PPOConfig
) -> dict[str, Any]:
    return {
        "wall_time_s": round(float(counters["wall_time_s"]), 1),
        "frames": counters["frames"],
        "episodes": counters["episodes"],
        "iterations": counters["iterations"],
        "updates": counters["updates"],
        "best_rmse_sum_deg": counters["best_rmse_sum_deg"],
        "best_iteration": counters.get("best_iteration"),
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
