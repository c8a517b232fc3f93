"""Gymnasium registration of ``ExoLeaderFollower-v0`` (done when :mod:`exo_pin` is imported)."""

from __future__ import annotations

import gymnasium as gym

from exo_pin.sim.config import EnvConfig

ENV_ID = "ExoLeaderFollower-v0"


def register() -> None:
    """Register ``ExoLeaderFollower-v0`` (and its vector entry point) with Gymnasium; idempotent."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="exo_pin.sim.env:ExoLeaderFollowerEnv",
        vector_entry_point="exo_pin.sim.vector_env:ExoLeaderFollowerVectorEnv",
        max_episode_steps=EnvConfig().max_episode_steps,
    )
