"""The naive alternative to the feasibility maps: clip the desired angles, differentiate.

A baseline to compare :func:`~exo_pin.gait.reference.build_reference` with (``exo reference``
prints both), never a reference to control with: clipping the 500 Hz desired angles into the range
of motion and differentiating them numerically gives velocity and acceleration spikes at every
clip, hence large inverse-dynamics torques.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from exo_pin.gait.reference import ReferenceConfig, ReferenceTrajectory, build_reference
from exo_pin.model.leg import ExoLegModel
from exo_pin.model.limits import ROM_RAD


def clipped_torque(config: ReferenceConfig, model: ExoLegModel) -> np.ndarray:
    """Peak |RNEA| [N m] of the naive reference: clip the desired angles, finite differences.

    This is the baseline the feasibility maps replace (never use it for control): the desired
    angle is reconstructed without any map, clipped into ``[lower + margin, upper - margin]`` on
    the 500 Hz grid, and differentiated with central differences.

    Args:
        config: The reference's configuration (source, cycle, margin; its feasibility mode and
            velocity check are ignored).
        model: The leg whose inverse dynamics (RNEA) are evaluated, and whose device limits clip.

    Returns:
        Peak ``|tau|`` per joint (hip, knee) [N m] over the middle one of three cycles.
    """
    device = model.device
    lo, hi = ROM_RAD  # the widest range of motion a device may have: +-360 deg
    wide = dataclasses.replace(device, rom_lower=(lo, lo), rom_upper=(hi, hi))
    unmapped = build_reference(
        dataclasses.replace(config, feasibility="none", check_velocity=False),
        3 * config.cycle_duration,
        0.0,
        None,
        wide,
    )
    q = np.clip(unmapped.q, device.lower + config.rom_margin, device.upper - config.rom_margin)
    dt = unmapped.control_dt
    v = np.gradient(q, dt, axis=0)
    a = np.gradient(v, dt, axis=0)
    n = unmapped.cycle_steps
    middle = slice(n, 2 * n)  # a full cycle away from the grid's ends
    clipped = ReferenceTrajectory(
        dt, unmapped.time[middle], q[middle], v[middle], a[middle],
        unmapped.imu_time, unmapped.imu_q, unmapped.imu_steps, unmapped.cycle_duration,
        unmapped.delay,
    )  # fmt: skip
    return np.abs(clipped.inverse_dynamics(model)).max(axis=0)
