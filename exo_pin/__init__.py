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
    "ENV_ID",
    "EnvConfig",
    "ExoLeaderFollowerEnv",
    "ExoLeaderFollowerVectorEnv",
    "ExoLegModel",
    "ExoPinError",
    "GRAVITY",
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
    "ShapeError",
    "SubjectDistribution",
    "__version__",
    "default_subject",
    "generate_urdf",
    "load_model",
    "load_parameters",
    "parameters_from_mapping",
    "pd_torque",
    "register",
    "subject_from_anthropometry",
    "subject_from_example_robot_data",
]
