"""The 500 Hz runtime loop: read the bus, rebuild the reference, control, supervise, send.

Each cycle ``k`` (due at ``k T``, :class:`~controllers.runtime.clock.FixedRateClock`):

| stage | what |
|---|---|
| ``read`` | drain the bus: motor replies (decoded, glitch-checked) and leader IMU samples |
| ``reference`` | the gait-phase estimator and the desired preview from the samples |
| ``control`` | the observation (``ObservationLayout``) and the controller |
| ``supervise`` | the safety layer: ``tau_safe = supervisor.step(...)`` (fall-back: plain PD) |
| ``send`` | encode and send the two torque commands |

``compute`` is the issue's "compute per cycle (estimator, controller, supervisor,
encode/decode)": the stages' sum less the time inside the bus's own ``send`` and ``recv``
(:attr:`~controllers.runtime.transport.CanTransport.io_s`: python-can's copy and queue on the
``virtual`` bus, a system call on SocketCAN), which is reported beside it as ``bus_io``; the
stages' whole sum is ``cycle`` (``cycle_us_p99``: what the loop spends from its wake to the
commands sent). A cycle whose commands go out after the next deadline is an overrun
(``overrun_fraction``: a late wake counts); one whose own work from its wake to the supervisor
took more than a period is a compute overrun (``compute_overrun_fraction``), the ``overrun`` the
supervisor is told (three in a row fault it): a late wake alone is jitter. After the commands
the loop calls ``idle`` (the simulated device's :meth:`service`; nothing on a real bus) and
sleeps. Run time is nominal (``k T``): the ages the supervisor sees are in control
periods of the loop, whatever the wall clock did.

The safety layer sits behind :class:`SafetyLayer` (the supervisor's interface: ``enable``,
``estop``, ``step``, ``state``, ``events``); with none the controller's torque is sent as is.
:class:`HealthMonitor` records the symptoms the loop sees (stale replies, a frozen leader,
glitches, send errors, overruns) and when each injected fault was first seen.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import can
import numpy as np

from controllers.base import Controller
from controllers.runtime.clock import FixedRateClock, percentile_us, timing_stats
from controllers.runtime.reference import OnlineReference
from controllers.runtime.supervisor_states import SupervisorEvent, SupervisorState
from controllers.runtime.transport import CanTransport
from exo_pin.conventions import IMU_RATE, JOINTS, PAPER_KD, PAPER_KP, ObservationLayout
from exo_pin.device.faults import Fault
from exo_pin.model.parameters import DeviceParameters
from exo_pin.sim.wrappers import pd_torque

#: The loop's stages, in order.
STAGES = ("read", "reference", "control", "supervise", "send")
#: The oscillation guard's fall-back: the paper's plain PD (eq. 7) on the same observation.
PD_GAINS = (np.array(PAPER_KP), np.array(PAPER_KD))
#: A motor is stale once its reply is this many control periods old.
STALE_MOTOR_PERIODS = 2
#: The leader is stale once its newest sample is this many IMU periods old.
STALE_LEADER_PERIODS = 1.5


class SafetyLayer(Protocol):
    """What the loop needs of the safety supervisor (``controllers.runtime.supervisor``)."""

    events: list[SupervisorEvent]

    @property
    def state(self) -> SupervisorState: ...

    @property
    def safe_to_exit(self) -> bool: ...

    def enable(self, t: float) -> bool: ...

    def stop(self, t: float, reason: str = ...) -> bool: ...

    def fault(self, t: float, reason: str) -> bool: ...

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
    ) -> np.ndarray: ...


#: The symptom that detects each fault kind (``{joint}``: the faulty joint's name; ``*``: any).
SYMPTOMS = {
    "drop": "*_reply_missing",
    "delay": "*_reply_missing",
    "silent_motor": "{joint}_stale",
    "encoder_glitch": "{joint}_encoder_glitch",
    "leader_freeze": "leader_stale",
    "bus_off": "send_error",
    "overrun": "overrun",
}


class HealthMonitor:
    """Symptoms per cycle, their onsets as events, and each injected fault's detection.

    Args:
        dt: Control period [s].
        faults: The injected faults.
    """

    def __init__(self, dt: float, faults: Sequence[Fault]) -> None:
        self.dt = dt
        self.faults = tuple(faults)
        self.events: list[tuple[float, str, str]] = []
        self._was: dict[str, bool] = {}
        self._glitches = [0, 0]
        self._names = tuple(
            (f"{name}_reply_missing", f"{name}_stale", f"{name}_encoder_glitch") for name in JOINTS
        )

    def _onset(self, t: float, name: str, now: bool, age: float | None = None) -> None:
        """Log ``name`` when it turns on (with the ``age`` [s] that shows it, formatted only
        then: this runs every cycle)."""
        if now and not self._was.get(name, False):
            self.events.append((t, name, "" if age is None else f"age {age:.4g} s"))
        self._was[name] = now

    def observe(
        self,
        t: float,
        motor_age: np.ndarray,
        leader_age: float,
        glitches: list[int],
        send_error: bool,
        overrun: bool,
    ) -> None:
        """Record one cycle's symptoms at run time ``t`` [s]."""
        dt = self.dt
        for j, (missing, stale, glitch) in enumerate(self._names):
            age = float(motor_age[j])
            self._onset(t, missing, age > 0.5 * dt, age)
            self._onset(t, stale, age > (STALE_MOTOR_PERIODS - 0.5) * dt, age)
            self._onset(t, glitch, glitches[j] > self._glitches[j])
        self._glitches[:] = glitches
        stale_leader = leader_age > STALE_LEADER_PERIODS / IMU_RATE
        self._onset(t, "leader_stale", stale_leader, leader_age)
        self._onset(t, "send_error", send_error)
        self._onset(t, "overrun", overrun)

    def report(
        self, onsets: dict[Fault, float] | None = None, bus_latency: float = 0.0
    ) -> list[dict[str, Any]]:
        """Per injected fault: its onset, deadline, and the first onset of its symptom after it.

        Args:
            onsets: When each fault first changed a frame [s] (the device's record); a fault
                not in it counts from its ``start``.
            bus_latency: The replies' latency [s], allowed on top of each deadline (a symptom
                can only be seen once the frame that shows it has crossed the bus).
        """
        out = []
        for fault in self.faults:
            onset = (onsets or {}).get(fault, fault.start)
            symptom = SYMPTOMS[fault.kind].format(joint=JOINTS[fault.joint])
            names = [symptom.replace("*", j) for j in JOINTS] if "*" in symptom else [symptom]
            seen = [t for t, name, _ in self.events if name in names and t >= onset - 1e-12]
            t = seen[0] if seen else None
            latency = None if t is None else t - onset
            out.append(
                {
                    "kind": fault.kind,
                    "joint": JOINTS[fault.joint],
                    "start_s": fault.start,
                    "onset_s": onset,
                    "deadline_s": fault.deadline,
                    "bus_latency_s": bus_latency,
                    "symptom": "/".join(names),
                    "detected_s": t,
                    "latency_s": latency,
                    "in_time": latency is not None
                    and latency <= fault.deadline + bus_latency + 1e-9,
                }
            )
        return out


class RuntimeLoop:
    """The fixed-rate loop (module docstring).

    Args:
        transport: The bus.
        reference: The online reference.
        controller: A controller that reads only the observation (``pd``, ``td3``, ``const``,
            ``exported``), already reset.
        layout: The observation layout.
        supervisor: The safety layer, or ``None`` (the torque is sent as the controller gives it).
        idle: Called after the commands are sent each episode cycle (the simulated device's
            period).
        held: Called after the commands of each held cycle (the simulated device answering
            without moving time).
        faults: Faults; the runtime injects ``bus_off`` and ``overrun``, the monitor watches all.
        rate: Control rate [Hz].
        spin: Time spun before each deadline [s].
        torque_limit: Without a supervisor, the torque is saturated at this (hip, knee) [N m]
            (default: Table 1's), as the motor driver and the simulation saturate it.
        on_cycle: Called after each episode cycle's commands are sent, with ``(k, t, q,
            q_des, tau_controller, tau_sent)`` (the live view,
            :class:`exo_pin.record.rerun_live.LiveView`); its time is outside the cycle's
            compute.
    """

    def __init__(
        self,
        transport: CanTransport,
        reference: OnlineReference,
        controller: Controller,
        layout: ObservationLayout,
        *,
        supervisor: SafetyLayer | None = None,
        idle: Callable[[], None] | None = None,
        held: Callable[[], None] | None = None,
        faults: Sequence[Fault] = (),
        rate: float = 500.0,
        spin: float = 4e-4,
        torque_limit: np.ndarray | None = None,
        on_cycle: Callable[[int, float, Any, Any, Any, Any], None] | None = None,
    ) -> None:
        self.on_cycle = on_cycle
        self.transport, self.reference, self.controller = transport, reference, controller
        self.layout, self.supervisor, self.idle, self.held = layout, supervisor, idle, held
        self.faults = tuple(faults)
        self.torque_limit = np.asarray(
            DeviceParameters().max_torque if torque_limit is None else torque_limit, dtype=float
        )
        self.clock = FixedRateClock(rate, spin)
        self.dt = self.clock.period
        self.monitor = HealthMonitor(self.dt, self.faults)

    def _injected(self, kind: str, t: float) -> Fault | None:
        for fault in self.faults:
            if fault.kind == kind and fault.active(t):
                return fault
        return None

    def _held(self, c: int, t: float, stopping: bool) -> bool:
        """One cycle with the device held (before or after the episode): read, supervise zero
        controller torque, send. Whether the supervisor is done (assisting, or safe to exit)."""
        sup, tr = self.supervisor, self.transport
        self.clock.wait(c)
        self.reference.add(tr.read(t))
        m = tr.motors
        if sup is None:
            return True
        tau = sup.step(
            t, m.q, m.v, np.zeros(2), float(m.age(t).max()), self.reference.age(t), False
        )
        try:
            tr.send_torque(np.asarray(tau, dtype=np.float64))
        except can.CanError as exc:
            sup.fault(t, f"CAN send failed: {exc}")
            return True
        if self.held is not None:
            self.held()
        if stopping:
            return bool(sup.safe_to_exit)
        return sup.state is SupervisorState.ASSIST

    def run(self, n_cycles: int, max_held: int = 1000) -> dict[str, Any]:
        """Enable (device held), run ``n_cycles`` episode cycles, stop (device held).

        With a supervisor, the held cycles before the episode (at run times before 0) last until
        it assists, at most ``max_held``; those after it until it is safe to exit. Only the
        episode's cycles enter the statistics.
        """
        tr, ref, sup, sl = self.transport, self.reference, self.supervisor, self.layout.slices
        stage_s = np.zeros((n_cycles, len(STAGES)))
        io_s = np.zeros(n_cycles)
        sent = np.zeros((n_cycles, 2))
        wanted = np.zeros((n_cycles, 2))
        overrun = np.zeros(n_cycles, dtype=bool)
        compute_overrun = np.zeros(n_cycles, dtype=bool)
        saturated = 0
        send_ok = np.ones(n_cycles, dtype=bool)
        preview_short = 0
        obs = np.zeros(self.layout.size, dtype=np.float32)
        clock, perf, dt = self.clock, time.perf_counter, self.dt
        points, (kp, kd) = self.layout.preview_points, PD_GAINS
        bus_off = any(fault.kind == "bus_off" for fault in self.faults)
        # plain PD on this cycle's observation (the buffer is filled in place), computed only
        # while the oscillation guard blends it in
        fallback = functools.partial(pd_torque, obs, points, kp, kd)
        clock.start()
        c = 0
        if sup is not None:
            sup.enable(-max_held * dt)
            while c < max_held:
                c += 1
                if self._held(c - 1, (c - 1 - max_held) * dt, False):
                    break
        first = c
        for k in range(n_cycles):
            clock.wait(c)
            t = k * dt
            tr.io_s = 0.0
            c0 = perf()
            samples = tr.read(t)
            c1 = perf()
            ref.add(samples)
            q_des, v_des, known = ref.preview(k)
            preview_short += not known
            c2 = perf()
            m = tr.motors
            obs[sl["q"]], obs[sl["v"]], obs[sl["a"]] = m.q, m.v, m.a
            obs[sl["q_des"]], obs[sl["v_des"]] = q_des.ravel(), v_des.ravel()
            tau = np.asarray(self.controller(obs, {"time": t, "step": k}), dtype=np.float64)
            slow = self._injected("overrun", t)
            if slow is not None:
                until = perf() + slow.value
                while perf() < until:
                    pass
            c3 = perf()
            late = c3 - c0 > dt  # the controller overran: more than a period since it woke
            motor_age = m.age(t)
            leader_age = ref.age(t)
            if sup is not None:
                # the supervisor's read-only buffer, sent and recorded before its next step
                tau_safe = sup.step(
                    t,
                    m.q,
                    m.v,
                    tau,
                    float(motor_age.max()),
                    leader_age,
                    late,
                    tau_fallback=fallback,
                )
            else:  # saturated as the motor driver (and the simulation) would, and counted
                tau_safe = np.clip(tau, -self.torque_limit, self.torque_limit)
                saturated += bool(np.any(tau_safe != tau))
            c4 = perf()
            if bus_off:  # the interface refuses while the fault lasts
                tr.bus_off = self._injected("bus_off", t) is not None
            try:
                tr.send_torque(tau_safe)
            except can.CanError as exc:
                send_ok[k] = False
                if sup is not None:
                    sup.fault(t, f"CAN send failed: {exc}")
            c5 = perf()
            overrun[k] = c5 > clock.deadline(c + 1)
            compute_overrun[k] = late
            stage_s[k] = (c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4)
            io_s[k] = tr.io_s
            sent[k] = tau_safe if send_ok[k] else np.nan
            wanted[k] = tau
            self.monitor.observe(t, motor_age, leader_age, m.glitches, not send_ok[k], late)
            if self.on_cycle is not None:
                self.on_cycle(k, t, m.q, q_des[0], tau, sent[k])
            if self.idle is not None:
                self.idle()
            c += 1
        wakes = clock.wakes[first : first + n_cycles]
        if sup is not None:
            t_end = n_cycles * dt
            sup.stop(t_end, "end of run")
            for i in range(max_held):
                if tr.bus_off or self._held(c + i, t_end + i * dt, True):
                    break
        cycle = stage_s.sum(axis=1)
        compute = cycle - io_s
        return {
            "loop": {
                **timing_stats(wakes, dt, first),
                "compute_us_p50": percentile_us(compute, 50),
                "compute_us_p99": percentile_us(compute, 99),
                "bus_io_us_p50": percentile_us(io_s, 50),
                "bus_io_us_p99": percentile_us(io_s, 99),
                "cycle_us_p50": percentile_us(cycle, 50),
                "cycle_us_p99": percentile_us(cycle, 99),
                "overrun_fraction": float(overrun.mean()) if n_cycles else math.nan,
                "compute_overrun_fraction": float(compute_overrun.mean()) if n_cycles else math.nan,
                "cycles": n_cycles,
                "held_cycles_before": first,
            },
            "stages": {
                name: {
                    "us_p50": percentile_us(stage_s[:, i], 50),
                    "us_p99": percentile_us(stage_s[:, i], 99),
                }
                for i, name in enumerate(STAGES)
            },
            "signals": {
                "tau_sent": sent,
                "tau_controller": wanted,
                "overrun": overrun,
                "stage_s": stage_s,
                "bus_io_s": io_s,
            },
            "preview_short_cycles": int(preview_short),
            "send_errors": int((~send_ok).sum()),
            "unsupervised_saturated_cycles": saturated,
        }
