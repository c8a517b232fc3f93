"""Checks on a device log and on an identification: units and plausibility against the prior.

An identification that runs to the end can still be wrong by a constant factor: torques logged on
the motor side (the joint torque divided by the transmission ratio) give a leg of a fifth of the
mass with a good fit. :func:`far_from_prior` compares the result with the prior and names the
likely cause; ``exo identify`` refuses to write such a URDF unless ``--accept-far-from-prior``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import IdentificationError
from exo_pin.model.parameters import DeviceParameters, LegParameters
from exo_pin.sysid.base_parameters import AXIAL_NAMES, base_parameters
from exo_pin.sysid.device_log import DeviceLog

#: An identified base parameter or segment mass more than this factor above or below the prior's
#: is "far from the prior" (:func:`far_from_prior`): 2.5 admits a 30-190 kg wearer against the
#: default 75 kg prior, and refuses torques logged on the motor side (1/4.90, 1/4.44 of the
#: joint's).
FAR_FROM_PRIOR_FACTOR = 2.5
#: A log sampled slower than this [Hz] cannot be identified (the low-pass alone needs 6 Hz); a time
#: step of a second or more is most likely a time column in milliseconds.
MIN_SAMPLE_RATE = 20.0


def check_sample_rate(log: DeviceLog, rate: float) -> None:
    """Raise :class:`IdentificationError` if the log is sampled slower than ``MIN_SAMPLE_RATE``.

    A time step of a second or more is named as a time column in milliseconds.
    """
    if rate >= MIN_SAMPLE_RATE:
        return
    dt = 1.0 / rate
    hint = (
        ": is the time column in milliseconds? It must be in seconds (time_s)" if dt >= 1.0 else ""
    )
    raise IdentificationError(
        f"{log.source}: the time step is {dt:g} s ({rate:g} Hz); identification needs at least "
        f"{MIN_SAMPLE_RATE:g} Hz{hint}"
    )


def check_torques(log: DeviceLog) -> None:
    """Raise :class:`IdentificationError` if a joint's torque column is zero throughout."""
    for j, joint in enumerate(JOINTS):
        if not np.any(log.tau[:, j]):
            raise IdentificationError(
                f"{log.source}: the {joint} torque is zero in every sample; identification needs "
                "the joint torques the drive applied (is the column empty or not logged?)"
            )


def far_from_prior(
    base: Mapping[str, float],
    leg: LegParameters,
    prior: LegParameters,
    device: DeviceParameters | None = None,
    factor: float = FAR_FROM_PRIOR_FACTOR,
) -> list[str]:
    """What in an identification lies more than ``factor`` times above or below ``prior``.

    Compared: the axial base parameters (what the data determine) and the segment masses. When
    the identified values are low by about a joint's transmission ratio, the message names the
    ratio: torques logged on the motor side instead of the joint side are the likely cause.

    Args:
        base: The identified base parameters (``IdentificationResult.base``).
        leg: The identified leg (``IdentificationResult.leg``).
        prior: The nominal leg (the one ``identify`` split the masses with).
        device: Gives the transmission ratios named in the hint (default ``DeviceParameters()``).
        factor: Largest accepted ratio either way [-].

    Returns:
        One sentence per parameter out of range (empty: all within ``factor`` of the prior), then,
        if any, one naming the likely cause.
    """
    device = device or DeviceParameters()
    identified = {**base, "m_t": leg.m_t, "m_s": leg.m_s}
    nominal = {
        **dict(zip(AXIAL_NAMES, base_parameters(prior).tolist(), strict=True)),
        "m_t": prior.m_t,
        "m_s": prior.m_s,
    }
    far, ratios = [], []
    for name, value in identified.items():
        ratio = value / nominal[name]
        if not 1.0 / factor <= ratio <= factor:
            far.append(f"{name}={value:.4g} is {ratio:.3g} x the prior's {nominal[name]:.4g}")
            ratios.append(ratio)
    if not far:
        return []
    hip, knee = device.transmission_ratio
    if all(r < 1.0 for r in ratios):
        cause = (
            f"the torques look like motor-side torques: the joint torque is the motor torque "
            f"times the transmission ratio ({hip:.2f} hip, {knee:.2f} knee); a wrong prior is "
            "the other cause"
        )
    elif all(r > 1.0 for r in ratios):
        cause = (
            f"the torques may be multiplied by the transmission ratio twice ({hip:.2f} hip, "
            f"{knee:.2f} knee) or be in the wrong unit; a wrong prior is the other cause"
        )
    else:
        cause = "check the torque units and sign, the transmission ratios and the prior"
    return [*far, f"likely cause: {cause}"]
