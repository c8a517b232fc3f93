"""The leader's motion and the follower's desired trajectory: sources, smoothing, the pipeline."""

from exo_pin.gait.leader import LeaderMotion, leader_motion, load_gait_cycle, read_leader_csv
from exo_pin.gait.phase import (
    EventPhaseEstimator,
    OscillatorPhaseEstimator,
    PhaseEstimate,
    PhaseEstimator,
    make_estimator,
)
from exo_pin.gait.reference import ReferenceConfig, ReferenceTrajectory, build_reference
from exo_pin.gait.walks import PROFILES, Walk, make_walk

__all__ = [
    "EventPhaseEstimator",
    "LeaderMotion",
    "OscillatorPhaseEstimator",
    "PROFILES",
    "PhaseEstimate",
    "PhaseEstimator",
    "ReferenceConfig",
    "ReferenceTrajectory",
    "Walk",
    "build_reference",
    "leader_motion",
    "load_gait_cycle",
    "make_estimator",
    "make_walk",
    "read_leader_csv",
]
