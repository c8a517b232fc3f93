"""The low-pass filter the adapters' scale and residual and ``ctw``'s share pass through."""

from __future__ import annotations

import numpy as np

__all__ = ["ScaleSmoother"]


class ScaleSmoother:
    """Two cascaded first-order low-pass filters (a critically damped second-order filter).

    ``y1 += alpha (target - y1)``, ``y2 += alpha (y1 - y2)`` each control step, ``alpha = 1 -
    exp(-2 pi f_c dt)``. Each stage is a convex combination of its input and its state, so the
    output stays inside the range of the targets (the certified bound holds) and never
    overshoots; above the cut-off a decision-to-decision change is attenuated by ``(f_c / f)^2``
    (50 Hz ripple from 50 Hz decisions: by about 280 at 3 Hz).

    The two joints' states are plain floats: one step is the same IEEE arithmetic as on NumPy
    arrays (bit for bit) with one NumPy call, the output's, instead of six; in the 500 Hz
    runtime each NumPy call costs several times its hot time (``docs/device.md``).
    """

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        self.alpha = 1.0 - float(np.exp(-2.0 * np.pi * cutoff_hz * dt))
        self._y1 = [0.0, 0.0]
        self._y2 = [0.0, 0.0]

    @property
    def y1(self) -> np.ndarray:
        """The first stage's state (hip, knee)."""
        return np.array(self._y1)

    @property
    def y2(self) -> np.ndarray:
        """The output (hip, knee)."""
        return np.array(self._y2)

    def reset(self, value: np.ndarray) -> None:
        """Start at rest at ``value``."""
        v0, v1 = (float(x) for x in np.asarray(value, dtype=np.float64))
        self._y1 = [v0, v1]
        self._y2 = [v0, v1]

    def step(self, target: np.ndarray) -> np.ndarray:
        """One control step towards ``target``; the new output."""
        a, y1, y2 = self.alpha, self._y1, self._y2
        t0, t1 = float(target[0]), float(target[1])
        y1[0] += a * (t0 - y1[0])
        y1[1] += a * (t1 - y1[1])
        y2[0] += a * (y1[0] - y2[0])
        y2[1] += a * (y1[1] - y2[1])
        return np.array(y2)
