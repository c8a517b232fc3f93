"""What the TD3 and PPO configurations share: the training task and the JSON round trip.

Each trainer keeps every hyperparameter in its own frozen dataclass (``TD3Config``,
``PPOConfig``); both carry the same task fields (``reference``, ``cycle_duration``,
``body_mass``, ``height``, ``scatter``, ``reward``, ``reward_scale``, ``episode_duration``) and
take the methods below from :class:`TaskConfigMixin`.
"""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any, Self

from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.sim.config import EnvConfig, SubjectDistribution


class TaskConfigMixin:
    """``env_config()``, ``as_dict()`` and ``from_dict()`` for a trainer's config dataclass."""

    reference: str
    cycle_duration: float
    body_mass: tuple[float, float]
    height: tuple[float, float]
    scatter: float
    reward: str
    reward_scale: float
    episode_duration: float

    def env_config(self) -> EnvConfig:
        """The training environment: default scenario, randomised subjects, this reward."""
        return EnvConfig(
            reference=ReferenceConfig(source=self.reference, cycle_duration=self.cycle_duration),
            subjects=SubjectDistribution(self.body_mass, self.height, self.scatter),
            reward_mode=self.reward,
            reward_scale=self.reward_scale,
            episode_duration=self.episode_duration,
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of every field (tuples as lists)."""
        data = asdict(self)  # type: ignore[call-overload]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        """Inverse of :meth:`as_dict` (unknown keys are an error naming them)."""
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - names)
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} fields {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
