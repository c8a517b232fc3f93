"""A leader CSV of real walking, replayed as a recording in the phase mode (issue 12 item 1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from exo_pin.gait.recording import RECORDING_LEAD
from exo_pin.gait.reference import build_reference
from exo_pin.gait.trajectory import ReferenceConfig
from exo_pin.gait.walks import make_walk
from tools.cli import main


def _walk_csv(path: Path, duration: float) -> np.ndarray:
    """A 100 Hz CSV of a seeded accelerating walk (stride time changing); returns its rows."""
    walk = make_walk("accelerating", 1, duration)
    t = np.arange(0.0, duration, 0.01)
    q = walk.angles_at(t)
    rows = np.column_stack([t, q])
    lines = ["time_s,hip_rad,knee_rad", *(f"{a:.4f},{b:.6f},{c:.6f}" for a, b, c in rows)]
    path.write_text("\n".join(lines) + "\n")
    return rows


def test_a_long_csv_is_replayed_as_the_recording_in_the_phase_mode(tmp_path: Path) -> None:
    rows = _walk_csv(tmp_path / "walk.csv", 26.0)
    config = ReferenceConfig(source=str(tmp_path / "walk.csv"), delay="phase")
    ref = build_reference(config, 16.0, 0.1, None)
    # the IMU samples are the recording's own values (after the estimator's lead), not a
    # periodic model of it
    t_csv = ref.imu_time + RECORDING_LEAD
    inside = (t_csv >= 0.0) & (t_csv <= rows[-1, 0])
    for j in range(2):
        expected = np.interp(t_csv[inside], rows[:, 0], rows[:, 1 + j])
        np.testing.assert_allclose(ref.imu_q[inside, j], expected, atol=2e-3)


def test_a_single_cycle_csv_still_works_in_the_phase_mode(tmp_path: Path) -> None:
    _walk_csv(tmp_path / "cycle.csv", 1.2)
    config = ReferenceConfig(source=str(tmp_path / "cycle.csv"), delay="phase", cycle_duration=1.2)
    ref = build_reference(config, 4.4, 0.1, None)
    assert ref.q.shape[1] == 2 and np.all(np.isfinite(ref.q))


def test_a_csv_walk_meets_the_phase_targets_where_the_fixed_delay_fails(tmp_path, capsys) -> None:
    _walk_csv(tmp_path / "walk.csv", 26.0)
    args = ["evaluate", "--controllers", "pd", "--reference", str(tmp_path / "walk.csv")]
    args += ["--duration", "16", "--clean", "--subjects", "1"]
    assert main([*args, "--delay", "phase"]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("pd: phase error"))
    rms, peak = (
        float(x) for x in line.split("phase error ")[1].split(" % max")[0].split(" % rms, ")
    )
    assert rms <= 2.0 and peak <= 5.0, line
    assert "ground truth: offline" in line
    # the paper's fixed delay treats the recording as one periodic cycle and leaves the ROM
    assert main([*args, "--delay", "fixed"]) == 3
