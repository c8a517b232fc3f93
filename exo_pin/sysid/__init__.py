"""Subject identification: excitation design, device logs, base parameters, the fit, the URDF."""

from exo_pin.sysid.base_parameters import JointFriction
from exo_pin.sysid.checks import far_from_prior
from exo_pin.sysid.device_log import DeviceLog, SensorNoise
from exo_pin.sysid.excitation import ExcitationDesign, design_excitation
from exo_pin.sysid.filtering import FilterSettings
from exo_pin.sysid.fourier import FourierTrajectory
from exo_pin.sysid.identification import IdentificationResult, identify, validate
from exo_pin.sysid.simulate import SimulatedExcitation, simulate_excitation

__all__ = [
    "DeviceLog",
    "ExcitationDesign",
    "FilterSettings",
    "FourierTrajectory",
    "IdentificationResult",
    "JointFriction",
    "SensorNoise",
    "SimulatedExcitation",
    "design_excitation",
    "far_from_prior",
    "identify",
    "simulate_excitation",
    "validate",
]
