"""PPO training of the PD adapter with torchrl (the paper's section 4: TCN + Beta policy).

:func:`train_ppo` reads as the ``make_*`` steps over a
:class:`~controllers.learning.run.TrainingRun` (which owns the counters, the resume state,
validation, the best policy and the finished record): the batched adapter task
(:func:`make_env`: the vector env, :class:`~exo_pin.sim.wrappers.PDAdapterVectorWrapper` with
the PPO bounds ``[0, 2]``, and :class:`FrameStackVectorWrapper` for the last 50 frames), the Beta
actor and the critic (:func:`make_actor`, :func:`make_critic`), torchrl's ``ClipPPOLoss`` and
``GAE`` (:func:`make_loss`), Adam, the collector (:func:`make_collector`: per iteration
``rollout_steps`` steps of every sub-env, :func:`collect`) and the update step
(:class:`PPOUpdate`: advantages with ``GAE``, then ``epochs`` passes of minibatch updates).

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

from functools import partial
from pathlib import Path
from typing import Any, Unpack, cast

import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from controllers.adapter import AdapterConfig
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
    SynchronisedCollector,
    collect,
)
from controllers.learning.run import Metrics, RunOptions, TrainedPolicy, TrainingRun, Unit
from controllers.learning.safe_task import safe_env, task_validation
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wrappers import PDAdapterVectorWrapper

__all__ = [
    "CHECKPOINT_NAME",
    "FrameStackVectorWrapper",
    "PPOConfig",
    "PPOOptions",
    "PPOUpdate",
    "RolloutState",
    "SynchronisedCollector",
    "checkpoint_name",
    "collect",
    "make_actor",
    "make_collector",
    "make_critic",
    "make_env",
    "make_loss",
    "make_optimizer",
    "policy_architecture",
    "train_ppo",
    "validate",
]

#: The finished policy's file name in the output folder.
CHECKPOINT_NAME = "ppo.pt"
#: The trainer's name and what it calls a batch (``rollout_steps`` of every sub-env).
PPO_RUN = Unit("ppo", "iteration", "iterations")


# --- factories ----------------------------------------------------------------------------------
def make_env(config: PPOConfig) -> FrameStackVectorWrapper:
    """The adapter task with stacked frames (``num_envs`` sub-envs).

    The paper's task: the batched vector env (one physics step for every sub-env at once). The
    safe task: ``num_envs`` :class:`~controllers.learning.safe_task.SafeAdapterWrapper` envs
    (each on the task's conditions, a decision every ``action_repeat`` control steps), as
    TD3's safe task builds its one env, in gymnasium's ``SyncVectorEnv`` (``NEXT_STEP``
    autoreset, as the batched env's).
    """
    task = config.task
    if task.safety == "none":
        base = ExoLeaderFollowerVectorEnv(config.collector.num_envs, config.env_config())
        adapter = PDAdapterVectorWrapper(base, bounds=task.bounds, kp=task.kp, kd=task.kd)
        return FrameStackVectorWrapper(adapter, config.network.frames)
    envs = SyncVectorEnv(
        [partial(safe_env, task, config.collector.action_repeat)] * config.collector.num_envs,
        autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    return FrameStackVectorWrapper(envs, config.network.frames)


def checkpoint_name(config: PPOConfig) -> str:
    """The finished policy's file name: ``ppo.pt`` (``ppo_safe_<reward>.pt`` on the safe task,
    ``ppo_safe_pdg_<reward>.pt`` on its model-aware base)."""
    task = config.task
    if task.safety == "none":
        return CHECKPOINT_NAME
    kind = "residual" if task.safety == "residual" else "safe"
    base = "" if task.base == "pd" else f"{task.base}_"
    return f"ppo_{kind}_{base}{task.reward}.pt"


def policy_architecture(config: PPOConfig) -> dict[str, Any]:
    """What :func:`~controllers.learning.ppo_policy.ppo_policy_from_checkpoint` rebuilds it from."""
    env_config, network = config.env_config(), config.network
    return architecture(
        env_config.preview_points,
        network.frames,
        network.channels,
        network.dilations,
        network.kernel_size,
        config.task.kp,
        config.task.kd,
        tuple(float(x) for x in env_config.device.torque_limit),
        hold_steps=config.collector.action_repeat,
    )


def make_actor(config: PPOConfig) -> ProbabilisticActor:
    """The Beta policy as a torchrl ``ProbabilisticActor`` (``observation`` -> ``action``)."""
    bounds = config.task.bounds
    net = BetaActorNet(policy_architecture(config), bounds, config.network.initial_concentration)
    module = TensorDictModule(
        net, in_keys=["observation"], out_keys=["concentration1", "concentration0"]
    )
    lo, hi = bounds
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
    optim = config.optim
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=optim.clip_epsilon,
        entropy_bonus=optim.entropy_coeff > 0,
        entropy_coeff=optim.entropy_coeff,
        critic_coeff=optim.critic_coeff,
        loss_critic_type=optim.critic_loss,
        normalize_advantage=True,
    )
    loss.set_keys(sample_log_prob=LOG_PROB_KEY)
    gae = GAE(gamma=optim.gamma, lmbda=optim.lmbda, value_network=critic, average_gae=False)
    return loss, gae


def validate(actor: ProbabilisticActor, config: PPOConfig, episodes: int) -> dict[str, float]:
    """RMSE of the deterministic (Beta mean) adapter on the validation episodes [deg] (on the
    safe task over its conditions, with the HF and chatter figures:
    :func:`~controllers.learning.safe_task.task_validation`)."""
    net: BetaActorNet = actor.module[0].module
    controller = PPOAdapter(
        StackedMeanPolicy(net, config.network.frames),
        name="ppo",
        hold_steps=config.collector.action_repeat,
        config=AdapterConfig.for_task(config.task.safety, config.task.base, config.task.strap_lead),
    )
    metrics = task_validation(controller, config.task, episodes)
    net.train()
    return metrics


def make_optimizer(config: PPOConfig, loss: ClipPPOLoss) -> torch.optim.Optimizer:
    """Adam over the actor's and the critic's parameters."""
    return torch.optim.Adam(loss.parameters(), lr=config.optim.lr)


def make_collector(
    config: PPOConfig, env: FrameStackVectorWrapper, actor: ProbabilisticActor, run: TrainingRun
) -> SynchronisedCollector:
    """The synchronised episodes ``run`` still needs, from the episode it stands at."""
    first = int(run.counters.get("episodes", 0))
    episodes = run.remaining_batches // config.iterations_per_episode
    return SynchronisedCollector(
        env,
        actor,
        config.seed,
        config.collector.rollout_steps,
        config.iterations_per_episode,
        (first, first + episodes),
        config.optim.reward_multiplier,
    )


class PPOUpdate:
    """PPO's update step: ``GAE`` advantages, then ``epochs`` passes of minibatch steps of
    ``ClipPPOLoss`` over the valid transitions (gradient-norm clipped)."""

    def __init__(
        self, config: PPOConfig, loss: ClipPPOLoss, gae: GAE, optimizer: torch.optim.Optimizer
    ) -> None:
        self.config, self.loss, self.gae, self.optimizer = config, loss, gae, optimizer
        self.params = list(loss.parameters())

    def __call__(self, data: TensorDictBase, counters: dict[str, Any]) -> dict[str, Any]:
        with torch.no_grad():
            self.gae(data)
        flat = data[data["valid"]]
        target, value = flat["value_target"], flat["state_value"]
        explained = 1.0 - float((target - value).var() / target.var().clamp_min(1e-12))
        means, steps = self._epochs(flat)
        counters["updates"] += steps
        return {
            "train_reward_per_step": float(data["next", "reward"].mean()),
            "mean_scale": data["action"].mean((0, 1)).tolist(),
            "value_explained_variance": explained,
            **means,
        }

    def _epochs(self, flat: TensorDictBase) -> tuple[dict[str, float], int]:
        optim = self.config.optim
        sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "entropy": 0.0}
        steps = 0
        for _ in range(optim.epochs):
            order = torch.randperm(flat.shape[0])
            for start in range(0, flat.shape[0], optim.minibatch_size):
                terms = self.loss(flat[order[start : start + optim.minibatch_size]])
                total = terms["loss_objective"] + terms["loss_critic"]
                if "loss_entropy" in terms.keys():  # noqa: SIM118 (a TensorDict)
                    total = total + terms["loss_entropy"]
                self.optimizer.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.params, optim.max_grad_norm)
                self.optimizer.step()
                steps += 1
                for key in sums:
                    if key in terms.keys():  # noqa: SIM118
                        sums[key] += float(terms[key].detach())
        return {k: v / max(steps, 1) for k, v in sums.items()}, steps


# --- training -------------------------------------------------------------------------------------
class PPOOptions(RunOptions, total=False):
    """:func:`train_ppo`'s options: :class:`~controllers.learning.run.RunOptions` and

    Attributes:
        stop_after_episodes: Stop after this many synchronised episodes in this call (for
            tests); ``None`` runs to ``total_frames``.
    """

    stop_after_episodes: int | None


def train_ppo(config: PPOConfig, out_dir: str | Path, **options: Unpack[PPOOptions]) -> Metrics:
    """Train the PPO PD adapter; write ``OUT/ppo.pt`` (+ ``.json``) and ``OUT/resume/``.

    The shipped weights are the policy with the best validation RMSE (summed over hip and knee,
    no range-of-motion exit) seen at the periodic validations (the last one if none qualified).
    ``options``: :class:`PPOOptions`.

    Returns:
        The sidecar's metrics (``finished`` false if stopped early).
    """
    episodes = options.pop("stop_after_episodes", None)
    stop = None if episodes is None else episodes * config.iterations_per_episode
    run_options = cast(RunOptions, options)  # stop_after_episodes is popped
    run = TrainingRun(config, out_dir, PPO_RUN, stop_after_batches=stop, **run_options)
    env = make_env(config)
    actor, critic = make_actor(config), make_critic(config)
    loss, gae = make_loss(config, actor, critic)
    optimizer = make_optimizer(config, loss)
    run.restore({"loss": loss, "optimizer": optimizer})
    collector = make_collector(config, env, actor, run)
    net: BetaActorNet = actor.module[0].module
    trained = TrainedPolicy(
        net,
        partial(validate, actor, config, config.evaluation.eval_episodes),
        policy_architecture(config),
        checkpoint_name(config),
    )
    update = PPOUpdate(config, loss, gae, optimizer)
    return run.train(collector, update, trained, validate_untrained=True)
