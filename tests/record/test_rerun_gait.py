"""The Rerun recording of a phase-mode evaluation carries the estimated phase and delay."""

from __future__ import annotations

import json

import numpy as np

from exo_pin.gait.reference import ReferenceConfig, build_reference
from exo_pin.record.rerun_read import read_time_series
from tools.evaluate import main


def test_evaluate_records_estimated_phase_and_delay(tmp_path, capsys):
    rrd, out = tmp_path / "walk.rrd", tmp_path / "walk.json"
    args = ["--controllers", "pd", "--reference", "walk:decelerating:3", "--delay", "phase"]
    args += ["--subjects", "1", "--duration", "3", "--clean", "--rrd", str(rrd), "--json", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "pd: phase error" in printed and "ground truth: generated" in printed
    result = json.loads(out.read_text())
    assert "walking" in result["controllers"]["pd"]
    assert result["config"]["delay"] == "phase"
    series = read_time_series(rrd)
    times, delay = series["/gait/ep00/delay"]
    ref = build_reference(
        ReferenceConfig(source="walk:decelerating:3", delay="phase"), 3.0, 0.102, None
    )
    log = ref.phase_log
    assert log is not None
    keep = (log["imu_time"] >= 0) & (log["imu_time"] <= ref.time[-1])
    np.testing.assert_allclose(times, np.round(log["imu_time"][keep] * 1e9), atol=1)
    np.testing.assert_allclose(delay[:, 0], log["delay"][keep])
    _, phase = series["/gait/ep00/phase"]
    assert phase.shape[1] == 2 and np.all((phase >= 0) & (phase < 1))
