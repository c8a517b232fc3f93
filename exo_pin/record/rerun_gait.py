"""Rerun logging of the gait phase estimate and the phase-mode delay of a reference.

Entities (on :data:`~exo_pin.record.rerun_log.TIMELINE`, one value per leader IMU sample from
t = 0), under ``/gait/<episode>``:

    phase    [estimated, true] phase within the stride [-] (the true one from the walk)
    period   [estimated, true] stride time [s]
    delay    [phase-mode delay, true half stride] [s]
    hold     weight of the held posture [-] and the leader's standing weight

``true`` is the walk's own ground truth, or a recording's offline (non-causal) estimate.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from exo_pin.record.rerun_log import TIMELINE

#: Root of the gait entities.
GAIT_ROOT = "/gait"


def log_gait(rec: rr.RecordingStream, name: str, reference: Any) -> list[str]:
    """Log one reference's estimator log against its walk; returns the entity paths written.

    A reference without a phase log (the fixed delay) or without a walk writes nothing.
    """
    log, walk = reference.phase_log, reference.walk
    if log is None or walk is None:
        return []
    t = np.asarray(log["imu_time"])
    keep = (t >= 0.0) & (t <= float(reference.time[-1]))
    t = t[keep]
    index = rr.TimeColumn(TIMELINE, duration=np.round(t * 1e9).astype("timedelta64[ns]"))
    true_phase = walk.phase_at(t)
    # the estimate's phase count is arbitrary after a stop: compare within the stride
    series = {
        "phase": np.stack([np.mod(log["phase"][keep], 1.0), np.mod(true_phase, 1.0)], axis=1),
        "period": np.stack([log["period"][keep], walk.period_at(t)], axis=1),
        "delay": np.stack([log["delay"][keep], t - walk.time_at_phase(true_phase - 0.5)], axis=1),
        "hold": np.stack([log["hold"][keep], walk.standing_at(t)], axis=1),
    }
    labels = {
        "phase": ["estimated phase", "true phase"],
        "period": ["estimated stride", "true stride"],
        "delay": ["phase-mode delay", "true half stride"],
        "hold": ["hold weight", "leader standing"],
    }
    paths = []
    for key, values in series.items():
        path = f"{GAIT_ROOT}/{name}/{key}"
        rec.log(path, rr.SeriesLines(names=labels[key]), static=True)
        rec.send_columns(path, indexes=[index], columns=rr.Scalars.columns(scalars=values))
        paths.append(path)
    return paths
