"""Walking metrics against ground truth: identities on ideal and shifted followers."""

from __future__ import annotations

import numpy as np
import pytest

from exo_pin.gait.leader import leader_motion
from exo_pin.gait.metrics import gait_metrics, knee_peak_phase, knee_peaks
from exo_pin.gait.walks import make_walk

TEMPLATE = leader_motion("gait", 1.0, 6)(np.arange(512) / 512.0)


def _ideal(walk, time, shift=0.0):
    """The leader at its true phase minus one half (minus ``shift`` strides)."""
    return walk.angles_at(walk.time_at_phase(walk.phase_at(time) - 0.5 - shift))


@pytest.mark.parametrize("profile", ["decelerating", "stop_and_go"])
def test_ideal_follower_has_no_phase_or_symmetry_error(profile):
    walk = make_walk(profile, 1, 16.0)
    time = np.arange(0, 16.0, 0.002)
    q = _ideal(walk, time)
    m = gait_metrics(time, q, q, walk, TEMPLATE)
    assert m["phase_error_pct"]["events"] >= 5
    assert m["phase_error_pct"]["max"] < 0.3
    assert m["symmetry_error_deg"]["hip"] < 1e-6
    assert m["symmetry_error_deg"]["knee"] < 1e-6
    assert np.nanmax(m["rmse_by_phase_deg"]["knee"]) == 0.0


def test_a_follower_late_by_4_percent_shows_4_percent():
    walk = make_walk("accelerating", 2, 16.0)
    time = np.arange(0, 16.0, 0.002)
    late = _ideal(walk, time, shift=0.04)
    m = gait_metrics(time, late, late, walk, TEMPLATE)
    # late: the leader is already further on at the follower's event -> negative error
    assert m["phase_error_pct"]["mean"] == pytest.approx(-4.0, abs=0.3)
    assert m["phase_error_pct"]["rms"] == pytest.approx(4.0, abs=0.3)


def test_knee_peak_phase_matches_the_peaks_of_the_cycle():
    phase = knee_peak_phase(TEMPLATE)
    t = np.arange(0, 5.0, 0.001)
    peaks = knee_peaks(t, leader_motion("gait", 1.0, 6)(t)[:, 1])
    np.testing.assert_allclose(peaks % 1.0, phase, atol=2e-3)
