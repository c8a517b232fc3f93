"""Every hyperparameter of a PPO adapter run (:class:`PPOConfig`), grouped as the TD3 run's are.

Besides the shared task and evaluation groups, PPO has its own sub-envs and rollout length
(:class:`PPOCollectorConfig`), TCN and Beta head (:class:`PPONetworkConfig`) and loss, GAE and
Adam settings (:class:`PPOOptimConfig`). Names: :mod:`controllers.learning.config`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controllers.learning.config import (
    BASE_INPUTS,
    RESIDUAL_FIELDS,
    SAFE_TASK_FIELDS,
    EvaluationConfig,
    TaskConfig,
    TrainingConfig,
    check_ints,
)
from exo_pin.conventions import CONTROL_RATE, PPO_BOUNDS
from exo_pin.exceptions import ParameterError

__all__ = [
    "RESIDUAL_PPO",
    "SAFE_PPO",
    "PPOCollectorConfig",
    "PPOConfig",
    "PPONetworkConfig",
    "PPOOptimConfig",
]


@dataclass(frozen=True)
class PPOCollectorConfig:
    """What is collected per iteration.

    Attributes:
        total_frames: Decisions (over all sub-envs) of the run, rounded up to whole
            synchronised episodes (``num_envs * steps_per_episode``); a decision is a control
            step on the paper's task.
        num_envs: Sub-environments stepped together (batched physics on the paper's task; one
            safe-task env each on the safe task).
        rollout_steps: Decisions of every sub-env per PPO iteration; must divide the episode's.
        action_repeat: Control steps per decision (the paper's task: 1, a decision every control
            step; the safe task: as TD3's, 10, a decision per leader sample, the scale
            low-passed in between).
    """

    total_frames: int = 140_800
    num_envs: int = 16
    rollout_steps: int = 275
    action_repeat: int = 1

    def __post_init__(self) -> None:
        check_ints(self, ("total_frames", "num_envs", "rollout_steps", "action_repeat"))


@dataclass(frozen=True)
class PPONetworkConfig:
    """The TCN encoders and the Beta head.

    Attributes:
        frames: Stacked observations the networks read (the paper: 50).
        channels: TCN channels per residual block (the paper: 16, 32, 64, 128).
        dilations: TCN dilation per block (1, 2, 4, 8: receptive field 61 frames).
        kernel_size: TCN kernel size (the paper: 3).
        initial_concentration: Beta ``alpha = beta`` at initialisation (the initial mean is the
            middle of the bounds, i.e. the PD controller for ``[0, 2]``).
    """

    frames: int = 50
    channels: tuple[int, ...] = (16, 32, 64, 128)
    dilations: tuple[int, ...] = (1, 2, 4, 8)
    kernel_size: int = 3
    initial_concentration: float = 3.0

    def __post_init__(self) -> None:
        check_ints(self, ("frames", "kernel_size"))
        if not self.initial_concentration > 1.0:
            raise ParameterError(
                f"initial_concentration={self.initial_concentration!r} must be > 1"
            )


@dataclass(frozen=True)
class PPOOptimConfig:
    """``ClipPPOLoss``, ``GAE`` and the optimiser.

    Attributes:
        gamma: Discount factor per control step.
        lmbda: GAE's lambda.
        clip_epsilon: PPO's clipping of the probability ratio.
        epochs: Passes over each iteration's data.
        minibatch_size: Transitions per gradient step.
        lr: Adam learning rate (actor and critic).
        entropy_coeff: Weight of the entropy bonus.
        critic_coeff: Weight of the value loss.
        critic_loss: ``ClipPPOLoss``'s ``loss_critic_type``: ``"l2"`` (the value must explain
            almost all of the return's variance for the per-action signal to show; Huber's
            linear tail learns that slowly), ``"smooth_l1"`` or ``"l1"``.
        max_grad_norm: Gradient-norm clip per step (over the actor's and the critic's
            parameters together).
        reward_multiplier: Factor on the env's rewards as the loss sees them (TD3's field of
            the same name). The paper's task keeps 1; the safe task's rewards are sums over
            10 control steps, and with 1 the value loss (hundreds) dominated the joint
            gradient clip, scaling the actor's step down with it.
    """

    gamma: float = 0.95
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    epochs: int = 8
    minibatch_size: int = 275
    lr: float = 1e-3
    entropy_coeff: float = 1e-3
    critic_coeff: float = 0.5
    critic_loss: str = "l2"
    max_grad_norm: float = 1.0
    reward_multiplier: float = 1.0

    def __post_init__(self) -> None:
        check_ints(self, ("epochs", "minibatch_size"))
        for name in ("gamma", "lmbda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be in (0, 1]")
        for name in ("lr", "clip_epsilon", "max_grad_norm", "reward_multiplier"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be > 0")
        for name in ("entropy_coeff", "critic_coeff"):
            if not getattr(self, name) >= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be >= 0")
        if self.critic_loss not in ("l2", "smooth_l1", "l1"):
            raise ParameterError(
                f"critic_loss={self.critic_loss!r} must be 'l2', 'smooth_l1' or 'l1'"
            )


@dataclass(frozen=True, init=False)
class PPOConfig(TrainingConfig):
    """Every hyperparameter of a PPO adapter run (the paper's section 4: TCN + Beta policy).

    Attributes:
        seed: Run seed: network initialisation, action sampling, minibatch order and the
            training episodes' env seeds (0-999).
        threads: Torch intra-op threads.
        checkpoint_every: Write the resume state every this many synchronised episodes.
        task: The adapter task; the paper's PPO bound ``(0, 2)``.
        collector: Sub-envs and steps per iteration.
        optim: Loss, advantages and optimiser.
        network: TCN and Beta head.
        evaluation: Validation every 8 iterations on 4 episodes.
    """

    task: TaskConfig = TaskConfig(bounds=PPO_BOUNDS)
    collector: PPOCollectorConfig = PPOCollectorConfig()
    optim: PPOOptimConfig = PPOOptimConfig()
    network: PPONetworkConfig = PPONetworkConfig()
    evaluation: EvaluationConfig = EvaluationConfig(eval_every=8, eval_episodes=4)

    def __post_init__(self) -> None:
        task, repeat = self.task, self.collector.action_repeat
        if task.safety == "none" and (task.conditions or repeat != 1):
            raise ParameterError(
                f"conditions={task.conditions!r}, action_repeat={repeat}: the paper's PPO task "
                "decides every control step on one env configuration; a condition set or a "
                "decision every action_repeat steps is the safe task's (exo train ppo --safe)"
            )
        if task.base in BASE_INPUTS:
            raise ParameterError(
                f"base={task.base!r} adds the share estimator's state to the policy's "
                "observation, which only TD3's policy reads; PPO trains on 'pd', 'pdg', 'ct' "
                "or 'ctw'"
            )
        super().__post_init__()
        if not 0 <= self.seed < 1000:
            raise ParameterError(f"seed={self.seed!r} must be in [0, 1000)")
        control = int(round(self.task.episode_duration * CONTROL_RATE))
        if control % repeat != 0:
            raise ParameterError(
                f"action_repeat={repeat} must divide the {control} control steps of a "
                f"{self.task.episode_duration} s episode"
            )
        steps, rollout = self.steps_per_episode, self.collector.rollout_steps
        if steps % rollout != 0:
            raise ParameterError(
                f"rollout_steps={rollout} must divide the {steps} decisions of a "
                f"{self.task.episode_duration} s episode"
            )

    @classmethod
    def omitted_at_default(cls) -> dict[str, Any]:
        """Also ``action_repeat`` and ``reward_multiplier`` at 1 (the shipped PPO adapter's
        record predates them)."""
        return {**super().omitted_at_default(), "action_repeat": 1, "reward_multiplier": 1.0}

    @property
    def steps_per_episode(self) -> int:
        """Decisions of one training episode (control steps / ``action_repeat``)."""
        control = int(round(self.task.episode_duration * CONTROL_RATE))
        return control // self.collector.action_repeat

    @property
    def iterations_per_episode(self) -> int:
        """PPO iterations per synchronised episode."""
        return self.steps_per_episode // self.collector.rollout_steps

    @property
    def episodes(self) -> int:
        """Synchronised episodes (each ``num_envs`` episodes) of the run."""
        per_episode = self.collector.num_envs * self.steps_per_episode
        return -(-self.collector.total_frames // per_episode)

    @property
    def frames_per_batch(self) -> int:
        """Control steps of one iteration over all sub-envs."""
        return self.collector.num_envs * self.collector.rollout_steps

    @property
    def total_batches(self) -> int:
        """PPO iterations of the run."""
        return self.episodes * self.iterations_per_episode


#: ``exo train ppo --safe``: the safe-adaptation task (:mod:`controllers.learning.safe_task`), as
#: ``exo train td3 --safe`` trains it: the scale in ``[0.3, 2]`` clipped to the episode wearer's
#: certified bound and low-passed, the smoothness penalty, the suite's training split; one
#: decision per 10 control steps (the leader's 50 Hz), so 50 frames are the last second. A
#: 4.4 s episode is 220 decisions: one iteration per synchronised episode of 16 envs.
SAFE_PPO: dict[str, object] = {
    **SAFE_TASK_FIELDS,
    "collector.action_repeat": 10,
    "collector.rollout_steps": 220,
    "collector.total_frames": 66_000,
    "optim.reward_multiplier": 0.01,
    "evaluation.eval_every": 2,
    "evaluation.eval_episodes": 10,
}

#: ``exo train ppo --residual``: the residual adapter (``task.safety = "residual"``) on the safe
#: task, as ``exo train td3 --residual`` (whose range is 0.45 since): PD at ``min(1, b)`` plus
#: the action in ``[-0.3, 0.3]`` times the torque limit, through an 8 Hz critically damped filter
#: (the Beta's initial mean, 0, is PD itself).
RESIDUAL_PPO: dict[str, object] = {**SAFE_PPO, **RESIDUAL_FIELDS}
