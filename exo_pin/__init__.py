"""exo-pin: a verified simulation and control stack for a single-side lower-limb exoskeleton."""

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
from .human import DisturbanceConfig, HumanConfig, HumanTorque, disturbance_torques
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
    "CheckpointError",
    "DEFAULT_URDF",
    "DeviceParameters",
    "DisturbanceConfig",
    "ENV_ID",
    "EnvConfig",
    "ExoLeaderFollowerEnv",
    "ExoLeaderFollowerVectorEnv",
    "ExoLegModel",
    "ExoPinError",
    "GRAVITY",
    "HumanConfig",
    "HumanTorque",
    "IdentificationError",
    "JOINT_NAMES",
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
    "ShapeError",
    "SubjectDistribution",
    "__version__",
    "build_reference",
    "default_subject",
    "disturbance_torques",
    "generate_urdf",
    "load_model",
    "load_parameters",
    "parameters_from_mapping",
    "pd_torque",
    "register",
    "subject_from_anthropometry",
    "subject_from_example_robot_data",
]
