"""The learned PD adapter: ``tau = a * tau_PD`` per joint, ``a = policy(obs)`` (paper, sec. 3.2).

``policy`` is any callable mapping a flat observation to the scale ``a`` (hip, knee): a torch
module (run on the CPU in inference mode, float32, no gradients), or a plain function. A
:class:`~controllers.learning.networks.ScalePolicy` is run through its NumPy snapshot
(:class:`~controllers.learning.networks.NumpyScalePolicy`, taken when the adapter is built), which
is about four times faster for one observation. A scale
outside the bounds is an error, never clipped: a policy must respect the bounds it was trained
with (:class:`~controllers.learning.networks.ScalePolicy` does by construction).

Two safety options (:class:`AdapterConfig`, both off by default so the shipped checkpoints and
the demo figures are unchanged):

* ``stability_bound``: the policy's scale is clipped to ``[low, min(high, b_j)]`` per joint, with
  ``b`` the certified bound of :func:`controllers.stability.stability_bound`. The bound is a
  property of the device and its wearer's model, not a user input, so clipping the *policy's
  output* to it is the device limit at work (as the torque limit saturates the command), not a
  silent change of what a user asked for.
* ``scale_interpolation="linear"``: between two decisions the scale moves linearly from the
  previous decision to the new one over the ``hold_steps`` steps, so the adapter itself never
  makes the torque jump (``"hold"``, the default, holds each decision as trained).

:meth:`AdapterConfig.safe` is the safe adapters' options (:mod:`controllers.learning.safe_task`):
the bound of each episode's wearer, and ``scale_interpolation="lowpass"`` (every control step the
scale follows the latest decision through a critically damped 3 Hz filter,
:class:`ScaleSmoother`); optionally the policy's output as a fraction of the bound
(``scale_relative``) and the wearer's gravity torque added (``gravity``). A checkpoint trained on
the safe task gets them from :func:`controllers.registry.td3_adapter`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch

from controllers.base import Controller, gain_pair
from controllers.filters import ScaleSmoother
from controllers.learning.checkpoint import load_checkpoint
from controllers.learning.networks import NumpyScalePolicy, ScalePolicy
from exo_pin.conventions import CONTROL_RATE, PAPER_KD, PAPER_KP, TD3_BOUNDS
from exo_pin.exceptions import CheckpointError, ParameterError, ShapeError
from exo_pin.sim.wrappers import pd_torque

if TYPE_CHECKING:
    from controllers.computed_torque import ComputedTorque
    from controllers.wearer_share import WearerShareCT
    from exo_pin.model.leg import ExoLegModel
    from exo_pin.model.parameters import LegParameters
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Margin allowed on the bounds for float32 rounding.
BOUND_TOLERANCE = 1e-5
#: Ways the scale goes from one decision to the next.
SCALE_INTERPOLATIONS = ("hold", "linear", "lowpass")
#: Cut-off of the ``"lowpass"`` scale filter [Hz]: well below the 25 Hz the HF metric counts.
SCALE_CUTOFF_HZ = 3.0
#: Cut-off of the residual adapter's torque filter [Hz] (:attr:`AdapterConfig.residual`): above
#: the gait's main harmonics (a 1.1 s stride's first five are below 4.6 Hz), a 50 Hz decision
#: ripple attenuated about 40 times.
RESIDUAL_CUTOFF_HZ = 8.0
#: The longest measurement delay [control periods] the stability certificate covers
#: (:attr:`controllers.stability.LoopModel.delay_steps`).
MAX_CERTIFIED_DELAY = 10
#: Loops the stability bound may be computed for (:class:`controllers.stability.LoopModel`).
STABILITY_LOOPS = ("device", "simulator")


@dataclass(frozen=True)
class AdapterConfig:
    """Safety options of :class:`PDAdapter` (module docstring); the defaults are today's adapter.

    Attributes:
        stability_bound: Clip the policy's scale to the certified stability bound per joint.
        stability_margin: Model-error margin of the bound: the leg's inertia may be this much
            below the model's [-] (:func:`controllers.stability.stability_bound`).
        stability_loop: ``"device"`` (one period of read-compute-write delay, as a real loop
            has) or ``"simulator"`` (no delay, as :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`).
        stability_model: The model the bound is computed on (nominal or identified); ``None``:
            the env's configured subject when it is fixed, or, when subjects are drawn, the
            lightest leg the distribution can draw (smallest mass and height, every segment
            factor at ``1 - scatter``) - never the drawn subject itself.
        scale_interpolation: ``"hold"``, ``"linear"`` or ``"lowpass"`` (every control step the
            scale follows the latest decision through :class:`ScaleSmoother`).
        scale_cutoff_hz: Cut-off of the ``"lowpass"`` filter [Hz].
        gravity: Add the gravity torque ``G(q)`` of the wearer's identified model at the
            measured angles, unscaled (a model-aware base: ``tau = a tau_PD + G(q)``, issue 17);
            needs ``stability_model="episode"`` (the same model as the bound).
        feedforward: Add computed torque's feed-forward on the desired trajectory,
            ``RNEA(q_d, v_d, a_d) + D v_d + F tanh(v_d / s)`` of the wearer's identified model
            (:meth:`controllers.computed_torque.ComputedTorque.feedforward`), unscaled
            (``task.base="ct"``: ``tau = a tau_PD + tau_ff``); it reads ``q_des``, ``v_des`` and
            ``a_des`` from the step's info and, depending on the reference only, leaves the
            certified loop (PD at the scale) unchanged. Needs ``stability_model="episode"``;
            excludes ``gravity`` (its feed-forward already holds ``G``).
        wearer_share: With ``feedforward``, leave the wearer the share of it they are estimated
            to give (``task.base="ctw"``: the feed-forward of
            :class:`controllers.wearer_share.WearerShareCT`, its estimator fed the whole torque
            the adapter sends).
        base_inputs: With ``wearer_share``, the policy reads the share estimator's state
            after the observation (``task.base="ctw_est"``,
            :meth:`controllers.wearer_share.WearerShareCT.estimator_inputs`).
        strap_lead: With ``wearer_share`` and a cuffed wearer, the feed-forward also leads the
            PD's reference by this share of the straps' stretch, in ``[0, 1]``, 0 off
            (``task.base="ctw_cuffs_est"`` with ``task.strap_lead``,
            :meth:`controllers.wearer_share.WearerShareCT.strap_lead`); nothing without cuffs.
        scale_relative: The policy's output is a fraction of the bound, not the scale: the
            scale is ``u * b_j`` (the safe task, :mod:`controllers.learning.safe_task`); needs
            ``stability_bound``.
        residual: The policy's output ``u`` (within the bounds, a sub-range of ``[-1, 1]``) is a
            residual torque, ``u_j`` times joint ``j``'s torque limit, added to the PD torque at
            the scale ``min(1, b_j)`` (PD itself, or its certified bound where that is lower):
            ``tau = min(1, b) tau_PD [+ G(q)] + r``, ``r`` the decisions through a critically
            damped :data:`RESIDUAL_CUTOFF_HZ` low-pass (issue 17's bounded, rate-limited
            residual); needs ``stability_bound`` and the ``"lowpass"`` interpolation.

    ``stability_model="episode"`` takes each episode's wearer as an identification would return
    it (``exo identify`` recovers the parameters within 0.1 %, ``docs/identification.md``), as
    the safe task trains with; the margin covers the model error. Its bound is that of the loop
    the adapter runs in: ``stability_loop`` names the loop it was trained in (the simulator's,
    no delay), and the adapter's :attr:`~controllers.base.Controller.measurement_delay` (``exo
    evaluate --latency``, the runtime's bus latency) adds the read-compute-write delay, which
    about halves it (0.93 against 1.86 on the default wearer).
    """

    stability_bound: bool = False
    stability_margin: float = 0.2
    stability_loop: str = "device"
    stability_model: LegParameters | ExoLegModel | str | None = None
    scale_interpolation: str = "hold"
    scale_relative: bool = False
    scale_cutoff_hz: float = SCALE_CUTOFF_HZ
    gravity: bool = False
    residual: bool = False
    feedforward: bool = False
    wearer_share: bool = False
    base_inputs: bool = False
    strap_lead: float = 0.0

    @classmethod
    def for_task(
        cls, safety: str, base: str = "pd", strap_lead: float | None = None
    ) -> AdapterConfig | None:
        """The options a run with ``task.safety = safety``, ``task.base = base`` and
        ``task.strap_lead = strap_lead`` (``None``: its default, ``ctw_cuffs``'s) trains with
        (``None``: the paper's task); what every loader of a checkpoint or an export runs it
        with."""
        from controllers.learning.config import (
            BASE_INPUTS,
            FEEDFORWARD_BASES,
            SHARE_BASES,
            STRAP_BASES,
        )
        from controllers.wearer_share import STRAP_COMPLIANCE

        if safety == "none":
            return None
        return cls.safe(
            safety == "fraction",
            gravity=base == "pdg",
            residual=safety == "residual",
            feedforward=base in FEEDFORWARD_BASES,
            wearer_share=base in SHARE_BASES,
            base_inputs=base in BASE_INPUTS,
            strap_lead=(STRAP_COMPLIANCE if strap_lead is None else strap_lead)
            if base in STRAP_BASES
            else 0.0,
        )

    @classmethod
    def safe(
        cls,
        relative: bool = False,
        gravity: bool = False,
        residual: bool = False,
        feedforward: bool = False,
        wearer_share: bool = False,
        base_inputs: bool = False,
        strap_lead: float = 0.0,
    ) -> AdapterConfig:
        """The options the safe task trains with: the bound of each episode's wearer in the
        simulator's loop, 20 % margin, the 3 Hz low-pass scale filter; the policy's output the
        scale, clipped to the bound (``task.safety="bound"``), or with ``relative`` a fraction
        of the bound (``task.safety="fraction"``), or with ``residual`` a residual torque over
        PD (``task.safety="residual"``); with ``gravity`` plus ``G(q)`` (``task.base="pdg"``),
        with ``feedforward`` plus computed torque's feed-forward (``task.base="ct"``), with
        ``wearer_share`` less the wearer's estimated share of it (``task.base="ctw"``), with
        ``strap_lead`` leading a cuffed wearer's straps (``task.base="ctw_cuffs_est"``)."""
        return cls(
            stability_bound=True,
            stability_margin=0.2,
            stability_loop="simulator",
            stability_model="episode",
            scale_interpolation="lowpass",
            scale_relative=relative,
            gravity=gravity,
            residual=residual,
            feedforward=feedforward,
            wearer_share=wearer_share,
            base_inputs=base_inputs,
            strap_lead=strap_lead,
        )

    def __post_init__(self) -> None:
        cutoff = self.scale_cutoff_hz
        if isinstance(cutoff, bool) or not isinstance(cutoff, int | float) or not cutoff > 0.0:
            raise ParameterError(f"scale_cutoff_hz={cutoff!r} must be a number > 0 [Hz]")
        if isinstance(self.stability_model, str) and self.stability_model != "episode":
            raise ParameterError(
                f"stability_model={self.stability_model!r}: expected 'episode', a model, "
                "parameters or None"
            )
        if self.gravity and self.stability_model != "episode":
            raise ParameterError(
                "gravity=True needs stability_model='episode' (G comes from the wearer's "
                "identified model, the bound's)"
            )
        if self.feedforward and (self.stability_model != "episode" or self.gravity):
            raise ParameterError(
                "feedforward=True needs stability_model='episode' (the feed-forward comes from "
                "the wearer's identified model, the bound's) and gravity=False (the "
                "feed-forward already holds G)"
            )
        if self.wearer_share and not self.feedforward:
            raise ParameterError("wearer_share=True needs feedforward=True")
        if self.base_inputs and not self.wearer_share:
            raise ParameterError("base_inputs=True needs wearer_share=True (the share estimator)")
        from controllers.wearer_share import check_strap_gain

        check_strap_gain("strap_lead", self.strap_lead)
        if self.strap_lead and not self.wearer_share:
            raise ParameterError(
                f"strap_lead={self.strap_lead!r} needs wearer_share=True (the lead leaves the "
                "wearer's share)"
            )
        if self.scale_relative and not self.stability_bound:
            raise ParameterError("scale_relative=True needs stability_bound=True")
        if self.residual and (
            not self.stability_bound or self.scale_relative or self.scale_interpolation != "lowpass"
        ):
            raise ParameterError(
                "residual=True needs stability_bound=True, scale_relative=False and "
                "scale_interpolation='lowpass'"
            )
        if self.stability_model == "episode" and (
            self.stability_loop != "simulator" or self.stability_margin != 0.2
        ):
            raise ParameterError(
                "stability_model='episode' is the safe task's bound: "
                "stability_loop='simulator', stability_margin=0.2"
            )
        if self.scale_interpolation not in SCALE_INTERPOLATIONS:
            raise ParameterError(
                f"scale_interpolation={self.scale_interpolation!r} must be one of "
                f"{SCALE_INTERPOLATIONS}"
            )
        if self.stability_loop not in STABILITY_LOOPS:
            raise ParameterError(
                f"stability_loop={self.stability_loop!r} must be one of {STABILITY_LOOPS}"
            )
        if not 0.0 <= self.stability_margin < 1.0:
            raise ParameterError(f"stability_margin={self.stability_margin!r} must be in [0, 1)")


class PDAdapter(Controller):
    """PD torque (eq. 7) scaled per joint by a policy's output.

    Args:
        policy: Observation (float32 array or tensor of shape (n,)) -> scale (2,).
        bounds: ``(low, high)`` of the scale the policy was trained with.
        kp: PD proportional gains (hip, knee) [N m/rad].
        kd: PD derivative gains (hip, knee) [N m s/rad].
        name: Label for reports.
        hold_steps: Query the policy every this many control steps (from the episode's first)
            and hold its scale in between, as the policy was trained
            (:attr:`controllers.learning.td3.TD3Config.action_repeat`); the PD torque is recomputed
            every step.
        config: Safety options (:class:`AdapterConfig`; default: none, today's adapter).
        nominal: With ``config.stability_model="episode"``, a fixed model of the wearer (e.g. an
            identified URDF, ``td3_ctw:FILE``) in place of each episode's identified one: the
            model-aware base's terms and the certified bound come from it. ``None``: the
            episode's.
    """

    def __init__(
        self,
        policy: Callable[[Any], Any],
        bounds: tuple[float, float] = TD3_BOUNDS,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
        name: str = "adapter",
        hold_steps: int = 1,
        config: AdapterConfig | None = None,
        nominal: ExoLegModel | LegParameters | None = None,
    ) -> None:
        if not callable(policy):
            raise ParameterError(f"policy is a {type(policy).__name__}; expected a callable")
        lo, hi = float(bounds[0]), float(bounds[1])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ParameterError(f"bounds={bounds!r} must be finite with low < high")
        if isinstance(hold_steps, bool) or not isinstance(hold_steps, int) or hold_steps < 1:
            raise ParameterError(f"hold_steps={hold_steps!r} must be an integer >= 1")
        self.hold_steps = hold_steps
        self.config = config if config is not None else AdapterConfig()
        if nominal is not None:
            from exo_pin.model.leg import ExoLegModel, load_model
            from exo_pin.model.parameters import LegParameters

            if not isinstance(nominal, ExoLegModel | LegParameters):
                raise ParameterError(
                    f"nominal is a {type(nominal).__name__}; expected None, ExoLegModel or "
                    "LegParameters"
                )
            if self.config.stability_model != "episode":
                raise ParameterError(
                    "nominal needs config.stability_model='episode' (the safe task's options; "
                    "it replaces the episode's identified model), got "
                    f"{self.config.stability_model!r}"
                )
            if isinstance(nominal, LegParameters):
                nominal = load_model(nominal)
        self.nominal: ExoLegModel | None = nominal
        if self.config.residual and not -1.0 <= lo < hi <= 1.0:
            raise ParameterError(
                f"bounds={bounds!r}: a residual is a fraction of the torque limit, within [-1, 1]"
            )
        self.scale_high: np.ndarray | None = None
        self.last_residual: np.ndarray | None = None
        self._limit = np.ones(2)
        self._pd_scale = np.ones(2)
        self._bounds_cache: dict[Any, np.ndarray] = {}
        self._prev_decision: np.ndarray | None = None
        self._decision: np.ndarray | None = None
        self._calls = 0
        self._dt = 1.0 / CONTROL_RATE
        self._smoother: ScaleSmoother | None = None
        self._gravity: tuple[Any, Any] | None = None
        self._feedforward: ComputedTorque | None = None
        self.policy = policy
        self.bounds = (lo, hi)
        self.kp = gain_pair("kp", kp)
        self.kd = gain_pair("kd", kd)
        self.name = name
        self.last_scale = None
        self._torch = isinstance(policy, torch.nn.Module)
        self._fast: Callable[[np.ndarray], np.ndarray] | None = None
        if isinstance(policy, ScalePolicy):
            self._fast = NumpyScalePolicy(policy)
        if self._torch:
            cast(torch.nn.Module, policy).eval()
            policy_bounds = getattr(policy, "bounds", None)
            if policy_bounds is not None and not np.allclose(policy_bounds, self.bounds):
                raise ParameterError(
                    f"policy bounds {list(policy_bounds)} differ from bounds={list(self.bounds)}"
                )

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        self._dt = float(env.config.control_dt)
        self._calls = 0
        self._prev_decision = self._decision = None
        self.scale_high = self._stability_high(env) if self.config.stability_bound else None
        if self.config.residual:  # PD at its certified bound where that is below 1
            assert self.scale_high is not None  # residual needs stability_bound (AdapterConfig)
            self._pd_scale = np.minimum(1.0, self.scale_high)
        self._gravity = None
        if self.config.gravity:
            # the wearer as identified (AdapterConfig), or the fixed nominal model
            model = (env.episode.model if self.nominal is None else self.nominal).model
            self._gravity = (model, model.createData())
        self._feedforward = (
            feedforward_model(
                env, self.config.wearer_share, self.nominal, self.config.strap_lead, self.kp
            )
            if self.config.feedforward
            else None
        )
        self._limit = np.asarray(env.config.device.torque_limit, dtype=np.float64)
        self.last_residual = None
        features = getattr(self.policy, "features", None)
        needed = getattr(features, "preview_points", None)
        if needed is not None and needed != self.preview_points:
            raise ParameterError(
                f"{self.name}: the policy was trained with preview_points={needed}; the env has "
                f"preview_points={self.preview_points}"
            )

    def scale(self, obs: np.ndarray) -> np.ndarray:
        """The policy's scale ``a`` (hip, knee) for one observation, checked against the bounds."""
        if self._fast is not None:
            scale = self._fast(obs)
        elif self._torch:
            with torch.inference_mode():
                out = self.policy(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
            scale = out.numpy().astype(np.float64)
        else:
            scale = np.asarray(self.policy(obs), dtype=np.float64)
        if scale.shape != (2,):
            raise ShapeError(f"{self.name}: policy returned shape {scale.shape}; expected (2,)")
        lo, hi = self.bounds
        hip, knee = float(scale[0]), float(scale[1])  # NaN fails both comparisons
        low, high = lo - BOUND_TOLERANCE, hi + BOUND_TOLERANCE
        if not (low <= hip <= high and low <= knee <= high):
            raise ParameterError(
                f"{self.name}: policy scale {scale.tolist()} is outside the bounds [{lo}, {hi}]"
            )
        return scale

    @property
    def _raw_bound(self) -> bool:
        """The bound itself is kept (the output is a fraction of it, or a residual over PD)."""
        return self.config.scale_relative or self.config.residual

    def _stability_high(self, env: ExoLeaderFollowerEnv) -> np.ndarray:
        """``min(high, b_j)`` per joint for this episode's nominal model (cached per model)."""
        from controllers.stability import LoopModel, stability_bound

        model = self.config.stability_model
        if model == "episode":
            from controllers.stability import episode_bound

            delay = self.measurement_delay
            if delay > MAX_CERTIFIED_DELAY:
                raise ParameterError(
                    f"{self.name}: no certified stability bound for a loop whose measurements "
                    f"arrive {delay} control periods late (the certificate covers 0-"
                    f"{MAX_CERTIFIED_DELAY}); lower the latency or run a controller without one"
                )
            bound = episode_bound(env, self.kp, self.kd, delay, self.nominal)
            return bound if self._raw_bound else np.minimum(self.bounds[1], bound)
        if model is None:
            model = nominal_model(env)
        leg = getattr(model, "parameters", model)
        key = (leg, self.config.stability_margin, self.config.stability_loop)
        if key not in self._bounds_cache:
            from exo_pin.model.leg import ExoLegModel, load_model

            exo = model if isinstance(model, ExoLegModel) else load_model(model)
            loop_kind = (
                LoopModel.simulator if self.config.stability_loop == "simulator" else LoopModel
            )
            loop = loop_kind(dt=env.config.control_dt, kp=tuple(self.kp), kd=tuple(self.kd))
            certified = stability_bound(exo, loop, self.config.stability_margin)
            self._bounds_cache[key] = np.array(certified.per_joint)
        bound = self._bounds_cache[key]
        return bound if self._raw_bound else np.minimum(self.bounds[1], bound)

    def _decide(self, obs: np.ndarray) -> np.ndarray:
        scale = self.scale(obs)
        if self.config.residual:
            return scale * self._limit  # the residual torque the policy asks for [N m]
        if self.config.scale_relative and self.scale_high is not None:
            return scale * self.scale_high  # a fraction of the certified bound
        if self.scale_high is not None:
            scale = np.minimum(scale, self.scale_high)  # the device's stability limit
        return scale

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        arr = self._check_obs(obs)
        phase = self._calls % self.hold_steps
        if phase == 0 or self._decision is None:
            self._prev_decision = self._decision
            # the policy reads the layout's observation (what it was trained on), not the
            # values after it (the cuff force sensor's, when the env has one)
            seen = arr[: arr.size - self._extra_obs] if self._extra_obs else arr
            if self.config.base_inputs:  # the base's estimator state after the observation
                share = cast("WearerShareCT", self._feedforward)
                seen = np.concatenate([seen, share.estimator_inputs()])
            self._decision = self._decide(seen)
        mode = self.config.scale_interpolation
        if self.config.residual:
            if self._smoother is None or self._calls == 0:
                self._smoother = ScaleSmoother(RESIDUAL_CUTOFF_HZ, self._dt)
                self._smoother.reset(np.zeros(2))  # no residual before the first decision
            self.last_residual = self._smoother.step(self._decision)
            self.last_scale = self._pd_scale
        elif mode == "lowpass":
            if self._smoother is None or self._calls == 0:
                self._smoother = ScaleSmoother(self.config.scale_cutoff_hz, self._dt)
                self._smoother.reset(self._decision)
            self.last_scale = self._smoother.step(self._decision)
        elif mode == "linear" and self._prev_decision is not None:
            w = (phase + 1) / self.hold_steps
            self.last_scale = self._prev_decision + w * (self._decision - self._prev_decision)
        else:
            self.last_scale = self._decision
        self._calls += 1
        scale = self.last_scale
        tau = scale * pd_torque(arr, self.preview_points, self.kp, self.kd)
        if self._gravity is not None:
            tau = tau + gravity_torque(*self._gravity, arr[0:2])
        if self._feedforward is not None:
            tau = tau + desired_feedforward(self._feedforward, arr, info)
        if self.last_residual is not None:
            tau = tau + self.last_residual
        if self._feedforward is not None:
            tau = self._feedforward.command(tau)
        return tau


def feedforward_model(
    env: ExoLeaderFollowerEnv,
    wearer_share: bool = False,
    nominal: ExoLegModel | None = None,
    strap_lead: float = 0.0,
    kp: Any = None,
) -> ComputedTorque:
    """Computed torque on the episode's wearer as identified (``env.episode.model``, or the fixed
    ``nominal``), reset on ``env``: the model-aware base's feed-forward
    (:attr:`AdapterConfig.feedforward`); with ``wearer_share`` the share-estimating one
    (:class:`~controllers.wearer_share.WearerShareCT`), with ``strap_lead`` > 0 on a cuffed
    wearer leading the straps by that share as ``ctw_cuffs`` (its feed-forward then holds the
    lead's ``Kp dq``, at the adapter's gains ``kp``)."""
    from controllers.computed_torque import ComputedTorque
    from controllers.wearer_share import WearerShareCT

    model = env.episode.model if nominal is None else nominal
    if not wearer_share:
        ct = ComputedTorque(nominal=model, name="feedforward")
    else:
        lead = float(strap_lead) if env.config.cuffs is not None else 0.0
        gains = None if kp is None else (float(kp[0]), float(kp[1]))
        ct = WearerShareCT(nominal=model, strap_compliance=lead, kp=gains, name="feedforward")
    ct.reset(env)
    return ct


def desired_feedforward(ct: ComputedTorque, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
    """``ct``'s feed-forward for this step [N m] (:meth:`ComputedTorque.step_feedforward
    <controllers.computed_torque.ComputedTorque.step_feedforward>`: a
    :class:`~controllers.wearer_share.WearerShareCT`'s less the wearer's share, its estimator
    stepped on ``obs``); the caller reports the step's whole torque with ``ct.command``."""
    missing = [key for key in ("q_des", "v_des", "a_des") if key not in info]
    if missing:
        raise ParameterError(
            f"the model-aware base needs the desired trajectory in the step's info; "
            f"{missing[0]!r} is missing (a runtime without it runs the PD base)"
        )
    return ct.step_feedforward(obs, info)


def gravity_torque(model: Any, data: Any, q: np.ndarray) -> np.ndarray:
    """``G(q)`` of a Pinocchio model [N m] (the model-aware base's term)."""
    import pinocchio as pin

    return np.asarray(pin.computeGeneralizedGravity(model, data, np.asarray(q, dtype=np.float64)))


def nominal_model(env: ExoLeaderFollowerEnv) -> LegParameters | ExoLegModel:
    """The model a device would have of the env's wearer (:attr:`AdapterConfig.stability_model`).

    A fixed subject (``EnvConfig.subject``, a parameters file or URDF the user gave as the
    wearer's model) is returned as the episode's model; with drawn subjects, the lightest leg
    the distribution can draw (smallest body mass and height, every segment factor at
    ``1 - scatter``), the conservative nominal of a device fitted to that population.
    """
    from exo_pin.model.parameters import subject_from_anthropometry

    dist = env.config.subjects
    if dist is None:
        return env.episode.model
    base = subject_from_anthropometry(dist.body_mass[0], dist.height[0], env.config.device)
    f = 1.0 - dist.scatter
    return base.replace(
        m_t=base.m_t * f, m_s=base.m_s * f, I_t=base.I_t * f, I_s=base.I_s * f,
        l_ct=base.l_ct * f, l_cs=base.l_cs * f,
        name=f"lightest of {dist}",
    )  # fmt: skip


def scale_policy_from_checkpoint(path: str | Path) -> tuple[ScalePolicy, dict[str, Any]]:
    """Rebuild a :class:`~controllers.learning.networks.ScalePolicy` from a checkpoint.

    The checkpoint's configuration must carry ``"policy"`` (``preview_points``, ``hidden``,
    ``kp``, ``kd``, ``torque_limit``) and ``"bounds"``, as
    :func:`controllers.learning.td3.train_td3`
    writes them; the weights are checked against the rebuilt network's shapes and bounds.

    Returns:
        The policy (eval mode) and the checkpoint's JSON (``config`` and ``metrics``).

    Raises:
        CheckpointError: missing or inconsistent file, configuration or tensors.
    """
    from controllers.learning.checkpoint import _read_sidecar

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    config = _read_sidecar(path).get("config", {})
    arch = config.get("policy")
    bounds = config.get("bounds")
    if not isinstance(arch, dict) or bounds is None:
        raise CheckpointError(
            f"checkpoint {str(path)!r}: its configuration lacks 'policy' or 'bounds'; not a "
            "scale-policy checkpoint"
        )
    try:
        policy = ScalePolicy(
            int(arch["preview_points"]),
            (float(bounds[0]), float(bounds[1])),
            hidden=tuple(int(h) for h in arch["hidden"]),
            kp=tuple(arch["kp"]),
            kd=tuple(arch["kd"]),
            torque_limit=tuple(arch["torque_limit"]),
            extra_inputs=int(arch.get("extra_inputs", 0)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint {str(path)!r}: bad 'policy' entry {arch!r}: {exc}"
        ) from exc
    ckpt = load_checkpoint(path, expected=policy.state_dict(), bounds=policy.bounds)
    policy.load_state_dict(ckpt.state_dict)
    policy.eval()
    return policy, {
        "config": ckpt.config,
        "metrics": ckpt.metrics,
        "hold_steps": int(arch.get("hold_steps", 1)),
    }
