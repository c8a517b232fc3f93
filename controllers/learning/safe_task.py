"""The safe-adaptation task (issue 16, item 5): the bound and smoothness inside the training loop.

A run with ``task.safety = "bound"`` (``exo train td3 --safe``) or ``"fraction"`` trains the
adapter as :class:`~controllers.adapter.PDAdapter` runs it with
:meth:`~controllers.adapter.AdapterConfig.safe`:

* **The certified bound in the loop.** ``b`` is the per-joint stability bound of the episode's
  wearer (:func:`controllers.stability.stability_bound`, the simulator's loop, the 20 %
  model-error margin), from the wearer's model as an identification returns it (``exo
  identify``, within 0.1 %, ``docs/identification.md``); the margin covers the rest. With
  ``"bound"`` the policy's output is the scale, clipped to ``b`` (``a = min(u, b)``: the device
  limit at work, as the torque limit saturates a command); with ``"fraction"`` it is a fraction
  of the bound (``a = u b``, ``u`` in ``[0, 1]``). Either way no decision leaves the certified
  region. The fraction was tried first: one ``u`` means about the same closed-loop damping on
  every wearer, but the torque's HF content follows the *absolute* gain (``docs/
  safe_adaptation.md``), so it gave heavy wearers rough torque and light ones too little gain.
* **No torque step from the adapter.** Every control step the scale follows the latest decision
  (one every ``action_repeat`` control steps) through a critically damped 3 Hz low-pass
  (:class:`~controllers.adapter.ScaleSmoother`, ``scale_interpolation="lowpass"``): no step, no
  overshoot past the bound, and the 50 Hz ripple of changing decisions attenuated about 280
  times. (Linear interpolation between decisions was tried first: its corners every 20 ms put
  the policy's decision-to-decision changes straight into the > 25 Hz band, 4-6x PD's HF
  fraction at the hip.)
* **Smoothness in the reward.** Every control step pays ``-smoothness_weight * sum_j h_j^2``,
  with ``h`` the applied torque through a causal 4th-order Butterworth high-pass at the metric's
  25 Hz (:data:`controllers.smoothness.HF_CUTOFF_HZ`) [N m]: the power that
  ``torque_hf_fraction`` counts. The sparse mode pays its tracking reward once per
  :data:`~exo_pin.conventions.SPARSE_PERIOD` steps but ten times as much, so a decision's
  tracking reward is the same in both modes and the penalty is too. With the weight of
  ``--safe`` (1.0) the best *constant* scale sits at the edge of the HF rule (about twice PD's
  HF fraction; ``python -m tools.bench_safe_task``, ``docs/safe_adaptation.md``).
* **Every training condition.** With ``task.conditions = "train"`` each episode draws one
  condition of the suite's training split (:data:`controllers.suite.SPLITS`), seeded by the
  episode's seed (:class:`ConditionMixture`); the validation cycles through them
  (:func:`mixture_validation`), and a validation whose torque is rougher than PD's (HF fraction
  above 2x PD's on a joint, or any chatter event) is never kept as the best policy.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scipy.signal import butter

from controllers.adapter import (
    RESIDUAL_CUTOFF_HZ,
    SCALE_CUTOFF_HZ,
    AdapterConfig,
    ScaleSmoother,
    desired_feedforward,
    feedforward_model,
    gravity_torque,
)
from controllers.learning.config import CONDITION_SETS, SAFETY_MODES
from controllers.stability import episode_bound
from exo_pin.conventions import CONTROL_RATE
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.wrappers import ScaledPD

if TYPE_CHECKING:
    from controllers.base import Controller
    from controllers.computed_torque import ComputedTorque
    from controllers.learning.config import TaskConfig
    from controllers.wearer_share import WearerShareCT
    from exo_pin.sim.config import EnvConfig

__all__ = [
    "CONDITION_SETS",
    "SAFETY_MODES",
    "ConditionMixture",
    "HighPass",
    "SafeAdapterWrapper",
    "admissible",
    "mixture_configs",
    "mixture_validation",
    "safe_env",
    "task_env",
    "task_validation",
]

#: A validation is admissible when each joint's HF fraction is at most this times PD's.
HF_ADMISSIBLE_RATIO = 2.0


class HighPass:
    """Causal 4th-order Butterworth high-pass per joint, one sample at a time (two biquads)."""

    def __init__(self, cutoff_hz: float, dt: float = 1.0 / CONTROL_RATE, joints: int = 2) -> None:
        self.sos = butter(4, cutoff_hz, btype="highpass", fs=1.0 / dt, output="sos")
        self.state = np.zeros((self.sos.shape[0], 2, joints))

    def reset(self) -> None:
        self.state[:] = 0.0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = np.asarray(x, dtype=np.float64)
        for i, (b0, b1, b2, _, a1, a2) in enumerate(self.sos):  # transposed direct form II
            z = self.state[i]
            out = b0 * y + z[0]
            z[0] = b1 * y - a1 * out + z[1]
            z[1] = b2 * y - a2 * out
            y = out
        return y


class SafeAdapterWrapper(ScaledPD, gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """The safe adapter task on one env: a decision every ``repeat`` control steps (module doc).

    The action ``u`` is in ``Box(low, high, (2,))``; the wrapped env (the leader-follower env in
    a ``TimeLimit``, or a :class:`ConditionMixture`) receives ``a * tau_PD`` with ``a`` the
    low-passed ``min(u, b)`` (``relative``: ``u * b``) (starting at rest at the episode's first
    decision), exactly as :class:`~controllers.adapter.PDAdapter` with
    :meth:`~controllers.adapter.AdapterConfig.safe` computes it. The rewards of the ``repeat``
    steps are summed, less the smoothness penalty.
    ``info["scale"]`` is the last step's scale, ``info["smoothness_penalty"]`` the decision's.
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        bounds: tuple[float, float],
        kp: tuple[float, float],
        kd: tuple[float, float],
        repeat: int,
        smoothness_weight: float,
        relative: bool = False,
        gravity: bool = False,
        residual: bool = False,
        feedforward: bool = False,
        wearer_share: bool = False,
        base_inputs: bool = False,
        strap_lead: float = 0.0,
    ) -> None:
        super().__init__(env)
        from controllers.smoothness import HF_CUTOFF_HZ

        config = env.unwrapped.config  # type: ignore[attr-defined]
        self._configure(config, bounds, kp, kd)  # action mode, finite bounds, gains
        lo, hi = self.bounds
        # the torque structure's rules are the deployed adapter's (one place: AdapterConfig)
        AdapterConfig.safe(
            relative,
            gravity=gravity,
            residual=residual,
            feedforward=feedforward,
            wearer_share=wearer_share,
            base_inputs=base_inputs,
            strap_lead=strap_lead,
        )
        if residual:
            ok, expected = -1.0 <= lo < hi <= 1.0, "-1 <= low < high <= 1 (a fraction of the limit)"
        else:
            ok = 0.0 <= lo < hi and (hi <= 1.0 or not relative)
            expected = "0 <= low < high" + (" <= 1 (a fraction of the bound)" if relative else "")
        if not ok:
            raise ParameterError(f"bounds={bounds!r}: expected {expected}")
        self.relative = bool(relative)
        self.residual = bool(residual)
        self._limit = np.asarray(config.device.torque_limit, dtype=np.float64)
        self.gravity = bool(gravity)
        self._gravity: tuple[Any, Any] | None = None
        self.feedforward = bool(feedforward)
        self.wearer_share = bool(wearer_share)
        self.base_inputs = bool(base_inputs)
        self.strap_lead = float(strap_lead)
        self._feedforward: ComputedTorque | None = None
        self._info: dict[str, Any] = {}
        if not (np.isfinite(smoothness_weight) and smoothness_weight >= 0.0):
            raise ParameterError(f"smoothness_weight={smoothness_weight!r} must be >= 0")
        self.repeat = int(repeat)
        self.smoothness_weight = float(smoothness_weight)
        self.action_space = spaces.Box(lo, hi, (2,), dtype=np.float32)
        if self.base_inputs:  # the estimator's state after the observation
            from controllers.wearer_share import ESTIMATOR_INPUT_BOUNDS

            inner = env.observation_space
            assert isinstance(inner, spaces.Box)
            extra_low, extra_high = (np.array(b, dtype=np.float32) for b in ESTIMATOR_INPUT_BOUNDS)
            self.observation_space = spaces.Box(
                np.concatenate([inner.low, extra_low]),
                np.concatenate([inner.high, extra_high]),
                dtype=np.float32,
            )
        self._highpass = HighPass(HF_CUTOFF_HZ, float(config.control_dt))
        cutoff = RESIDUAL_CUTOFF_HZ if residual else SCALE_CUTOFF_HZ
        self._smoother = ScaleSmoother(cutoff, float(config.control_dt))
        self._bound = np.ones(2)
        self._prev: np.ndarray | None = None
        self._obs: np.ndarray | None = None

    @property
    def bound(self) -> np.ndarray:
        """The current episode's certified bound (hip, knee)."""
        return self._bound

    def _base(self) -> ExoLeaderFollowerEnv:
        return self.env.unwrapped  # type: ignore[return-value]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        base = self._base()
        self._bound = episode_bound(base, self.kp, self.kd)
        if self.gravity:
            model = base.episode.model.model
            self._gravity = (model, model.createData())
        if self.feedforward:
            self._feedforward = feedforward_model(
                base, self.wearer_share, strap_lead=self.strap_lead, kp=self.kp
            )
        self._prev = None
        self._obs = obs
        self._info = info
        self._highpass.reset()
        info["bound"] = self._bound.copy()
        return self._seen(obs), info

    def _seen(self, obs: np.ndarray) -> np.ndarray:
        """What the policy reads: the observation, and with :attr:`base_inputs` the share
        estimator's state after it (as :class:`~controllers.adapter.PDAdapter` gives it)."""
        if not self.base_inputs:
            return obs
        share = cast("WearerShareCT", self._feedforward)
        extra = share.estimator_inputs().astype(np.float32)
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (2,):
            raise ShapeError(f"action has shape {u.shape}; expected (2,) (hip, knee)")
        if not self._in_bounds(u):
            lo, hi = self.bounds
            raise ParameterError(f"action={u.tolist()} outside the bounds [{lo}, {hi}]")
        if self._obs is None:
            raise ParameterError("step() before reset()")
        if self.residual:
            decision = u * self._limit  # the residual torque [N m]
        else:
            decision = u * self._bound if self.relative else np.minimum(u, self._bound)
        if self._prev is None:
            self._smoother.reset(np.zeros(2) if self.residual else decision)
        weight = self.smoothness_weight
        total, penalty = 0.0, 0.0
        obs, terminated, truncated = self._obs, False, False
        info: dict[str, Any] = self._info
        scale = decision
        pd_scale = np.minimum(1.0, self._bound)
        for _ in range(self.repeat):
            residual = self._smoother.step(decision) if self.residual else None
            scale = pd_scale if residual is not None else self._smoother.step(decision)
            tau = scale * self._pd(obs)
            if self._gravity is not None:
                tau = tau + gravity_torque(*self._gravity, obs[0:2])
            if self._feedforward is not None:
                tau = tau + desired_feedforward(self._feedforward, obs, info)
            if residual is not None:
                tau = tau + residual
            if self._feedforward is not None:
                tau = self._feedforward.command(tau)
            obs, reward, terminated, truncated, info = self.env.step(tau)
            high = self._highpass(np.asarray(info.get("tau_applied", tau)))
            cost = weight * float(high @ high)
            penalty += cost
            total += float(reward) - cost
            if terminated or truncated:
                break
        self._prev = decision
        self._obs = obs
        self._info = info
        info["scale"] = scale
        info["smoothness_penalty"] = penalty
        return self._seen(obs), total, terminated, truncated, info


def task_env(task: TaskConfig) -> gym.Env[np.ndarray, np.ndarray]:
    """The task's env before the adapter: a :class:`ConditionMixture` over its conditions, or
    its own env in a ``TimeLimit``."""
    if task.conditions:
        return ConditionMixture(mixture_configs(task))
    config = task.env_config()
    return gym.wrappers.TimeLimit(
        ExoLeaderFollowerEnv(config), max_episode_steps=config.max_episode_steps
    )


def safe_env(task: TaskConfig, repeat: int) -> SafeAdapterWrapper:
    """The safe task on one env (:func:`task_env` in :class:`SafeAdapterWrapper`), a decision
    every ``repeat`` control steps: what TD3 and PPO train on; the torque structure the
    deployed adapter runs (:meth:`~controllers.adapter.AdapterConfig.for_task`)."""
    options = AdapterConfig.for_task(task.safety, task.base, task.strap_lead)
    if options is None:
        raise ParameterError(f"safety={task.safety!r}: the paper's task is not a safe task")
    return SafeAdapterWrapper(
        task_env(task),
        task.bounds,
        task.kp,
        task.kd,
        repeat,
        task.smoothness_weight,
        relative=options.scale_relative,
        gravity=options.gravity,
        residual=options.residual,
        feedforward=options.feedforward,
        wearer_share=options.wearer_share,
        base_inputs=options.base_inputs,
        strap_lead=options.strap_lead,
    )


def mixture_configs(task: TaskConfig) -> list[tuple[str, EnvConfig]]:
    """``(condition, env config)`` of the task's condition set, with the task's reward."""
    if task.conditions == "":
        return [("task", task.env_config())]
    from controllers.suite import TRAINING_SETS, condition

    out = []
    for name in TRAINING_SETS[task.conditions]:
        cfg = condition(name).env_config(task.episode_duration)
        cfg = replace(
            cfg,
            reward_mode=task.reward,
            reward_scale=task.reward_scale,
            episode_duration=task.episode_duration,
            tracking_joints=task.tracking_joints,
            interaction_weight=task.interaction_weight,
        )
        out.append((name, cfg))
    return out


class ConditionMixture(gym.Env[np.ndarray, np.ndarray]):
    """One leader-follower env per condition; each reset draws one from its seed.

    The condition of the episode with seed ``s`` is ``default_rng(s).integers(n)`` (so a
    resumed run replays the same draws); ``unwrapped`` is the drawn env (its ``config``,
    ``episode``). Every env is wrapped in its own ``TimeLimit``.
    """

    def __init__(self, configs: list[tuple[str, EnvConfig]]) -> None:
        if not configs:
            raise ParameterError("ConditionMixture needs at least one condition")
        self.names = [name for name, _ in configs]
        self.envs = [
            gym.wrappers.TimeLimit(ExoLeaderFollowerEnv(c), max_episode_steps=c.max_episode_steps)
            for _, c in configs
        ]
        first = self.envs[0]
        shapes = {e.observation_space.shape for e in self.envs}
        if len(shapes) != 1:
            raise ShapeError(
                f"the conditions' observations differ in shape: {sorted(map(str, shapes))}"
            )
        self.observation_space = first.observation_space
        self.action_space = first.action_space
        self.current = 0

    @property
    def unwrapped(self) -> ExoLeaderFollowerEnv:
        env = self.envs[self.current].unwrapped
        assert isinstance(env, ExoLeaderFollowerEnv)
        return env

    @property
    def condition(self) -> str:
        """The current episode's condition."""
        return self.names[self.current]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.current = int(np.random.default_rng(seed).integers(len(self.envs)))
        obs, info = self.envs[self.current].reset(seed=seed, options=options)
        info["condition"] = self.condition
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.envs[self.current].step(action)
        return obs, float(reward), terminated, truncated, info


def mixture_validation(controller: Controller, task: TaskConfig, episodes: int) -> dict[str, Any]:
    """Validation over the task's conditions: episode ``i`` on condition ``i mod n``; the
    errors on the joints the task's reward tracks (``tracking_joints``: in cuffs, the person's).

    The figures of :func:`controllers.evaluation.validation_metrics` pooled over the episodes,
    plus ``torque_hf_fraction`` per joint (pooled) and ``chatter_events``; with cuffed episodes
    ``cuff_force_rms_n``, each cuff's force magnitude RMS over them, summed over the two cuffs.
    """
    from controllers.evaluation import evaluate_controller, validation_seed
    from controllers.smoothness import chatter_events, hf_power

    configs = mixture_configs(task)
    errors, returns, rom = [], [], 0
    high = np.zeros(2)
    power = np.zeros(2)
    chatter = 0
    forces = []
    for i in range(episodes):
        _, cfg = configs[i % len(configs)]
        res = evaluate_controller(controller, cfg, [validation_seed(i)])
        r = res["rollouts"][0]
        person = task.tracking_joints == "person" and "q_human" in r.extras
        errors.append(r.q_des - r.extras["q_human"] if person else r.error)
        returns.append(res["return_mean"])
        rom += int(res["rom_violations"])
        h, t = hf_power(r.tau_applied, cfg.control_dt)
        high += np.asarray(h)
        power += np.asarray(t)
        chatter += int(np.sum(chatter_events(r.tau_applied, cfg.control_dt)))
        if "cuff_force_magnitude" in r.extras:
            forces.append(np.asarray(r.extras["cuff_force_magnitude"]))
    err = np.concatenate(errors)
    hip, knee = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    hf = np.divide(high, power, out=np.zeros(2), where=power > 0)
    cuffs = {}
    if forces:
        rms = np.sqrt(np.mean(np.concatenate(forces) ** 2, axis=0))
        cuffs["cuff_force_rms_n"] = float(rms.sum())
    return {
        **cuffs,
        "rmse_hip_deg": float(hip),
        "rmse_knee_deg": float(knee),
        "rmse_sum_deg": float(hip + knee),
        "return_mean": float(np.mean(returns)),
        "rom_violations": rom,
        "hf_fraction_hip": float(hf[0]),
        "hf_fraction_knee": float(hf[1]),
        "chatter_events": chatter,
    }


def task_validation(controller: Controller, task: TaskConfig, episodes: int) -> dict[str, Any]:
    """The trainers' validation: :func:`mixture_validation` for a safe task or a condition set,
    :func:`controllers.evaluation.validation_metrics` (unchanged) for the paper's task."""
    if task.safety == "none" and not task.conditions:
        from controllers.evaluation import validation_metrics

        return validation_metrics(controller, task.env_config(), episodes)
    return mixture_validation(controller, task, episodes)


def admissible(val: dict[str, Any], pd: dict[str, Any], force_budget: float = 0.0) -> bool:
    """Whether a validation may be kept as the best policy.

    The paper's task (no HF figures in the validation): always. The safe task: its torque is
    PD-like (no chatter, HF fraction <= 2x PD's on each joint) and it tracks better than PD on
    the same episodes: an early, near-PD-gain policy is smooth but no adapter worth keeping
    (one such validation was the only admissible one of a short run, and was kept, at 1.5x
    PD's error, over later ones at 0.75-0.82x a little above the HF rule). With
    ``force_budget`` > 0 and cuffed validation episodes, also its cuff force RMS at most that
    many times PD's (:attr:`EvaluationConfig.cuff_force_budget
    <controllers.learning.config.EvaluationConfig.cuff_force_budget>`). With none admissible
    the run keeps its last validated policy (:class:`~controllers.learning.run.TrainingRun`).
    """
    if "hf_fraction_hip" not in val:
        return True
    force, pd_force = val.get("cuff_force_rms_n"), pd.get("cuff_force_rms_n")
    over_budget = (
        force_budget > 0.0
        and force is not None
        and pd_force is not None
        and force > force_budget * pd_force
    )
    if over_budget:  # the cuffs' force budget (issue 13's box)
        return False
    if int(val.get("chatter_events", 0)) > 0:
        return False
    if "rmse_sum_deg" in pd and not val["rmse_sum_deg"] < pd["rmse_sum_deg"]:
        return False
    for j in ("hip", "knee"):
        mine, ref = val.get(f"hf_fraction_{j}"), pd.get(f"hf_fraction_{j}")
        if mine is not None and ref is not None and mine > HF_ADMISSIBLE_RATIO * ref:
            return False
    return True
