"""The one reward function of the leader-follower task, with named terms (single and vector env).

As Gymnasium's MuJoCo environments do, the reward is a sum of named terms, each reported in
``info`` (``reward_tracking``, ``reward_velocity_limit``, ``reward_range_of_motion``):

| term | value |
|---|---|
| tracking | ``w * (abs(e_hip) + abs(e_knee))`` with ``e = q_des - q`` [rad] after the step |
| velocity limit | ``velocity_penalty`` (-100) per joint whose velocity limit was hit in the step |
| range of motion | ``rom_penalty`` (-1000) when an angle left the range of motion |
| interaction | ``-interaction_weight * (abs(F_thigh) + abs(F_shank))`` [N] (cuffs; 0 by default) |

``q`` is the device's joints; with cuffs and ``EnvConfig.tracking_joints="person"``, the
person's own (the simulator's truth: the reward may know it, the observation does not).

The sparse cadence sets the tracking weight ``w``: ``-reward_scale`` every step (``"dense"``), or
``-reward_scale * sparse_period`` on the steps where a leader IMU sample is due and 0 on the
others (``"sparse"``: "10 actions with one reward"). The same function serves Python floats (the
single env) and NumPy arrays (the vector env), so a new term is one change here.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from exo_pin.sim.config import EnvConfig

Value = float | np.ndarray

#: The names of the terms as reported in ``info`` (``"reward_" + name``).
TERM_NAMES = ("tracking", "velocity_limit", "range_of_motion", "interaction")


class RewardTerms(NamedTuple):
    """The reward's named terms (floats, or arrays of one value per sub-environment)."""

    tracking: Value
    velocity_limit: Value
    range_of_motion: Value
    interaction: Value = 0.0

    @property
    def total(self) -> Value:
        """The reward: the sum of the terms."""
        return self.tracking + self.velocity_limit + self.range_of_motion + self.interaction

    def info(self) -> dict[str, Value]:
        """The terms under their ``info`` keys."""
        return {f"reward_{name}": value for name, value in zip(TERM_NAMES, self, strict=True)}


def tracking_weight(config: EnvConfig, sparse_due: bool | np.ndarray) -> Value:
    """The sparse cadence: the weight of the tracking error this step (see the module docstring).

    Args:
        config: The environment's configuration (``reward_mode``, ``reward_scale``,
            ``sparse_period``).
        sparse_due: Whether a leader IMU sample is due on arriving at this step (per sub-env).
    """
    if config.reward_mode == "dense":
        return -config.reward_scale
    weight = -config.reward_scale * config.sparse_period
    if isinstance(sparse_due, np.ndarray):
        return np.where(sparse_due, weight, 0.0)
    return weight if sparse_due else 0.0


def reward_terms(
    config: EnvConfig,
    abs_error: Value,
    sparse_due: bool | np.ndarray,
    velocity_clips: Value,
    rom_exit: bool | np.ndarray,
    cuff_force: Value = 0.0,
) -> RewardTerms:
    """The reward's terms after one control step.

    Args:
        config: The environment's configuration.
        abs_error: ``abs(e_hip) + abs(e_knee)`` after the step [rad].
        sparse_due: Whether a leader IMU sample is due on arriving at this step.
        velocity_clips: Number of joints whose velocity limit was hit in the step.
        rom_exit: Whether the range of motion was left in the step.
        cuff_force: ``abs(F_thigh) + abs(F_shank)``, the cuff forces after the step [N] (0 for
            the rigid wearer). Trading tracking against interaction force: raise
            ``EnvConfig.interaction_weight`` from 0 (``docs/cuffs.md``).
    """
    return RewardTerms(
        tracking=tracking_weight(config, sparse_due) * abs_error,
        velocity_limit=config.velocity_penalty * velocity_clips,
        range_of_motion=config.rom_penalty * rom_exit,
        interaction=-config.interaction_weight * cuff_force,
    )
