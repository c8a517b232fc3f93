"""The leader reference pipeline: sources, IMU sampling, causal reconstruction, feasibility."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from exo_pin import DeviceParameters, LeaderReferenceError, ParameterError, load_model
from exo_pin.gait.clipping import clipped_torque
from exo_pin.gait.leader import GAIT_CYCLE_CSV, leader_motion, load_gait_cycle, read_leader_csv
from exo_pin.gait.reference import ReferenceConfig, build_reference, desired_from_samples
from exo_pin.gait.smoothing import quasi_interpolate, soft_saturate
from tools.reference import main as reference_main

#: A range of motion wide enough that no map is needed (the "none" feasibility).
WIDE = DeviceParameters(rom_lower=(-1.0, -1.0), rom_upper=(5.5, 2.5))
RAW = ReferenceConfig(feasibility="none", rom_margin=0.0, check_velocity=False)


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def default_ref():
    return build_reference(ReferenceConfig(), 3.3, 0.1, None)


def write_csv(path: Path, rows: list[list[object]], header=("time_s", "hip_rad", "knee_rad")):
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def sine_rows(n: int = 40, cycles: int = 1, period: float = 1.0) -> list[list[float]]:
    t = np.linspace(0.0, cycles * period, n * cycles + 1)
    return [
        [
            x,
            0.3 + 0.3 * math.sin(2 * math.pi * x / period),
            0.6 - 0.5 * math.cos(2 * math.pi * x / period),
        ]
        for x in t
    ]


# --- the vendored data ---------------------------------------------------------------------
def test_gait_cycle_is_vendored_with_licence():
    folder = GAIT_CYCLE_CSV.parent
    assert (folder / "LICENSE").read_text().startswith(" " * 33 + "Apache License")
    assert "myosuite" in (folder / "README.md").read_text()
    cycle = load_gait_cycle()
    assert cycle.shape == (247, 2)
    # The intact leg's documented range: hip -18..+30 deg, knee -3..+62 deg.
    np.testing.assert_allclose(np.degrees(cycle.min(axis=0)), [-18.15, -2.97], atol=0.01)
    np.testing.assert_allclose(np.degrees(cycle.max(axis=0)), [29.64, 61.87], atol=0.01)


# --- CSV validation ------------------------------------------------------------------------
def test_csv_missing_column(tmp_path):
    path = write_csv(tmp_path / "a.csv", [[0, 0, 0]] * 10, header=("time_s", "hip_rad", "knee"))
    with pytest.raises(LeaderReferenceError, match=r"missing column 'knee_rad'.*'knee'"):
        read_leader_csv(path)


def test_csv_non_monotonic_time(tmp_path):
    rows = sine_rows()
    rows[5][0] = rows[3][0]
    path = write_csv(tmp_path / "b.csv", rows)
    with pytest.raises(
        LeaderReferenceError,
        match=rf"line 7 has time_s={float(rows[5][0])!r} after {float(rows[4][0])!r} on line 6",
    ):
        read_leader_csv(path)


def test_csv_nan(tmp_path):
    rows = sine_rows()
    rows[4][2] = "nan"
    path = write_csv(tmp_path / "c.csv", rows)
    with pytest.raises(LeaderReferenceError, match=r"line 6, column 'knee_rad': value 'nan'"):
        read_leader_csv(path)


def test_csv_not_a_number(tmp_path):
    rows = sine_rows()
    rows[2][1] = "abc"
    path = write_csv(tmp_path / "d.csv", rows)
    with pytest.raises(
        LeaderReferenceError, match=r"line 4, column 'hip_rad': 'abc' is not a number"
    ):
        read_leader_csv(path)


def test_csv_too_few_samples(tmp_path):
    path = write_csv(tmp_path / "e.csv", sine_rows()[:5])
    with pytest.raises(LeaderReferenceError, match=r"5 rows is too few samples; at least 8"):
        read_leader_csv(path)


def test_csv_span_must_match_cycle_duration(tmp_path):
    path = write_csv(tmp_path / "f.csv", sine_rows(period=1.0))
    with pytest.raises(LeaderReferenceError, match=r"spans 1 s.*cycle_duration=1.5"):
        build_reference(ReferenceConfig(source=str(path), cycle_duration=1.5), 1.0, 0.0, None)


def test_csv_missing_file():
    with pytest.raises(LeaderReferenceError, match=r"'no/such.csv' is neither"):
        ReferenceConfig(source="no/such.csv")


def test_csv_source_two_cycles(tmp_path):
    """A two-cycle CSV keeps its own time, is periodic, and sets the cycle duration."""
    path = write_csv(tmp_path / "g.csv", sine_rows(n=50, cycles=2, period=1.02))
    config = dataclasses.replace(RAW, source=str(path), cycle_duration=1.0, harmonics=None)
    leader = leader_motion(config.source, config.cycle_duration, config.harmonics)
    assert leader.period == pytest.approx(2.04)
    assert leader.cycle_duration == pytest.approx(1.02)
    t = np.linspace(-1.0, 3.0, 301)
    expected = np.stack(
        [0.3 + 0.3 * np.sin(2 * np.pi * t / 1.02), 0.6 - 0.5 * np.cos(2 * np.pi * t / 1.02)], -1
    )
    np.testing.assert_allclose(leader(t), expected, atol=1e-5)
    ref = build_reference(config, 2.0, 0.0, None, WIDE)
    assert ref.cycle_duration == pytest.approx(1.02)
    assert ref.delay == pytest.approx(0.51)


# --- feasibility and smoothness ------------------------------------------------------------
@pytest.mark.parametrize("feasibility", ["affine", "soft"])
def test_reference_stays_inside_rom_with_margin(feasibility):
    config = ReferenceConfig(feasibility=feasibility)
    ref = build_reference(config, 2.2, 0.0, None)
    device = DeviceParameters()
    assert np.all(ref.q >= device.lower + config.rom_margin)
    assert np.all(ref.q <= device.upper - config.rom_margin)
    # The raw leader does leave the ROM (hip extension, knee hyperextension): the map is needed.
    assert np.all(ref.leader_min < device.lower)
    # It stays close to it: each joint comes within 1.5 deg of the band's end.
    assert np.degrees(ref.q.min(axis=0) - ref.lower).max() < 1.5


def test_noisy_reference_stays_inside_rom():
    config = ReferenceConfig(imu_noise_std=math.radians(2.0))
    ref = build_reference(config, 20.0, 0.0, np.random.default_rng(3))
    device = DeviceParameters()
    assert np.all((ref.q > device.lower) & (ref.q < device.upper))


@pytest.mark.parametrize("feasibility", ["affine", "soft"])
def test_velocity_and_acceleration_are_derivatives(feasibility):
    """v and a are the time derivatives of q and v (finite differences agree)."""
    ref = build_reference(ReferenceConfig(feasibility=feasibility), 2.2, 0.0, None)
    dt = ref.control_dt
    fd_v = (ref.q[2:] - ref.q[:-2]) / (2 * dt)
    fd_a = (ref.v[2:] - ref.v[:-2]) / (2 * dt)
    assert np.abs(fd_v - ref.v[1:-1]).max() < 1e-3 * np.abs(ref.v).max()
    assert np.abs(fd_a - ref.a[1:-1]).max() < 1e-2 * np.abs(ref.a).max()


@pytest.mark.parametrize("feasibility", ["affine", "soft"])
def test_velocity_and_acceleration_are_continuous(feasibility):
    """A jump does not shrink with the step; a continuous signal's increments shrink with it.

    At 10x the control rate, the largest step-to-step change of v and a must shrink about 10x
    (bounded by (max |a|) dt and (max |jerk|) dt), and stay far below the signal's own size.
    """
    coarse = build_reference(ReferenceConfig(feasibility=feasibility), 1.1, 0.0, None)
    fine = build_reference(
        ReferenceConfig(feasibility=feasibility, control_rate=5000.0), 1.1, 0.0, None
    )
    for name in ("v", "a"):
        jump_coarse = np.abs(np.diff(getattr(coarse, name), axis=0)).max(axis=0)
        jump_fine = np.abs(np.diff(getattr(fine, name), axis=0)).max(axis=0)
        assert np.all(jump_fine < jump_coarse / 5.0), (name, jump_coarse, jump_fine)
        assert np.all(jump_coarse < 0.1 * np.abs(getattr(coarse, name)).max(axis=0))
    # Mean-value bound: |v[k+1] - v[k]| <= max|a| dt (5 % slack for sampling of max|a|).
    dv = np.abs(np.diff(coarse.v, axis=0)).max(axis=0)
    assert np.all(dv <= 1.05 * np.abs(coarse.a).max(axis=0) * coarse.control_dt)


def test_peak_torque_is_sane_and_far_below_naive_clipping(model, capsys):
    config = ReferenceConfig()
    ref = build_reference(config, 1.1, 0.0, None)
    peak = ref.peak_torque(model)
    naive = clipped_torque(config, model)
    with capsys.disabled():
        print(f"\npeak inverse-dynamics torque (hip, knee) = {peak.round(1)} N m; "
              f"naive clipping {naive.round(0)} N m; limits {model.device.max_torque}")  # fmt: skip
    # A swinging leg of ~12 kg at 1.1 s: tens of N m, not hundreds.
    assert np.all(peak > 10.0) and peak[0] < 120.0 and peak[1] < 80.0
    assert np.all(naive > 5.0 * peak)
    assert np.all(naive > 300.0)


def test_peak_torque_is_rnea_over_one_cycle(model, default_ref):
    tau = default_ref.inverse_dynamics(model)
    for k in (0, 137, 401):
        np.testing.assert_allclose(
            tau[k], model.inverse_dynamics(default_ref.q[k], default_ref.v[k], default_ref.a[k])
        )
    n = default_ref.cycle_steps
    assert n == 550
    np.testing.assert_allclose(default_ref.peak_torque(model), np.abs(tau[:n]).max(axis=0))
    short = build_reference(ReferenceConfig(), 0.5, 0.0, None)
    with pytest.raises(LeaderReferenceError, match=r"less than one cycle \(550 steps\)"):
        short.peak_torque(model)


def test_too_fast_cadence_is_rejected():
    with pytest.raises(LeaderReferenceError, match=r"knee velocity -?\d+\.\d+ rad/s.*7.86.*0.8"):
        build_reference(ReferenceConfig(cycle_duration=0.8), 1.0, 0.0, None)
    ref = build_reference(ReferenceConfig(cycle_duration=0.8, check_velocity=False), 1.0, 0.0, None)
    assert np.abs(ref.v[:, 1]).max() > 7.86


def test_soft_saturate_properties():
    x = np.linspace(-3.0, 3.0, 2001)[:, None] * np.ones(2)
    lower, upper, width = np.array([-0.5, 0.0]), np.array([1.0, 2.0]), 0.05
    ones = np.ones_like(x)
    y, dy, d2y = soft_saturate(x, ones, np.zeros_like(x), lower, upper, width)
    assert np.all((y >= lower) & (y <= upper))  # strictly inside in exact arithmetic
    assert np.all(np.diff(y, axis=0) >= 0.0) and np.all(dy >= 0.0)
    near = (x > lower - 5 * width) & (x < upper + 5 * width)
    assert np.all(dy[near] > 0.0)  # strictly increasing wherever it is representable
    inside = (x > lower + 10 * width) & (x < upper - 10 * width)
    assert np.abs(y - x)[inside].max() < 1e-5
    h = x[1, 0] - x[0, 0]
    np.testing.assert_allclose((y[2:] - y[:-2]) / (2 * h), dy[1:-1], atol=1e-4)
    np.testing.assert_allclose((dy[2:] - dy[:-2]) / (2 * h), d2y[1:-1], atol=2e-2)


def test_quasi_interpolant_is_exact_on_cubics():
    h = 0.02
    j = np.arange(-10, 60)
    poly = np.array([[0.3, -1.0, 2.0, -0.7], [1.0, 0.5, -3.0, 4.0]])  # c0 + c1 t + c2 t^2 + c3 t^3
    t = j * h

    def f(t, d):
        out = []
        for c in poly:
            p = np.polynomial.Polynomial(c).deriv(d)
            out.append(p(t))
        return np.stack(out, -1)

    s = np.linspace(0.0, 0.9, 457)
    q, v, a = quasi_interpolate(f(t, 0), int(j[0]), h, s)
    np.testing.assert_allclose(q, f(s, 0), atol=1e-12)
    np.testing.assert_allclose(v, f(s, 1), atol=1e-10)
    np.testing.assert_allclose(a, f(s, 2), atol=1e-8)


# --- timing: delay, rates, causality --------------------------------------------------------
def test_delay_is_half_a_cycle():
    ref = build_reference(RAW, 3.0, 0.2, None, WIDE)
    leader = leader_motion("gait", 1.1, 6)
    assert ref.delay == pytest.approx(0.55) and ref.delay_steps == 275
    # The quasi-interpolant's error is O(h^4) on q, O(h^3) on v, O(h^2) on a.
    for d, (x, tol) in enumerate(zip((ref.q, ref.v, ref.a), (1e-3, 3e-3, 3e-2), strict=True)):
        truth = leader(ref.time - 0.55, d)
        assert np.abs(x - truth).max() < tol * np.abs(truth).max(), d
    # Without the delay the error would be large (the check above is not vacuous).
    assert np.abs(ref.q - leader(ref.time)).max() > 0.3


def test_imu_at_50_hz_and_control_at_500_hz():
    config = dataclasses.replace(RAW, imu_latency=0.007)
    ref = build_reference(config, 2.0, 0.1, None, WIDE)
    assert ref.control_dt == pytest.approx(0.002)
    np.testing.assert_allclose(np.diff(ref.time), 0.002, atol=1e-12)
    assert ref.time[0] == 0.0 and ref.time[-1] >= 2.1 - 1e-12
    np.testing.assert_allclose(np.diff(ref.imu_time), 0.02, atol=1e-12)
    np.testing.assert_array_equal(np.diff(ref.imu_steps), 10)
    # A sample measured at t arrives at the first control step at or after t + latency.
    np.testing.assert_array_equal(ref.imu_steps, np.round(ref.imu_time / 0.002) + 4)
    np.testing.assert_allclose(ref.imu_q, leader_motion("gait", 1.1, 6)(ref.imu_time))
    # The history recorded before t = 0 covers the half-cycle delay and the look-back.
    assert ref.imu_time[0] <= -0.55 - 0.04
    assert ref.max_preview_steps == 275 - 30 - 4


def test_noise_is_seeded_and_reproducible():
    config = ReferenceConfig(imu_noise_std=0.01)
    a = build_reference(config, 20.0, 0.0, np.random.default_rng(7))
    b = build_reference(config, 20.0, 0.0, np.random.default_rng(7))
    c = build_reference(config, 20.0, 0.0, np.random.default_rng(8))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.imu_q, b.imu_q)
    assert np.abs(a.q - c.q).max() > 1e-3
    noise = a.imu_q - leader_motion("gait", 1.1, 6)(a.imu_time)
    assert noise.std() == pytest.approx(0.01, rel=0.1)
    with pytest.raises(ParameterError, match=r"imu_noise_std=0.01 rad > 0 needs a seeded rng"):
        build_reference(config, 1.0, 0.0, None)


def test_causality_future_samples_do_not_change_known_values():
    """Perturb one IMU sample: every preview window shown before it arrives is unchanged."""
    config = dataclasses.replace(ReferenceConfig(), imu_latency=0.03, imu_noise_std=0.005)
    preview = 0.4
    ref = build_reference(config, 4.0, preview, np.random.default_rng(0))
    P = ref.preview_steps
    assert P == 200 <= ref.max_preview_steps
    first = int(round(ref.imu_time[0] * 50))
    args = (config, np.array(ref.imu_q), first, ref.n_steps, ref.delay_steps)
    kwargs = {"device": DeviceParameters(), "leader_range": (ref.leader_min, ref.leader_max)}
    q0, _, _ = desired_from_samples(*args, **kwargs)
    np.testing.assert_array_equal(q0, ref.q)  # the same code path as build_reference
    for m in (60, 90, 123):
        perturbed = np.array(ref.imu_q)
        perturbed[m] += 0.05
        q1, v1, a1 = desired_from_samples(
            config, perturbed, first, ref.n_steps, ref.delay_steps, **kwargs
        )
        changed = np.flatnonzero(np.any((q1 != ref.q) | (v1 != ref.v) | (a1 != ref.a), axis=1))
        assert changed.size > 0
        arrival = ref.imu_steps[m]
        # At step k the controller sees desired[k .. k + P]; before arrival nothing it saw changed.
        assert changed[0] - P >= arrival, (m, changed[0], arrival)
        # ... and the bound is tight to within one IMU period plus a step.
        assert changed[0] - P - arrival < 10 + ref.max_preview_steps - P + 1


def test_preview_that_is_not_causal_is_rejected():
    config = ReferenceConfig(imu_latency=0.03)
    limit = (275 - 30 - 15) * 0.002
    build_reference(config, 1.0, limit, None)
    with pytest.raises(
        LeaderReferenceError,
        match=r"preview=0.5 s \(250 steps\) is not causal.*0.46 s \(230 steps\)",
    ):
        build_reference(config, 1.0, 0.5, None)


def test_cycle_duration_scales_time():
    slow = build_reference(dataclasses.replace(RAW, cycle_duration=1.2), 2.4, 0.0, None, WIDE)
    fast = build_reference(dataclasses.replace(RAW, cycle_duration=1.0), 2.0, 0.0, None, WIDE)
    u = np.arange(0, 200)  # phase u / 100 of a cycle
    np.testing.assert_allclose(slow.q[6 * u], fast.q[5 * u], atol=2e-3)
    np.testing.assert_allclose(slow.v[6 * u] * 1.2, fast.v[5 * u] * 1.0, atol=2e-2)
    assert slow.delay == pytest.approx(0.6) and fast.delay == pytest.approx(0.5)


def test_eq8_is_periodic_min_max_normalised():
    leader = leader_motion("eq8", 1.1, None)
    t = np.linspace(-2.0, 2.0, 1001)
    np.testing.assert_allclose(leader(t + 1.1), leader(t), atol=1e-12)
    dense = leader(np.linspace(0.0, 1.1, 20000))
    np.testing.assert_allclose(dense.min(axis=0), [2.6, 0.0], atol=1e-6)
    np.testing.assert_allclose(dense.max(axis=0), [4.9, 1.6], atol=1e-6)
    # Velocity by finite differences.
    e = 1e-6
    np.testing.assert_allclose((leader(t + e) - leader(t - e)) / (2 * e), leader(t, 1), atol=1e-6)
    config = dataclasses.replace(RAW, source="eq8", cycle_duration=2 * math.pi)
    ref = build_reference(config, 13.0, 0.0, None, WIDE)
    n = ref.cycle_steps
    np.testing.assert_allclose(ref.q[n : 2 * n], ref.q[:n], atol=2e-3)
    # The literal eq. (8) hip lies wholly above the ROM: the affine map refuses it, clearly.
    with pytest.raises(LeaderReferenceError, match=r"hip range \[2.6, 4.9\] rad does not overlap"):
        build_reference(ReferenceConfig(source="eq8", cycle_duration=2 * math.pi), 1.0, 0.0, None)


# --- configuration and containers ----------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"control_rate": 475.0},
            r"control_rate=475.0 Hz must be an integer multiple of imu_rate=50.0",
        ),
        ({"cycle_duration": -1.0}, r"cycle_duration=-1.0 must be finite and > 0"),
        ({"imu_noise_std": -0.1}, r"imu_noise_std=-0.1 must be finite and >= 0"),
        ({"imu_latency": float("nan")}, r"imu_latency=nan"),
        ({"feasibility": "clip"}, r"feasibility='clip'; expected one of"),
        ({"harmonics": 0}, r"harmonics=0 must be None or an integer in \[1, 50\]"),
        ({"rom_margin": 2.0}, r"rom_margin=2.0 rad leaves no room"),
    ],
)
def test_invalid_config(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        build_reference(ReferenceConfig(**kwargs), 1.0, 0.0, None)


def test_invalid_duration_and_preview():
    with pytest.raises(ParameterError, match=r"duration=0.0 must be finite and > 0"):
        build_reference(ReferenceConfig(), 0.0, 0.0, None)
    with pytest.raises(ParameterError, match=r"preview=-0.1 must be finite and >= 0"):
        build_reference(ReferenceConfig(), 1.0, -0.1, None)


def test_arrays_are_read_only(default_ref):
    for name in ("time", "q", "v", "a", "imu_time", "imu_q", "imu_steps"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(default_ref, name)[0] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        default_ref.delay = 0.0  # type: ignore[misc]


def test_cli_prints_the_peak_torque(capsys):
    assert reference_main(["--json"]) == 0
    out = capsys.readouterr().out
    assert '"peak_torque_nm": {"hip": ' in out and '"device_max_torque_nm": {"hip": 33.8' in out
    assert reference_main(["--source", "eq8"]) == 2
    assert "does not overlap" in capsys.readouterr().err


def test_fit_map_makes_eq8_feasible_where_affine_refuses() -> None:
    """eq. (8)'s hip lies wholly above the ROM (docs/errata.md): 'affine' refuses it, 'fit' maps
    the hip's whole range onto the band and keeps the knee's affine map."""
    T = 2 * math.pi
    with pytest.raises(LeaderReferenceError, match="does not overlap"):
        build_reference(ReferenceConfig(source="eq8", cycle_duration=T), 7.0, 0.1, None)
    cfg = ReferenceConfig(source="eq8", feasibility="fit", cycle_duration=T)
    ref = build_reference(cfg, 7.0, 0.1, None)
    device = DeviceParameters()
    lo, hi = device.lower + cfg.rom_margin, device.upper - cfg.rom_margin
    assert np.all(ref.q >= device.lower) and np.all(ref.q <= device.upper)
    np.testing.assert_allclose(ref.q[:, 0].min(), lo[0], atol=2e-3)
    np.testing.assert_allclose(ref.q[:, 0].max(), hi[0], atol=2e-3)
    # the knee (printed range [0, 91.7] deg) only loses the part below the band
    np.testing.assert_allclose(np.degrees(ref.q[:, 1].max()), 91.67, atol=0.05)
    gait_fit = build_reference(ReferenceConfig(feasibility="fit"), 2.0, 0.1, None)
    gait_affine = build_reference(ReferenceConfig(), 2.0, 0.1, None)
    np.testing.assert_array_equal(gait_fit.q, gait_affine.q)
