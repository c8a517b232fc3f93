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
    """

    def __init__(self, cutoff_hz: float, dt: float) -> None:
        self.alpha = 1.0 - float(np.exp(-2.0 * np.pi * cutoff_hz * dt))
        self.y1 = np.zeros(2)
        self.y2 = np.zeros(2)

    def reset(self, value: np.ndarray) -> None:
        """Start at rest at ``value``."""
        self.y1 = np.array(value, dtype=np.float64)
        self.y2 = self.y1.copy()

    def step(self, target: np.ndarray) -> np.ndarray:
        """One control step towards ``target``; the new output."""
        self.y1 = self.y1 + self.alpha * (target - self.y1)
        self.y2 = self.y2 + self.alpha * (self.y1 - self.y2)
        return self.y2
