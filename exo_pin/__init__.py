"""exo-pin: a verified simulation and control stack for a single-side lower-limb exoskeleton."""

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
from .urdf_gen import generate_urdf

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_URDF",
    "GRAVITY",
    "JOINT_NAMES",
    "CheckpointError",
    "DeviceParameters",
    "ExoLegModel",
    "ExoPinError",
    "IdentificationError",
    "JointLimits",
    "LeaderReferenceError",
    "LegParameters",
    "ModelError",
    "ParameterError",
    "ParameterFile",
    "ShapeError",
    "__version__",
    "default_subject",
    "generate_urdf",
    "load_model",
    "load_parameters",
    "parameters_from_mapping",
    "subject_from_anthropometry",
    "subject_from_example_robot_data",
]
