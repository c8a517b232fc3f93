"""Subject identification: excitation design, device logs, base parameters, the fit, the URDF."""

from exo_pin.sysid.base_parameters import JointFriction
from exo_pin.sysid.checks import far_from_prior
from exo_pin.sysid.device_log import DeviceLog, SensorNoise
from exo_pin.sysid.excitation import FourierTrajectory, design_excitation, simulate_excitation
from exo_pin.sysid.identification import IdentificationResult, identify

__all__ = [
    "DeviceLog",
    "FourierTrajectory",
    "IdentificationResult",
    "JointFriction",
    "SensorNoise",
    "design_excitation",
    "far_from_prior",
    "identify",
    "simulate_excitation",
]
