"""The simulated device in its own process, on a loopback-only CAN bus over UDP multicast.

On the real exoskeleton the runtime's process holds only the runtime: the leg, the wearer and the
actuators are elsewhere. :class:`DeviceProcess` gives the simulation the same layout: a
:class:`~exo_pin.device.simulated.SimulatedDevice` in a process of its own (``spawn``: nothing of
the runtime's process is inherited), on python-can's ``udp_multicast`` interface with a time to
live of 0, which RFC 1112 keeps on the host: the frames never reach a network. Each side opens
the same group and port (:func:`loopback_bus`); each receives every frame, its own included, and
keeps those it handles (the device: commands to :data:`~exo_pin.device.protocol.MOTOR_IDS`; the
runtime: replies and leader samples).

The two stay in lock-step, as in-process: each period the runtime sends its commands, then a
SYNC frame (:data:`SYNC_ID`, the CANopen SYNC identifier; its byte says advance, hold or end).
The device takes the frames before the SYNC as the period's, services the period (physics,
replies, leader samples) and acknowledges on a pipe; :meth:`DeviceProcess.service` returns at
the acknowledgement. So a run is repeatable and the same as with the in-process device, while the
runtime's caches and core hold only the runtime's work. On a machine with more than one core the
device process is pinned to the last core (:func:`device_cpu`) and the runtime, while it runs,
to the others (:func:`pinned`).
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator, Sequence
from typing import Any

import can
import numpy as np

from exo_pin.child import ChildProcess
from exo_pin.device.faults import Fault
from exo_pin.device.protocol import MOTOR_IDS
from exo_pin.device.simulated import DeviceConfig, SimulatedDevice
from exo_pin.exceptions import DeviceError, ParameterError
from exo_pin.sim.config import EnvConfig

#: The CANopen SYNC identifier: the runtime's end-of-period frame.
SYNC_ID = 0x080
#: The SYNC frame's byte: a period with the leg held, one that advances it, the end of the run.
HOLD, ADVANCE, END = 0, 1, 2
#: python-can's IPv4 multicast group (``UdpMulticastBus.DEFAULT_GROUP_IPv4``).
LOOPBACK_GROUP = "239.74.163.2"
#: Seconds the runtime waits for the device process to start, or to answer one period.
START_TIMEOUT = 60.0
PERIOD_TIMEOUT = 5.0


def loopback_bus(port: int) -> can.BusABC:
    """The host-local CAN bus on UDP ``port``: python-can's ``udp_multicast`` with TTL 0.

    Raises:
        ParameterError: ``port`` is not a port number above the system range.
        DeviceError: the host cannot open it (no multicast on the loopback).
    """
    if not (isinstance(port, int) and 1024 <= port <= 65535):
        raise ParameterError(f"port={port!r}; expected a UDP port number in 1024-65535")
    try:
        return can.Bus(interface="udp_multicast", channel=LOOPBACK_GROUP, port=port, hop_limit=0)
    except (OSError, can.CanError) as exc:
        raise DeviceError(
            f"cannot open the loopback UDP multicast bus ({LOOPBACK_GROUP}, port {port}): "
            f"{exc}; this host may not route multicast on its loopback (run --bus virtual)"
        ) from exc


def free_port() -> int:
    """A UDP port no socket of this host holds now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def device_cpu() -> int | None:
    """The core the device process is pinned to (the last this process may use), or ``None``
    where there is only one (both then share it)."""
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[-1] if len(cpus) > 1 else None


@contextlib.contextmanager
def pinned(exclude: int | None) -> Iterator[None]:
    """This process on every core it may use but ``exclude`` (the device's), then as before."""
    before = os.sched_getaffinity(0)
    if exclude is None or before == {exclude}:
        yield
        return
    os.sched_setaffinity(0, before - {exclude})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def _serve(
    conn: Any,
    env_config: EnvConfig,
    seed: int,
    config: DeviceConfig,
    faults: Sequence[Fault],
    subject: Any,
    port: int,
    cpu: int | None,
) -> None:
    """The device process: service a period at each SYNC, report at the end."""
    device = None
    parent = os.getppid()
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        device = SimulatedDevice(
            env_config, seed, config=config, faults=faults, subject=subject, bus=loopback_bus(port)
        )
        conn.send(("ready", None))
        frames: list[can.Message] = []
        while True:
            msg = device.bus.recv(1.0)
            if msg is None:
                if os.getppid() != parent:  # the runtime died: nobody will send the end
                    return
                continue
            ident = msg.arbitration_id
            if ident in MOTOR_IDS:
                frames.append(msg)
            elif ident == SYNC_ID and len(msg.data) == 1:
                mode = msg.data[0]
                if mode == END:
                    conn.send(("report", _report(device)))
                    return
                device.service(advance=mode == ADVANCE, frames=frames)
                frames = []
                conn.send(("ack", None))
    finally:  # an exception goes to the runtime (exo_pin.child)
        if device is not None:
            device.close()


def _report(device: SimulatedDevice) -> dict[str, Any]:
    return {
        "records": device.records(),
        "steps": device.steps,
        "terminated": device.terminated,
        "counts": device.counts(),
    }


class DeviceProcess:
    """A :class:`~exo_pin.device.simulated.SimulatedDevice` in its own process (module
    docstring), driven through the runtime's bus.

    Args:
        env_config, seed, config, faults, subject: As :class:`SimulatedDevice` (``config.channel``
            is unused: the bus is the loopback one on ``port``).
        bus: The runtime's bus (:func:`loopback_bus` on ``port``): the SYNC frames go out on it,
            after the runtime's commands.
        port: The loopback bus's UDP port.
        cpu: The core to pin the device process to (default :func:`device_cpu`).

    Raises:
        DeviceError: the process did not start, or reported an error, within
            :data:`START_TIMEOUT`.
    """

    def __init__(
        self,
        env_config: EnvConfig,
        seed: int,
        *,
        bus: can.BusABC,
        port: int,
        config: DeviceConfig | None = None,
        faults: Sequence[Fault] = (),
        subject: Any = None,
        cpu: int | None = -1,
    ) -> None:
        self.config = config or DeviceConfig()
        self.bus = bus
        self.cpu = device_cpu() if cpu == -1 else cpu
        # what the runtime side needs before the end, computed as the device computes it
        probe = SimulatedDevice.static(env_config, self.config, faults)
        self.dt, self.n_steps, self.latency_steps, self.faults = probe
        self._report: dict[str, Any] | None = None
        self._sync = [
            can.Message(arbitration_id=SYNC_ID, data=bytes([mode]), is_extended_id=False)
            for mode in (HOLD, ADVANCE, END)
        ]
        self._child = ChildProcess(
            _serve,
            (env_config, seed, self.config, tuple(faults), subject, port, self.cpu),
            name="exo-pin-device",
            method="spawn",
            error=DeviceError,
            what="the simulated device process",
            start_timeout=START_TIMEOUT,
        )

    def service(self, advance: bool = True) -> None:
        """One period of the device: SYNC after the commands, back at its acknowledgement.

        Raises:
            DeviceError: the device failed, or did not answer within :data:`PERIOD_TIMEOUT`.
            can.CanError: the bus refused the SYNC.
        """
        if self._report is not None:
            raise DeviceError("the simulated device process has ended; no more periods")
        self.bus.send(self._sync[ADVANCE if advance else HOLD])
        self._child.expect("ack", PERIOD_TIMEOUT)

    def finish(self) -> None:
        """End the run: the device reports what happened (:meth:`records` and the counts) and
        its process exits. A second call does nothing."""
        if self._report is not None:
            return
        self.bus.send(self._sync[END])
        self._report = self._child.expect("report", PERIOD_TIMEOUT)
        self._child.stop(PERIOD_TIMEOUT)

    def close(self) -> None:
        """Stop the process (after :meth:`finish`, or killed if it never got there)."""
        self._child.stop(0.1 if self._report is not None else 0.0)

    def _reported(self, key: str) -> Any:
        if self._report is None:
            raise DeviceError(f"{key} is known once the run is finished (DeviceProcess.finish)")
        return self._report[key]

    def records(self) -> dict[str, np.ndarray]:
        """The per-step truth (as :meth:`SimulatedDevice.records`)."""
        return dict(self._reported("records"))

    @property
    def steps(self) -> int:
        """Control steps simulated."""
        return int(self._reported("steps"))

    @property
    def terminated(self) -> bool:
        """Whether the episode ended early (the leg left the range of motion)."""
        return bool(self._reported("terminated"))

    def counts(self) -> dict[str, Any]:
        """As :meth:`SimulatedDevice.counts`."""
        return dict(self._reported("counts"))
