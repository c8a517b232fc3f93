"""The configuration of a TD3 adapter run: every hyperparameter, grouped by concern.

:class:`TD3Config` holds the run-level fields and the groups ``task``
(:class:`~controllers.learning.config.TaskConfig`), ``collector`` (:class:`TD3CollectorConfig`),
``optim`` (:class:`TD3OptimConfig`), ``network`` (:class:`TD3NetworkConfig`) and ``evaluation``
(:class:`~controllers.learning.config.EvaluationConfig`); see :mod:`controllers.learning.config`
for the names (``optim.gamma`` or ``gamma``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controllers.learning.config import (
    RESIDUAL_FIELDS,
    SAFE_TASK_FIELDS,
    EvaluationConfig,
    TaskConfig,
    TrainingConfig,
    check_ints,
)
from exo_pin.conventions import TD3_BOUNDS
from exo_pin.exceptions import ParameterError

__all__ = [
    "RESIDUAL_TASK",
    "SAFE_TASK",
    "TD3CollectorConfig",
    "TD3Config",
    "TD3NetworkConfig",
    "TD3OptimConfig",
]


@dataclass(frozen=True)
class TD3CollectorConfig:
    """What is collected, how it is explored and kept.

    Attributes:
        total_frames: Policy decisions (transitions) collected in the whole run.
        init_random_frames: Initial transitions with uniformly random scales (warm-up).
        action_repeat: Control steps each policy decision is held for (10: one decision per
            leader IMU sample, 50 Hz; the PD torque it scales is still computed every control
            step). 1 is the paper's per-step decision, which did not train reliably here (see
            ``docs/controllers.md``). A transition (frame) is one decision.
        exploration_sigma: Standard deviation of the Gaussian exploration noise on the scale.
        buffer_size: Replay buffer capacity [transitions].
        pipelined: Collect in a process beside the learner, one episode ahead (both cores:
            episode ``n`` is collected with the weights learnt from episodes ``0..n-2``;
            deterministic and resumable to the bit, but not the in-process run's numbers:
            :mod:`controllers.learning.td3_pipeline`).
    """

    total_frames: int = 33_000
    init_random_frames: int = 1_100
    action_repeat: int = 10
    exploration_sigma: float = 0.1
    buffer_size: int = 200_000
    pipelined: bool = False

    def __post_init__(self) -> None:
        check_ints(self, ("total_frames", "action_repeat", "buffer_size"))
        if not isinstance(self.init_random_frames, int) or self.init_random_frames < 0:
            raise ParameterError(f"init_random_frames={self.init_random_frames!r} must be >= 0")
        if not self.exploration_sigma >= 0.0:
            raise ParameterError(f"exploration_sigma={self.exploration_sigma!r} must be >= 0")
        if not isinstance(self.pipelined, bool):
            raise ParameterError(f"pipelined={self.pipelined!r} must be true or false")


@dataclass(frozen=True)
class TD3OptimConfig:
    """The loss and its optimisers.

    Attributes:
        gamma: Discount factor per decision.
        tau: Soft target update rate (``target <- (1 - tau) target + tau online``).
        lr_actor: Adam learning rate of the policy.
        lr_critic: Adam learning rate of the critics.
        batch_size: Transitions per gradient step.
        updates_per_frame: Critic gradient steps per collected transition.
        policy_delay: Critic steps per policy (and target) update (TD3's delayed update).
        policy_noise: Target policy smoothing noise std (``TD3Loss.policy_noise``).
        noise_clip: Clip of the target smoothing noise (``TD3Loss.noise_clip``).
        critic_loss: ``"smooth_l1"`` (Huber: a rare penalty's large TD error does not swamp the
            gradient) or ``"l2"``.
        reward_multiplier: Factor on the env's rewards seen by the critic (torchrl's
            ``RewardScaling``): keeps Q values of order 1 despite the -100 / -1000 penalties.
    """

    gamma: float = 0.95
    tau: float = 0.005
    lr_actor: float = 3e-4
    lr_critic: float = 1e-3
    batch_size: int = 256
    updates_per_frame: float = 1.0
    policy_delay: int = 2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    critic_loss: str = "smooth_l1"
    reward_multiplier: float = 0.01

    def __post_init__(self) -> None:
        check_ints(self, ("batch_size", "policy_delay"))
        if not 0.0 < self.gamma < 1.0:
            raise ParameterError(f"gamma={self.gamma!r} must be in (0, 1)")
        if not 0.0 < self.tau <= 1.0:
            raise ParameterError(f"tau={self.tau!r} must be in (0, 1]")
        if self.critic_loss not in ("smooth_l1", "l2"):
            raise ParameterError(f"critic_loss={self.critic_loss!r} must be 'smooth_l1' or 'l2'")
        for name in ("lr_actor", "lr_critic", "updates_per_frame", "reward_multiplier"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be > 0")
        for name in ("policy_noise", "noise_clip"):
            if not getattr(self, name) >= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be >= 0")


@dataclass(frozen=True)
class TD3NetworkConfig:
    """The networks' widths.

    Attributes:
        actor_hidden: Hidden widths of the policy MLP.
        critic_hidden: Hidden widths of each critic MLP.
    """

    actor_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (128, 128)


@dataclass(frozen=True, init=False)
class TD3Config(TrainingConfig):
    """Every hyperparameter of a TD3 adapter run (the paper's section 4 best: sparse reward).

    Attributes:
        seed: Run seed: network initialisation, exploration, replay sampling and the training
            episodes' env seeds.
        threads: Torch intra-op threads.
        checkpoint_every: Write the resume state every this many batches (episodes).
        task: The adapter task; the paper's TD3 bound ``(-0.1, 2)``. One episode per
            collector batch (``frames_per_batch = episode_duration / control_dt /
            action_repeat``).
        collector: Collection, exploration and replay.
        optim: Loss and optimisers.
        network: Network widths.
        evaluation: Validation every 10 batches on 4 episodes.
    """

    checkpoint_every: int = 10
    task: TaskConfig = TaskConfig(bounds=TD3_BOUNDS)
    collector: TD3CollectorConfig = TD3CollectorConfig()
    optim: TD3OptimConfig = TD3OptimConfig()
    network: TD3NetworkConfig = TD3NetworkConfig()
    evaluation: EvaluationConfig = EvaluationConfig(eval_every=10, eval_episodes=4)

    @classmethod
    def omitted_at_default(cls) -> dict[str, Any]:
        """Also ``pipelined`` off (every TD3 record before the pipelined mode)."""
        return {**super().omitted_at_default(), "pipelined": False}

    @property
    def frames_per_batch(self) -> int:
        """Transitions per collector batch: one full episode of decisions."""
        return -(-self.env_config().max_episode_steps // self.collector.action_repeat)

    @property
    def total_batches(self) -> int:
        """Collector batches (episodes) of the run."""
        return -(-self.collector.total_frames // self.frames_per_batch)


#: ``exo train td3 --safe``: the safe-adaptation task (:mod:`controllers.learning.safe_task`) on
#: the suite's training split. The scale is the action in ``[0.3, 2]``, clipped to the episode
#: wearer's certified bound (a range 0.8 of the paper's ``[-0.1, 2]``, so the exploration and
#: target-smoothing noises are 0.8 of theirs).
SAFE_TASK: dict[str, object] = {
    **SAFE_TASK_FIELDS,
    "collector.exploration_sigma": 0.08,
    "optim.policy_noise": 0.16,
    "optim.noise_clip": 0.4,
    "evaluation.eval_episodes": 10,
}

#: ``exo train td3 --residual``: the residual adapter (``task.safety = "residual"``,
#: :attr:`controllers.adapter.AdapterConfig.residual`) on the safe task: PD at ``min(1, b)``
#: plus a residual torque, the action in ``[-0.45, 0.45]`` times the torque limit, through an
#: 8 Hz critically damped filter. The action range is about half of ``--safe``'s, and so are the
#: noises: exploration 0.06, target smoothing 0.12, clipped at 0.3. (PPO's ``--residual`` keeps
#: :data:`~controllers.learning.config.RESIDUAL_FIELDS`' ``[-0.3, 0.3]``; the TD3 range was 0.3
#: too until the 0.45 run gave 0.42x PD's summed RMSE on the training split against 0.47x,
#: docs/safe_adaptation.md.)
RESIDUAL_TASK: dict[str, object] = {
    **SAFE_TASK,
    **RESIDUAL_FIELDS,
    "task.bounds": (-0.45, 0.45),
    "collector.exploration_sigma": 0.06,
    "optim.policy_noise": 0.12,
    "optim.noise_clip": 0.3,
}
