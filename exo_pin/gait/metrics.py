"""Walking metrics against a walk's ground truth (issue 12's definitions).

* **Phase error** at each follower gait event (its swing knee peak): the follower's event phase
  (the template's knee-peak phase) minus (the leader's true phase at that time minus 1/2), wrapped
  to [-1/2, 1/2), in % of a stride. Events count once ``skip_strides`` strides have passed since
  a start (the walk's beginning or a restart) and while the leader walks (standing weight 0 at the
  event and half a stride earlier).
* **Symmetry error**: the follower's angles minus the leader's true angles half its true current
  stride earlier (at the time the leader's phase was its phase minus 1/2), RMS per joint [deg] over
  the same walking times. It includes the feasibility map's shallower hip extension.
* **RMSE per gait phase**: the tracking error (angle minus desired) RMS per joint in ten bins of
  the follower's phase (the leader's true phase minus 1/2) [deg].
* **Stop detection**: for each stop, strides from the leader coming to rest to the estimator
  leaving ``walking`` (``delay="phase"`` only).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from exo_pin.conventions import JOINTS
from exo_pin.gait.phase import template_phases

#: Bins of the phase for the RMSE per gait phase.
PHASE_BINS = 10


def knee_peak_phase(template: np.ndarray) -> float:
    """Phase [strides] of the swing knee peak in a (hip, knee) template cycle (n, 2)."""
    swapped = np.asarray(template)[:, ::-1]
    return template_phases(swapped)[0]


def knee_peaks(time: np.ndarray, knee: np.ndarray) -> np.ndarray:
    """Times [s] of the knee swing peaks: local maxima above mid + span/4 after a dip below mid."""
    mid, span = 0.5 * (knee.max() + knee.min()), knee.max() - knee.min()
    peaks, armed = [], False
    dt = float(time[1] - time[0])
    for k in range(1, len(knee) - 1):
        if knee[k] < mid:
            armed = True
        y0, y1, y2 = knee[k - 1], knee[k], knee[k + 1]
        if armed and y0 < y1 >= y2 and y1 > mid + 0.25 * span:
            curv = y0 - 2.0 * y1 + y2
            peaks.append(time[k] + (0.5 * (y0 - y2) / curv * dt if curv < 0 else 0.0))
            armed = False
    return np.array(peaks)


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + 0.5) % 1.0 - 0.5


def gait_metrics(
    time: np.ndarray,
    q: np.ndarray,
    q_des: np.ndarray,
    walk: Any,
    template: np.ndarray,
    *,
    skip_strides: float = 3.0,
    phase_log: dict[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Phase error, symmetry error, RMSE per gait phase and stop detection of one episode.

    Args:
        time: Control times (n,) [s].
        q: Follower angles (n, 2) [rad].
        q_des: Desired angles (n, 2) [rad].
        walk: The leader's :class:`~exo_pin.gait.walks.Walk` (ground truth).
        template: The gait template cycle (m, 2) [rad] (phase 0 at row 0).
        skip_strides: Strides after a start before events count.
        phase_log: The reference's ``phase_log`` (for the stop detection), or ``None``.

    Returns:
        ``phase_error_pct`` (``rms``, ``max``, ``mean``, ``events``), ``symmetry_error_deg``
        (hip, knee), ``rmse_by_phase_deg`` (hip, knee: lists of :data:`PHASE_BINS`),
        ``stop_detection_strides`` (list) and ``rom_ok``.
    """
    phi_k = knee_peak_phase(template)
    lead_phase = walk.phase_at(time)
    starts = np.array(walk.starts)
    start_phase = walk.phase_at(np.maximum(starts, walk.time[0]))

    def settled(t: np.ndarray, phase: np.ndarray) -> np.ndarray:
        half = walk.time_at_phase(phase - 0.5)
        ok = (walk.standing_at(t) < 1e-6) & (walk.standing_at(half) < 1e-6)
        last = np.searchsorted(starts, t, side="right") - 1
        since = phase - start_phase[np.maximum(last, 0)]
        return ok & (last >= 0) & (since >= skip_strides)

    events = knee_peaks(time, q[:, 1])
    if len(events):
        ev_phase = walk.phase_at(events)
        keep = settled(events, ev_phase)
        err = 100.0 * _wrap(phi_k - (ev_phase[keep] - 0.5))
    else:
        err = np.array([])
    phase_error = {
        "rms": float(np.sqrt(np.mean(err**2))) if err.size else math.nan,
        "max": float(np.abs(err).max()) if err.size else math.nan,
        "mean": float(err.mean()) if err.size else math.nan,
        "events": int(err.size),
    }
    mask = settled(time, lead_phase)
    sym, by_phase = {}, {}
    half_time = walk.time_at_phase(lead_phase - 0.5)
    mirror = walk.angles_at(half_time)
    follower_phase = (lead_phase - 0.5) % 1.0
    bins = np.minimum((follower_phase * PHASE_BINS).astype(int), PHASE_BINS - 1)
    for j, joint in enumerate(JOINTS):
        diff = np.degrees(q[mask, j] - mirror[mask, j])
        sym[joint] = float(np.sqrt(np.mean(diff**2))) if diff.size else math.nan
        track = np.degrees(q[:, j] - q_des[:, j])
        by_phase[joint] = [
            float(np.sqrt(np.mean(track[mask & (bins == b)] ** 2)))
            if np.any(mask & (bins == b))
            else math.nan
            for b in range(PHASE_BINS)
        ]
    detection = []
    if phase_log is not None:
        ticks, walking = phase_log["imu_time"], phase_log["walking"]
        for t_stop in walk.stops:
            after = np.flatnonzero((ticks >= t_stop - 2.0) & ~walking)
            after = after[ticks[after] >= t_stop - 1.0] if after.size else after
            if after.size:
                latency = ticks[after[0]] - t_stop
                detection.append(float(latency / walk.period_at(t_stop)))
            else:
                detection.append(math.nan)
    return {
        "phase_error_pct": phase_error,
        "symmetry_error_deg": sym,
        "rmse_by_phase_deg": by_phase,
        "stop_detection_strides": detection,
    }
