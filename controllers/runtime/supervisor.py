"""The safety supervisor: a state machine between the controller and the bus (issue 18 item 4).

Every torque the runtime sends passes through :meth:`Supervisor.step`, which enforces, in order:

1. the checks (ENABLE and ASSIST): finite joint state, fresh motor replies and leader samples
   (watchdog), the hard range of motion, the velocity limits, consecutive controller overruns,
   a finite controller torque. A failed check is a FAULT, latched until :meth:`Supervisor.reset`.
2. in ASSIST: the oscillation guard's fall-back blend, the soft range-of-motion damping, the
   torque limit, then the torque-rate limit (each limiting counted in the statistics);
3. in FAULT and STOPPED: a ramp of the sent torque to zero at ``limits.ramp_rate`` (never faster
   than the torque-rate limit), then zero torque (the transparent mode);
4. in IDLE and ENABLE: zero torque.

The states, their transitions and the detection deadlines are tabulated in ``docs/safety.md``.
Every transition is an entry of :attr:`Supervisor.events`; so are the guard's engagements and
releases (events whose ``from_state`` and ``to_state`` are the same).

``step`` does constant work per call and allocates no array: it works on Python floats and
returns a read-only view of the supervisor's own output buffer, overwritten by the next call
(copy it to keep it). ``python -m tools.bench_supervisor`` measures its cost.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.runtime.oscillation import SUPERVISOR_RMS_FLOOR, OscillationGuard
from controllers.runtime.supervisor_limits import SupervisorLimits, positive
from controllers.runtime.supervisor_states import Guard, SupervisorEvent, SupervisorState
from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError, ShapeError

__all__ = ["Guard", "Supervisor", "SupervisorEvent", "SupervisorLimits", "SupervisorState"]

#: Slack of the watchdog comparisons [s]: an age of exactly N periods is stale despite rounding.
AGE_SLACK = 1e-9
#: Relative slack of the last ramp step: the ramp ends within ``ramp_down_time`` despite rounding.
RAMP_SLACK = 1e-12


_S = SupervisorState
_INDEX = {state: i for i, state in enumerate(SupervisorState)}


class Supervisor:
    """Safety state machine and limiter between a controller and the motors.

    Args:
        limits: The limits enforced.
        control_dt: Control period [s] (``1 / CONTROL_RATE``).
        imu_dt: Leader IMU period [s] (``1 / IMU_RATE``).
        guard: The oscillation guard; default :class:`OscillationGuard` on ``control_dt`` with
            its RMS floor (the allocation-free twin of issue 16's
            :class:`controllers.guard.OscillationMonitor`, which may be passed instead). It is
            fed the torque sent at each ASSIST step.

    Attributes:
        events: Every transition and guard event, in order.
        motor_stale_s: Age at which a motor reply is stale [s].
        leader_stale_s: Age at which a leader sample is stale [s].

    Raises:
        ParameterError: ``limits`` is not a :class:`SupervisorLimits`, or a period is not a
            finite number > 0.
    """

    def __init__(
        self,
        limits: SupervisorLimits,
        control_dt: float,
        imu_dt: float,
        *,
        guard: Guard | None = None,
    ) -> None:
        if not isinstance(limits, SupervisorLimits):
            raise ParameterError(f"limits={limits!r} must be a SupervisorLimits")
        self._limits = limits
        self.control_dt = positive("control_dt", control_dt, "s")
        self.imu_dt = positive("imu_dt", imu_dt, "s")
        if guard is None:
            guard = OscillationGuard(self.control_dt, rms_floor=SUPERVISOR_RMS_FLOOR)
        self.guard: Guard = guard
        self.motor_stale_s = limits.motor_stale_periods * self.control_dt
        self.leader_stale_s = limits.leader_stale_periods * self.imu_dt
        self._motor_stale = self.motor_stale_s - AGE_SLACK
        self._leader_stale = self.leader_stale_s - AGE_SLACK
        dt = self.control_dt
        self._tmax = limits.torque_max
        self._dmax = tuple(r * dt for r in limits.torque_rate_max)
        self._ramp = tuple(r * dt for r in limits.ramp_rate)
        # a remainder of rounding (1e-12 of a step) ends the ramp instead of one step more
        self._snap = tuple(r * (1.0 + RAMP_SLACK) for r in self._ramp)
        self._vmax = limits.velocity_max
        self._lo = limits.rom_lower
        self._hi = limits.rom_upper
        width = limits.soft_zone_width
        self._soft_lo = tuple(lo + width for lo in limits.rom_lower)
        self._soft_hi = tuple(hi - width for hi in limits.rom_upper)
        self._soft_gain = limits.soft_zone_damping / width
        self._buffer = np.zeros(len(JOINTS))
        self._view = self._buffer.view()
        self._view.flags.writeable = False
        self.events: list[SupervisorEvent] = []
        self._state = _S.IDLE
        self._out = [0.0, 0.0]
        self._weight = 0.0
        self._enable_count = 0
        self._enable_steps = 0
        self._waiting = False
        self._overrun_run = 0
        self._steps = 0
        self._state_steps = [0] * len(SupervisorState)
        self._torque_limited = [0, 0]
        self._rate_limited = [0, 0]
        self._soft_zone = [0, 0]
        self._peak = [0.0, 0.0]
        self._guard_steps = 0
        self._guard_engaged = 0
        self._guard_again = 0
        self._guard_since = math.inf
        self._engage_times = [-math.inf] * limits.guard_fault_engagements
        self._overruns = 0
        self._faults = 0

    # --- state ---------------------------------------------------------------------------------
    @property
    def limits(self) -> SupervisorLimits:
        """The limits enforced (fixed for the supervisor's life: its step caches them)."""
        return self._limits

    @property
    def state(self) -> SupervisorState:
        """The current state."""
        return self._state

    @property
    def output(self) -> np.ndarray:
        """The torque sent last [N m] (read-only view, overwritten by the next step)."""
        return self._view

    @property
    def guard_weight(self) -> float:
        """The oscillation guard's fall-back weight used by the next step [-]."""
        return self._weight

    @property
    def safe_to_exit(self) -> bool:
        """Whether the motors may leave motor mode: not assisting and the sent torque is zero."""
        state = self._state
        settled = self._out[0] == 0.0 and self._out[1] == 0.0
        return settled and state in (_S.IDLE, _S.FAULT, _S.STOPPED)

    def _go(self, t: float, to: SupervisorState, reason: str) -> None:
        self.events.append(SupervisorEvent(float(t), self._state, to, reason))
        self._state = to

    def enable(self, t: float) -> bool:
        """IDLE -> ENABLE (motors in motor mode at zero torque; checks start); False elsewhere."""
        if self._state is not _S.IDLE:
            return False
        self._enable_count = 0
        self._enable_steps = 0
        self._overrun_run = 0
        self._go(t, _S.ENABLE, "enable requested")
        return True

    def estop(self, t: float, reason: str) -> bool:
        """Emergency stop: any state -> STOPPED, torque ramped to zero; False if STOPPED."""
        return self._stop(t, f"emergency stop: {reason}")

    def stop(self, t: float, reason: str = "end of run") -> bool:
        """End of a run: any state -> STOPPED, torque ramped to zero; False if STOPPED."""
        return self._stop(t, f"stop: {reason}")

    def _stop(self, t: float, reason: str) -> bool:
        if self._state is _S.STOPPED:
            return False
        self._go(t, _S.STOPPED, reason)
        return True

    def reset(self, t: float) -> bool:
        """FAULT -> IDLE (fault acknowledged) once the torque is zero; False otherwise."""
        if self._state is not _S.FAULT or not self.safe_to_exit:
            return False
        self._go(t, _S.IDLE, "fault reset")
        return True

    def fault(self, t: float, reason: str) -> bool:
        """ENABLE or ASSIST -> FAULT (e.g. a CAN send failed), latched; False elsewhere."""
        if self._state not in (_S.ENABLE, _S.ASSIST):
            return False
        self._faults += 1
        self._go(t, _S.FAULT, reason)
        return True

    # --- the step ------------------------------------------------------------------------------
    def _check(
        self,
        q0: float,
        q1: float,
        v0: float,
        v1: float,
        motor_age_s: float,
        leader_age_s: float,
    ) -> str | None:
        """The reason of the first failed check, or None (no formatting unless one fails).

        Sets ``_waiting``: whether the failure is one ENABLE waits out (stale data, overruns).
        """
        self._waiting = True
        if not motor_age_s < self._motor_stale:
            return (
                f"motor replies stale: the latest is {motor_age_s * 1e3:.3f} ms old, limit "
                f"{self._limits.motor_stale_periods} control periods "
                f"({self.motor_stale_s * 1e3:.3f} ms)"
            )
        if not leader_age_s < self._leader_stale:
            return (
                f"leader data stale: the latest sample is {leader_age_s * 1e3:.3f} ms old, "
                f"limit {self._limits.leader_stale_periods} IMU periods "
                f"({self.leader_stale_s * 1e3:.3f} ms)"
            )
        if self._overrun_run >= self._limits.overrun_periods:
            return f"controller overran {self._overrun_run} consecutive deadlines"
        self._waiting = False
        if not (
            math.isfinite(q0) and math.isfinite(q1) and math.isfinite(v0) and math.isfinite(v1)
        ):
            return f"non-finite joint state q=({q0!r}, {q1!r}) rad, v=({v0!r}, {v1!r}) rad/s"
        for j, q in ((0, q0), (1, q1)):
            if q < self._lo[j] or q > self._hi[j]:
                return (
                    f"{JOINTS[j]} at {math.degrees(q):.3f} deg outside its hard range of motion "
                    f"[{math.degrees(self._lo[j]):.3f}, {math.degrees(self._hi[j]):.3f}] deg"
                )
        for j, v in ((0, v0), (1, v1)):
            if abs(v) > self._vmax[j]:
                return f"{JOINTS[j]} over-speed: |v|={abs(v):.4g} rad/s > {self._vmax[j]:.4g} rad/s"
        return None

    def step(
        self,
        t: float,
        q: Any,
        v: Any,
        tau_cmd: Any,
        motor_age_s: float,
        leader_age_s: float,
        overrun: bool,
        *,
        tau_fallback: Any = None,
    ) -> np.ndarray:
        """Supervise one control step and return the torque to send [N m].

        Args:
            t: Time of this step [s] (logged with events).
            q: Measured joint angles (hip, knee) [rad], shape (2,).
            v: Measured joint velocities [rad/s], shape (2,).
            tau_cmd: The controller's torque [N m], shape (2,) (ignored outside ASSIST).
            motor_age_s: Age of the latest motor reply [s] (NaN or inf: none yet).
            leader_age_s: Age of the latest leader sample [s] (NaN or inf: none yet).
            overrun: Whether the controller missed this step's deadline.
            tau_fallback: The torque the oscillation guard falls back to [N m], shape (2,)
                (e.g. plain PD's), or a function of no arguments that returns it (called only
                while the guard blends it in); ``None``: zero torque (transparent).

        Returns:
            The torque to send (hip, knee) [N m]: a read-only view of the supervisor's buffer.

        Raises:
            ShapeError: ``q``, ``v`` or ``tau_cmd`` does not hold two values (a caller's bug,
                not a fault of the device).
        """
        if len(q) != 2 or len(v) != 2 or len(tau_cmd) != 2:
            raise ShapeError(
                f"q, v and tau_cmd must hold 2 values (hip, knee); got {len(q)}, {len(v)}, "
                f"{len(tau_cmd)}"
            )
        self._steps += 1
        if overrun:
            self._overruns += 1
            self._overrun_run += 1
        else:
            self._overrun_run = 0
        state = self._state
        if state is _S.ENABLE or state is _S.ASSIST:
            q0, q1, v0, v1 = float(q[0]), float(q[1]), float(v[0]), float(v[1])
            reason = self._check(q0, q1, v0, v1, motor_age_s, leader_age_s)
            if state is _S.ENABLE:
                self._enable_step(t, reason)
            elif reason is not None:
                self.fault(t, reason)
            else:
                self._assist(t, q0, q1, v0, v1, tau_cmd, tau_fallback)
        state = self._state
        if state is _S.FAULT or state is _S.STOPPED:
            for j in (0, 1):
                tau, ramp, snap = self._out[j], self._ramp[j], self._snap[j]
                self._out[j] = tau - ramp if tau > snap else tau + ramp if tau < -snap else 0.0
        self._state_steps[_INDEX[state]] += 1
        buffer = self._buffer
        buffer[0], buffer[1] = self._out
        return self._view

    def _enable_step(self, t: float, reason: str | None) -> None:
        """ENABLE: count passing checks to ASSIST, wait out stale data, fault on the rest."""
        self._enable_steps += 1
        if reason is None:
            self._enable_count += 1
            if self._enable_count >= self._limits.enable_periods:
                self._go(t, _S.ASSIST, f"checks passed for {self._enable_count} control periods")
                self.guard.reset()
                self._weight = 0.0
        elif not self._waiting:
            self.fault(t, reason)
        elif self._enable_steps >= self._limits.enable_timeout_periods:
            self.fault(t, f"enable timed out after {self._enable_steps} control periods: {reason}")
        else:
            self._enable_count = 0

    def _assist(
        self,
        t: float,
        q0: float,
        q1: float,
        v0: float,
        v1: float,
        tau_cmd: Any,
        tau_fallback: Any,
    ) -> None:
        """ASSIST: the guard's blend, soft-zone damping, torque limit, rate limit, guard update."""
        c0, c1 = float(tau_cmd[0]), float(tau_cmd[1])
        if not (math.isfinite(c0) and math.isfinite(c1)):
            self.fault(t, f"non-finite controller torque ({c0!r}, {c1!r}) N m")
            return
        w = self._weight
        if w > 0.0:
            f0 = f1 = 0.0
            if tau_fallback is not None:
                fb = tau_fallback() if callable(tau_fallback) else tau_fallback
                f0, f1 = float(fb[0]), float(fb[1])
                if not (math.isfinite(f0) and math.isfinite(f1)):
                    self.fault(t, f"non-finite fall-back torque ({f0!r}, {f1!r}) N m")
                    return
            c0 += w * (f0 - c0)
            c1 += w * (f1 - c1)
        q, v = (q0, q1), (v0, v1)
        for j, c in ((0, c0), (1, c1)):
            qj, vj = q[j], v[j]
            if qj < self._soft_lo[j] and vj < 0.0:
                c -= self._soft_gain * (self._soft_lo[j] - qj) * vj
                self._soft_zone[j] += 1
            elif qj > self._soft_hi[j] and vj > 0.0:
                c -= self._soft_gain * (qj - self._soft_hi[j]) * vj
                self._soft_zone[j] += 1
            tmax = self._tmax[j]
            if c > tmax or c < -tmax:
                c = tmax if c > 0.0 else -tmax
                self._torque_limited[j] += 1
            prev, dmax = self._out[j], self._dmax[j]
            if c > prev + dmax:
                c = prev + dmax
                self._rate_limited[j] += 1
            elif c < prev - dmax:
                c = prev - dmax
                self._rate_limited[j] += 1
            self._out[j] = c
            if abs(c) > self._peak[j]:
                self._peak[j] = abs(c)
        before = self._weight
        # a tuple, not the output buffer: a guard may keep what it is given (no aliasing)
        self._weight = float(self.guard.update((self._out[0], self._out[1])))
        if self._weight > 0.0:
            self._guard_steps += 1
            if self._weight > before:  # engaged, or engaged again while ramping back
                detail = getattr(self.guard, "reason", "")
                detail = f": {detail}" if detail else ""
                if before == 0.0:
                    self._guard_engaged += 1
                    self._guard_since = t
                    self._note(t, f"oscillation guard engaged{detail}")
                    self._repeated(t)
                else:
                    self._guard_again += 1
                    self._note(t, f"oscillation guard engaged again (weight {before:.3f}){detail}")
            if t - self._guard_since > self._limits.guard_fault_time:
                self.fault(
                    t,
                    f"persistent oscillation: the guard has been active for "
                    f"{t - self._guard_since:.3f} s (limit {self._limits.guard_fault_time:g} s)",
                )
        elif before > 0.0:
            self._note(t, "oscillation guard released: assistance back to the controller")

    def _repeated(self, t: float) -> None:
        """FAULT when the guard engaged ``guard_fault_engagements`` times in its window."""
        times, count = self._engage_times, self._guard_engaged
        times[count % len(times)] = float(t)
        earliest = times[(count + 1) % len(times)]
        if t - earliest <= self._limits.guard_fault_window:
            self.fault(
                t,
                f"repeated oscillation: the guard engaged {len(times)} times in "
                f"{t - earliest:.3f} s (limit: {len(times)} in "
                f"{self._limits.guard_fault_window:g} s)",
            )

    def _note(self, t: float, reason: str) -> None:
        self.events.append(SupervisorEvent(float(t), self._state, self._state, reason))

    # --- reports -------------------------------------------------------------------------------
    @property
    def stats(self) -> dict[str, Any]:
        """Counters since construction (JSON-ready)."""
        return {
            "steps": self._steps,
            "steps_by_state": {s.value: self._state_steps[_INDEX[s]] for s in SupervisorState},
            "torque_limited_steps": dict(zip(JOINTS, self._torque_limited, strict=True)),
            "torque_rate_limited_steps": dict(zip(JOINTS, self._rate_limited, strict=True)),
            "soft_zone_damped_steps": dict(zip(JOINTS, self._soft_zone, strict=True)),
            "peak_torque_nm": dict(zip(JOINTS, self._peak, strict=True)),
            "guard_active_steps": self._guard_steps,
            "guard_engagements": self._guard_engaged,
            "guard_engaged_again": self._guard_again,
            "overruns": self._overruns,
            "faults": self._faults,
        }

    def to_json(self) -> dict[str, Any]:
        """The supervisor's part of a run's JSON: limits, deadlines, state, events, counters."""
        return {
            "state": self._state.value,
            "control_dt_s": self.control_dt,
            "imu_dt_s": self.imu_dt,
            "limits": self._limits.as_dict(),
            "deadlines": {
                "motor_stale_s": self.motor_stale_s,
                "leader_stale_s": self.leader_stale_s,
                "overrun_periods": self._limits.overrun_periods,
                "ramp_down_time_s": self._limits.ramp_down_time,
            },
            "events": [event.as_dict() for event in self.events],
            "stats": self.stats,
        }
