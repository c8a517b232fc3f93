"""A simulated device on python-can's ``virtual`` bus: two AK motors and the leader IMU.

Behind the frames of :mod:`exo_pin.device.protocol` sits one
:class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` episode: the Pinocchio leg (RK4 at 2 kHz, four
substeps a 500 Hz period), the wearer and the disturbances, the leader reference and its 50 Hz
IMU samples, the encoder model (``EnvConfig.encoder_resolution``). Each :meth:`service` is one
control period of the device:

1. read the frames on its bus: enter / exit / zero commands and MIT-mode commands per motor;
2. each motor in motor mode applies ``kp (p_des - p) + kd (v_des - v) + t_ff`` of its latest
   command, or zero torque once no command came for ``command_timeout`` (the actuator's own
   watchdog); the torque is held over the period;
3. the physics advances one period (until the episode ends: then the leg is held);
4. each motor that got a frame answers with the state at the period's end (the encoder's,
   quantised, then the reply's 16/12-bit fields), ``latency`` later; the leader IMU sends each
   sample when it is due.

The device is serviced in lock-step by the runtime (in its idle time after the commands are
sent), so a run is repeatable and the same as ``exo evaluate`` with the same latency and
quantisation. Faults (:mod:`exo_pin.device.faults`) change step 4. The motors' mounting (zero and
direction, :class:`~exo_pin.device.calibration.Calibration`) is the device's, hidden from the
runtime, which must calibrate.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from exo_pin.device.calibration import Calibration
from exo_pin.device.faults import DEVICE_FAULTS, Fault
from exo_pin.device.protocol import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    LEADER_ID,
    MOTOR_IDS,
    REPLY_ID,
    ZERO_POSITION,
    LeaderSample,
    MitRanges,
    MotorCommand,
    MotorReply,
    pack_leader,
    pack_reply,
    unpack_command,
)
from exo_pin.exceptions import ParameterError
from exo_pin.gait.leader import leader_motion
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Columns recorded per control step (as :func:`controllers.evaluation.run_episode`).
RECORDED = ("q_des", "v_des", "q", "v", "a", "tau_cmd", "tau_applied", "tau_human", "tau_dist")


@dataclass(frozen=True)
class DeviceConfig:
    """The simulated device's bus and actuator settings.

    Attributes:
        channel: The virtual bus channel.
        latency: Bus latency of the replies [s], rounded up to control periods.
        command_timeout: The actuators' own watchdog: zero torque after this long without a
            command [s].
        ranges: The MIT-mode field ranges.
        zero: The motors' encoder zero (motor position at ``q = 0``) [rad].
        direction: The motors' mounting direction (+1 / -1).
    """

    channel: str = "exo-pin"
    latency: float = 0.0
    command_timeout: float = 0.02
    ranges: MitRanges = field(default_factory=MitRanges)
    zero: tuple[float, float] = (0.0, 0.0)
    direction: tuple[int, int] = (1, 1)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latency) and self.latency >= 0.0):
            raise ParameterError(f"latency={self.latency!r} s must be finite and >= 0")
        if not (math.isfinite(self.command_timeout) and self.command_timeout > 0.0):
            raise ParameterError(f"command_timeout={self.command_timeout!r} s must be > 0")


def _leader_samples(
    config: EnvConfig, ref: Any, first: int, n_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """The leader IMU samples the device sends: the episode's (those its reference was built
    from), then the leader's motion on to the end of the run (the desired trajectory, half a
    cycle behind, never reads these; the runtime's leader watchdog and phase estimator do)."""
    rc = config.reference
    ratio = rc.steps_per_sample
    steps, q = np.asarray(ref.imu_steps), np.asarray(ref.imu_q)
    last = n_steps // ratio + 1
    more = np.arange(first + len(q), last + 1)
    if more.size == 0 or rc.source not in ("gait", "eq8"):
        return steps, q
    leader = leader_motion(rc.source, rc.cycle_duration, rc.harmonics)
    latency = steps[-1] - (first + len(q) - 1) * ratio
    return (
        np.concatenate([steps, more * ratio + latency]),
        np.concatenate([q, leader(more / rc.imu_rate)]),
    )


class SimulatedDevice:
    """Two simulated AK motors and a leader IMU answering on a virtual CAN bus.

    Args:
        env_config: The episode's configuration (subject, wearer, reference, encoder).
        seed: The episode's seed (``env.reset(seed=seed)``); also seeds the dropped frames.
        config: Bus and actuator settings.
        faults: Faults to inject (those of :data:`~exo_pin.device.faults.DEVICE_FAULTS`; the
            others are the runtime's and ignored here).
        subject: A subject for ``env.reset(options={"subject": ...})``.
        bus: The bus to answer on (default: python-can's ``virtual`` bus on ``config.channel``);
            :mod:`exo_pin.device.process` gives it a loopback UDP bus in its own process.
    """

    def __init__(
        self,
        env_config: EnvConfig,
        seed: int,
        *,
        config: DeviceConfig | None = None,
        faults: Sequence[Fault] = (),
        subject: Any = None,
        bus: can.BusABC | None = None,
    ) -> None:
        self.config = config or DeviceConfig()
        self.env = ExoLeaderFollowerEnv(env_config)
        options = {"subject": subject} if subject is not None else None
        self._obs, self._info = self.env.reset(seed=seed, options=options)
        episode = self.env.episode
        self.mount = Calibration(
            self.config.zero,
            self.config.direction,
            tuple(float(r) for r in episode.model.device.transmission_ratio),  # type: ignore[arg-type]
        )
        self.dt, self.n_steps, self.latency_steps, self.faults = self.static(
            env_config, self.config, faults
        )
        self._rng = np.random.default_rng(seed)
        self._timeout_steps = self.config.command_timeout / self.dt
        self.bus = (
            bus if bus is not None else can.Bus(interface="virtual", channel=self.config.channel)
        )
        self.k = 0
        self._tick = 0  # services so far: the bus's clock (held ones included)
        self.ended = False
        self.terminated = False
        self.enabled = [False, False]
        self._command = [MotorCommand(0.0, 0.0, 0.0, 0.0, 0.0)] * 2
        self._last_command = [-math.inf, -math.inf]
        self._pending: deque[tuple[int, can.Message]] = deque()
        ref = episode.reference
        self._imu_first = int(round(ref.imu_time[0] * env_config.reference.imu_rate))
        self._imu_steps, self._imu_q = _leader_samples(
            env_config, ref, self._imu_first, self.n_steps
        )
        self._imu_next = 0
        self._imu_last: LeaderSample | None = None
        self._effect = 0
        self._rec = {key: np.zeros((self.n_steps, 2)) for key in RECORDED}
        self._reward = np.zeros(self.n_steps)
        self._clip = np.zeros((self.n_steps, 2), dtype=bool)
        self._rom = np.zeros(self.n_steps, dtype=bool)
        self.frames_sent = 0
        self.frames_dropped = 0
        #: Run time of each fault's first effect on a frame [s] (by index in ``faults``).
        self.first_effect: dict[int, float] = {}

    @staticmethod
    def static(
        env_config: EnvConfig, config: DeviceConfig, faults: Sequence[Fault]
    ) -> tuple[float, int, int, tuple[Fault, ...]]:
        """``(dt, n_steps, latency_steps, faults)`` of a device: its period [s], the episode's
        control steps, the reply latency in periods (rounded up) and the faults it injects."""
        dt = env_config.control_dt
        return (
            dt,
            env_config.max_episode_steps,
            math.ceil(config.latency / dt - 1e-9),
            tuple(f for f in faults if f.kind in DEVICE_FAULTS),
        )

    # --- bus ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Shut the device's bus down."""
        self.bus.shutdown()

    def _time(self) -> float:
        return self.k * self.dt

    def _active(self, kind: str, joint: int | None = None) -> Fault | None:
        t = self._time()
        for i, fault in enumerate(self.faults):
            if fault.kind == kind and fault.active(t) and (joint is None or fault.joint == joint):
                self._effect = i
                return fault
        return None

    def _affected(self) -> None:
        """The fault last returned by :meth:`_active` changed a frame now."""
        self.first_effect.setdefault(self._effect, self._time())

    def _waiting(self) -> Iterator[can.Message]:
        while (msg := self.bus.recv(0.0)) is not None:
            yield msg

    def _read_commands(self, frames: Iterable[can.Message] | None = None) -> set[int]:
        """Handle ``frames`` (default: every frame waiting on the bus); the joints addressed."""
        addressed: set[int] = set()
        for msg in self._waiting() if frames is None else frames:
            if msg.arbitration_id not in MOTOR_IDS or len(msg.data) != 8:
                continue
            j = MOTOR_IDS.index(msg.arbitration_id)
            data = bytes(msg.data)
            addressed.add(j)
            if data == ENTER_MOTOR_MODE:
                self.enabled[j] = True
            elif data == EXIT_MOTOR_MODE:
                self.enabled[j] = False
            elif data == ZERO_POSITION:  # the present position becomes the encoder's zero
                zero = list(self.mount.zero)
                zero[j] = self.mount.zero[j] - self.mount.motor_position(j, float(self._obs[j]))
                self.mount = Calibration((zero[0], zero[1]), self.mount.direction, self.mount.ratio)
            else:
                self._command[j] = unpack_command(data, self.config.ranges)
                self._last_command[j] = self.k
        return addressed

    def _joint_torque(self) -> np.ndarray:
        tau = np.zeros(2)
        for j in range(2):
            if not self.enabled[j] or self.k - self._last_command[j] > self._timeout_steps:
                continue
            cmd = self._command[j]
            p = self.mount.motor_position(j, float(self._info["q"][j]))
            w = self.mount.motor_velocity(j, float(self._info["v"][j]))
            motor = cmd.kp * (cmd.p_des - p) + cmd.kd * (cmd.v_des - w) + cmd.t_ff
            tau[j] = self.mount.joint_torque(j, motor)
        return tau

    def _step_physics(self, tau: np.ndarray) -> None:
        k, info = self.k, self._info
        for key in ("q_des", "v_des", "q", "v", "a"):
            self._rec[key][k] = info[key]
        self._obs, reward, terminated, _, self._info = self.env.step(tau)
        for key in ("tau_cmd", "tau_applied", "tau_human", "tau_dist"):
            self._rec[key][k] = self._info[key]
        self._reward[k] = reward
        self._clip[k], self._rom[k] = self._info["velocity_clip"], self._info["rom_exit"]
        if terminated:
            self.terminated = True

    def _reply(self, j: int) -> None:
        if self._active("silent_motor", j) is not None:
            self._affected()
            return
        drop = self._active("drop")
        if drop is not None and self._rng.random() < drop.value:
            self._affected()
            self.frames_dropped += 1
            return
        q, v = float(self._obs[j]), float(self._obs[2 + j])
        glitch = self._active("encoder_glitch", j)
        if glitch is not None:
            self._affected()
            q += glitch.value
        tau = float(self._info["tau_applied"][j]) if self.enabled[j] else 0.0
        reply = MotorReply(
            MOTOR_IDS[j],
            self.mount.motor_position(j, q),
            self.mount.motor_velocity(j, v),
            self.mount.motor_torque(j, tau),
        )
        data = pack_reply(reply, self.config.ranges)
        delay = self._active("delay")
        extra = 0 if delay is None else int(delay.value)
        if extra:
            self._affected()
        msg = can.Message(arbitration_id=REPLY_ID, data=data, is_extended_id=False)
        self._pending.append((self._tick + self.latency_steps + extra, msg))

    def _send_leader(self) -> None:
        while self._imu_next < len(self._imu_steps) and self._imu_steps[self._imu_next] <= self.k:
            i = self._imu_next
            sample = LeaderSample(
                float(self._imu_q[i, 0]), float(self._imu_q[i, 1]), self._imu_first + i, 0
            )
            if self._active("leader_freeze") is not None and self._imu_last is not None:
                self._affected()
                sample = self._imu_last
            self._imu_last = sample
            data = pack_leader(sample)
            self._send(can.Message(arbitration_id=LEADER_ID, data=data, is_extended_id=False))
            self._imu_next += 1

    def _send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self.frames_sent += 1

    def _release(self) -> None:
        kept: deque[tuple[int, can.Message]] = deque()
        while self._pending:
            due, msg = self._pending.popleft()
            if due <= self._tick:
                self._send(msg)
            else:
                kept.append((due, msg))
        self._pending = kept

    def service(self, advance: bool = True, frames: Iterable[can.Message] | None = None) -> None:
        """One control period of the device (module docstring); ``advance=False`` answers the
        frames waiting with the leg held (the handshake, the goodbye, and the held cycles while
        the supervisor enables and stops); the bus latency runs on either. ``frames``: the
        frames of this period, already read off the bus (default: read them now)."""
        addressed = self._read_commands(frames)
        if advance:
            if not self.ended:
                self._step_physics(self._joint_torque())
            self.k += 1
            self.ended = self.ended or self.terminated or self.k >= self.n_steps
        for j in sorted(addressed):
            self._reply(j)
        self._send_leader()
        self._release()
        self._tick += 1

    def finish(self) -> None:
        """End the run: later periods hold the leg (as :class:`~exo_pin.device.process.
        DeviceProcess`, whose process then reports and exits)."""
        self.ended = True

    # --- what happened ------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Control steps simulated."""
        return min(self.k, self.n_steps)

    def counts(self) -> dict[str, Any]:
        """``frames_sent``, ``frames_dropped``, ``enabled`` (per motor, now) and
        ``first_effect`` (run time of each fault's first effect, by index in ``faults``)."""
        return {
            "frames_sent": self.frames_sent,
            "frames_dropped": self.frames_dropped,
            "enabled": list(self.enabled),
            "first_effect": dict(self.first_effect),
        }

    def records(self) -> dict[str, np.ndarray]:
        """The per-step truth (as ``run_episode`` records it) of the steps simulated."""
        n = self.steps
        out = {key: arr[:n].copy() for key, arr in self._rec.items()}
        out["reward"] = self._reward[:n].copy()
        out["velocity_clip"] = self._clip[:n].copy()
        out["rom_exit"] = self._rom[:n].copy()
        return out

    def jig(self, q: Sequence[float]) -> None:
        """Hold the leg at joint angles ``q`` [rad] at rest (a calibration jig), before a run."""
        state = np.asarray(q, dtype=np.float64)
        self.env._q = [float(state[0]), float(state[1])]  # noqa: SLF001 (the jig moves the leg)
        self.env._v = [0.0, 0.0]
        self._obs = self.env._observation()
        self._info = self.env._info()
