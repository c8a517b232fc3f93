"""A runtime oscillation guard: detect chatter in the applied torque, fall back to PD, ramp back.

:class:`OscillationMonitor` is the streaming core (O(1) work and memory per step, whatever the
episode's length): fed the applied torque of each control step, it returns the *fallback weight*
``w`` in [0, 1] (0: the wrapped controller's torque, 1: plain PD). It uses the definitions of
:mod:`controllers.smoothness` over a short trailing window (default 0.25 s, 125 steps: half a
chatter window; a 0.1 s window mistook the shipped adapter's 50 Hz scale steps for chatter):

* sign-flip rate: flips among the window's transitions (a running count over a ring buffer);
* HF fraction: energy of the torque through a second-order Butterworth high-pass at 25 Hz over
  the window's mean-removed energy (running sums of ``x``, ``x^2`` and ``hp(x)^2``). It is the
  streaming stand-in for the periodogram fraction of
  :func:`controllers.smoothness.torque_hf_fraction` (a filter, not a window's FFT, so the two
  differ near the cut-off; both give ~0 for a 5 Hz sine and ~1 for a 60 Hz one,
  ``tests/controllers/test_guard.py``).

A joint oscillates when its flip rate exceeds :data:`~controllers.smoothness.CHATTER_FLIP_RATE`
or its HF fraction exceeds :data:`~controllers.smoothness.CHATTER_HF_FRACTION` (the chatter
thresholds), judged once the window is full; when that has held for ``confirm_s`` (0.1 s)
without a break, ``w = 1`` at once and is held while the oscillation lasts and for ``hold_s``
after it clears; then ``w`` ramps linearly back to 0 over
``ramp_s``. A new oscillation during the hold keeps ``w = 1`` (the same event); one during the
ramp ends that event and starts a new one. Each event is logged (:class:`GuardEvent`).

:class:`GuardedController` wraps any controller: ``tau = (1 - w) tau_inner + w tau_PD`` (for the
PD adapter ``tau = a tau_PD`` this is the scale ``(1 - w) a + w``); ``guarded:SPEC`` in
:func:`controllers.registry.make_controller`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import Controller
from controllers.pd import PD
from controllers.smoothness import (
    CHATTER_FLIP_RATE,
    CHATTER_HF_FRACTION,
    CONTROL_DT,
    HF_CUTOFF_HZ,
)
from exo_pin.conventions import JOINTS, N_JOINTS
from exo_pin.exceptions import ParameterError

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Default detection window [s].
GUARD_WINDOW_S = 0.25
#: Default time the fallback is held after the oscillation clears [s].
GUARD_HOLD_S = 0.2
#: Default time a joint must be judged oscillating without a break before the guard acts [s]
#: (the shipped adapter's scale steps give the 112 kg wearer's knee 0.25 s windows above the HF
#: threshold for up to 27 steps, 54 ms, without chatter; real chatter lasts hundreds of steps).
GUARD_CONFIRM_S = 0.1
#: Default ramp from plain PD back to the wrapped controller [s].
GUARD_RAMP_S = 0.5
#: Mean-removed window energy below which the HF fraction is 0 (a constant torque) [N^2 m^2].
ENERGY_FLOOR = 1e-12


def butterworth_highpass(cutoff_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Second-order Butterworth high-pass (bilinear, pre-warped): ``(b, a)`` with ``a[0] = 1``.

    Args:
        cutoff_hz: -3 dB frequency [Hz], below the Nyquist frequency ``1 / (2 dt)``.
        dt: Sample period [s].
    """
    if not 0 < cutoff_hz < 0.5 / dt:
        raise ParameterError(
            f"cutoff_hz={cutoff_hz!r} must lie in (0, {0.5 / dt:g}) Hz (the Nyquist frequency)"
        )
    k = math.tan(math.pi * cutoff_hz * dt)
    q = math.sqrt(2.0)
    norm = 1.0 / (1.0 + q * k + k * k)
    b = np.array([1.0, -2.0, 1.0]) * norm
    a = np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - q * k + k * k) * norm])
    return b, a


@dataclass
class GuardEvent:
    """One fall-back: when it started and ended and what triggered it.

    Attributes:
        start_step: Step of the torque sample that triggered it (``w`` is 1 from this update).
        ramp_step: Step at which the ramp back began (``None`` while still held).
        end_step: Step at which ``w`` reached 0 again (``None`` while not back).
        joints: Joints found oscillating at the trigger (``"hip"``, ``"knee"``).
        flip_rate: Each joint's flip rate in the window at the trigger [-].
        hf_fraction: Each joint's HF fraction in the window at the trigger [-].
    """

    start_step: int
    ramp_step: int | None
    end_step: int | None
    joints: list[str]
    flip_rate: list[float]
    hf_fraction: list[float]

    def as_dict(self, dt: float, ramp_steps: int, offset: int = 0) -> dict[str, Any]:
        """JSON-ready, with the times [s] of each step.

        Args:
            dt: Control period [s].
            ramp_steps: The monitor's ramp length [steps] (to rebuild the weight).
            offset: Added to every step (1 when the weight acts on the next command).
        """
        out = asdict(self)
        for key in ("start", "ramp", "end"):
            step = out[f"{key}_step"]
            step = None if step is None else step + offset
            out[f"{key}_step"] = step
            out[f"{key}_time_s"] = None if step is None else round(step * dt, 9)
        out["ramp_steps"] = int(ramp_steps)
        return out


class OscillationMonitor:
    """Streaming chatter detector returning the fallback weight (module docstring).

    Args:
        dt: Control period [s].
        window_s: Detection window [s] (at least 4 steps).
        hold_s: Time ``w`` stays 1 after the oscillation clears [s], >= 0.
        ramp_s: Duration of the linear ramp from 1 back to 0 [s], >= 0 (0: a step back).
        confirm_s: A joint must be judged oscillating this long without a break before the
            guard falls back [s] (while it is already held on PD, one judgement suffices).
        flip_threshold: Flip rate above which a joint oscillates [-].
        hf_threshold: HF fraction above which a joint oscillates [-].
        cutoff_hz: High-pass cut-off [Hz].
    """

    def __init__(
        self,
        dt: float = CONTROL_DT,
        window_s: float = GUARD_WINDOW_S,
        hold_s: float = GUARD_HOLD_S,
        ramp_s: float = GUARD_RAMP_S,
        flip_threshold: float = CHATTER_FLIP_RATE,
        hf_threshold: float = CHATTER_HF_FRACTION,
        cutoff_hz: float = HF_CUTOFF_HZ,
        confirm_s: float = GUARD_CONFIRM_S,
    ) -> None:
        for name, value in (("dt", dt), ("window_s", window_s)):
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name}={value!r} must be finite and > 0 [s]")
        for name, value in (("hold_s", hold_s), ("ramp_s", ramp_s), ("confirm_s", confirm_s)):
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"{name}={value!r} must be finite and >= 0 [s]")
        n = int(round(window_s / dt))
        if n < 4:
            raise ParameterError(f"window_s={window_s!r} s is {n} steps of {dt} s; expected >= 4")
        self.dt = float(dt)
        self.window = n
        self.hold_steps = int(round(hold_s / dt))
        self.ramp_steps = int(round(ramp_s / dt))
        self.confirm_steps = max(1, int(round(confirm_s / dt)))
        self.flip_threshold = float(flip_threshold)
        self.hf_threshold = float(hf_threshold)
        self._b, self._a = butterworth_highpass(cutoff_hz, dt)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new episode); the event log is cleared."""
        n = self.window
        self.events: list[GuardEvent] = []
        self.weight = 0.0
        self._step = -1
        self._prev = np.zeros(N_JOINTS)
        self._flips = np.zeros((n, N_JOINTS))
        self._x = np.zeros((n, N_JOINTS))
        self._hp2 = np.zeros((n, N_JOINTS))
        self._sum_flips = np.zeros(N_JOINTS)
        self._sum_x = np.zeros(N_JOINTS)
        self._sum_x2 = np.zeros(N_JOINTS)
        self._sum_hp2 = np.zeros(N_JOINTS)
        self._xin = np.zeros((2, N_JOINTS))  # x[k-1], x[k-2]
        self._yout = np.zeros((2, N_JOINTS))  # y[k-1], y[k-2]
        self._clear_since: int | None = None
        self._run = 0
        self.flip_rate = np.zeros(N_JOINTS)
        self.hf_fraction = np.zeros(N_JOINTS)

    @property
    def step(self) -> int:
        """Index of the last sample fed (-1 before the first)."""
        return self._step

    def update(self, tau_applied: Any) -> float:
        """Feed one step's applied torque (hip, knee) [N m]; return the fallback weight ``w``."""
        x = np.asarray(tau_applied, dtype=np.float64)
        if x.shape != (N_JOINTS,) or not np.all(np.isfinite(x)):
            raise ParameterError(
                f"tau_applied={tau_applied!r} must be two finite torques (hip, knee) [N m]"
            )
        self._step += 1
        k = self._step
        if k == 0:  # start the filter at rest on the first sample: no start-up transient
            self._xin[:] = x
        b, a = self._b, self._a
        y = b[0] * x + b[1] * self._xin[0] + b[2] * self._xin[1]
        y -= a[1] * self._yout[0] + a[2] * self._yout[1]
        self._xin[1], self._xin[0] = self._xin[0], x
        self._yout[1], self._yout[0] = self._yout[0], y
        flip = (x * self._prev < 0.0).astype(np.float64) if k > 0 else np.zeros(N_JOINTS)
        self._prev = x.copy()  # the caller may reuse its buffer
        i = k % self.window
        self._sum_flips += flip - self._flips[i]
        self._sum_x += x - self._x[i]
        self._sum_x2 += x * x - self._x[i] ** 2
        self._sum_hp2 += y * y - self._hp2[i]
        self._flips[i], self._x[i], self._hp2[i] = flip, x, y * y
        if k % (16 * self.window) == self.window - 1:  # refresh the sums: no drift
            self._sum_flips = self._flips.sum(axis=0)
            self._sum_x = self._x.sum(axis=0)
            self._sum_x2 = (self._x**2).sum(axis=0)
            self._sum_hp2 = self._hp2.sum(axis=0)
        return self._judge(k)

    def _judge(self, k: int) -> float:
        n = self.window
        if k < n - 1:
            return self.weight
        # the window's transitions: n - 1 in the first window (step 0 has no predecessor), n after
        self.flip_rate = self._sum_flips / (n - 1 if k < n else n)
        energy = self._sum_x2 - self._sum_x**2 / n
        self.hf_fraction = np.where(
            energy > ENERGY_FLOOR, self._sum_hp2 / np.maximum(energy, ENERGY_FLOOR), 0.0
        )
        self.hf_fraction = np.minimum(self.hf_fraction, 1.0)
        bad = (self.flip_rate > self.flip_threshold) | (self.hf_fraction > self.hf_threshold)
        self._run = self._run + 1 if bad.any() else 0
        last = self.events[-1] if self.events else None
        holding = self.weight > 0.0 and last is not None and last.ramp_step is None
        if bad.any() and (holding or self._run >= self.confirm_steps):
            if not holding:
                if last is not None and last.end_step is None:
                    last.end_step = k  # a new oscillation during the ramp ends this event
                self.events.append(
                    GuardEvent(
                        start_step=k,
                        ramp_step=None,
                        end_step=None,
                        joints=[j for j, hit in zip(JOINTS, bad, strict=True) if hit],
                        flip_rate=[float(v) for v in self.flip_rate],
                        hf_fraction=[float(v) for v in self.hf_fraction],
                    )
                )
            self.weight = 1.0
            self._clear_since = None
            return 1.0
        if self.weight == 0.0:
            return 0.0
        if self._clear_since is None:
            self._clear_since = k
        since = k - self._clear_since
        if since < self.hold_steps:
            return self.weight
        event = self.events[-1]
        if event.ramp_step is None:
            event.ramp_step = k
        done = since - self.hold_steps + 1
        self.weight = 0.0 if done >= self.ramp_steps else 1.0 - done / self.ramp_steps
        if self.weight == 0.0:
            event.end_step = k
        return self.weight


def weight_series(events: list[dict[str, Any]], steps: int) -> np.ndarray:
    """The fallback weight at each of ``steps`` steps, rebuilt from logged events.

    Args:
        events: :meth:`GuardEvent.as_dict` records (``start_step``, ``ramp_step``, ``end_step``,
            ``ramp_steps``), e.g. a rollout's ``meta["guard_events"]``.
        steps: Length of the series.
    """
    out = np.zeros(steps)
    for e in events:
        start, ramp, end = e["start_step"], e["ramp_step"], e["end_step"]
        out[start : steps if ramp is None else ramp] = 1.0
        if ramp is not None:
            idx = np.arange(ramp, min(steps if end is None else end, steps))
            out[idx] = 1.0 - (idx - ramp + 1) / max(int(e["ramp_steps"]), 1)
    return np.clip(out, 0.0, 1.0)


class GuardedController(Controller):
    """``inner`` with an oscillation guard: plain PD while its applied torque chatters.

    The monitor is fed ``info["tau_applied"]`` (the torque applied in the previous step) at
    each call, so a detection acts from the next command on. The events of the last episode are
    in :attr:`guard_events` (JSON-ready; :func:`controllers.evaluation.run_episode` keeps them
    in the rollout's ``meta["guard_events"]``).

    Args:
        inner: The guarded controller.
        monitor: The detector (default :class:`OscillationMonitor` at the env's control period).
        fallback: The fallback (default the paper's PD).
    """

    def __init__(
        self,
        inner: Controller,
        monitor: OscillationMonitor | None = None,
        fallback: Controller | None = None,
    ) -> None:
        if not isinstance(inner, Controller):
            raise ParameterError(f"inner is a {type(inner).__name__}; expected a Controller")
        self.inner = inner
        self.fallback = fallback if fallback is not None else PD()
        self._given_monitor = monitor
        self.monitor = monitor if monitor is not None else OscillationMonitor()
        self.name = f"guarded:{inner.name}"
        self.last_scale = None
        self.last_weight = 0.0

    def set_measurement_delay(self, steps: int) -> None:
        super().set_measurement_delay(steps)
        self.inner.set_measurement_delay(steps)
        self.fallback.set_measurement_delay(steps)

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        self.inner.reset(env)
        self.fallback.reset(env)
        if self._given_monitor is None and self.monitor.dt != env.config.control_dt:
            self.monitor = OscillationMonitor(dt=env.config.control_dt)
        self.monitor.reset()
        self.last_weight = 0.0

    @property
    def guard_events(self) -> list[dict[str, Any]]:
        """The fall-backs of the current episode (:meth:`GuardEvent.as_dict`), in env steps: the
        weight of an update fed step ``k``'s torque acts on the command of step ``k + 1``."""
        m = self.monitor
        return [e.as_dict(m.dt, m.ramp_steps, offset=1) for e in m.events]

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if int(info.get("step", 0)) > 0:
            self.last_weight = self.monitor.update(info["tau_applied"])
        w = self.last_weight
        tau = np.asarray(self.inner(obs, info), dtype=np.float64)
        inner_scale = self.inner.last_scale
        if w == 0.0:
            self.last_scale = inner_scale
            return tau
        pd = np.asarray(self.fallback(obs, info), dtype=np.float64)
        if inner_scale is not None:
            self.last_scale = (1.0 - w) * np.asarray(inner_scale) + w
        return (1.0 - w) * tau + w * pd
