"""One run of the runtime against the simulated device on a virtual CAN bus, start to end.

:func:`run_virtual`: the simulated device (:mod:`exo_pin.device.simulated`) and the runtime's
transport open the same ``virtual`` channel; the runtime puts both motors in motor mode and
reads their first replies and the leader's buffered samples (the handshake), runs the 500 Hz
loop (:class:`~controllers.runtime.loop.RuntimeLoop`) for the episode, then commands zero torque
and takes the motors out of motor mode. The device's truth becomes a
:class:`~exo_pin.record.rollout.Rollout`, so the metrics are those of ``exo evaluate``
(:func:`controllers.evaluation.metrics_from_rollouts`). With ``bus="udp"`` the device runs in
its own process on a loopback-only bus instead (:mod:`exo_pin.device.process`): the same run.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from typing import Any

import can
import numpy as np

from controllers.base import Controller
from controllers.evaluation import metrics_from_rollouts
from controllers.registry import make_controller
from controllers.runtime.clock import realtime
from controllers.runtime.loop import RuntimeLoop, SafetyLayer
from controllers.runtime.reference import OnlineReference
from controllers.runtime.supervisor import Supervisor
from controllers.runtime.supervisor_limits import SupervisorLimits
from controllers.runtime.transport import CanTransport
from exo_pin.conventions import JOINTS, ObservationLayout
from exo_pin.device.calibration import Calibration
from exo_pin.device.faults import Fault
from exo_pin.device.process import DeviceProcess, device_cpu, free_port, loopback_bus, pinned
from exo_pin.device.protocol import ENTER_MOTOR_MODE, EXIT_MOTOR_MODE
from exo_pin.device.simulated import DeviceConfig, SimulatedDevice
from exo_pin.exceptions import DeviceError, ParameterError
from exo_pin.model.parameters import DeviceParameters
from exo_pin.record.rollout import Rollout
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Device periods the handshake waits for both motors' first replies.
HANDSHAKE_PERIODS = 100
#: Periods of zero-torque commands after the first replies (the bus latency's pipeline fills).
SETTLE_PERIODS = 10
#: Where the simulated device runs (:func:`run_virtual`'s ``bus``).
BUSES = ("virtual", "udp")
#: Builds the safety layer from the device's limits and the control and IMU periods [s].
SupervisorFactory = Callable[[DeviceParameters, float, float], SafetyLayer]


def standard_supervisor(device: DeviceParameters, control_dt: float, imu_dt: float) -> Supervisor:
    """The safety supervisor with the device's limits (:class:`SupervisorLimits.from_device`)."""
    return Supervisor(SupervisorLimits.from_device(device), control_dt, imu_dt)


def _rollout(
    device: SimulatedDevice | DeviceProcess,
    own: ExoLeaderFollowerEnv,
    name: str,
    scale: np.ndarray,
    seed: int,
) -> Rollout:
    rec = device.records()
    n = device.steps
    params = own.episode.model.parameters
    return Rollout(
        time=np.arange(n) * device.dt,
        **{k: rec[k] for k in ("q_des", "v_des", "q", "v", "a")},
        **{k: rec[k] for k in ("tau_cmd", "tau_applied", "tau_human", "tau_dist")},
        scale=scale[:n],
        reward=rec["reward"],
        velocity_clip=rec["velocity_clip"],
        rom_exit=rec["rom_exit"],
        meta={
            "controller": name,
            "subject": params.name,
            "control_dt": device.dt,
            "seed": int(seed),
            "planned_steps": int(device.n_steps),
            "terminated": bool(device.terminated),
            "subject_parameters": {k: v for k, v in params.as_dict().items() if k != "name"},
        },
    )


def _handshake(
    transport: CanTransport, device: SimulatedDevice | DeviceProcess, payload: bytes, t: float
) -> list[Any]:
    """Send ``payload`` to both motors and wait (device periods, held) until both answered;
    return the leader samples received meanwhile."""
    before = list(transport.motors.replies)
    for j in (0, 1):
        transport.send_payload(j, payload)
    samples = []
    settled = 0
    for _ in range(HANDSHAKE_PERIODS):
        device.service(advance=False)
        samples += transport.read(t)
        if all(a > b for a, b in zip(transport.motors.replies, before, strict=True)):
            settled += 1
            if settled > SETTLE_PERIODS:
                return samples
        transport.send_torque(np.zeros(2))  # keep the replies flowing through the latency
    silent = [
        joint
        for joint, a, b in zip(JOINTS, transport.motors.replies, before, strict=True)
        if a <= b
    ]
    raise DeviceError(
        f"the motors did not answer {payload.hex().upper()} within {HANDSHAKE_PERIODS} periods "
        f"(silent: {silent or 'none'}); expected replies from both for {SETTLE_PERIODS} periods"
    )


def _goodbye(
    transport: CanTransport, device: SimulatedDevice | DeviceProcess, t: float
) -> list[bool]:
    """Zero torque, then exit motor mode; which motors answered the exit (a silent one cannot:
    its own command timeout has already zeroed its torque)."""
    before = list(transport.motors.replies)
    transport.send_torque(np.zeros(2))
    for j in (0, 1):
        transport.send_payload(j, EXIT_MOTOR_MODE)
    for _ in range(SETTLE_PERIODS + device.latency_steps + 1):
        device.service(advance=False)
        transport.read(t)
    return [a > b + 1 for a, b in zip(transport.motors.replies, before, strict=True)]


def loop_warnings(controller: Controller, latency: float, dt: float) -> list[str]:
    """What a run should say about its controller and this loop before anyone trusts it.

    The safe adapters (:meth:`~controllers.adapter.AdapterConfig.safe`: the bound of the
    episode's wearer) certify their bound for the loop they run in (their
    :attr:`~controllers.base.Controller.measurement_delay`, the bus latency here). An adapter
    clipped to a bound computed for a *fixed* loop without delay (``AdapterConfig(
    stability_bound=True, stability_loop="simulator")`` on a fixed model, as ``td3_bounded``)
    does not: with a control period of latency or more the loop's own bound is about half
    (``docs/stability.md``), and it may oscillate until the supervisor falls back or faults.
    """
    from controllers.adapter import PDAdapter

    if not isinstance(controller, PDAdapter) or latency < dt - 1e-12:
        return []
    cfg = controller.config
    if not cfg.stability_bound or cfg.stability_loop != "simulator":
        return []
    if cfg.stability_model == "episode":
        return []  # its bound follows the delay it is told
    return [
        f"{controller.name}: its scale is clipped to the stability bound of a loop without "
        f"delay; with {latency * 1e3:g} ms of bus latency this loop's bound is about half, and "
        "the adapter may oscillate until the supervisor falls back or faults (docs/device.md)"
    ]


def run_virtual(
    controller: str | Controller,
    env_config: EnvConfig,
    seed: int,
    *,
    latency: float = 0.0,
    faults: Sequence[Fault] = (),
    supervisor: SupervisorFactory | None = None,
    spin: float = 4e-4,
    subject: Any = None,
    realtime_priority: int | None = None,
    bus: str = "virtual",
    live: str | None = None,
) -> dict[str, Any]:
    """Run ``controller`` for one episode of ``env_config`` on the simulated device.

    Args:
        controller: A specification (``pd``, ``td3[:CKPT]``, ``exported:DIR``, ``const:A``) or
            a controller that reads only the observation.
        env_config: The episode (``episode_duration`` is the run's length).
        seed: The episode's seed (``exo evaluate``'s :func:`~controllers.evaluation.evaluation_seed`
            to compare with it).
        latency: Bus latency of the replies [s].
        faults: Faults to inject (device's and runtime's).
        supervisor: Builds the safety layer (:func:`standard_supervisor`); ``None`` sends the
            controller's torque as is (tests of the loop alone).
        spin: Time spun before each deadline [s].
        subject: A subject for the episode (as ``exo evaluate --subject``).
        realtime_priority: Run the loop under ``SCHED_FIFO`` at this priority
            (:func:`~controllers.runtime.clock.realtime`); ``None``: the normal scheduler.
        live: A Rerun viewer's gRPC URL: the run's angles and torques are streamed to it while
            it runs (:class:`exo_pin.record.rerun_live.LiveView`, 50 Hz); ``None``: no live view.

    Returns:
        ``loop``, ``stages``, ``controllers`` (``{name: metrics}`` as ``exo evaluate``),
        ``faults`` (each injected fault's detection), ``health_events``, ``supervisor_events``,
        ``device`` (frame counts), ``preview_short_cycles``, ``send_errors``, ``rollout`` and
        ``signals`` (per-cycle torques sent and wanted, overruns, and ``stage_s``: each cycle's
        time in each of :data:`~controllers.runtime.loop.STAGES` [s]).
    """
    if bus not in BUSES:
        raise ParameterError(f"bus={bus!r}; expected one of {list(BUSES)}")
    ctrl = make_controller(controller) if isinstance(controller, str) else controller
    # the controller's own env, reset as the device's: the wearer's model a device holds
    # after identifying its wearer (a model-aware controller or the safe adapter's bound
    # reads it), never the device's simulation state
    own = ExoLeaderFollowerEnv(env_config)
    own.reset(seed=seed, options=None if subject is None else {"subject": subject})
    device_config = DeviceConfig(channel=f"exo-pin-{uuid.uuid4().hex[:12]}", latency=latency)
    device: SimulatedDevice | DeviceProcess
    cpu = None
    if bus == "virtual":
        device = SimulatedDevice(
            env_config, seed, config=device_config, faults=faults, subject=subject
        )
        runtime_bus = can.Bus(interface="virtual", channel=device_config.channel)
    else:
        port = free_port()
        runtime_bus = loopback_bus(port)
        cpu = device_cpu()
        try:
            device = DeviceProcess(
                env_config,
                seed,
                bus=runtime_bus,
                port=port,
                config=device_config,
                faults=faults,
                subject=subject,
                cpu=cpu,
            )
        except BaseException:
            runtime_bus.shutdown()
            raise
    try:
        ref_traj = own.episode.reference
        dev_params = own.episode.model.device
        hip_ratio, knee_ratio = (float(r) for r in dev_params.transmission_ratio)
        calibration = Calibration(ratio=(hip_ratio, knee_ratio))
        transport = CanTransport(runtime_bus, calibration)
        reference = OnlineReference(
            env_config.reference,
            dev_params,
            (np.array(ref_traj.leader_min), np.array(ref_traj.leader_max)),
            device.n_steps,
            env_config.preview_offsets,
            int(round(ref_traj.imu_time[0] * env_config.reference.imu_rate)),
        )
        # the replies arrive device.latency_steps periods late: a safe adapter certifies its
        # bound for that loop, not the delay-free simulator's
        ctrl.set_measurement_delay(device.latency_steps)
        ctrl.reset(own)
        safety = (
            None
            if supervisor is None
            else supervisor(dev_params, env_config.control_dt, 1.0 / env_config.reference.imu_rate)
        )
        scale = np.full((device.n_steps, 2), np.nan)
        steps = {"k": 0}

        def idle() -> None:
            k = steps["k"]
            if ctrl.last_scale is not None and k < len(scale):
                scale[k] = ctrl.last_scale
            steps["k"] = k + 1
            device.service()

        view = None
        if live is not None:
            from exo_pin.record.rerun_live import LiveView

            view = LiveView(live, f"run_{ctrl.name}")
        reference.add(_handshake(transport, device, ENTER_MOTOR_MODE, 0.0))
        loop = RuntimeLoop(
            transport,
            reference,
            ctrl,
            ObservationLayout.of(env_config.preview_points),
            supervisor=safety,
            idle=idle,
            held=lambda: device.service(advance=False),
            faults=faults,
            rate=1.0 / env_config.control_dt,
            spin=spin,
            torque_limit=np.asarray(dev_params.max_torque),
            on_cycle=view,
        )
        try:
            with realtime(realtime_priority), pinned(cpu):
                result = loop.run(device.n_steps)
        finally:
            if view is not None:
                view.close()
        transport.bus_off = False  # the goodbye: zero torque, then out of motor mode
        exit_confirmed = _goodbye(transport, device, result["loop"]["cycles"] * device.dt)
        reference.flush()  # the estimator's last samples
        device.finish()
        rollout = _rollout(device, own, ctrl.name, scale, seed)
        counts = device.counts()
        result.update(
            {
                "controllers": {ctrl.name: metrics_from_rollouts([rollout])},
                "faults": loop.monitor.report(
                    {device.faults[i]: t for i, t in counts["first_effect"].items()},
                    device.latency_steps * device.dt,
                ),
                "health_events": [
                    {"t_s": t, "symptom": s, "detail": d} for t, s, d in loop.monitor.events
                ],
                "supervisor_events": []
                if safety is None
                else [event.as_dict() for event in safety.events],
                "device": {
                    "frames_sent": counts["frames_sent"],
                    "frames_dropped": counts["frames_dropped"],
                    "motors_enabled_at_end": counts["enabled"],
                    "exit_confirmed": exit_confirmed,
                    "replies": list(transport.motors.replies),
                    "glitches_rejected": list(transport.motors.glitches),
                    "leader_samples": reference.samples_received,
                },
                "phase": None
                if reference.estimate is None
                else {
                    "period_s": reference.estimate.period,
                    "strides": reference.estimate.strides,
                    "state": reference.estimate.state,
                },
                "rollout": rollout,
                "model": own.episode.model,
                "warnings": loop_warnings(ctrl, latency, env_config.control_dt),
            }
        )
        return result
    finally:
        device.close()
        runtime_bus.shutdown()
