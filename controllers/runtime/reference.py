"""The desired trajectory rebuilt online from the leader IMU samples as they arrive.

The same steps as :func:`exo_pin.gait.reference.build_reference` (fixed half-cycle delay): the
causal C2 quasi-interpolant of the samples, delayed by half a cycle, through the affine
feasibility map into the range of motion, evaluated by the same function
(:func:`exo_pin.gait.trajectory.desired_from_samples`), block by block: half a cycle of delay
makes ~240 control steps known ahead of the preview, so a block as long as the samples allow is
computed once the known part runs within ``EXTEND_MARGIN`` steps of the preview's end (about one
cycle in 150, outside the cost of the others). The affine map needs the leader's range over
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
from exo_pin.gait.trajectory import LOOKAHEAD_SAMPLES, ReferenceConfig, desired_from_samples
from exo_pin.model.parameters import DeviceParameters

#: Extend the computed trajectory (as far as the samples allow) once fewer than this many
#: control steps past the preview are known: one block every ~150 cycles, not one per sample.
EXTEND_MARGIN = 50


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
        self._samples = np.full((n_samples - self.first_index, N_JOINTS), np.nan)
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
            if j <= self.latest_index or j - self.first_index >= len(self._samples):
                continue  # a repeat (frozen leader) or past the run's end
            self._samples[j - self.first_index] = (s.hip, s.knee)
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
        j_hi = min(j_hi, self.first_index + len(self._samples) - 1)
        window = self._samples[j_lo - self.first_index : j_hi - self.first_index + 1]
        q, v, _ = desired_from_samples(
            self.config, window, j_lo, n, self.delay_steps - m0,
            device=self.device, leader_range=self.leader_range,
        )  # fmt: skip
        self._q[m0 : last + 1], self._v[m0 : last + 1] = q, v
        self._known = last + 1

    def age(self, t: float) -> float:
        """Age of the newest sample at run time ``t`` [s]: ``t`` minus its measurement time
        (its index over the IMU rate); ``inf`` before the first."""
        return t - self.latest_time

    def preview(self, k: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """Desired angles and velocities at ``k + offsets`` ((P, 2) each), and whether all were
        known (if not, the unknown ones hold the last known sample)."""
        idx = k + self.offsets
        if idx[-1] + EXTEND_MARGIN >= self._known:
            self._extend()
        ok = bool(idx[-1] < self._known)
        if not ok:
            idx = np.minimum(idx, max(self._known - 1, 0))
        return self._q[idx], self._v[idx], ok
