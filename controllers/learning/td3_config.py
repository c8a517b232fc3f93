"""The configuration of a TD3 adapter run: every hyperparameter in one typed, documented place."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.learning.task_config import TaskConfigMixin
from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION, PAPER_KD, PAPER_KP, TD3_BOUNDS
from exo_pin.exceptions import ParameterError


@dataclass(frozen=True)
class TD3Config(TaskConfigMixin):
    """Every hyperparameter of a TD3 adapter run.

    Attributes:
        reward: ``"sparse"`` (one reward per 10 actions, on the leader's IMU samples: the
            paper's best) or ``"dense"`` (every control step).
        seed: Run seed: network initialisation, exploration, replay sampling and the training
            episodes' env seeds.
        total_frames: Control steps (transitions) collected in the whole run.
        init_random_frames: Initial transitions with uniformly random scales (warm-up).
        episode_duration: Length of a training episode [s]; one episode per collector batch
            (``frames_per_batch = episode_duration / control_dt``).
        reference: Leader reference source (``"gait"``, ``"eq8"`` or a CSV path).
        cycle_duration: Gait cycle duration [s].
        body_mass: Range of the randomised subjects' body mass [kg].
        height: Range of the randomised subjects' height [m].
        scatter: Relative spread of each segment parameter around the anthropometric table.
        reward_scale: Reward per radian of tracking error (the env's ``reward_scale``).
        action_repeat: Control steps each policy decision is held for (10: one decision per
            leader IMU sample, 50 Hz; the PD torque it scales is still computed every control
            step). 1 is the paper's per-step decision, which did not train reliably here (see
            ``docs/controllers.md``). A transition (frame) is one decision.
        reward_multiplier: Factor on the env's rewards seen by the critic (torchrl's
            ``RewardScaling``): keeps Q values of order 1 despite the -100 / -1000 penalties.
        critic_loss: ``"smooth_l1"`` (Huber: a rare penalty's large TD error does not swamp the
            gradient) or ``"l2"``.
        bounds: ``(low, high)`` of the PD scale; the paper's TD3 bound ``(-0.1, 2)``.
        kp: PD proportional gains (hip, knee) [N m/rad] (eq. 7).
        kd: PD derivative gains (hip, knee) [N m s/rad].
        actor_hidden: Hidden widths of the policy MLP.
        critic_hidden: Hidden widths of each critic MLP.
        gamma: Discount factor per control step.
        tau: Soft target update rate (``target <- (1 - tau) target + tau online``).
        lr_actor: Adam learning rate of the policy.
        lr_critic: Adam learning rate of the critics.
        batch_size: Transitions per gradient step.
        buffer_size: Replay buffer capacity [transitions].
        updates_per_frame: Critic gradient steps per collected transition.
        policy_delay: Critic steps per policy (and target) update (TD3's delayed update).
        exploration_sigma: Standard deviation of the Gaussian exploration noise on the scale.
        policy_noise: Target policy smoothing noise std (``TD3Loss.policy_noise``).
        noise_clip: Clip of the target smoothing noise (``TD3Loss.noise_clip``).
        eval_every: Evaluate the deterministic policy every this many batches (episodes).
        eval_episodes: Validation episodes per evaluation (randomised, unseen subjects).
        checkpoint_every: Write the resume state every this many batches.
        threads: Torch intra-op threads (1 keeps runs bit-reproducible and the cost honest).
    """

    reward: str = "sparse"
    seed: int = 0
    total_frames: int = 33_000
    init_random_frames: int = 1_100
    episode_duration: float = EPISODE_DURATION
    reference: str = "gait"
    cycle_duration: float = CYCLE_DURATION
    body_mass: tuple[float, float] = (55.0, 95.0)
    height: tuple[float, float] = (1.55, 1.90)
    scatter: float = 0.1
    reward_scale: float = 10.0
    action_repeat: int = 10
    reward_multiplier: float = 0.01
    critic_loss: str = "smooth_l1"
    bounds: tuple[float, float] = TD3_BOUNDS
    kp: tuple[float, float] = PAPER_KP
    kd: tuple[float, float] = PAPER_KD
    actor_hidden: tuple[int, ...] = (64, 64)
    critic_hidden: tuple[int, ...] = (128, 128)
    gamma: float = 0.95
    tau: float = 0.005
    lr_actor: float = 3e-4
    lr_critic: float = 1e-3
    batch_size: int = 256
    buffer_size: int = 200_000
    updates_per_frame: float = 1.0
    policy_delay: int = 2
    exploration_sigma: float = 0.1
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    eval_every: int = 10
    eval_episodes: int = 4
    checkpoint_every: int = 10
    threads: int = 1

    def __post_init__(self) -> None:
        if self.reward not in ("dense", "sparse"):
            raise ParameterError(f"reward={self.reward!r} must be 'dense' or 'sparse'")
        for name in (
            "total_frames",
            "batch_size",
            "buffer_size",
            "policy_delay",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "threads",
            "action_repeat",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name}={value!r} must be an integer >= 1")
        if not isinstance(self.init_random_frames, int) or self.init_random_frames < 0:
            raise ParameterError(f"init_random_frames={self.init_random_frames!r} must be >= 0")
        if not 0.0 < self.gamma < 1.0:
            raise ParameterError(f"gamma={self.gamma!r} must be in (0, 1)")
        if not 0.0 < self.tau <= 1.0:
            raise ParameterError(f"tau={self.tau!r} must be in (0, 1]")
        if self.critic_loss not in ("smooth_l1", "l2"):
            raise ParameterError(f"critic_loss={self.critic_loss!r} must be 'smooth_l1' or 'l2'")
        for name in (
            "lr_actor",
            "lr_critic",
            "updates_per_frame",
            "reward_scale",
            "reward_multiplier",
        ):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be > 0")
        for name in ("exploration_sigma", "policy_noise", "noise_clip"):
            if not getattr(self, name) >= 0.0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be >= 0")
        lo, hi = self.bounds
        if not lo < hi:
            raise ParameterError(f"bounds={self.bounds!r} must satisfy low < high")

    @property
    def frames_per_batch(self) -> int:
        """Transitions per collector batch: one full episode of decisions."""
        return -(-self.env_config().max_episode_steps // self.action_repeat)
