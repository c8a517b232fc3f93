"""exo-pin: a verified simulation and control stack for a single-side lower-limb exoskeleton."""

from .analytic import AnalyticLeg
from .base_parameters import JointFriction
from .device_log import DeviceLog, SensorNoise
from .env import ExoLeaderFollowerEnv
from .env_config import EnvConfig, SubjectDistribution
from .exceptions import (
    CheckpointError,
    ExoPinError,
    IdentificationError,
    LeaderReferenceError,
    ModelError,
    ParameterError,
    ShapeError,
)
from .excitation import FourierTrajectory, design_excitation, simulate_excitation
from .human import DisturbanceConfig, HumanConfig, HumanTorque, disturbance_torques
from .identification import IdentificationResult, identify
from .model import DEFAULT_URDF, JOINT_NAMES, ExoLegModel, JointLimits, load_model
from .parameters import (
    GRAVITY,
    DeviceParameters,
    LegParameters,
    ParameterFile,
    default_subject,
    load_parameters,
    parameters_from_mapping,
    subject_from_anthropometry,
    subject_from_example_robot_data,
)
from .reference import ReferenceConfig, ReferenceTrajectory, build_reference
from .registration import ENV_ID, register
from .urdf_gen import generate_urdf
from .vector_env import ExoLeaderFollowerVectorEnv
from .wrappers import PDAdapterVectorWrapper, PDAdapterWrapper, pd_torque

register()

__version__ = "0.1.0"

__all__ = [
    "AnalyticLeg",
    "CheckpointError",
    "DEFAULT_URDF",
    "DeviceLog",
    "DeviceParameters",
    "DisturbanceConfig",
    "ENV_ID",
    "EnvConfig",
    "ExoLeaderFollowerEnv",
    "ExoLeaderFollowerVectorEnv",
    "ExoLegModel",
    "ExoPinError",
    "FourierTrajectory",
    "GRAVITY",
    "HumanConfig",
    "HumanTorque",
    "IdentificationError",
    "IdentificationResult",
    "JOINT_NAMES",
    "JointFriction",
    "JointLimits",
    "LeaderReferenceError",
    "LegParameters",
    "ModelError",
    "PDAdapterVectorWrapper",
    "PDAdapterWrapper",
    "ParameterError",
    "ParameterFile",
    "ReferenceConfig",
    "ReferenceTrajectory",
    "SensorNoise",
    "ShapeError",
    "SubjectDistribution",
    "__version__",
    "build_reference",
    "default_subject",
    "design_excitation",
    "disturbance_torques",
    "generate_urdf",
    "identify",
    "load_model",
    "load_parameters",
    "parameters_from_mapping",
    "pd_torque",
    "register",
    "simulate_excitation",
    "subject_from_anthropometry",
    "subject_from_example_robot_data",
]
