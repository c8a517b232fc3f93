"""The leader's motion and the follower's desired trajectory: sources, smoothing, the pipeline."""

from exo_pin.gait.leader import LeaderMotion, leader_motion, load_gait_cycle, read_leader_csv
from exo_pin.gait.reference import ReferenceConfig, ReferenceTrajectory, build_reference

__all__ = [
    "LeaderMotion",
    "ReferenceConfig",
    "ReferenceTrajectory",
    "build_reference",
    "leader_motion",
    "load_gait_cycle",
    "read_leader_csv",
]
