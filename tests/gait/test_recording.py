"""OpenSim motion files: read with their header and sign conventions, replayed as a walk."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from exo_pin.exceptions import LeaderReferenceError
from exo_pin.gait.recording import RECORDING_LEAD, read_opensim_motion, recording_gaps
from exo_pin.gait.reference import ReferenceConfig, build_reference
from exo_pin.gait.walks import make_walk


def _write_mot(path: Path, time, hip, knee, *, degrees=True, knee_name="knee_angle_r") -> Path:
    scale = 180.0 / np.pi if degrees else 1.0
    header = [
        "Coordinates",
        "version=1",
        f"nRows={len(time)}",
        "nColumns=4",
        f"inDegrees={'yes' if degrees else 'no'}",
        "endheader",
        f"time\tpelvis_tilt\thip_flexion_r\t{knee_name}",
    ]
    rows = [
        f"{t:.5f}\t0.0\t{h * scale:.6f}\t{k * scale:.6f}"
        for t, h, k in zip(time, hip, knee, strict=True)
    ]
    path.write_text("\n".join(header + rows) + "\n")
    return path


@pytest.fixture
def decelerating_mot(tmp_path):
    walk = make_walk("decelerating", 1, 14.0)
    t = np.arange(walk.time[0], 13.9, 0.01)  # a 100 Hz lab recording
    q = walk.angles_at(t)
    # gait2392 convention: knee negative in flexion
    path = _write_mot(tmp_path / "ik.mot", t + 7.0, q[:, 0], -q[:, 1])
    return walk, t, q, path


def test_reads_degrees_columns_and_knee_sign(decelerating_mot):
    _, t, q, path = decelerating_mot
    time, angles = read_opensim_motion(path, knee_sign=-1)
    np.testing.assert_allclose(time, t + 7.0, atol=1e-5)
    np.testing.assert_allclose(angles, q, atol=1e-7)


def test_radians_header_is_honoured(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    path = _write_mot(tmp_path / "rad.sto", t, np.sin(t), np.cos(t), degrees=False)
    _, angles = read_opensim_motion(path)
    np.testing.assert_allclose(angles[:, 0], np.sin(t), atol=1e-6)


def test_bad_files_name_file_line_and_column(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    path = _write_mot(tmp_path / "k.mot", t, t, t, knee_name="knee_angle_l")
    with pytest.raises(LeaderReferenceError, match=r"k.mot: missing column 'knee_angle_r'; found"):
        read_opensim_motion(path)
    lines = path.read_text().splitlines()
    fields = lines[11].split("\t")
    fields[2] = "abc"
    lines[11] = "\t".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LeaderReferenceError, match=r"line 12, column 'hip_flexion_r': 'abc'"):
        read_opensim_motion(path, columns=("hip_flexion_r", "knee_angle_l"))
    (tmp_path / "h.mot").write_text("no header here\n1 2 3\n")
    with pytest.raises(LeaderReferenceError, match="no 'endheader'"):
        read_opensim_motion(tmp_path / "h.mot")


def test_a_recording_is_replayed_once_with_offline_ground_truth(decelerating_mot):
    walk, t, _, path = decelerating_mot
    config = ReferenceConfig(source=str(path), delay="phase", knee_sign=-1)
    ref = build_reference(config, 8.0, 0.102, None)
    rec = ref.walk
    assert "offline" in rec.truth
    # episode time 0 is the recording's start + RECORDING_LEAD
    shift = (t[0] + RECORDING_LEAD) - 0.0
    probe = np.linspace(0.0, 8.0, 30)
    np.testing.assert_allclose(rec.angles_at(probe), walk.angles_at(probe + shift), atol=1e-4)
    # the offline phase follows the walk's true phase (up to a constant number of strides)
    err = rec.phase_at(probe) - walk.phase_at(probe + shift)
    assert np.ptp(err) < 0.02
    with pytest.raises(LeaderReferenceError, match="the episode needs"):
        build_reference(config, 30.0, 0.102, None)


def _write_c3d(path: Path, time, hip_deg, knee_deg, labels=("Subj:LHipAngles", "Subj:LKneeAngles")):
    ezc3d = pytest.importorskip("ezc3d")
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    points = np.zeros((4, 2, len(time)))
    points[0, 0], points[0, 1], points[3] = hip_deg, knee_deg, 1.0
    c3d["data"]["points"] = points
    c3d.write(str(path))
    return path


def test_c3d_plug_in_gait_angles(tmp_path, decelerating_mot):
    walk, t, q, _ = decelerating_mot
    path = _write_c3d(tmp_path / "pig.c3d", t, np.degrees(q[:, 0]), np.degrees(q[:, 1]))
    from exo_pin.gait.recording import read_c3d_angles

    time, angles = read_c3d_angles(path, side="L")
    np.testing.assert_allclose(time, np.arange(len(t)) / 100.0)
    np.testing.assert_allclose(angles, q, atol=1e-5)
    with pytest.raises(LeaderReferenceError, match=r"no point 'RHipAngles'; labels found"):
        read_c3d_angles(path, side="R")
    ref = build_reference(ReferenceConfig(source=str(path), delay="phase"), 6.0, 0.102, None)
    assert "offline" in ref.walk.truth
    # a missing (NaN) frame inside is a dropped sample: left out, a gap of the recording
    bad = np.degrees(q[:, 0])
    bad[42:45] = np.nan
    path = _write_c3d(tmp_path / "gap.c3d", t, bad, np.degrees(q[:, 1]))
    time, angles = read_c3d_angles(path)
    assert len(time) == len(t) - 3 and 0.42 not in time
    assert recording_gaps(time, "gap.c3d") == ((0.41, 0.45),)
    # at the first (or last) frame it is refused: nothing to hold there
    bad = np.degrees(q[:, 0])
    bad[0] = np.nan
    path = _write_c3d(tmp_path / "first.c3d", t, bad, np.degrees(q[:, 1]))
    with pytest.raises(LeaderReferenceError, match=r"channel 'LHipAngles', frame 0: value missing"):
        read_c3d_angles(path)


def _gap_mot(tmp_path: Path, gap: float, at: float = 6.03) -> tuple[Path, Path]:
    """A steady walk as a 100 Hz .mot, and the same with no rows for ``gap`` s after episode
    time ``at``."""
    walk = make_walk("steady", 0, 16.0)
    t = np.arange(walk.time[0], 15.9, 0.01)
    q = walk.angles_at(t)
    g0 = t[0] + RECORDING_LEAD + at
    keep = ~((t > g0 + 1e-9) & (t < g0 + gap - 1e-9))
    full = _write_mot(tmp_path / "full.mot", t, q[:, 0], q[:, 1])
    cut = _write_mot(tmp_path / f"gap{gap}.mot", t[keep], q[keep, 0], q[keep, 1])
    return full, cut


@pytest.mark.parametrize("delay", ["phase", "fixed"])
@pytest.mark.parametrize("at", [6.03, 6.55])  # 6.55: the hip-flexion peak (6.71 s) is in the gap
def test_a_short_gap_is_held_flagged_and_counted(tmp_path, delay, at):
    full, cut = _gap_mot(tmp_path, 0.3, at=at)
    ref0 = build_reference(ReferenceConfig(source=str(full), delay=delay), 10.0, 0.102, None)
    ref = build_reference(ReferenceConfig(source=str(cut), delay=delay), 10.0, 0.102, None)
    assert ref0.samples_held == 0 and ref0.walk.gaps == ()
    assert len(ref.walk.gaps) == 1 and ref.walk.gaps[0] == pytest.approx((at, at + 0.3))
    # the 50 Hz samples strictly inside (at, at + 0.3) s, 15 of them, held
    held = np.flatnonzero(ref.imu_held)
    np.testing.assert_allclose(ref.imu_time[held], at + 0.01 + 0.02 * np.arange(15), atol=1e-9)
    np.testing.assert_array_equal(ref.imu_q[held], np.repeat(ref.imu_q[held[:1] - 1], 15, axis=0))
    outside = ~ref.imu_held
    np.testing.assert_allclose(ref.imu_q[outside], ref0.imu_q[outside], atol=1e-6)
    # the offline truth is not misled by the gap (a peak near it is put midway)
    probe = np.linspace(0.0, 10.0, 1001)
    assert np.max(np.abs(ref.walk.phase_at(probe) - ref0.walk.phase_at(probe))) < 0.005
    if delay == "phase":
        log, log0 = ref.phase_log, ref0.phase_log
        np.testing.assert_array_equal(log["held"], ref.imu_held)
        # the estimator coasts over the held run: never a stop, no false stride, and the
        # estimate after the gap is the one without it
        np.testing.assert_array_equal(log["walking"], log0["walking"])
        assert np.max(np.abs(log["phase"] - log0["phase"])[log0["walking"]]) < 0.01
    # elsewhere the desired is the full recording's; across the gap it is the bridged replay
    far = np.abs(ref.time - at - 0.15 - ref.delay) > 1.2
    # (a peak coasted over is taken at its predicted time, not the measured one: the phase
    # mode's delay after it differs by a few ms)
    tol = 1e-6 if delay == "fixed" or at == 6.03 else np.radians(0.5)
    np.testing.assert_allclose(ref.q[far], ref0.q[far], atol=tol)


def test_the_held_samples_are_counted_by_evaluate(tmp_path):
    from controllers.evaluation import evaluate_controller
    from controllers.registry import make_controller
    from exo_pin.sim.config import EnvConfig

    _, cut = _gap_mot(tmp_path, 0.3, at=2.03)
    reference = ReferenceConfig(source=str(cut), delay="phase")
    res = evaluate_controller(
        make_controller("pd"), EnvConfig.clean(reference=reference, episode_duration=4.0), [0]
    )
    assert res["walking"]["leader_samples_held"] == 15
    assert res["walking"]["episodes"][0]["leader_samples_held"] == 15


def test_a_long_gap_is_refused_never_bridged(tmp_path):
    _, cut = _gap_mot(tmp_path, 1.2)
    with pytest.raises(
        LeaderReferenceError,
        match=r"gap1.2.mot: no samples from t=.* a gap of 1.2 s; gaps up to 1 s are held",
    ):
        build_reference(ReferenceConfig(source=str(cut), delay="phase"), 10.0, 0.102, None)
    # shorter than the stream's limit but longer than the replay can bridge causally
    _, cut = _gap_mot(tmp_path, 0.6)
    for delay in ("phase", "fixed"):
        with pytest.raises(
            LeaderReferenceError, match=r"a gap of 0.6.* longer than the delay can bridge"
        ):
            build_reference(ReferenceConfig(source=str(cut), delay=delay), 10.0, 0.102, None)
