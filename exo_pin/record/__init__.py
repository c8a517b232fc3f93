"""Rollout files, Rerun recordings and the Meshcat viewer (Rerun and Meshcat load on first use)."""

from exo_pin.record.rollout import Rollout

__all__ = ["Rollout"]
