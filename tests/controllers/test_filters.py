"""The adapters' low-pass (``controllers.filters.ScaleSmoother``): its law, bit for bit."""

from __future__ import annotations

import numpy as np

from controllers.filters import ScaleSmoother


def test_the_float_smoother_is_the_array_law_bit_for_bit() -> None:
    """Two cascaded first-order stages, ``y1 += alpha (target - y1)``, ``y2 += alpha (y1 -
    y2)``: the float implementation gives the array formula's values exactly over 5,000 steps
    of random targets, starts at rest where it is reset, and returns a fresh array each step."""
    rng = np.random.default_rng(0)
    smoother = ScaleSmoother(3.0, 0.002)
    start = np.array([0.3, -0.2])
    smoother.reset(start)
    np.testing.assert_array_equal(smoother.y1, start)
    np.testing.assert_array_equal(smoother.y2, start)
    y1, y2, alpha = start.copy(), start.copy(), smoother.alpha
    assert alpha == 1.0 - np.exp(-2.0 * np.pi * 3.0 * 0.002)
    previous = None
    for _ in range(5000):
        target = rng.normal(size=2)
        out = smoother.step(target)
        y1 = y1 + alpha * (target - y1)
        y2 = y2 + alpha * (y1 - y2)
        np.testing.assert_array_equal(out, y2)
        assert out is not previous
        previous = out
    np.testing.assert_array_equal(smoother.y1, y1)


def test_the_smoother_settles_on_a_held_target_without_overshoot() -> None:
    smoother = ScaleSmoother(3.0, 0.002)
    smoother.reset(np.zeros(2))
    outputs = np.array([smoother.step(np.array([1.0, -2.0])) for _ in range(2000)])
    assert np.all(np.diff(outputs[:, 0]) >= 0.0) and np.all(outputs[:, 0] <= 1.0)
    assert np.all(np.diff(outputs[:, 1]) <= 0.0) and np.all(outputs[:, 1] >= -2.0)
    np.testing.assert_allclose(outputs[-1], [1.0, -2.0], atol=1e-6)
