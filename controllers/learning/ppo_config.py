"""Every hyperparameter of a PPO adapter run (:class:`PPOConfig`), in one typed dataclass."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.learning.task_config import TaskConfigMixin
from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION, PAPER_KD, PAPER_KP, PPO_BOUNDS
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig


@dataclass(frozen=True)
class PPOConfig(TaskConfigMixin):
    """Every hyperparameter of a PPO adapter run.

    Attributes:
        reward: ``"sparse"`` (one reward per 10 actions: the paper's setting for its PPO run) or
            ``"dense"``.
        seed: Run seed: network initialisation, action sampling, minibatch order and the
            training episodes' env seeds.
        total_frames: Control steps (over all sub-envs) of the run, rounded up to whole
            synchronised episodes (``num_envs * steps_per_episode``).
        num_envs: Sub-environments stepped together (batched physics).
        rollout_steps: Steps of every sub-env per PPO iteration; must divide the episode's steps.
        episode_duration: Length of a training episode [s].
        reference: Leader reference source (``"gait"``, ``"eq8"`` or a CSV path).
        cycle_duration: Gait cycle duration [s].
        body_mass: Range of the randomised subjects' body mass [kg].
        height: Range of the randomised subjects' height [m].
        scatter: Relative spread of each segment parameter around the anthropometric table.
        reward_scale: Reward per radian of tracking error (the env's ``reward_scale``).
        bounds: ``(low, high)`` of the PD scale; the paper's PPO bound ``(0, 2)``.
        kp: PD proportional gains (hip, knee) [N m/rad] (eq. 7).
        kd: PD derivative gains (hip, knee) [N m s/rad].
        frames: Stacked observations the networks read (the paper: 50).
        channels: TCN channels per residual block (the paper: 16, 32, 64, 128).
        dilations: TCN dilation per block (1, 2, 4, 8: receptive field 61 frames).
        kernel_size: TCN kernel size (the paper: 3).
        initial_concentration: Beta ``alpha = beta`` at initialisation (the initial mean is the
            middle of the bounds, i.e. the PD controller for ``[0, 2]``).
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
        max_grad_norm: Gradient-norm clip per step.
        eval_every: Validate the deterministic policy every this many iterations.
        eval_episodes: Validation episodes per validation (randomised, unseen subjects).
        checkpoint_every: Write the resume state every this many synchronised episodes.
        threads: Torch intra-op threads (1 keeps runs bit-reproducible and the cost honest).
    """

    reward: str = "sparse"
    seed: int = 0
    total_frames: int = 140_800
    num_envs: int = 16
    rollout_steps: int = 275
    episode_duration: float = EPISODE_DURATION
    reference: str = "gait"
    cycle_duration: float = CYCLE_DURATION
    body_mass: tuple[float, float] = (55.0, 95.0)
    height: tuple[float, float] = (1.55, 1.90)
    scatter: float = 0.1
    reward_scale: float = 10.0
    bounds: tuple[float, float] = PPO_BOUNDS
    kp: tuple[float, float] = PAPER_KP
    kd: tuple[float, float] = PAPER_KD
    frames: int = 50
    channels: tuple[int, ...] = (16, 32, 64, 128)
    dilations: tuple[int, ...] = (1, 2, 4, 8)
    kernel_size: int = 3
    initial_concentration: float = 3.0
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
    eval_every: int = 8
    eval_episodes: int = 4
    checkpoint_every: int = 1
    threads: int = 1

    def __post_init__(self) -> None:
        if self.reward not in ("dense", "sparse"):
            raise ParameterError(f"reward={self.reward!r} must be 'dense' or 'sparse'")
        for name in (
            "total_frames",
            "num_envs",
            "rollout_steps",
            "frames",
            "kernel_size",
            "epochs",
            "minibatch_size",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "threads",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name}={value!r} must be an integer >= 1")
        if not 0 <= self.seed < 1000:
            raise ParameterError(f"seed={self.seed!r} must be in [0, 1000)")
        for name in ("gamma", "lmbda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be in (0, 1]")
        for name in ("lr", "reward_scale", "clip_epsilon", "max_grad_norm"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be > 0")
        for name in ("entropy_coeff", "critic_coeff"):
            if not getattr(self, name) >= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be >= 0")
        if self.critic_loss not in ("l2", "smooth_l1", "l1"):
            raise ParameterError(
                f"critic_loss={self.critic_loss!r} must be 'l2', 'smooth_l1' or 'l1'"
            )
        if not self.initial_concentration > 1.0:
            raise ParameterError(
                f"initial_concentration={self.initial_concentration!r} must be > 1"
            )
        lo, hi = self.bounds
        if not lo < hi:
            raise ParameterError(f"bounds={self.bounds!r} must satisfy low < high")
        steps = self.steps_per_episode
        if steps % self.rollout_steps != 0:
            raise ParameterError(
                f"rollout_steps={self.rollout_steps} must divide the {steps} control steps of a "
                f"{self.episode_duration} s episode"
            )

    @property
    def steps_per_episode(self) -> int:
        """Control steps of one training episode."""
        return int(round(self.episode_duration * ReferenceConfig().control_rate))

    @property
    def iterations_per_episode(self) -> int:
        """PPO iterations per synchronised episode."""
        return self.steps_per_episode // self.rollout_steps

    @property
    def episodes(self) -> int:
        """Synchronised episodes (each ``num_envs`` episodes) of the run."""
        per_episode = self.num_envs * self.steps_per_episode
        return -(-self.total_frames // per_episode)
