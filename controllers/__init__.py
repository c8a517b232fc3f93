"""Controllers of the exoskeleton leg on one interface, checkpoints, and their evaluation.

``controllers.td3`` (torchrl training) is not imported here, to keep ``import controllers``
light; import it explicitly.
"""

from .adapter import PDAdapter, scale_policy_from_checkpoint
from .base import Controller
from .checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from .computed_torque import ComputedTorque
from .evaluation import (
    evaluate,
    evaluate_controller,
    make_controller,
    metrics_from_rollouts,
    register_controller,
    run_episode,
)
from .pd import PD

__all__ = [
    "Checkpoint",
    "ComputedTorque",
    "Controller",
    "PD",
    "PDAdapter",
    "evaluate",
    "evaluate_controller",
    "load_checkpoint",
    "make_controller",
    "metrics_from_rollouts",
    "register_controller",
    "run_episode",
    "save_checkpoint",
    "scale_policy_from_checkpoint",
]
