"""The runtime's side of the bus: torque commands out, motor replies and leader samples in.

:class:`CanTransport` owns one python-can bus (``virtual`` in tests; ``socketcan`` on a real
interface, unchanged) and turns frames into joint units through the
:class:`~exo_pin.device.calibration.Calibration`. A reply whose angle jumps further than the
device could move since the last one (``glitch_speed`` times the time between them) is rejected
as an encoder glitch and counted: the motor's state then ages like a missing reply.

The time spent inside the bus's own ``send`` and ``recv`` (the interface's I/O: a system call
on SocketCAN, a copy and a queue on python-can's ``virtual`` bus) is summed in :attr:`CanTransport.
io_s`, so the runtime can report its compute (encode, decode and the rest) apart from the I/O.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import can
import numpy as np

from exo_pin.device.calibration import Calibration
from exo_pin.device.protocol import (
    LEADER_ID,
    MOTOR_IDS,
    REPLY_ID,
    LeaderSample,
    MitRanges,
    torque_command,
    unpack_leader,
    unpack_reply,
)
from exo_pin.exceptions import ParameterError

#: Sequence numbers at or above this are negative sample indices (samples before t = 0).
SEQUENCE_WRAP = 1 << 16


@dataclass
class MotorStates:
    """The latest accepted reply of each motor, in joint units.

    Attributes:
        q: Joint angles [rad].
        v: Joint velocities [rad/s].
        a: Joint accelerations from the last two accepted replies [rad/s^2].
        tau: Joint torques the motors report [N m].
        received: Run time at which each was accepted [s] (``-inf``: never).
        replies: Replies accepted per motor.
        glitches: Replies rejected as encoder glitches per motor.
    """

    q: np.ndarray = field(default_factory=lambda: np.zeros(2))
    v: np.ndarray = field(default_factory=lambda: np.zeros(2))
    a: np.ndarray = field(default_factory=lambda: np.zeros(2))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(2))
    received: list[float] = field(default_factory=lambda: [-math.inf, -math.inf])
    replies: list[int] = field(default_factory=lambda: [0, 0])
    glitches: list[int] = field(default_factory=lambda: [0, 0])

    def age(self, t: float) -> np.ndarray:
        """Age of each motor's state at run time ``t`` [s] (``inf`` if never received)."""
        return np.array([t - r for r in self.received])


class CanTransport:
    """Torque commands out, replies and leader samples in, on one CAN bus.

    Args:
        bus: An open python-can bus (e.g. ``can.Bus(interface="virtual", channel=...)``).
        calibration: Motor shaft <-> joint.
        ranges: MIT-mode field ranges of the motors.
        glitch_speed: Fastest plausible joint speed between replies [rad/s].

    Attributes:
        io_s: Seconds spent inside the bus's ``send`` and ``recv`` since it was last set to 0
            (the runtime loop zeroes it each cycle).
    """

    def __init__(
        self,
        bus: can.BusABC,
        calibration: Calibration,
        ranges: MitRanges | None = None,
        glitch_speed: float = 20.0,
    ) -> None:
        if not (math.isfinite(glitch_speed) and glitch_speed > 0):
            raise ParameterError(f"glitch_speed={glitch_speed!r} rad/s must be > 0")
        self.bus = bus
        self.calibration = calibration
        self.ranges = ranges or MitRanges()
        self.glitch_speed = float(glitch_speed)
        self.motors = MotorStates()
        self.bus_off = False
        self.frames_sent = 0
        self.io_s = 0.0
        self._messages = [
            can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in MOTOR_IDS
        ]

    def send_payload(self, joint: int, data: bytes) -> None:
        """Send 8 bytes to motor ``joint``.

        Raises:
            can.CanError: the interface refused (bus-off, or an injected bus-off).
        """
        if self.bus_off:
            raise can.CanOperationError("CAN interface is bus-off (injected)")
        msg = self._messages[joint]
        msg.data = bytearray(data)
        t0 = time.perf_counter()
        try:
            self.bus.send(msg)
        finally:
            self.io_s += time.perf_counter() - t0
        self.frames_sent += 1

    def send_torque(self, tau: np.ndarray) -> None:
        """Send the joint torques (hip, knee) [N m] as two pure-torque MIT commands."""
        cal, ranges = self.calibration, self.ranges
        for j in (0, 1):
            self.send_payload(j, torque_command(cal.motor_torque(j, float(tau[j])), ranges))

    def read(self, t: float) -> list[LeaderSample]:
        """Take every waiting frame at run time ``t`` [s]: update :attr:`motors`; return the
        leader samples received, in order."""
        samples: list[LeaderSample] = []
        cal, m, recv, perf = self.calibration, self.motors, self.bus.recv, time.perf_counter
        while True:
            t0 = perf()
            msg = recv(0.0)
            self.io_s += perf() - t0
            if msg is None:
                break
            ident = msg.arbitration_id
            if ident == LEADER_ID and len(msg.data) == 8:
                samples.append(unpack_leader(bytes(msg.data)))
            elif ident == REPLY_ID and len(msg.data) == 6:
                reply = unpack_reply(bytes(msg.data), self.ranges)
                if reply.motor_id not in MOTOR_IDS:
                    continue
                j = MOTOR_IDS.index(reply.motor_id)
                q = cal.joint_angle(j, reply.position)
                v = cal.joint_velocity(j, reply.velocity)
                since = t - m.received[j]
                if m.replies[j] and abs(q - m.q[j]) > self.glitch_speed * max(since, 1e-3):
                    m.glitches[j] += 1
                    continue
                if m.replies[j] and since > 0.0:
                    m.a[j] = (v - m.v[j]) / since
                m.q[j], m.v[j] = q, v
                m.tau[j] = cal.joint_torque(j, reply.torque)
                m.received[j] = t
                m.replies[j] += 1
        return samples


def sample_index(sequence: int) -> int:
    """The leader sample's index from its 16-bit sequence (runs up to 600 s: 30,000 samples)."""
    return sequence - SEQUENCE_WRAP if sequence >= SEQUENCE_WRAP // 2 else sequence
