"""Rest-to-rest periodic joint trajectories: one finite Fourier series per joint.

A joint trajectory is a finite Fourier series per joint (Swevers et al., 1997), periodic with base
frequency ``f`` [Hz] and ``K`` harmonics, ``w = 2 pi f``::

    q_i(t) = c_i + sum_k  a_ik / (w k) sin(w k t) - b_ik / (w k) cos(w k t)
    v_i(t) =       sum_k  a_ik cos(w k t) + b_ik sin(w k t)

The first harmonic's coefficients are tied to the others (``a_i1 = -sum_k a_ik``,
``b_i1 = -sum_k k b_ik``) by :meth:`FourierTrajectory.from_free` so that every period starts and
ends at rest (zero velocity and acceleration): the device can start it from standstill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exo_pin.exceptions import ParameterError


def _frozen(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ParameterError(f"{name} has shape {arr.shape}; expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}={arr.tolist()} contains non-finite values")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic joint trajectory, one finite Fourier series per joint (hip, knee).

    Attributes:
        base_frequency: Base frequency ``f`` [Hz]; the period is ``1 / f``.
        offset: Constant term ``c`` of each joint (2,) [rad].
        sin_coeffs: ``a_ik`` (2, K) [rad/s], multiplying ``sin(w k t) / (w k)`` in the angle.
        cos_coeffs: ``b_ik`` (2, K) [rad/s], multiplying ``-cos(w k t) / (w k)`` in the angle.
    """

    base_frequency: float
    offset: np.ndarray
    sin_coeffs: np.ndarray
    cos_coeffs: np.ndarray

    def __post_init__(self) -> None:
        f = self.base_frequency
        if isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 < f < math.inf:
            raise ParameterError(f"base_frequency={f!r} must be a finite number > 0 [Hz]")
        object.__setattr__(self, "base_frequency", float(f))
        object.__setattr__(self, "offset", _frozen(self.offset, (2,), "offset"))
        a = np.asarray(self.sin_coeffs, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != 2 or a.shape[1] < 1:
            raise ParameterError(f"sin_coeffs has shape {a.shape}; expected (2, K) with K >= 1")
        object.__setattr__(self, "sin_coeffs", _frozen(a, a.shape, "sin_coeffs"))
        object.__setattr__(self, "cos_coeffs", _frozen(self.cos_coeffs, a.shape, "cos_coeffs"))

    @property
    def harmonics(self) -> int:
        """Number of harmonics ``K``."""
        return int(self.sin_coeffs.shape[1])

    @property
    def period(self) -> float:
        """Period ``1 / f`` [s]."""
        return 1.0 / self.base_frequency

    @classmethod
    def from_free(
        cls, base_frequency: float, free: np.ndarray, harmonics: int
    ) -> FourierTrajectory:
        """Build a rest-to-rest trajectory from its free parameters.

        Args:
            base_frequency: Base frequency [Hz].
            free: ``[c (2), a_i2..a_iK (2 x (K-1)), b_i2..b_iK (2 x (K-1))]``, row-major per joint.
            harmonics: ``K >= 2``.
        """
        if harmonics < 2:
            raise ParameterError(f"harmonics={harmonics!r} must be >= 2 for a rest-to-rest design")
        n = harmonics - 1
        free = np.asarray(free, dtype=np.float64)
        if free.shape != (2 + 4 * n,):
            raise ParameterError(f"free has shape {free.shape}; expected ({2 + 4 * n},)")
        a_free = free[2 : 2 + 2 * n].reshape(2, n)
        b_free = free[2 + 2 * n :].reshape(2, n)
        k = np.arange(2, harmonics + 1)
        a = np.hstack([-a_free.sum(axis=1, keepdims=True), a_free])
        b = np.hstack([-(b_free * k).sum(axis=1, keepdims=True), b_free])
        return cls(base_frequency, free[:2], a, b)

    def evaluate(self, t: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angles [rad], velocities [rad/s], accelerations [rad/s^2], each (N, 2), at times [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        w = 2.0 * math.pi * self.base_frequency
        wk = w * np.arange(1, self.harmonics + 1)
        phase = np.outer(t, wk)  # (N, K)
        s, c = np.sin(phase), np.cos(phase)
        a, b = self.sin_coeffs, self.cos_coeffs
        q = self.offset + s @ (a / wk).T - c @ (b / wk).T
        v = c @ a.T + s @ b.T
        acc = -s @ (a * wk).T + c @ (b * wk).T
        return q, v, acc
