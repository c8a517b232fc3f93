"""Causal C2 reconstruction of uniform samples and smooth maps into a band.

Pure numerical building blocks of :mod:`exo_pin.gait.reference`: the cubic B-spline
quasi-interpolant
(C2, local, exact on cubics) and the two feasibility maps (soft saturation, affine rescale), each
returning angle, velocity and acceleration with the derivatives carried by the chain rule.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import LeaderReferenceError


def quasi_interpolate(
    samples: np.ndarray, first_index: int, sample_dt: float, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic B-spline quasi-interpolant of uniform samples, with its first two derivatives.

    Control points ``c_j = (-y_{j-1} + 8 y_j - y_{j+1}) / 6`` make the uniform cubic B-spline exact
    on cubic polynomials (error O(h^4)) while staying C2 and local: the value at time ``s`` in
    ``[t_i, t_{i+1})`` uses samples ``i-2 .. i+3`` only.

    Args:
        samples: Samples ``y_j`` (M, 2) at times ``(first_index + m) * sample_dt``.
        first_index: Index ``j`` of ``samples[0]``.
        sample_dt: Sampling period ``h`` [s].
        s: Evaluation times [s], shape (N,).

    Returns:
        Angle, velocity and acceleration, each (N, 2).
    """
    c = (-samples[:-2] + 8.0 * samples[1:-1] - samples[2:]) / 6.0  # c[m] is sample m + 1's point
    u = s / sample_dt
    seg = np.floor(u).astype(np.int64)
    f = (u - seg)[:, None]
    base = seg - 1 - (first_index + 1)  # index into c of c_{seg-1}
    if base.min() < 0 or base.max() + 3 >= len(c):
        raise LeaderReferenceError("internal: evaluation times outside the sampled window")
    p0, p1, p2, p3 = (c[base + m] for m in range(4))
    return bspline_segment(p0, p1, p2, p3, f, sample_dt)


def bspline_segment(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, f: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A uniform cubic B-spline segment and its first two derivatives.

    Args:
        p0, p1, p2, p3: The segment's four control points (each (N, 2)).
        f: Position inside the segment, in [0, 1) (shape (N, 1)).
        h: Knot spacing [s].

    Returns:
        Value, first and second derivative with respect to time, each (N, 2).
    """
    g = 1.0 - f
    x = (g**3 * p0 + (3 * f**3 - 6 * f**2 + 4) * p1 + (-3 * f**3 + 3 * f**2 + 3 * f + 1) * p2
         + f**3 * p3) / 6.0  # fmt: skip
    dx = (-(g**2) * p0 + (3 * f**2 - 4 * f) * p1 + (-3 * f**2 + 2 * f + 1) * p2 + f**2 * p3) / (
        2.0 * h
    )
    ddx = (g * p0 + (3 * f - 2) * p1 + (1 - 3 * f) * p2 + f * p3) / h**2
    return x, dx, ddx


def _softplus(z: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, z)


def soft_saturate(
    q: np.ndarray, v: np.ndarray, a: np.ndarray, lower: np.ndarray, upper: np.ndarray, width: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth (C-infinity), strictly increasing map of R onto the open interval (lower, upper).

    ``y = lower + w [softplus((q - lower)/w) - softplus((q - upper)/w)]``: within a few widths ``w``
    of the interior it is the identity (error below ``w exp(-d/w)`` at distance ``d``); outside
    it flattens smoothly. Velocity and acceleration follow by the chain rule.
    """
    z_lo, z_hi = (q - lower) / width, (q - upper) / width
    # Two equal forms (softplus(z) = z + softplus(-z)); each is free of cancellation on its side.
    low_side = lower + width * (_softplus(z_lo) - _softplus(z_hi))
    high_side = upper + width * (_softplus(-z_lo) - _softplus(-z_hi))
    y = np.where(q < 0.5 * (lower + upper), low_side, high_side)
    s_lo, s_hi = expit(z_lo), expit(z_hi)
    d1 = s_lo - s_hi
    d2 = (s_lo * (1.0 - s_lo) - s_hi * (1.0 - s_hi)) / width
    return y, d1 * v, d2 * v**2 + d1 * a


def affine_rescale(
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    cycle_min: np.ndarray,
    cycle_max: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    fit_outside: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map the cycle's range ``[cycle_min, cycle_max]`` onto its intersection with the band.

    A joint whose cycle does not overlap the band at all raises, unless ``fit_outside``: then its
    whole range is mapped onto the whole band (the paper's eq. 8 hip, see ``docs/errata.md``).
    """
    span = cycle_max - cycle_min
    if np.any(span <= 0):
        j = int(np.flatnonzero(span <= 0)[0])
        raise LeaderReferenceError(
            f"the leader's {JOINTS[j]} does not move (range [{cycle_min[j]:.4g}, "
            f"{cycle_max[j]:.4g}] rad); nothing to rescale"
        )
    lo, hi = np.maximum(cycle_min, lower), np.minimum(cycle_max, upper)
    outside = hi <= lo
    if np.any(outside) and not fit_outside:
        j = int(np.flatnonzero(outside)[0])
        raise LeaderReferenceError(
            f"the leader's {JOINTS[j]} range [{cycle_min[j]:.4g}, {cycle_max[j]:.4g}] rad "
            f"does not overlap the feasible band [{lower[j]:.4g}, {upper[j]:.4g}] rad; an affine "
            "rescale is meaningless (use feasibility='fit' or 'soft')"
        )
    lo, hi = np.where(outside, lower, lo), np.where(outside, upper, hi)
    gain = (hi - lo) / span
    return lo + (q - cycle_min) * gain, v * gain, a * gain
