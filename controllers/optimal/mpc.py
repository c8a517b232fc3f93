"""A preview MPC controller: receding-horizon BoxFDDP over the preview the device really has.

What it knows, and from where:

* **Preview.** The desired trajectory is the leader's motion of half a stride ago, so at control
  step ``k`` the device knows it up to ``k + reference.max_preview_steps`` (half a stride less
  the IMU latency and the reconstruction's 3-sample look-ahead: 245 steps, 0.49 s, at the
  default 1.1 s stride). The controller reads ``env.episode.reference.q / v`` at steps
  ``k .. k + H`` only, with ``H = horizon`` (default 0.2 s) and refuses a horizon beyond the
  causal preview.
* **Model.** The episode's subject model by default (as computed torque ``ct`` uses it), or its
  masses and inertias times ``1 + model_error``; the device's limits and joint friction (known
  actuator properties, as ``ct`` reads them).
* **Wearer.** The nominal passive stiffness and damping of the default scenario
  (:meth:`HumanConfig.default_scenario`, not the episode's), as a device would have them from a
  clinical test, plus an estimate of the rest from a disturbance observer
  (:class:`~controllers.optimal.wearer_estimate.WearerEstimate`): ``wearer="share"`` (default)
  models the wearer's torque as an online-estimated share of the desired motion's inverse
  dynamics, known over the whole preview; ``"observer"`` holds the low-passed unexplained torque
  constant; ``"oracle"`` (a non-causal diagnostic) knows the true wearer torque and disturbances
  over the preview; ``"passive"`` / ``"none"`` estimate nothing.
* **State.** The measured ``(q, v)`` of the observation.

Every ``replan_steps`` control steps (10: 50 Hz) it re-solves the horizon's
:class:`~controllers.optimal.problem.TrackingProblem` (knots every ``knot_steps`` control steps,
torque limits as hard bounds) for ``max_iterations`` BoxFDDP iterations, warm-started from the
previous plan shifted by the replan period. The knots are
:class:`~controllers.optimal.ramp.RampKnotModel` (default): the torque ramps linearly over each
knot and a plan starts at the torque applied now, so the applied torque is continuous across
knots and replans, with a torque-rate cost ``rate_weight``; ``rate_weight=None`` gives the first
version's zero-order-hold knots (a 50 Hz staircase with a step at every replan). Between
replans, at 500 Hz, it applies ``u = ff(t) - K_i (x - x*(t))``: the plan's torque at the middle of
the control step, Crocoddyl's feedback gains ``K_i`` on ``(q, v)`` and the plan's state
interpolated linearly between knots, clipped to the torque limits.

Compute is timed: each replan's wall time is recorded (:attr:`PreviewMPC.replan_times`). The
simulation assumes a solve that meets the ``deadline`` (default 20 ms, the replan period) is
available at once; one that misses it is **discarded** (it would arrive after the next replan
was due) and the previous plan goes on, with its gains, from where it is; misses are counted
(:attr:`PreviewMPC.deadline_misses`). Past the end of a plan the last knot is held. On a loaded
machine the misses change the tracking: the benchmark also runs it without a deadline.
"""

from __future__ import annotations

import functools
import math
import time
from typing import TYPE_CHECKING, Any

import crocoddyl
import numpy as np

from controllers.base import Controller
from controllers.computed_torque import scaled_parameters
from controllers.optimal.problem import PassiveTorque, TrackingProblem, TrackingWeights
from controllers.optimal.ramp import RampKnotModel, ramp_torque
from controllers.optimal.wearer_estimate import WEARER_MODES, WearerEstimate
from controllers.registry import register_controller
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import load_model
from exo_pin.sim.wearer import HumanConfig

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Default weight of the torque-rate cost on ramp knots [1/((N m/s)^2 s)]. 1e-6 tracked to
#: 0.40 deg summed on the benchmark's episodes with 19x / 3.6x PD's torque power above 25 Hz
#: (the ramps' slope changes every 20 ms); 5e-5 tracks to 0.57 deg inside issue 16's rule of
#: 2x PD's (docs/optimal_control.md).
RATE_WEIGHT = 5e-5
#: Step lengths a replan's line search tries (Crocoddyl's default is ten, 1 down to 2^-9). A
#: replan that backtracks that far costs about three times the median one and set the p99; with
#: four the p99 halved and the tracking was the same (docs/optimal_control.md).
LINE_SEARCH_STEPS = 4

#: Wearer torque estimates the controller can use (``oracle``: a non-causal diagnostic).
WEARER_ESTIMATES = WEARER_MODES


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"{name}={value!r} must be an integer >= 1")
    return value


class PreviewMPC(Controller):
    """Receding-horizon BoxFDDP tracking with feedback gains between replans (module docstring).

    Args:
        horizon: Preview used [s]; at most the reference's causal preview.
        knot_steps: Control steps per knot (10: 20 ms knots).
        replan_steps: Control steps between replans (10: 50 Hz); a multiple of ``knot_steps``.
        max_iterations: Most BoxFDDP iterations per replan.
        deadline: Longest replan wall time accepted [s]; a slower one is discarded.
        wearer: One of :data:`WEARER_ESTIMATES` (module docstring); default ``"share"``.
        observer_time: Time constant of the disturbance observer's low-pass [s].
        share_time: Time constant of the share's weighted least squares [s].
        model_error: Relative error of the nominal masses and inertias (as ``ct:E``), in (-1, 10].
        weights: Cost weights; default :class:`TrackingWeights` with ``effort=1e-4`` (10x the
            floor's; the first version's 1e-2 traded tracking for effort: 0.2 s plans tracked
            worse than 0.1 s ones).
        name: Label for reports.
        rate_weight: Weight of the torque-rate cost [1/((N m/s)^2 s)] on ramp knots (torque
            continuous, starting at the torque applied now); ``None``: zero-order-hold knots
            (each knot's torque held, the first version: a 50 Hz staircase).
        line_search_steps: Step lengths the line search tries, ``1, 1/2, ..., 2^(1 - n)``
            (:data:`LINE_SEARCH_STEPS`); 10 is Crocoddyl's default.
    """

    def __init__(
        self,
        horizon: float = 0.2,
        knot_steps: int = 10,
        replan_steps: int = 10,
        max_iterations: int = 3,
        deadline: float = 0.020,
        wearer: str = "share",
        observer_time: float = 0.05,
        share_time: float = 1.0,
        model_error: float = 0.0,
        weights: TrackingWeights | None = None,
        name: str = "mpc",
        rate_weight: float | None = RATE_WEIGHT,
        line_search_steps: int = LINE_SEARCH_STEPS,
    ) -> None:
        if not (math.isfinite(horizon) and horizon > 0.0):
            raise ParameterError(f"horizon={horizon!r} s must be > 0")
        self.knot_steps = _positive_int("knot_steps", knot_steps)
        self.replan_steps = _positive_int("replan_steps", replan_steps)
        if replan_steps % knot_steps:
            raise ParameterError(
                f"replan_steps={replan_steps} must be a multiple of knot_steps={knot_steps}"
            )
        self.max_iterations = _positive_int("max_iterations", max_iterations)
        self.line_search_steps = _positive_int("line_search_steps", line_search_steps)
        if not (math.isfinite(deadline) and deadline > 0.0):
            raise ParameterError(f"deadline={deadline!r} s must be > 0")
        if wearer not in WEARER_ESTIMATES:
            raise ParameterError(f"wearer={wearer!r}; expected one of {WEARER_ESTIMATES}")
        err = float(model_error)
        if not (math.isfinite(err) and -1.0 < err <= 10.0):
            raise ParameterError(f"model_error={model_error!r} must be finite and in (-1, 10]")
        if not (math.isfinite(observer_time) and observer_time > 0.0):
            raise ParameterError(f"observer_time={observer_time!r} s must be > 0")
        self.horizon, self.deadline, self.wearer, self.model_error = horizon, deadline, wearer, err
        self.observer_time = float(observer_time)
        if not (math.isfinite(share_time) and share_time > 0.0):
            raise ParameterError(f"share_time={share_time!r} s must be > 0")
        self.share_time = float(share_time)
        self.weights = weights if weights is not None else TrackingWeights(effort=1e-4)
        if rate_weight is not None and not (math.isfinite(rate_weight) and rate_weight >= 0.0):
            raise ParameterError(f"rate_weight={rate_weight!r} must be None or finite and >= 0")
        self.rate_weight = rate_weight
        self.ramp = rate_weight is not None
        self.name = name
        self.last_scale = None
        #: Wall time of every replan [s], over all episodes.
        self.replan_times: list[float] = []
        #: BoxFDDP iterations of every replan, over all episodes.
        self.replan_iterations: list[int] = []
        #: Replans that missed the deadline (their plan was discarded), over all episodes.
        self.deadline_misses = 0

    # --- episode ------------------------------------------------------------------------------
    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        ep = env.episode
        true_model, device = ep.model, ep.model.device
        model = true_model
        if self.model_error != 0.0:
            model = load_model(scaled_parameters(true_model.parameters, self.model_error), device)
        ref = ep.reference
        steps = int(round(self.horizon / ref.control_dt))
        if steps > ref.max_preview_steps:
            raise ParameterError(
                f"horizon={self.horizon} s is {steps} control steps; the device knows the "
                f"desired trajectory only {ref.max_preview_steps} steps ahead"
            )
        self.n_knots = max(1, steps // self.knot_steps)
        if self.replan_steps > self.n_knots * self.knot_steps:
            raise ParameterError(
                f"replan_steps={self.replan_steps} is longer than the horizon's "
                f"{self.n_knots * self.knot_steps} control steps"
            )
        true_torque = None
        if self.wearer == "oracle":
            h = ep.human
            passive = PassiveTorque.of(device, h.stiffness, h.rest_angle, h.damping)
            n = ep.tau_dist.shape[0]
            true_torque = h.residual[:n] + ep.tau_dist
        elif self.wearer != "none":
            nominal = HumanConfig.default_scenario()
            passive = PassiveTorque.of(
                device, nominal.stiffness, nominal.rest_angle, nominal.damping
            )
        else:
            passive = PassiveTorque.of(device)
        self._wearer = WearerEstimate(
            self.wearer,
            model.model,
            passive,
            ref.q,
            ref.v,
            ref.a,
            ref.control_dt,
            self.observer_time,
            self.share_time,
            true_torque,
        )
        self._q_ref, self._v_ref = ref.q, ref.v
        self._last_cmd: np.ndarray | None = None
        self._limit = np.asarray(device.torque_limit, dtype=np.float64)
        q_des, v_des = self._window(0)
        x0 = np.concatenate([ep.q0, ep.v0])
        factory = None
        if self.rate_weight is not None:
            factory = functools.partial(
                RampKnotModel,
                model.model,
                passive,
                device,
                self.weights,
                rate_weight=self.rate_weight,
            )
            x0 = np.concatenate([x0, np.zeros(2)])
        self._tp = TrackingProblem(
            model.model,
            device,
            passive,
            q_des,
            v_des,
            np.zeros((self.n_knots, 2)),
            ref.control_dt * self.knot_steps,
            self.weights,
            x0=x0,
            knot_factory=factory,
        )
        self._solver = crocoddyl.SolverBoxFDDP(self._tp.problem)
        self._solver.th_stop = 1e-6
        self._solver.alphas = [0.5**i for i in range(self.line_search_steps)]
        # The plan in use: start step, states (N+1, 4), device torques (N, 2), gains (N, 2, 4).
        self._plan_k = 0
        nx = x0.shape[0]
        self._plan_xs = np.hstack([q_des, v_des, np.zeros((self.n_knots + 1, nx - 4))])
        self._plan_us = np.zeros((self.n_knots, 2))
        self._plan_gains = np.zeros((self.n_knots, 2, nx))

    def _window(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Desired samples at the knots of a plan starting at step ``k`` (causal preview)."""
        idx = np.minimum(
            k + self.knot_steps * np.arange(self.n_knots + 1), self._q_ref.shape[0] - 1
        )
        return self._q_ref[idx], self._v_ref[idx]

    def _replan(self, k: int, x: np.ndarray) -> None:
        t0 = time.perf_counter()
        tp, solver = self._tp, self._solver
        q_des, v_des = self._window(k)
        known = self._wearer.knots(k, self.n_knots, self.knot_steps)
        for i, knot in enumerate(tp.knots):
            knot.set(q_des[i], v_des[i], known[min(i, self.n_knots - 1)])
        shift = min((k - self._plan_k) // self.knot_steps, self.n_knots)
        xs = np.concatenate([self._plan_xs[shift:], np.repeat(self._plan_xs[-1:], shift, 0)])
        us = np.concatenate([self._plan_us[shift:], np.repeat(self._plan_us[-1:], shift, 0)])
        if self.ramp:
            # continuity: the new plan starts at the torque applied now
            last = np.zeros(2) if self._last_cmd is None else self._last_cmd
            x = np.concatenate([x, last])
        xs[0] = x
        tp.problem.x0 = x
        solver.solve(list(xs), list(us), self.max_iterations, False)
        elapsed = time.perf_counter() - t0
        self.replan_times.append(elapsed)
        self.replan_iterations.append(int(solver.iter))
        if elapsed > self.deadline:
            self.deadline_misses += 1
            return
        self._plan_k = k
        self._plan_xs = np.array(solver.xs)
        self._plan_us = np.array(solver.us)
        self._plan_gains = np.array(solver.K)

    # --- control ------------------------------------------------------------------------------
    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        obs = self._check_obs(obs)
        if not hasattr(self, "_tp"):
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        k = int(info["step"])
        x = obs[0:4]
        self._wearer.update(k, obs, self._last_cmd)
        if k % self.replan_steps == 0:
            self._replan(k, x)
        j = k - self._plan_k
        i = min(j // self.knot_steps, self.n_knots - 1)
        m = j - i * self.knot_steps
        frac = min(m / self.knot_steps, 1.0)
        x_plan = (1.0 - frac) * self._plan_xs[i, :4] + frac * self._plan_xs[i + 1, :4]
        gains = self._plan_gains[i, :, :4]
        if self.ramp:
            # the ramp at the middle of this control step (the env holds it over the step)
            mid = min((m + 0.5) / self.knot_steps, 1.0)
            ff = ramp_torque(self._plan_xs[i, 4:], self._plan_us[i], mid)
        else:
            ff = self._plan_us[i]
        u = ff - gains @ (x - x_plan)
        self._last_cmd = np.clip(u, -self._limit, self._limit)
        return self._last_cmd.copy()

    def compute_report(self) -> dict[str, float | int]:
        """Replan wall times (p50, p99, max) [ms], count and deadline misses."""
        t = np.asarray(self.replan_times) * 1e3
        if t.size == 0:
            return {"replans": 0, "deadline_misses": 0}
        return {
            "replans": int(t.size),
            "p50_ms": round(float(np.percentile(t, 50)), 3),
            "p99_ms": round(float(np.percentile(t, 99)), 3),
            "max_ms": round(float(t.max()), 3),
            "deadline_ms": self.deadline * 1e3,
            "deadline_misses": self.deadline_misses,
            "iterations_mean": round(float(np.mean(self.replan_iterations)), 2),
        }


def _mpc(arg: str | None) -> Controller:
    if arg is None:
        return PreviewMPC()
    if arg in WEARER_ESTIMATES:
        return PreviewMPC(wearer=arg, name=f"mpc:{arg}")
    if arg == "zoh":
        return PreviewMPC(rate_weight=None, name="mpc:zoh")
    try:
        error = float(arg)
    except ValueError:
        raise ParameterError(
            f"'mpc:{arg}': expected mpc, mpc:<wearer> with a wearer in {WEARER_ESTIMATES}, "
            "mpc:zoh (held-torque knots) or mpc:<model error>"
        ) from None
    return PreviewMPC(model_error=error, name=f"mpc:{error:g}")


register_controller("mpc", _mpc)
__all__ = ["PreviewMPC", "WEARER_ESTIMATES"]
