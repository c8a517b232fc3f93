"""The safety supervisor: every transition, every watchdog and limit path, on synthetic inputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controllers.runtime import OscillationGuard, Supervisor, SupervisorLimits, SupervisorState
from exo_pin.conventions import CONTROL_RATE, IMU_RATE
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.parameters import DeviceParameters

S = SupervisorState
DT = 1.0 / CONTROL_RATE
IMU_DT = 1.0 / IMU_RATE
LIMITS = SupervisorLimits()
#: A posture well inside both soft zones [rad].
Q_MID = np.array([0.5, 1.0])
ZERO = np.zeros(2)
MOTOR_AGE = 0.3 * DT
LEADER_AGE = 0.3 * IMU_DT


class Bench:
    """A supervisor driven step by step with nominal inputs unless told otherwise."""

    def __init__(self, limits: SupervisorLimits = LIMITS) -> None:
        self.sup = Supervisor(limits, DT, IMU_DT)
        self.k = 0
        self.outputs: list[np.ndarray] = []

    @property
    def t(self) -> float:
        return self.k * DT

    def step(
        self,
        tau: object = ZERO,
        *,
        q: object = Q_MID,
        v: object = ZERO,
        motor_age: float = MOTOR_AGE,
        leader_age: float = LEADER_AGE,
        overrun: bool = False,
        fallback: object = None,
    ) -> np.ndarray:
        out = self.sup.step(
            self.t,
            np.asarray(q, float),
            np.asarray(v, float),
            np.asarray(tau, float),
            motor_age,
            leader_age,
            overrun,
            tau_fallback=None
            if fallback is None
            else fallback
            if callable(fallback)
            else np.asarray(fallback, float),
        )
        self.k += 1
        self.outputs.append(out.copy())
        return out

    def run(self, n: int, tau: object = ZERO, **kwargs: object) -> np.ndarray:
        for _ in range(n):
            out = self.step(tau, **kwargs)  # type: ignore[arg-type]
        return out

    def to_assist(self) -> None:
        assert self.sup.enable(self.t)
        self.run(LIMITS.enable_periods)
        assert self.sup.state is S.ASSIST

    def transitions(self) -> list[tuple[S, S]]:
        return [(e.from_state, e.to_state) for e in self.sup.events if e.from_state != e.to_state]


def assisting(tau: object = ZERO) -> Bench:
    """A bench in ASSIST that has been sending ``tau`` long enough to reach it."""
    bench = Bench()
    bench.to_assist()
    bench.run(40, tau)
    return bench


# --- the state machine ----------------------------------------------------------------------------
def test_starts_idle_sending_zero_torque_whatever_is_commanded() -> None:
    bench = Bench()
    assert bench.sup.state is S.IDLE and bench.sup.safe_to_exit
    out = bench.run(5, tau=(20.0, -20.0), v=(50.0, 0.0), motor_age=math.inf)
    assert out.tolist() == [0.0, 0.0]
    assert bench.sup.state is S.IDLE and bench.sup.events == []


def test_enable_sends_zero_until_the_checks_pass_then_assists() -> None:
    bench = Bench()
    assert bench.sup.enable(0.0)
    assert bench.sup.state is S.ENABLE and not bench.sup.safe_to_exit
    out = bench.run(LIMITS.enable_periods - 1, tau=(5.0, 5.0))
    assert bench.sup.state is S.ENABLE and out.tolist() == [0.0, 0.0]
    bench.step((5.0, 5.0))
    assert bench.sup.state is S.ASSIST
    assert bench.transitions() == [(S.IDLE, S.ENABLE), (S.ENABLE, S.ASSIST)]
    assert "checks passed for 50 control periods" in bench.sup.events[-1].reason
    # the first assisted step starts from zero torque, within the rate limit
    out = bench.step((5.0, 5.0))
    assert out.tolist() == pytest.approx([1500.0 * DT, 1500.0 * DT], abs=1e-12)


def test_enable_is_refused_outside_idle() -> None:
    bench = Bench()
    bench.to_assist()
    assert not bench.sup.enable(bench.t)
    bench.run(1, motor_age=1.0)
    assert bench.sup.state is S.FAULT and not bench.sup.enable(bench.t)
    bench.sup.stop(bench.t)
    assert not bench.sup.enable(bench.t) and bench.sup.state is S.STOPPED


@pytest.mark.parametrize(
    ("inputs", "reason"),
    [
        ({"q": (LIMITS.rom_lower[0] - 0.01, 1.0)}, "hip at"),
        ({"v": (0.0, 9.0)}, "knee over-speed"),
        ({"q": (math.nan, 1.0)}, "non-finite joint state"),
    ],
)
def test_a_failed_check_in_enable_faults(inputs: dict[str, object], reason: str) -> None:
    bench = Bench()
    bench.sup.enable(0.0)
    bench.run(3)
    bench.step(**inputs)  # type: ignore[arg-type]
    assert bench.sup.state is S.FAULT
    assert reason in bench.sup.events[-1].reason
    assert bench.transitions() == [(S.IDLE, S.ENABLE), (S.ENABLE, S.FAULT)]


def test_enable_waits_for_fresh_data_and_restarts_its_count() -> None:
    bench = Bench()
    bench.sup.enable(0.0)
    bench.run(100, motor_age=math.inf, leader_age=math.inf, q=(math.nan, math.nan))
    bench.run(LIMITS.enable_periods - 1)
    bench.step(leader_age=math.inf)  # one stale sample: the count starts again
    bench.run(LIMITS.enable_periods - 1)
    assert bench.sup.state is S.ENABLE
    bench.step()
    assert bench.transitions() == [(S.IDLE, S.ENABLE), (S.ENABLE, S.ASSIST)]


@pytest.mark.parametrize(
    ("inputs", "reason"),
    [
        ({"motor_age": math.inf}, "motor replies stale"),
        ({"leader_age": 10 * IMU_DT}, "leader data stale"),
        ({"overrun": True}, "controller overran"),
    ],
)
def test_enable_faults_when_the_data_stay_stale_past_its_timeout(
    inputs: dict[str, object], reason: str
) -> None:
    bench = Bench()
    bench.sup.enable(0.0)
    bench.run(LIMITS.enable_timeout_periods - 1, **inputs)
    assert bench.sup.state is S.ENABLE
    bench.step(**inputs)  # type: ignore[arg-type]
    assert bench.sup.state is S.FAULT
    assert bench.sup.events[-1].reason.startswith("enable timed out after 500 control periods: ")
    assert reason in bench.sup.events[-1].reason


def test_assist_passes_a_torque_inside_the_limits_unchanged() -> None:
    bench = assisting((12.5, -7.25))
    assert bench.step((12.5, -7.25)).tolist() == [12.5, -7.25]
    assert bench.sup.stats["torque_limited_steps"] == {"hip": 0, "knee": 0}


def test_fault_latches_until_reset_after_the_ramp_then_can_assist_again() -> None:
    bench = assisting((10.0, 10.0))
    bench.step((10.0, 10.0), v=(0.0, -8.0))
    assert bench.sup.state is S.FAULT
    assert not bench.sup.reset(bench.t), "reset while the torque is still ramping down"
    bench.run(100, (10.0, 10.0))  # good inputs again: still latched, zero torque
    assert bench.sup.state is S.FAULT and bench.outputs[-1].tolist() == [0.0, 0.0]
    assert bench.sup.safe_to_exit and bench.sup.reset(bench.t)
    assert bench.sup.state is S.IDLE
    bench.to_assist()
    assert bench.transitions() == [
        (S.IDLE, S.ENABLE),
        (S.ENABLE, S.ASSIST),
        (S.ASSIST, S.FAULT),
        (S.FAULT, S.IDLE),
        (S.IDLE, S.ENABLE),
        (S.ENABLE, S.ASSIST),
    ]
    assert bench.sup.stats["faults"] == 1


@pytest.mark.parametrize("state", [S.IDLE, S.ENABLE, S.ASSIST, S.FAULT])
def test_estop_from_any_state_stops_and_ramps_to_zero(state: S) -> None:
    bench = Bench()
    if state is not S.IDLE:
        bench.sup.enable(0.0)
        bench.run(2)
    if state in (S.ASSIST, S.FAULT):
        bench.run(LIMITS.enable_periods, (20.0, -20.0))
        bench.run(10, (20.0, -20.0))
    if state is S.FAULT:
        bench.step((20.0, -20.0), motor_age=1.0)
    assert bench.sup.state is state
    before = bench.outputs[-1] if bench.outputs else ZERO
    assert bench.sup.estop(bench.t, "button pressed")
    assert bench.sup.state is S.STOPPED
    event = bench.sup.events[-1]
    assert (event.from_state, event.to_state) == (state, S.STOPPED)
    assert event.reason == "emergency stop: button pressed"
    ramp = np.array(LIMITS.ramp_rate) * DT
    bench.run(60, (20.0, -20.0))
    steps = np.diff(np.vstack([before, *bench.outputs[-60:]]), axis=0)
    assert np.all(np.abs(steps) <= ramp + 1e-12)
    assert bench.outputs[-1].tolist() == [0.0, 0.0] and bench.sup.safe_to_exit
    assert not bench.sup.estop(bench.t, "again") and not bench.sup.reset(bench.t)


def test_stop_ends_a_run_like_estop_with_its_own_reason() -> None:
    bench = assisting((5.0, 5.0))
    assert bench.sup.stop(bench.t)
    assert bench.sup.events[-1].reason == "stop: end of run"
    assert bench.run(10).tolist() == [0.0, 0.0]


# --- watchdogs ------------------------------------------------------------------------------------
def test_motor_age_of_three_control_periods_is_stale_just_under_is_not() -> None:
    bench = assisting()
    bench.step(motor_age=3 * DT - 1e-6)
    assert bench.sup.state is S.ASSIST
    bench.step(motor_age=3 * DT)
    assert bench.sup.state is S.FAULT
    assert "the latest is 6.000 ms old, limit 3 control periods (6.000 ms)" in (
        bench.sup.events[-1].reason
    )


def test_a_silent_motor_is_detected_within_three_control_periods() -> None:
    bench = assisting((8.0, 8.0))
    last_reply = bench.t - MOTOR_AGE  # replies stop after this one
    first_missing = last_reply + DT
    while bench.sup.state is S.ASSIST:
        bench.step((8.0, 8.0), motor_age=bench.t - last_reply)
        assert bench.k < 1000
    detected = (bench.k - 1) * DT
    assert 0 < detected - first_missing <= 3 * DT + 1e-12
    assert bench.sup.events[-1].to_state is S.FAULT


def test_a_frozen_leader_is_detected_within_three_imu_periods() -> None:
    bench = assisting((8.0, 8.0))
    last_sample = bench.t - LEADER_AGE
    first_missing = last_sample + IMU_DT
    bench.step((8.0, 8.0), leader_age=3 * IMU_DT - 1e-6)
    assert bench.sup.state is S.ASSIST
    while bench.sup.state is S.ASSIST:
        bench.step((8.0, 8.0), leader_age=bench.t - last_sample)
        assert bench.k < 1000
    detected = (bench.k - 1) * DT
    assert 0 < detected - first_missing <= 3 * IMU_DT + 1e-12
    assert "leader data stale" in bench.sup.events[-1].reason


@pytest.mark.parametrize("which", ["motor_age", "leader_age"])
def test_a_missing_age_is_stale(which: str) -> None:
    bench = assisting()
    bench.step(**{which: math.nan})  # type: ignore[arg-type]
    assert bench.sup.state is S.FAULT


def test_isolated_overruns_are_counted_three_in_a_row_fault() -> None:
    bench = assisting()
    for _ in range(5):
        bench.run(2, overrun=True)
        bench.step()
    assert bench.sup.state is S.ASSIST and bench.sup.stats["overruns"] == 10
    bench.run(3, overrun=True)
    assert bench.sup.state is S.FAULT
    assert bench.sup.events[-1].reason == "controller overran 3 consecutive deadlines"


# --- limits ---------------------------------------------------------------------------------------
def test_torque_limit_holds_and_each_limiting_is_counted() -> None:
    bench = assisting((100.0, -100.0))
    assert bench.outputs[-1].tolist() == [LIMITS.torque_max[0], -LIMITS.torque_max[1]]
    limited = bench.sup.stats["torque_limited_steps"]
    assert limited == {"hip": 40, "knee": 40}


def test_torque_rate_limit_makes_a_step_command_a_ramp() -> None:
    bench = assisting()
    bench.run(5, (30.0, -2.0))
    hip = np.array([o[0] for o in bench.outputs[-6:]])
    assert np.diff(hip) == pytest.approx(np.full(5, 1500.0 * DT), abs=1e-12)
    assert bench.outputs[-1][1] == -2.0  # 2 N m fits in one step
    assert bench.sup.stats["torque_rate_limited_steps"] == {"hip": 5, "knee": 0}


def test_over_speed_faults_the_speed_limit_itself_does_not() -> None:
    bench = assisting()
    bench.step(v=(LIMITS.velocity_max[0], -LIMITS.velocity_max[1]))
    assert bench.sup.state is S.ASSIST
    bench.step(v=(-(LIMITS.velocity_max[0] + 1e-6), 0.0))
    assert bench.sup.state is S.FAULT
    assert bench.sup.events[-1].reason.startswith("hip over-speed: |v|=7.12 rad/s > 7.12 rad/s")


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("end", ["lower", "upper"])
def test_soft_zone_damps_motion_towards_the_end_only(joint: int, end: str) -> None:
    width, damping = LIMITS.soft_zone_width, LIMITS.soft_zone_damping
    sign = -1.0 if end == "lower" else 1.0
    edge = LIMITS.rom_lower[joint] if end == "lower" else LIMITS.rom_upper[joint]
    depth = 0.25  # a quarter of the way from the zone's inner edge to the hard end
    q = Q_MID.copy()
    q[joint] = edge - sign * width * (1.0 - depth)
    outward = np.zeros(2)
    outward[joint] = 0.5 * sign
    bench = assisting()
    out = bench.step(q=q, v=outward)
    expected = -damping * depth * outward[joint]
    assert out[joint] == pytest.approx(expected, abs=1e-12)
    assert abs(expected) == pytest.approx(1.25)
    assert out[1 - joint] == 0.0
    assert bench.step(q=q, v=-outward)[joint] == 0.0, "no damping when moving away from the end"
    inside = q.copy()
    inside[joint] = edge - sign * (width + 1e-3)
    assert bench.step(q=inside, v=outward)[joint] == 0.0, "no damping before the zone"
    assert bench.sup.stats["soft_zone_damped_steps"][("hip", "knee")[joint]] == 1


@pytest.mark.parametrize("joint", [0, 1])
def test_leaving_the_hard_range_faults(joint: int) -> None:
    bench = assisting()
    q = Q_MID.copy()
    q[joint] = LIMITS.rom_upper[joint]
    bench.step(q=q)
    assert bench.sup.state is S.ASSIST, "the hard end itself is inside"
    q[joint] += 1e-9
    bench.step(q=q)
    assert bench.sup.state is S.FAULT
    assert "outside its hard range of motion" in bench.sup.events[-1].reason


def test_ramp_down_keeps_the_rate_limit_and_reaches_zero_within_the_ramp_time() -> None:
    bench = assisting((100.0, -100.0))
    start = bench.outputs[-1].copy()
    bench.step((100.0, -100.0), leader_age=1.0)
    assert bench.sup.state is S.FAULT
    n = math.ceil(LIMITS.ramp_down_time / DT)
    bench.run(n - 1, (100.0, -100.0))
    ramp = np.vstack([start, *bench.outputs[-n:]])
    steps = np.abs(np.diff(ramp, axis=0))
    assert np.all(steps <= np.array(LIMITS.torque_rate_max) * DT + 1e-12)
    assert np.allclose(steps[:-1], np.array(LIMITS.ramp_rate) * DT, rtol=0, atol=1e-9)
    assert ramp[-1].tolist() == [0.0, 0.0] and bench.sup.safe_to_exit


def test_non_finite_controller_torque_faults_and_never_reaches_the_bus() -> None:
    bench = assisting((4.0, 4.0))
    out = bench.step((math.nan, 4.0))
    assert bench.sup.state is S.FAULT and np.all(np.isfinite(out))
    assert "non-finite controller torque" in bench.sup.events[-1].reason


def test_output_never_exceeds_the_limits_under_random_inputs() -> None:
    rng = np.random.default_rng(18)
    bench = Bench()
    tmax = np.array(LIMITS.torque_max)
    dmax = np.array(LIMITS.torque_rate_max) * DT
    lo, hi = np.array(LIMITS.rom_lower), np.array(LIMITS.rom_upper)
    previous = np.zeros(2)
    states = set()
    for _ in range(20_000):
        action = rng.random()
        if action < 0.01:
            bench.sup.enable(bench.t)
        elif action < 0.012:
            bench.sup.reset(bench.t)
        elif action < 0.0125:
            bench.sup.estop(bench.t, "random")
        elif action < 0.013 and bench.sup.state is S.STOPPED:
            bench.sup = Supervisor(LIMITS, DT, IMU_DT)  # a new run
            previous = np.zeros(2)
        tau = rng.normal(0.0, 60.0, 2)
        if rng.random() < 0.001:
            tau[rng.integers(2)] = rng.choice([math.nan, math.inf])
        q = rng.uniform(lo - 0.02, hi + 0.02) if rng.random() < 0.01 else rng.uniform(lo, hi)
        v = rng.normal(0.0, 2.5, 2)
        motor_age = 4 * DT if rng.random() < 0.002 else rng.uniform(0, DT)
        leader_age = 4 * IMU_DT if rng.random() < 0.002 else rng.uniform(0, IMU_DT)
        out = bench.step(
            tau, q=q, v=v, motor_age=motor_age, leader_age=leader_age, overrun=rng.random() < 0.2
        )
        states.add(bench.sup.state)
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= tmax), out
        assert np.all(np.abs(out - previous) <= dmax + 1e-9), (out, previous)
        previous = out.copy()
    assert states == set(SupervisorState)
    chain = [e for e in bench.sup.events if e.from_state != e.to_state]
    for before, after in zip(chain, chain[1:], strict=False):
        assert after.from_state is before.to_state


# --- the guard ------------------------------------------------------------------------------------
def test_chattering_command_engages_the_guard_which_falls_back_and_logs() -> None:
    bench = assisting((5.0, 5.0))
    bench.run(200, (5.0, 5.0))  # the guard's 0.25 s window is full of a calm torque
    assert bench.sup.guard_weight == 0.0
    start = bench.k
    while bench.sup.guard_weight == 0.0:
        bench.step((3.0, -3.0) if bench.k % 2 else (-3.0, 3.0), fallback=(1.0, 0.5))
    # more than 10 % of the window's 125 steps flip after 13 steps of full chatter, and then
    # the guard waits its confirmation (0.1 s judged oscillating without a break)
    confirm = OscillationGuard(DT).confirm_steps
    assert 3 + confirm < bench.k - start <= 14 + confirm
    bench.run(100, (3.0, -3.0), fallback=(1.0, 0.5))
    assert bench.outputs[-1].tolist() == [1.0, 0.5]
    notes = [e for e in bench.sup.events if e.from_state == e.to_state == S.ASSIST]
    assert len(notes) == 1 and notes[0].reason.startswith("oscillation guard engaged: ")
    assert notes[0].t == pytest.approx((bench.k - 101) * DT)
    bench.run(1000, (1.0, 0.5), fallback=(1.0, 0.5))
    assert bench.sup.guard_weight == 0.0
    assert bench.sup.events[-1].reason.startswith("oscillation guard released")
    assert bench.sup.stats["guard_engagements"] == 1
    assert bench.sup.state is S.ASSIST, "one burst does not fault"


def test_issue_16s_monitor_as_the_guard_gives_the_same_torques() -> None:
    from controllers.guard import OscillationMonitor

    rng = np.random.default_rng(16)
    commands = rng.normal(0.0, 8.0, (1500, 2))
    commands[::3] *= -1.0
    sent = []
    for guard in (OscillationGuard(DT), OscillationMonitor(DT)):
        bench = Bench()
        bench.sup = Supervisor(LIMITS, DT, IMU_DT, guard=guard)
        bench.to_assist()
        bench.run(200, (5.0, 5.0))
        for tau in commands:
            bench.step(tau, fallback=0.5 * tau)
        sent.append(np.array(bench.outputs))
        assert bench.sup.stats["guard_engagements"] >= 1
    np.testing.assert_allclose(sent[0], sent[1], rtol=0, atol=1e-9)


def test_a_fallback_function_is_called_only_while_the_guard_blends_it_in() -> None:
    """The loop passes plain PD as a function, so a calm cycle does not compute it: the same
    torques as the array, and no call before the guard engages."""
    rng = np.random.default_rng(7)
    commands = np.concatenate([np.full((200, 2), 5.0), rng.normal(0.0, 8.0, (600, 2))])
    commands[200::2] *= -1.0
    sent, calls = [], []
    for lazy in (False, True):
        bench = assisting((5.0, 5.0))
        called: list[int] = []

        def pd_now(tau: np.ndarray, at: list[int] = called, on: Bench = bench) -> np.ndarray:
            at.append(on.k)
            return 0.5 * np.asarray(tau)

        for tau in commands:
            fb = (lambda tau=tau: pd_now(tau)) if lazy else 0.5 * tau
            bench.step(tau, fallback=fb)
        sent.append(np.array(bench.outputs))
        calls.append(called)
        assert bench.sup.stats["guard_engagements"] >= 1
    np.testing.assert_array_equal(sent[0], sent[1])
    assert calls[1] and min(calls[1]) > 200  # not on the calm steps
    # blended on the steps after one that left the guard active: its active steps, less the
    # last one if it still is
    active = bench.sup.stats["guard_active_steps"]
    assert len(calls[1]) == active - (bench.sup.guard_weight > 0.0)


def test_steady_torques_and_their_steps_are_not_taken_for_chatter() -> None:
    from controllers.guard import OscillationMonitor

    active = []
    for guard in (None, OscillationMonitor(DT)):
        bench = Bench()
        bench.sup = Supervisor(LIMITS, DT, IMU_DT, guard=guard)
        bench.to_assist()
        bench.run(300, (5.0, 5.0))  # sent: 3, 5, 5, ...
        bench.run(300, (2.0, 8.0))  # one 3 N m step each
        active.append(bench.sup.stats["guard_active_steps"])
    assert active[0] == 0, "the supervisor's RMS floor keeps the guard out"
    # the monitor has no floor: its 0.1 s confirmation keeps one step's high-pass burst out
    assert active[1] == 0, "a torque step read as chatter"


def test_guard_without_a_fallback_fades_out_and_persistent_chatter_faults() -> None:
    bench = assisting()
    bench.run(200)
    start = bench.k
    while bench.sup.state is S.ASSIST:
        bench.step((3.0, 0.0) if bench.k % 2 else (-3.0, 0.0))
        if bench.sup.guard_weight == 1.0:
            bench.step((3.0, 0.0) if bench.k % 2 else (-3.0, 0.0))
            assert bench.outputs[-1].tolist() == [0.0, 0.0], "transparent once fully engaged"
        assert bench.k < 20_000
    # the guard never releases (the chatter returns during each ramp back): FAULT after 3 s
    stats = bench.sup.stats
    assert stats["guard_engagements"] == 1 and stats["guard_engaged_again"] >= 1
    assert bench.sup.events[-1].reason.startswith("persistent oscillation: the guard has been")
    engaged = next(e.t for e in bench.sup.events if e.reason.startswith("oscillation guard"))
    assert 0 < engaged - start * DT < 0.25
    assert 0 < bench.sup.events[-1].t - engaged - LIMITS.guard_fault_time <= DT + 1e-9


def test_repeated_chatter_bursts_fault() -> None:
    bench = assisting()
    engaged = []
    while bench.sup.state is S.ASSIST:
        for k in range(60):  # a burst: a 50 Hz square wave of 8 N m
            bench.step((8.0 if k // 5 % 2 else -8.0, 0.0))
        bench.run(800)  # calm: the guard releases (window, 0.2 s hold, 0.5 s ramp)
        engaged.append(bench.sup.stats["guard_engagements"])
        assert bench.k < 20_000
    assert engaged == [1, 2, 3]
    assert bench.sup.events[-1].reason.startswith("repeated oscillation: the guard engaged 3 times")


# --- interface ------------------------------------------------------------------------------------
def test_output_is_a_read_only_view_and_json_is_complete() -> None:
    bench = assisting((3.0, 3.0))
    out = bench.step((3.0, 3.0))
    with pytest.raises(ValueError, match="read-only"):
        out[0] = 100.0
    bench.sup.estop(bench.t, "test")
    report = json.loads(json.dumps(bench.sup.to_json()))
    assert report["state"] == "stopped"
    assert [(e["from"], e["to"]) for e in report["events"]] == [
        ("idle", "enable"),
        ("enable", "assist"),
        ("assist", "stopped"),
    ]
    assert report["deadlines"]["motor_stale_s"] == pytest.approx(3 * DT)
    assert report["deadlines"]["leader_stale_s"] == pytest.approx(3 * IMU_DT)
    assert report["limits"]["torque_max_nm"] == list(DeviceParameters().max_torque)
    assert report["stats"]["steps"] == bench.k


def test_step_refuses_arrays_of_the_wrong_length() -> None:
    sup = Supervisor(LIMITS, DT, IMU_DT)
    with pytest.raises(ShapeError, match="must hold 2 values .* got 3, 2, 2"):
        sup.step(0.0, np.zeros(3), ZERO, ZERO, 0.0, 0.0, False)


def test_limits_are_stored_as_copies_and_cannot_change() -> None:
    import dataclasses

    torque = [20.0, 15.0]
    limits = SupervisorLimits(torque_max=torque)  # type: ignore[arg-type]
    torque[0] = 500.0
    assert limits.torque_max == (20.0, 15.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        limits.torque_max = (500.0, 500.0)  # type: ignore[misc]
    sup = Supervisor(limits, DT, IMU_DT)
    with pytest.raises(AttributeError):
        sup.limits = LIMITS  # type: ignore[misc]


def test_limits_default_to_the_device_and_follow_a_loaded_model() -> None:
    from exo_pin.model import load_model

    device = DeviceParameters()
    assert LIMITS.torque_max == device.max_torque
    assert LIMITS.velocity_max == device.max_velocity
    assert (LIMITS.rom_lower, LIMITS.rom_upper) == (device.rom_lower, device.rom_upper)
    from_model = SupervisorLimits.from_device(load_model().limits, ramp_down_time=0.2)
    assert from_model.torque_max == pytest.approx(device.max_torque)
    assert from_model.ramp_rate == pytest.approx(tuple(t / 0.2 for t in device.max_torque))
    stronger = DeviceParameters(max_torque=(50.0, 40.0))
    assert SupervisorLimits.from_device(stronger).torque_max == (50.0, 40.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"torque_max": (0.0, 30.0)}, r"torque_max\[hip\]=0.0 N m must be finite and > 0"),
        ({"torque_rate_max": (1500.0, math.inf)}, r"torque_rate_max\[knee\]=inf N m/s"),
        ({"velocity_max": (7.0,)}, r"velocity_max=\(7.0,\) must be a \(hip, knee\) pair"),
        ({"velocity_max": "77"}, r"velocity_max='77' must be a \(hip, knee\) pair"),
        ({"rom_lower": (True, 0.0)}, r"rom_lower\[hip\]=True must be a number \[rad\]"),
        ({"rom_lower": (2.0, 0.0)}, r"hip: rom_lower=2.0 rad >= rom_upper=1.9198"),
        ({"soft_zone_width": 1.2}, r"soft_zone_width=1.2 rad: the two soft zones of the hip"),
        ({"soft_zone_width": -0.1}, r"soft_zone_width=-0.1 rad must be finite and > 0"),
        ({"soft_zone_damping": -1.0}, r"soft_zone_damping=-1.0 N m s/rad must be finite and >= 0"),
        ({"motor_stale_periods": 0}, r"motor_stale_periods=0 must be an integer >= 1"),
        ({"leader_stale_periods": 2.5}, r"leader_stale_periods=2.5 must be an integer >= 1"),
        ({"ramp_down_time": 0.01}, r"ramp_down_time=0.01 s ramps the hip's 33.8 N m down at 3380"),
        ({"enable_timeout_periods": 10}, r"enable_timeout_periods=10 is shorter than enable_pe"),
    ],
)
def test_bad_limits_are_refused_with_a_clear_message(
    kwargs: dict[str, object], message: str
) -> None:
    with pytest.raises(ParameterError, match=message):
        SupervisorLimits(**kwargs)  # type: ignore[arg-type]


def test_bad_supervisor_arguments_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"control_dt=0.0 s must be finite and > 0"):
        Supervisor(LIMITS, 0.0, IMU_DT)
    with pytest.raises(ParameterError, match=r"imu_dt='0.02' must be a number \[s\]"):
        Supervisor(LIMITS, DT, "0.02")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="limits=.* must be a SupervisorLimits"):
        Supervisor({"torque_max": (1, 1)}, DT, IMU_DT)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"unknown SupervisorLimits fields \['torque'\]"):
        SupervisorLimits.from_device(DeviceParameters(), torque=3.0)
    with pytest.raises(ParameterError, match="must be a DeviceParameters or a model's JointLimits"):
        SupervisorLimits.from_device((33.8, 30.6))


def test_every_test_the_hazard_table_names_exists() -> None:
    import ast
    import re
    from pathlib import Path

    here = Path(__file__).resolve()
    text = (here.parents[3] / "docs" / "safety.md").read_text()
    named = re.findall(r"`(sup|guard)::(test_\w+)`", text)
    assert len(named) >= 30
    files = {"sup": here, "guard": here.with_name("test_oscillation_guard.py")}
    defined = {
        key: {n.name for n in ast.parse(path.read_text()).body if isinstance(n, ast.FunctionDef)}
        for key, path in files.items()
    }
    missing = [f"{key}::{name}" for key, name in named if name not in defined[key]]
    assert not missing
