"""The desired trajectory rebuilt online from the leader IMU samples as they arrive.

The same steps as :func:`exo_pin.gait.reference.build_reference` (fixed half-cycle delay): the
causal C2 quasi-interpolant of the samples, delayed by half a cycle, through the affine
feasibility map into the range of motion, evaluated by the same function
(:func:`exo_pin.gait.trajectory.desired_from_samples`), block by block: half a cycle of delay
makes ~240 control steps known ahead of the preview, so a block as long as the samples allow is
computed once, when the first samples arrive; after it, each control step computes the one step
that enters its margin (``EXTEND_MARGIN`` steps past the preview's end), in plain floats
(:class:`_StepMap`, the same formulas as the vectorised block, equal to 1e-12: tested). A block of
~150 steps every ~150 cycles cost 280-480 us in the loop (cold after the sleep), the largest
compute of any cycle; one step costs a few microseconds every cycle. The affine map needs the
leader's range over
a cycle (``leader_range``), measured before the run (on the simulated device: the reference's
``leader_min`` / ``leader_max``). The gait-phase estimator of :mod:`exo_pin.gait.phase` runs on
the same samples, one control period after each arrives (:meth:`OnlineReference.add`).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.runtime.transport import sample_index
from exo_pin.conventions import N_JOINTS
from exo_pin.device.protocol import LeaderSample
from exo_pin.exceptions import ParameterError
from exo_pin.gait.phase import PhaseEstimate, make_estimator
from exo_pin.gait.smoothing import affine_rescale, bspline_segment
from exo_pin.gait.trajectory import LOOKAHEAD_SAMPLES, ReferenceConfig, desired_from_samples
from exo_pin.model.parameters import DeviceParameters

#: Control steps known past the preview's end: each control step computes the steps that enter
#: this margin (one a cycle once running; at most ``CATCH_UP_STEPS`` after a gap in the samples).
EXTEND_MARGIN = 50
#: The most steps one control step computes (a leader back after a gap catches up gradually).
CATCH_UP_STEPS = 4


def _softplus(z: float) -> float:
    """``log(1 + exp(z))`` without overflow (``numpy.logaddexp(0, z)``)."""
    return max(z, 0.0) + math.log1p(math.exp(-abs(z)))


def _expit(z: float) -> float:
    """The logistic function without overflow (``scipy.special.expit``)."""
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


class _StepMap:
    """One control step of :func:`~exo_pin.gait.trajectory.desired_from_samples` in plain floats.

    The quasi-interpolant (:func:`~exo_pin.gait.smoothing.quasi_interpolate`) as a weighted sum
    of six samples (the weights of each of a segment's control steps computed once,
    :func:`_sample_weights`), then the feasibility map of ``_feasible`` (the affine rescale's
    gain and offset are taken from
    :func:`~exo_pin.gait.smoothing.affine_rescale` itself, with its checks; the soft saturation
    is :func:`~exo_pin.gait.smoothing.soft_saturate`'s formula), per joint.
    """

    def __init__(
        self,
        config: ReferenceConfig,
        device: DeviceParameters,
        leader_range: tuple[np.ndarray, np.ndarray],
    ) -> None:
        h = 1.0 / config.imu_rate
        #: per step of a segment (``r`` control steps into it): the six samples' weights
        self.weights = [
            _sample_weights(r / config.steps_per_sample, h) for r in range(config.steps_per_sample)
        ]
        one, zero = np.ones(N_JOINTS), np.zeros(N_JOINTS)
        lower, upper = device.lower + config.rom_margin, device.upper - config.rom_margin
        # (lo, cmin, gain) per joint of the affine map: q -> lo + (q - cmin) gain
        self.affine: list[tuple[float, float, float]] | None = None
        # (lower, upper, width) per joint of the soft saturation
        self.soft: list[tuple[float, float, float]] | None = None
        if config.feasibility in ("affine", "fit"):
            cmin = np.asarray(leader_range[0], dtype=float)
            lo, gain, _ = affine_rescale(
                cmin, one, zero, cmin, np.asarray(leader_range[1], dtype=float), lower, upper,
                fit_outside=config.feasibility == "fit",
            )  # fmt: skip
            self.affine = [(float(lo[j]), float(cmin[j]), float(gain[j])) for j in range(N_JOINTS)]
            if config.rom_margin > 0.0:
                width = config.rom_margin / 4.0
                self.soft = [
                    (float(device.lower[j]), float(device.upper[j]), width) for j in range(N_JOINTS)
                ]
        elif config.feasibility == "soft":
            self.soft = [
                (float(lower[j]), float(upper[j]), config.soft_width) for j in range(N_JOINTS)
            ]

    def __call__(self, r: int, y: list[float], i: int, j: int) -> tuple[float, float]:
        """Desired (q, v) of joint ``j`` at ``r / ratio`` of the way into its segment, from the
        six samples ``y[i : i + 6]`` (the segment's first sample is ``y[i + 2]``)."""
        wx, wv = self.weights[r]
        y0, y1, y2, y3, y4, y5 = y[i], y[i + 1], y[i + 2], y[i + 3], y[i + 4], y[i + 5]
        x = wx[0] * y0 + wx[1] * y1 + wx[2] * y2 + wx[3] * y3 + wx[4] * y4 + wx[5] * y5
        dx = wv[0] * y0 + wv[1] * y1 + wv[2] * y2 + wv[3] * y3 + wv[4] * y4 + wv[5] * y5
        if self.affine is not None:
            lo, cmin, gain = self.affine[j]
            x, dx = lo + (x - cmin) * gain, dx * gain
        if self.soft is not None:
            lower, upper, width = self.soft[j]
            z_lo, z_hi = (x - lower) / width, (x - upper) / width
            if x < 0.5 * (lower + upper):
                y_out = lower + width * (_softplus(z_lo) - _softplus(z_hi))
            else:
                y_out = upper + width * (_softplus(-z_lo) - _softplus(-z_hi))
            x, dx = y_out, (_expit(z_lo) - _expit(z_hi)) * dx
        return x, dx


def _sample_weights(f: float, h: float) -> tuple[list[float], list[float]]:
    """Weights of six consecutive samples in the value and the first derivative of the
    quasi-interpolant at ``f`` into the segment of the third (:func:`~exo_pin.gait.smoothing.
    quasi_interpolate`: control points ``(-y_{j-1} + 8 y_j - y_{j+1}) / 6``, then
    :func:`~exo_pin.gait.smoothing.bspline_segment`'s basis, evaluated on unit control points)."""
    wx, wv = [0.0] * 6, [0.0] * 6
    for k in range(4):  # control point k reads samples k, k + 1, k + 2 with (-1, 8, -1) / 6
        p0, p1, p2, p3 = (np.array(1.0 if i == k else 0.0) for i in range(4))
        bx, bv, _ = (float(b) for b in bspline_segment(p0, p1, p2, p3, np.array(f), h))
        for m, c in ((0, -1.0), (1, 8.0), (2, -1.0)):
            wx[k + m] += bx * c / 6.0
            wv[k + m] += bv * c / 6.0
    return wx, wv


class OnlineReference:
    """Leader samples in, the desired preview at each control step out.

    Args:
        config: The reference configuration (rates, cycle, feasibility map).
        device: The range of motion.
        leader_range: The leader's (min, max) angles over a cycle [rad].
        n_steps: Control steps of the run.
        preview_offsets: Control-step offsets of the preview samples.
        first_index: Index of the first sample the device sends (before t = 0).
    """

    def __init__(
        self,
        config: ReferenceConfig,
        device: DeviceParameters,
        leader_range: tuple[np.ndarray, np.ndarray],
        n_steps: int,
        preview_offsets: np.ndarray,
        first_index: int,
    ) -> None:
        if config.delay != "fixed" or config.source not in ("gait", "eq8"):
            raise ParameterError(
                f"the online reference rebuilds the fixed half-cycle delay of 'gait' or 'eq8'; "
                f"got delay={config.delay!r}, source={config.source!r}"
            )
        self.config, self.device, self.leader_range = config, device, leader_range
        self.dt = 1.0 / config.control_rate
        self.ratio = config.steps_per_sample
        self.delay_steps = round(config.cycle_duration / 2.0 / self.dt)
        self.offsets = np.asarray(preview_offsets, dtype=np.int64)
        self.first_index = int(first_index)
        n_total = n_steps + int(self.offsets.max()) + 1
        n_samples = n_total // self.ratio + LOOKAHEAD_SAMPLES + 4  # every sample of the run
        # every sample of the run as floats per joint (the one-step path reads them as they
        # are; a block stacks its window); NaN until it arrives
        self._n_samples = n_samples - self.first_index
        self._ys = [[math.nan] * self._n_samples for _ in range(N_JOINTS)]
        self._map = _StepMap(config, device, leader_range)
        self._q = np.full((n_total, N_JOINTS), np.nan)
        self._v = np.full((n_total, N_JOINTS), np.nan)
        self._known = 0  # control steps computed so far
        self.latest_index = self.first_index - 1
        self.latest_time = -math.inf  # measurement time of the newest sample [s]
        self.samples_received = 0
        self.estimator = make_estimator(config.estimator, initial_period=config.cycle_duration)
        self.estimate: PhaseEstimate | None = None
        self._unestimated: list[tuple[float, float, float]] = []

    def add(self, samples: list[LeaderSample]) -> None:
        """Take the samples received; compute the control steps they make known.

        The phase estimator takes the samples of the call before (:meth:`flush` takes the
        last): nothing this control step reads needs it (the preview was computed half a cycle
        ago), and the step a sample arrives in is the one that also runs the adapter's decision,
        so the estimator's update waits one control period (2 ms of a 20 ms sample period)
        rather than add to that step's compute.
        """
        self.flush()
        grew = False
        for s in samples:
            j = sample_index(s.sequence)
            if j <= self.latest_index or j - self.first_index >= self._n_samples:
                continue  # a repeat (frozen leader) or past the run's end
            i = j - self.first_index
            self._ys[0][i], self._ys[1][i] = float(s.hip), float(s.knee)
            self.latest_index, grew = j, True
            self.latest_time = j / self.config.imu_rate
            self.samples_received += 1
            self._unestimated.append((self.latest_time, s.hip, s.knee))
        if grew and self._known <= self.offsets[-1]:
            self._extend()  # the first block, as soon as the history has arrived

    def flush(self) -> None:
        """Give the phase estimator the samples it has not taken yet (:meth:`add`)."""
        for t, hip, knee in self._unestimated:
            self.estimate = self.estimator.update(t, hip, knee)
        self._unestimated.clear()

    def _extend(self) -> None:
        # step m reads samples up to floor((m - delay) / ratio) + LOOKAHEAD_SAMPLES
        last = (self.latest_index - LOOKAHEAD_SAMPLES + 1) * self.ratio + self.delay_steps - 1
        last = min(last, len(self._q) - 1)
        m0 = self._known
        if last < m0:
            return
        n = last - m0 + 1
        # one sample of slack each side: floor(s / h) may round an exact knot down
        j_lo = max((m0 - self.delay_steps) // self.ratio - 3, self.first_index)
        j_hi = (last - self.delay_steps) // self.ratio + LOOKAHEAD_SAMPLES + 1
        j_hi = min(j_hi, self.first_index + self._n_samples - 1)
        lo, hi = j_lo - self.first_index, j_hi - self.first_index + 1
        window = np.column_stack([ys[lo:hi] for ys in self._ys])
        q, v, _ = desired_from_samples(
            self.config, window, j_lo, n, self.delay_steps - m0,
            device=self.device, leader_range=self.leader_range,
        )  # fmt: skip
        self._q[m0 : last + 1], self._v[m0 : last + 1] = q, v
        self._known = last + 1

    def _extend_steps(self, until: int) -> None:
        """Compute steps ``_known ..`` up to ``until`` (at most ``CATCH_UP_STEPS``), one at a
        time, as far as the samples allow (step m reads samples up to
        ``floor((m - delay) / ratio) + LOOKAHEAD_SAMPLES``)."""
        m = self._known
        stop = min(until, m + CATCH_UP_STEPS - 1, len(self._q) - 1)
        step_map, ys, first = self._map, self._ys, self.first_index
        q_out, v_out = self._q, self._v
        while m <= stop:
            seg, r = divmod(m - self.delay_steps, self.ratio)  # the sample segment, steps in
            if seg + LOOKAHEAD_SAMPLES > self.latest_index:
                break
            i = seg - 2 - first
            for j in range(N_JOINTS):
                q_out[m, j], v_out[m, j] = step_map(r, ys[j], i, j)
            m += 1
        self._known = m

    def age(self, t: float) -> float:
        """Age of the newest sample at run time ``t`` [s]: ``t`` minus its measurement time
        (its index over the IMU rate); ``inf`` before the first."""
        return t - self.latest_time

    def preview(self, k: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """Desired angles and velocities at ``k + offsets`` ((P, 2) each), and whether all were
        known (if not, the unknown ones hold the last known sample)."""
        idx = k + self.offsets
        if idx[-1] >= self._known:  # the preview itself is short (the start, a leader gap)
            self._extend()  # as far as the samples allow, in one block
        elif idx[-1] + EXTEND_MARGIN >= self._known:
            self._extend_steps(int(idx[-1]) + EXTEND_MARGIN)
        ok = bool(idx[-1] < self._known)
        if not ok:
            idx = np.minimum(idx, max(self._known - 1, 0))
        return self._q[idx], self._v[idx], ok
