"""exo-pin: a verified simulation and control stack for a single-side lower-limb exoskeleton."""

from exo_pin.conventions import (
    CONTROL_RATE,
    CYCLE_DURATION,
    EPISODE_DURATION,
    JOINTS,
    PAPER_KD,
    PAPER_KP,
    PPO_BOUNDS,
    TD3_BOUNDS,
    ObservationLayout,
)
from exo_pin.exceptions import (
    CheckpointError,
    ExoPinError,
    IdentificationError,
    LeaderReferenceError,
    ModelError,
    OutputError,
    ParameterError,
    ShapeError,
)
from exo_pin.gait.reference import ReferenceConfig, ReferenceTrajectory, build_reference
from exo_pin.model.analytic import AnalyticLeg
from exo_pin.model.leg import DEFAULT_URDF, JOINT_NAMES, ExoLegModel, JointLimits, load_model
from exo_pin.model.parameter_files import ParameterFile, load_parameters, parameters_from_mapping
from exo_pin.model.parameters import (
    GRAVITY,
    DeviceParameters,
    LegParameters,
    default_subject,
    subject_from_anthropometry,
    subject_from_example_robot_data,
)
from exo_pin.model.urdf_gen import generate_urdf
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.registration import ENV_ID, register
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig, HumanTorque, disturbance_torques
from exo_pin.sim.wrappers import PDAdapterVectorWrapper, PDAdapterWrapper, pd_torque
from exo_pin.sysid.base_parameters import JointFriction
from exo_pin.sysid.device_log import DeviceLog, SensorNoise
from exo_pin.sysid.excitation import design_excitation
from exo_pin.sysid.fourier import FourierTrajectory
from exo_pin.sysid.identification import IdentificationResult, identify
from exo_pin.sysid.simulate import simulate_excitation

register()

__version__ = "0.1.0"

__all__ = [
    "AnalyticLeg",
    "CONTROL_RATE",
    "CYCLE_DURATION",
    "CheckpointError",
    "DEFAULT_URDF",
    "DeviceLog",
    "DeviceParameters",
    "DisturbanceConfig",
    "ENV_ID",
    "EPISODE_DURATION",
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
    "JOINTS",
    "JOINT_NAMES",
    "JointFriction",
    "JointLimits",
    "LeaderReferenceError",
    "LegParameters",
    "ModelError",
    "ObservationLayout",
    "OutputError",
    "PAPER_KD",
    "PAPER_KP",
    "PDAdapterVectorWrapper",
    "PDAdapterWrapper",
    "PPO_BOUNDS",
    "ParameterError",
    "ParameterFile",
    "ReferenceConfig",
    "ReferenceTrajectory",
    "SensorNoise",
    "ShapeError",
    "SubjectDistribution",
    "TD3_BOUNDS",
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
