"""Learned PD adapters: networks, TCN, Beta policy, checkpoints, resume, TD3 and PPO training.

The trainers (``controllers.learning.td3``, ``controllers.learning.ppo``) import torchrl and are
not imported here; import them explicitly.
"""

from controllers.learning.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

__all__ = ["Checkpoint", "load_checkpoint", "save_checkpoint"]
