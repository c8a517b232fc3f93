"""The 500 Hz runtime against the simulated device on a real python-can virtual bus."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from controllers.delayed import Delayed
from controllers.evaluation import evaluate, evaluation_config, evaluation_seed
from controllers.pd import PD
from controllers.runtime.session import run_virtual, standard_supervisor
from controllers.runtime.supervisor_limits import SupervisorLimits
from controllers.runtime.transport import CanTransport
from exo_pin.device.calibration import Calibration
from exo_pin.device.faults import FAULT_KINDS, Fault
from exo_pin.exceptions import DeviceError, ParameterError
from exo_pin.model.parameters import DeviceParameters
from exo_pin.record.rerun_read import recorded_rmse_deg
from exo_pin.sim.env import ExoLeaderFollowerEnv
from tools.cli import main

ROOT = Path(__file__).resolve().parents[3]
SUBJECT = ROOT / "urdf" / "default.toml"


def test_exo_run_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, rrd = tmp_path / "run.json", tmp_path / "run.rrd"
    args = ["run", "--bus", "virtual", "--duration", "2", "--subject", str(SUBJECT)]
    code = main([*args, "--json", str(out), "--rrd", str(rrd)])
    assert code == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    loop = result["loop"]
    assert set(loop) >= {"period_us_p50", "jitter_us_p99", "compute_us_p99", "overrun_fraction"}
    assert loop["cycles"] == 1000 and loop["period_us_p50"] > 0  # timings: the benchmark
    assert set(result["stages"]) == {"read", "reference", "control", "supervise", "send"}
    pd = result["controllers"]["pd"]
    assert pd["steps"] == 1000 and set(pd["rmse_deg"]) == {"hip", "knee"}
    states = [(e["from"], e["to"]) for e in result["supervisor_events"] if e["from"] != e["to"]]
    assert states[0] == ("idle", "enable") and ("enable", "assist") in states
    assert states[-1][1] == "stopped"  # the run ends commanded to zero torque
    assert result["device"]["exit_confirmed"] == [True, True]
    assert result["device"]["motors_enabled_at_end"] == [False, False]
    assert result["device"]["leader_samples"] >= 100 and result["phase"]["strides"] >= 1
    assert "RMSE hip" in capsys.readouterr().out
    recorded = recorded_rmse_deg(rrd, "run_pd")  # the recording holds the device's truth
    assert np.allclose(recorded, [pd["rmse_deg"]["hip"], pd["rmse_deg"]["knee"]], rtol=1e-4)


def test_exo_run_with_the_device_in_its_own_process(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "udp.json"
    args = ["run", "--duration", "0.4", "--latency", "0.002", "--json"]
    assert main(["run", "--bus", "udp", *args[1:], str(out)]) == 0, capsys.readouterr().err
    assert "on the loopback bus (device in its own process)" in capsys.readouterr().out
    here = tmp_path / "virtual.json"
    assert main([*args, str(here)]) == 0
    udp, virtual = json.loads(out.read_text()), json.loads(here.read_text())
    assert udp["loop"]["cycles"] == 200
    assert udp["controllers"]["pd"]["rmse_deg"] == virtual["controllers"]["pd"]["rmse_deg"]
    assert udp["device"]["exit_confirmed"] == [True, True]


def test_bad_options_are_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--fault", "melt@1"]) == 2
    assert "fault kind='melt'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["run", "--duration", "0"])
    assert stop.value.code == 2
    assert "--duration: '0' is out of range" in capsys.readouterr().err


@pytest.mark.slow
def test_runtime_tracks_as_exo_evaluate_at_the_same_latency_and_quantisation() -> None:
    """Unsupervised (the supervisor's limits would change the torque): the pipeline alone."""
    config = evaluation_config(episode_duration=1.5, subject_file=SUBJECT, encoder_bits=14)
    run = run_virtual("pd", config, evaluation_seed(0, 0), latency=0.004)
    sim = evaluate(
        ["pd"], subject_file=SUBJECT, n_subjects=1, episode_duration=1.5, latency=0.004,
        encoder_bits=14,
    )  # fmt: skip
    ours, theirs = run["controllers"]["pd"]["rmse_deg"], sim["controllers"]["pd"]["rmse_deg"]
    for joint in ("hip", "knee"):
        assert abs(ours[joint] / theirs[joint] - 1.0) < 0.05, (joint, ours, theirs)
    no_latency = evaluate(["pd"], subject_file=SUBJECT, n_subjects=1, episode_duration=1.5)
    assert no_latency["controllers"]["pd"]["rmse_deg"] != theirs  # the latency is not hidden


def _faulted(fault: Fault, duration: float = 0.8) -> dict[str, Any]:
    config = evaluation_config(episode_duration=duration, subject_file=SUBJECT)
    return run_virtual(
        "pd", config, evaluation_seed(0, 0), faults=[fault], supervisor=standard_supervisor
    )


FAULTS = {
    "drop": Fault("drop", start=0.3, value=0.5),
    "delay": Fault("delay", start=0.3, duration=0.02, value=4),
    "silent_motor": Fault("silent_motor", start=0.3, joint=1),
    "bus_off": Fault("bus_off", start=0.3),
    "encoder_glitch": Fault("encoder_glitch", start=0.3, duration=0.002, value=0.3),
    "leader_freeze": Fault("leader_freeze", start=0.3),
    "overrun": Fault("overrun", start=0.3, duration=0.02, value=0.005),
}
#: Faults after which the supervisor must fault (the others are tolerated or rejected).
MUST_FAULT = {"silent_motor", "bus_off", "leader_freeze", "overrun", "drop", "delay"}


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_each_injected_fault_is_detected_in_time_and_ends_safe(kind: str) -> None:
    result = _faulted(FAULTS[kind])
    (report,) = result["faults"]
    assert report["detected_s"] is not None, report
    assert report["in_time"], report
    limits = SupervisorLimits.from_device(DeviceParameters())
    sent = result["signals"]["tau_sent"]
    ok = sent[np.isfinite(sent).all(axis=1)]
    assert np.all(np.abs(ok) <= np.array(limits.torque_max) + 1e-9)
    steps = np.abs(np.diff(ok, axis=0))
    assert np.all(steps <= np.array(limits.torque_rate_max) * 0.002 + 1e-9)
    transitions = [(e["from"], e["to"], e["reason"]) for e in result["supervisor_events"]]
    if kind in MUST_FAULT:
        faults = [e for e in transitions if e[1] == "fault"]
        assert faults and faults[0][0] == "assist", transitions
    assert transitions[-1][1] in ("fault", "stopped")
    if kind != "bus_off":  # bus-off: the actuators' own timeout zeroes them (tested below)
        assert np.allclose(ok[-1], 0.0) or transitions[-1][1] == "stopped"


def test_bus_off_leaves_the_actuators_to_their_own_timeout() -> None:
    result = _faulted(FAULTS["bus_off"])
    applied = result["rollout"].tau_applied
    k = int(round((0.3 + 0.02) / 0.002)) + 2  # past the start plus the 20 ms command timeout
    assert result["send_errors"] > 0
    assert np.all(applied[k:] == 0.0)


def test_an_injected_bus_off_ends_with_its_duration() -> None:
    fault = Fault("bus_off", start=0.3, duration=0.1)
    config = evaluation_config(episode_duration=0.8, subject_file=SUBJECT)
    result = run_virtual("pd", config, evaluation_seed(0, 0), faults=[fault])
    refused = [fault.active(k * 0.002) for k in range(400)]
    assert result["send_errors"] == sum(refused) == 50
    sent = result["signals"]["tau_sent"]
    assert np.array_equal(~np.isfinite(sent).all(axis=1), refused)  # sent again after 0.4 s


def test_a_motor_silent_from_the_start_fails_the_handshake_naming_it() -> None:
    config = evaluation_config(episode_duration=0.2, subject_file=SUBJECT)
    silent = Fault("silent_motor", start=0.0, joint=1)
    expected = r"did not answer F+C within 100 periods \(silent: \['knee'\]\)"
    with pytest.raises(DeviceError, match=expected):
        run_virtual("pd", config, evaluation_seed(0, 0), faults=[silent])


def test_delayed_controller_sees_the_measured_state_late() -> None:
    env = ExoLeaderFollowerEnv(episode_duration=0.1)
    obs, info = env.reset(seed=0)
    late, now = Delayed(PD(), 2), PD()
    late.reset(env)
    now.reset(env)
    seen = [obs]
    for k in range(6):
        torque = late(obs, info)
        expected = obs.copy()
        expected[:6] = seen[max(0, k - 2)][:6]
        assert np.array_equal(torque, now(expected, info))
        obs, _, _, _, info = env.step(torque)
        seen.append(obs)
    with pytest.raises(ParameterError, match="steps=-1 must be an integer >= 0"):
        Delayed(PD(), -1)


def test_evaluate_gains_device_options_that_default_off() -> None:
    from controllers.evaluation import with_latency

    assert evaluation_config().encoder_resolution is None
    assert evaluation_config(encoder_bits=14).encoder_resolution == 2**14
    with pytest.raises(ParameterError, match="encoder_bits=0 must be an integer >= 1"):
        evaluation_config(encoder_bits=0)
    (wrapped,) = with_latency([PD()], 0.003, 0.002)
    assert isinstance(wrapped, Delayed) and wrapped.steps == 2 and wrapped.name == "pd"
    with pytest.raises(ParameterError, match="latency=-0.1 s must be finite and >= 0"):
        with_latency([PD()], -0.1, 0.002)
    plain = evaluate(["pd"], n_subjects=1, episode_duration=0.2)
    assert "latency_s" not in plain["config"] and "encoder_bits" not in plain["config"]


def test_the_safe_adapter_runs_on_the_device_inside_its_wearers_bound() -> None:
    """``exo run --controller td3_safe`` raised: the controller was reset on an env without an
    episode, so it had no wearer model for its bound; it now gets the device's wearer."""
    from controllers.stability import episode_bound
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    config = evaluation_config(episode_duration=0.6, subject_file=SUBJECT)
    run = run_virtual("td3_safe", config, evaluation_seed(0, 0), supervisor=standard_supervisor)
    assert [e["to"] for e in run["supervisor_events"]] == ["enable", "assist", "stopped"]
    env = ExoLeaderFollowerEnv(config)
    env.reset(seed=evaluation_seed(0, 0))
    bound = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    scale = run["rollout"].scale
    assert np.all(scale[np.isfinite(scale)] <= bound.max() + 1e-9)
    assert run["controllers"]["td3_safe"]["rmse_deg"] is not None


def test_on_a_delayed_loop_the_safe_adapters_bound_is_that_loops(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """With a control period of bus latency ``td3_safe`` chattered (its bound was the delay-free
    loop's, 1.70 on this wearer): the runtime now tells it the delay and its bound is the delayed
    loop's (about half), so it runs through without a supervisor fault. An adapter clipped to a
    fixed delay-free bound is flagged instead."""
    from controllers.adapter import AdapterConfig, PDAdapter
    from controllers.registry import make_controller
    from controllers.runtime.session import loop_warnings
    from controllers.stability import episode_bound
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    config = evaluation_config(episode_duration=0.6, subject_file=SUBJECT)
    run = run_virtual(
        "td3_safe", config, evaluation_seed(0, 0), latency=0.002, supervisor=standard_supervisor
    )
    assert [e["to"] for e in run["supervisor_events"]] == ["enable", "assist", "stopped"]
    env = ExoLeaderFollowerEnv(config)
    env.reset(seed=evaluation_seed(0, 0))
    delayed = episode_bound(env, (100.0, 100.0), (50.0, 50.0), delay_steps=1)
    free = episode_bound(env, (100.0, 100.0), (50.0, 50.0))
    assert np.all(delayed < 0.6 * free)
    scale = run["rollout"].scale
    assert np.all(scale[np.isfinite(scale)] <= delayed.max() + 1e-9)
    assert run["warnings"] == []
    dt = 0.002
    fixed = PDAdapter(
        lambda o: np.ones(2),
        config=AdapterConfig(stability_bound=True, stability_loop="simulator"),
        name="bounded",
    )
    (warning,) = loop_warnings(fixed, 0.002, dt)
    assert warning.startswith("bounded: its scale is clipped to the stability bound of a loop")
    assert "2 ms of bus latency" in warning
    assert loop_warnings(fixed, 0.0, dt) == []
    for spec in ("td3_safe", "td3_residual", "pd"):
        assert loop_warnings(make_controller(spec), 0.002, dt) == []
    args = ["run", "--controller", "td3_safe", "--latency", "0.002", "--duration", "0.2"]
    assert main([*args, "--subject", str(SUBJECT)]) == 0
    assert "warning:" not in capsys.readouterr().err


def test_the_phase_estimator_takes_each_sample_one_control_period_later() -> None:
    """The online reference stores a sample and extends the preview when it arrives; its phase
    estimator takes it at the next call (or flush), off the decision's control step, and ends
    with the estimate of every sample."""
    from controllers.runtime.reference import OnlineReference
    from exo_pin.device.protocol import LeaderSample
    from exo_pin.gait.phase import make_estimator
    from exo_pin.sim.config import EnvConfig

    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=3.0))
    env.reset(seed=0)
    ref_traj, config = env.episode.reference, env.config
    first = int(round(ref_traj.imu_time[0] * config.reference.imu_rate))
    online = OnlineReference(
        config.reference,
        env.episode.model.device,
        (np.array(ref_traj.leader_min), np.array(ref_traj.leader_max)),
        config.max_episode_steps,
        config.preview_offsets,
        first,
    )
    direct = make_estimator(
        config.reference.estimator, initial_period=config.reference.cycle_duration
    )

    def key(estimate: object) -> object:  # the phase may be NaN: compare the rest
        return None if estimate is None else (estimate.t, estimate.state, estimate.period)

    previous = None
    for i, (hip, knee) in enumerate(np.asarray(ref_traj.imu_q)):
        online.add([LeaderSample(float(hip), float(knee), (first + i) % (1 << 16), 0)])
        assert online.latest_index == first + i  # stored at once (the leader watchdog's age)
        assert key(online.estimate) == key(previous)  # estimated up to the sample before
        previous = direct.update((first + i) / config.reference.imu_rate, float(hip), float(knee))
    online.flush()
    assert key(online.estimate) == key(previous) and online.estimate.strides == previous.strides
    q_des, _, known = online.preview(0)
    assert known and np.allclose(q_des[0], ref_traj.q[0], atol=1e-9)  # the env's reference


@pytest.mark.parametrize("feasibility", ["affine", "fit", "soft"])
def test_the_online_reference_step_by_step_equals_the_block_reference(feasibility: str) -> None:
    """After its first block the online reference computes one step a cycle in plain floats;
    fed one sample per IMU period, every step it computed equals the vectorised
    ``desired_from_samples`` on all the samples, and with the default map the env's reference."""
    import dataclasses

    from controllers.runtime.reference import OnlineReference
    from exo_pin.device.protocol import LeaderSample
    from exo_pin.gait.trajectory import desired_from_samples
    from exo_pin.sim.config import EnvConfig

    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=3.0))
    env.reset(seed=0)
    ref_traj, config = env.episode.reference, env.config
    reference = dataclasses.replace(config.reference, feasibility=feasibility)
    first = int(round(ref_traj.imu_time[0] * reference.imu_rate))
    leader_range = (np.array(ref_traj.leader_min), np.array(ref_traj.leader_max))
    device = env.episode.model.device
    online = OnlineReference(
        reference, device, leader_range, config.max_episode_steps, config.preview_offsets, first
    )
    imu = np.asarray(ref_traj.imu_q)
    k, known_after_first_block = 0, None
    for i, (hip, knee) in enumerate(imu):
        online.add([LeaderSample(float(hip), float(knee), (first + i) % (1 << 16), 0)])
        for _ in range(online.ratio if first + i >= 0 else 0):
            if k < config.max_episode_steps:
                assert online.preview(k)[2]  # always known
                known_after_first_block = known_after_first_block or online._known
                k += 1
    n = online._known
    assert known_after_first_block is not None and n > known_after_first_block + 1000
    q, v, _ = desired_from_samples(
        reference, imu, first, n, online.delay_steps, device=device, leader_range=leader_range
    )
    assert np.abs(online._q[:n] - q).max() < 1e-12
    assert np.abs(online._v[:n] - v).max() < 1e-12
    if feasibility == "affine":  # the env's own reference (built offline from the same samples)
        m = min(n, len(ref_traj.q))
        assert np.abs(online._q[:m] - ref_traj.q[:m]).max() < 1e-9


class _SlowBus(can.BusABC):  # type: ignore[misc]
    """python-can's virtual bus whose send and recv each take at least ``delay`` [s]."""

    def __init__(self, channel: str, delay: float) -> None:
        self._bus = can.Bus(interface="virtual", channel=channel)
        self._delay = delay
        super().__init__(channel=channel)

    def _wait(self) -> None:
        until = time.perf_counter() + self._delay
        while time.perf_counter() < until:
            pass

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._wait()
        self._bus.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._wait()
        return self._bus.recv(timeout), False

    def shutdown(self) -> None:
        self._bus.shutdown()
        super().shutdown()


def test_the_transport_counts_the_buss_own_io_apart() -> None:
    """The compute the issue bounds is encode/decode and the rest; the interface's own send and
    recv (a copy and a queue here, a system call on SocketCAN) is counted apart, in io_s."""
    bus = _SlowBus("io-test", 2e-3)
    peer = can.Bus(interface="virtual", channel="io-test")
    try:
        transport = CanTransport(bus, Calibration(ratio=(1.0, 1.0)))
        t0 = time.perf_counter()
        transport.send_torque(np.zeros(2))  # two frames
        assert peer.recv(1.0) is not None and peer.recv(1.0) is not None
        transport.read(0.0)  # one empty recv
        wall = time.perf_counter() - t0
        assert 3 * 2e-3 <= transport.io_s <= wall
    finally:
        bus.shutdown()
        peer.shutdown()


def test_compute_is_the_cycle_less_the_bus_io() -> None:
    config = evaluation_config(episode_duration=0.3, subject_file=SUBJECT)
    run = run_virtual("pd", config, evaluation_seed(0, 0))
    cycle = run["signals"]["stage_s"].sum(axis=1)
    io = run["signals"]["bus_io_s"]
    assert io.shape == cycle.shape == (150,)
    assert np.all(io > 0) and np.all(io < cycle)  # every cycle drains and sends on the bus
    loop = run["loop"]
    assert loop["compute_us_p99"] == pytest.approx(np.percentile(cycle - io, 99) * 1e6)
    assert loop["cycle_us_p99"] == pytest.approx(np.percentile(cycle, 99) * 1e6)
    assert loop["bus_io_us_p50"] == pytest.approx(np.percentile(io, 50) * 1e6)
