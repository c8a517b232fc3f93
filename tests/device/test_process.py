"""The simulated device in its own process, on python-can's udp_multicast bus kept on the host."""

from __future__ import annotations

import os

import numpy as np
import pytest

from controllers.evaluation import evaluation_config, evaluation_seed
from controllers.runtime.session import BUSES, run_virtual, standard_supervisor
from exo_pin.device.faults import Fault
from exo_pin.device.process import DeviceProcess, free_port, loopback_bus, pinned
from exo_pin.exceptions import DeviceError, ParameterError
from exo_pin.sim.config import EnvConfig
from tools import run_device


def test_the_device_in_its_own_process_gives_the_same_run() -> None:
    """Same episode, latency, quantisation, supervisor and a dropped-frame fault: the device on
    the loopback bus in its own process and on the virtual bus in this one give the same truth,
    frame for frame."""
    config = evaluation_config(episode_duration=0.6, encoder_bits=14)
    faults = [Fault("drop", start=0.3, duration=0.1, value=0.5)]
    runs = {
        bus: run_virtual(
            "pd",
            config,
            evaluation_seed(0, 0),
            latency=0.002,
            faults=faults,
            supervisor=standard_supervisor,
            bus=bus,
        )
        for bus in ("virtual", "udp")
    }
    here, there = runs["virtual"], runs["udp"]
    np.testing.assert_array_equal(there["rollout"].q, here["rollout"].q)
    np.testing.assert_array_equal(there["rollout"].tau_applied, here["rollout"].tau_applied)
    np.testing.assert_array_equal(there["signals"]["tau_sent"], here["signals"]["tau_sent"])
    assert there["device"] == here["device"]
    assert there["device"]["frames_dropped"] > 0  # the fault acted, in the other process
    assert there["faults"] == here["faults"]
    assert there["supervisor_events"] == here["supervisor_events"]
    assert there["controllers"]["pd"]["rmse_deg"] == here["controllers"]["pd"]["rmse_deg"]


def test_an_unknown_bus_and_a_bad_port_are_refused_by_name() -> None:
    with pytest.raises(ParameterError, match=r"bus='can0'; expected one of \['virtual', 'udp'\]"):
        run_virtual("pd", EnvConfig.clean(episode_duration=0.1), 0, bus="can0")
    with pytest.raises(ParameterError, match="port=80; expected a UDP port number in 1024-65535"):
        loopback_bus(80)
    assert run_device.BUSES == BUSES  # exo run's --bus choices are the session's


def test_a_host_without_loopback_multicast_gets_a_device_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import can

    def refuse(**kwargs: object) -> None:
        raise OSError(19, "No such device")

    monkeypatch.setattr(can, "Bus", refuse)
    with pytest.raises(
        DeviceError, match=r"cannot open the loopback UDP multicast bus .*--bus virtual"
    ):
        loopback_bus(free_port())


def test_a_device_that_fails_in_its_process_says_why() -> None:
    """The child's own error comes back as a DeviceError with its traceback (here: a subject
    the environment refuses), not a hang."""
    port = free_port()
    bus = loopback_bus(port)
    try:
        with pytest.raises(DeviceError, match="simulated device process failed") as info:
            DeviceProcess(
                EnvConfig.clean(episode_duration=0.1), 0, bus=bus, port=port, subject=42, cpu=None
            )
        assert "subject" in str(info.value)
    finally:
        bus.shutdown()


def test_periods_after_the_end_and_records_before_it_are_refused() -> None:
    port = free_port()
    bus = loopback_bus(port)
    device = DeviceProcess(EnvConfig.clean(episode_duration=0.1), 0, bus=bus, port=port, cpu=None)
    try:
        with pytest.raises(DeviceError, match=r"known once the run is finished"):
            device.records()
        device.service(advance=True)
        device.service(advance=False)
        device.finish()
        device.finish()  # a second end does nothing
        assert device.steps == 1  # one period advanced the leg, the held one did not
        assert device.records()["q"].shape == (1, 2)
        with pytest.raises(DeviceError, match="has ended; no more periods"):
            device.service()
    finally:
        device.close()
        bus.shutdown()
    assert not device._child.process.is_alive()  # noqa: SLF001


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores to pin")
def test_pinned_keeps_the_runtime_off_the_device_core_and_restores_it() -> None:
    before = os.sched_getaffinity(0)
    core = max(before)
    with pinned(core):
        assert os.sched_getaffinity(0) == before - {core}
    assert os.sched_getaffinity(0) == before
