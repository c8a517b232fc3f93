"""TD3 training of the PD adapter with torchrl (the paper's section 4 best: TD3, sparse reward).

:func:`train_td3` reads as the ``make_*`` steps over a
:class:`~controllers.learning.run.TrainingRun` (which owns the counters, the resume state,
validation, the best policy and the finished record): the adapter task (:func:`make_env`), the
actor and twin critics (:func:`make_actor`, :func:`make_critic`), the exploration noise, the loss
(``TD3Loss`` with target policy smoothing, :func:`make_loss`) and its optimisers, the
``TensorDictReplayBuffer`` (:func:`make_buffer`), the ``Collector`` (:func:`make_collector`, one
episode per batch) and the update step (:class:`~controllers.learning.td3_update.PlainTD3Update`:
critic steps, delayed actor and ``SoftUpdate`` target steps, ``TD3Loss``'s arithmetic on plain
tensors, bit-identical to the loss module's own path, :class:`LossModuleTD3Update`).

Reproducibility and resuming:

* every episode's subject, reference noise and disturbances come from an env seed that depends
  only on the run seed and the episode's index (:func:`controllers.evaluation.training_seed`);
  validation and evaluation use disjoint seed ranges, so their subjects are unseen in training;
* each batch starts from an env reset (``reset_at_each_iter``), so between batches the whole
  state of the run is: network, target and optimiser tensors, the replay buffer, torch's RNG and a
  few counters. The run writes all of it to ``OUT/resume/`` every ``checkpoint_every`` batches
  (to a temporary folder, then renamed: a kill never leaves a half-written state).
  ``resume=True`` continues from there with the same results as an uninterrupted run (same
  thread count; tested to the bit on a tiny run); only transitions collected after the last
  checkpoint are collected again.
"""

from __future__ import annotations

import copy
from functools import partial
from pathlib import Path
from typing import Any, Unpack, cast

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule, ValueOperator
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from controllers.adapter import AdapterConfig, PDAdapter
from controllers.learning.config import BASE_INPUTS
from controllers.learning.networks import ObservationFeatures, QNetwork, ScalePolicy
from controllers.learning.run import (
    Metrics,
    RunCollector,
    RunOptions,
    TrainedPolicy,
    TrainingRun,
    Unit,
)
from controllers.learning.safe_task import task_validation
from controllers.learning.td3_collect import (
    CollectionStart,
    EpisodeCollector,
    EpisodeSeeder,
    HoldScale,
    TensorWriter,
    make_collector,
    make_env,
)
from controllers.learning.td3_config import TD3Config
from controllers.learning.td3_pipeline import PipelinedCollector
from controllers.learning.td3_update import LossModuleTD3Update, PlainTD3Update, TD3Update
from exo_pin.exceptions import ParameterError

#: The trainer's name and what it calls a batch (one episode).
TD3_RUN = Unit("td3", "batch", "batches")
#: The update steps ``train_td3(update_step=...)`` chooses from (bit-identical results).
UPDATE_STEPS: dict[str, type[TD3Update]] = {
    "plain": PlainTD3Update,
    "loss_module": LossModuleTD3Update,
}

__all__ = [
    "EpisodeCollector",
    "EpisodeSeeder",
    "HoldScale",
    "LossModuleTD3Update",
    "PlainTD3Update",
    "TD3Config",
    "TD3Options",
    "TD3Update",
    "TensorWriter",
    "UPDATE_STEPS",
    "checkpoint_name",
    "make_actor",
    "make_buffer",
    "make_collector",
    "make_critic",
    "make_env",
    "make_exploration",
    "make_loss",
    "make_optimizers",
    "policy_architecture",
    "train_td3",
    "validate",
]


def _torque_limit(config: TD3Config) -> tuple[float, float]:
    limit = config.env_config().device.torque_limit
    return float(limit[0]), float(limit[1])


def _pd_features(config: TD3Config) -> dict[str, Any]:
    """The PD-torque feature's gains and limit and the base's extra inputs
    (:data:`~controllers.learning.config.BASE_INPUTS`), for the networks'
    ``ObservationFeatures``."""
    return {
        "kp": config.task.kp,
        "kd": config.task.kd,
        "torque_limit": _torque_limit(config),
        "extra_inputs": BASE_INPUTS.get(config.task.base, 0),
    }


def policy_architecture(config: TD3Config) -> dict[str, Any]:
    """What :func:`controllers.adapter.scale_policy_from_checkpoint` needs to rebuild the policy."""
    return {
        "kind": "mlp_scale",
        "preview_points": config.env_config().preview_points,
        "hidden": list(config.network.actor_hidden),
        "kp": list(config.task.kp),
        "kd": list(config.task.kd),
        "torque_limit": list(_torque_limit(config)),
        "hold_steps": config.collector.action_repeat,
        "extra_inputs": BASE_INPUTS.get(config.task.base, 0),
    }


def make_actor(config: TD3Config) -> TensorDictModule:
    """The deterministic :class:`~controllers.learning.networks.ScalePolicy` as a td-module."""
    preview, hidden = config.env_config().preview_points, config.network.actor_hidden
    policy = ScalePolicy(preview, config.task.bounds, hidden, **_pd_features(config))
    return TensorDictModule(policy, in_keys=["observation"], out_keys=["action"])


def make_exploration(
    config: TD3Config, actor: TensorDictModule, action_spec: Any
) -> TensorDictSequential:
    """The collecting policy: the actor (its module, written by a :class:`TensorWriter`) plus
    constant Gaussian noise on the scale."""
    sigma = config.collector.exploration_sigma
    exploration = AdditiveGaussianModule(
        spec=action_spec, sigma_init=sigma, sigma_end=sigma, annealing_num_steps=1
    )
    writer = TensorWriter(actor.module, in_keys=actor.in_keys, out_keys=actor.out_keys)
    return TensorDictSequential(writer, exploration)


def collecting_policy(
    config: TD3Config, action_spec: Any
) -> tuple[TensorDictModule, TensorDictSequential]:
    """A fresh actor and the collecting policy over it (:func:`make_exploration`): what the
    pipelined collector's process collects with."""
    actor = make_actor(config)
    return actor, make_exploration(config, actor, action_spec)


def make_critic(config: TD3Config) -> ValueOperator:
    """One critic ``Q(observation, action)`` (TD3Loss makes the twin)."""
    preview, hidden = config.env_config().preview_points, config.network.critic_hidden
    features = ObservationFeatures(preview, **_pd_features(config))
    critic = QNetwork(features, config.task.bounds, hidden)
    return ValueOperator(critic, in_keys=["observation", "action"])


def make_loss(
    config: TD3Config, actor: TensorDictModule, critic: ValueOperator, action_spec: Any
) -> TD3Loss:
    """``TD3Loss`` with twin critics, target policy smoothing and TD(0) targets."""
    optim = config.optim
    loss = TD3Loss(
        actor_network=actor,
        qvalue_network=critic,
        action_spec=action_spec,
        num_qvalue_nets=2,
        policy_noise=optim.policy_noise,
        noise_clip=optim.noise_clip,
        loss_function=optim.critic_loss,
        delay_actor=True,
        delay_qvalue=True,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=optim.gamma)
    return loss


def make_optimizers(config: TD3Config, loss: TD3Loss) -> dict[str, torch.optim.Optimizer]:
    """Adam for the actor and for the twin critics."""
    optim = config.optim
    return {
        "actor": torch.optim.Adam(loss.actor_network_params.values(True, True), optim.lr_actor),
        "critic": torch.optim.Adam(loss.qvalue_network_params.values(True, True), optim.lr_critic),
    }


def make_buffer(config: TD3Config) -> TensorDictReplayBuffer:
    """The replay buffer (uniform sampling of ``optim.batch_size`` transitions)."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(config.collector.buffer_size),
        batch_size=config.optim.batch_size,
    )


def validate(policy: ScalePolicy, config: TD3Config, episodes: int) -> dict[str, float]:
    """RMSE of the deterministic adapter on the validation episodes (unseen subjects) [deg]."""
    task = config.task
    controller = PDAdapter(
        policy,
        task.bounds,
        task.kp,
        task.kd,
        name="td3",
        hold_steps=config.collector.action_repeat,
        config=AdapterConfig.for_task(task.safety, task.base, task.strap_lead),
    )
    return task_validation(controller, task, episodes)


def checkpoint_name(config: TD3Config) -> str:
    """The finished policy's file name: ``td3_<reward>.pt`` (``td3_safe_<reward>.pt`` safe,
    ``td3_safe_pdg_<reward>.pt`` on the model-aware base, ``td3_residual_<reward>.pt`` the
    residual adapter)."""
    safety = config.task.safety
    safe = {"none": "", "residual": "residual_"}.get(safety, "safe_")
    if config.task.base != "pd":
        safe += f"{config.task.base}_"
    return f"td3_{safe}{config.task.reward}.pt"


class TD3Options(RunOptions, total=False):
    """:func:`train_td3`'s options: :class:`~controllers.learning.run.RunOptions` and

    Attributes:
        stop_after_batches: Stop after this many batches (episodes) in this call, as a kill
            right after a checkpoint would (for tests); ``None`` runs to ``total_frames``.
    """

    stop_after_batches: int | None


def train_td3(
    config: TD3Config,
    out_dir: str | Path,
    *,
    update_step: str = "plain",
    **options: Unpack[TD3Options],
) -> Metrics:
    """Train the TD3 PD adapter; write ``OUT/td3_<reward>.pt`` (+ ``.json``) and ``OUT/resume/``.

    The shipped weights are the policy with the best validation RMSE (summed over hip and knee)
    seen at the periodic evaluations. ``options``: :class:`TD3Options`. ``update_step``:
    ``"plain"`` (:class:`PlainTD3Update`) or ``"loss_module"`` (:class:`LossModuleTD3Update`,
    ``TD3Loss``'s own path, ~2.5x slower a step); both give the same weights to the bit, so a
    run may be resumed with either.

    Raises:
        ParameterError: an unknown ``update_step``.

    Returns:
        The metrics written to the JSON sidecar (``finished`` false if stopped early).
    """
    if update_step not in UPDATE_STEPS:
        raise ParameterError(f"update_step={update_step!r} must be one of {sorted(UPDATE_STEPS)}")
    run = TrainingRun(config, out_dir, TD3_RUN, **options)
    env, seeder = make_env(config)
    actor = make_actor(config)
    explore = make_exploration(config, actor, env.action_spec)
    loss = make_loss(config, actor, make_critic(config), env.action_spec)
    target_updater = SoftUpdate(loss, tau=config.optim.tau)
    optimizers = make_optimizers(config, loss)
    buffer = make_buffer(config)
    policy = cast(ScalePolicy, actor.module)
    stateful: dict[str, Any] = {
        "loss": loss,
        "optim_actor": optimizers["actor"],
        "optim_critic": optimizers["critic"],
    }
    if config.collector.pipelined:  # the weights the next episode is collected with
        stateful["collecting_policy"] = copy.deepcopy(policy)
    run.restore(stateful, buffer)
    start = CollectionStart.of(run)
    collector: RunCollector
    if config.collector.pipelined:
        collector = PipelinedCollector(
            config, start, policy, stateful["collecting_policy"], collecting_policy
        )
    else:
        collector = make_collector(config, env, seeder, explore, start)
    update = UPDATE_STEPS[update_step](config, loss, target_updater, optimizers, buffer)
    trained = TrainedPolicy(
        policy,
        partial(validate, policy, config, config.evaluation.eval_episodes),
        policy_architecture(config),
        checkpoint_name(config),
    )
    return run.train(collector, update, trained)
