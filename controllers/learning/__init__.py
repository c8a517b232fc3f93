"""Learned PD adapters: networks, TCN, Beta policy, checkpoints, the run object, TD3 and PPO.

The trainers (``controllers.learning.td3``, ``controllers.learning.ppo``: ``make_*`` steps over
``controllers.learning.run.TrainingRun``, configured by ``controllers.learning.config``) import
torchrl and are not imported here; import them explicitly.
"""

from controllers.learning.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

__all__ = ["Checkpoint", "load_checkpoint", "save_checkpoint"]
