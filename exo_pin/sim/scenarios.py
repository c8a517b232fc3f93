"""Named wearer scenarios: who wears the exoskeleton (``exo evaluate --scenario NAME``).

Each scenario is a frozen :class:`WearerScenario` that sets the wearer fields of an
:class:`~exo_pin.sim.config.EnvConfig` (``human``, ``person``, and ``cuffs`` where the scenario
straps the person in cuffs) and leaves every other field (the
reference, subjects, disturbances, rewards) as the caller has it. ``"oracle"`` is today's default
wearer, so ``apply_scenario(config, "oracle")`` returns ``config`` unchanged when its wearer is
the default.

Adding a scenario: append a :class:`WearerScenario` to :data:`_BUILTIN` below (a unique
``snake_case`` name and a one-line description); a scenario that needs a new kind of wearer first
gets that wearer as an ``EnvConfig`` field with a default that keeps today's behaviour, then a
matching field here, set in :meth:`WearerScenario.apply` (as ``cuffs`` is).
Names are listed in ``docs/wearer.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

from exo_pin.exceptions import ParameterError
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.person import IntentConfig, PersonConfig, SpasticityConfig
from exo_pin.sim.wearer import HumanConfig

#: The scenario every env, evaluation and training run uses unless told otherwise.
DEFAULT_SCENARIO = "oracle"


@dataclass(frozen=True)
class WearerScenario:
    """One named wearer.

    Attributes:
        name: The scenario's name (``snake_case``).
        description: One line: who the wearer is.
        human: The oracle part of the wearer (residual fraction, passive springs).
        person: The person part (own intent, spasticity); ``None``: the oracle alone.
        cuffs: The cuffs the person is strapped in (``docs/cuffs.md``); ``None``: the scenario
            leaves the wearer's body as the configuration has it (rigid unless asked).
    """

    name: str
    description: str
    human: HumanConfig = field(default_factory=HumanConfig.default_scenario)
    person: PersonConfig | None = None
    cuffs: CuffConfig | None = None

    def apply(self, config: EnvConfig) -> EnvConfig:
        """``config`` with this scenario's wearer (every other field kept)."""
        cuffs = config.cuffs if self.cuffs is None else self.cuffs
        if (config.human, config.person, config.cuffs) == (self.human, self.person, cuffs):
            return config
        return replace(config, human=self.human, person=self.person, cuffs=cuffs)


def _person_human() -> HumanConfig:
    """The oracle's passive springs without its residual: the person supplies the effort."""
    return replace(HumanConfig.default_scenario(), residual_fraction=0.0)


_BUILTIN: tuple[WearerScenario, ...] = (
    WearerScenario(
        "oracle",
        "today's default: 30 % of the desired trajectory's inverse dynamics, in phase, plus "
        "passive springs",
    ),
    WearerScenario(
        "intent_mild",
        "own intent (60 ms lag, 80 % amplitude, stride variability, 120 ms voluntary loop) and "
        "mild spasticity (Ashworth 1+)",
        _person_human(),
        PersonConfig(IntentConfig(), SpasticityConfig.from_ashworth("1+")),
    ),
    WearerScenario(
        "intent_severe",
        "own intent, later and weaker (100 ms lag, 60 % amplitude), and severe spasticity "
        "(Ashworth 3)",
        _person_human(),
        PersonConfig(
            IntentConfig(phase_lag=0.1, amplitude=0.6, lag_variability=0.03),
            SpasticityConfig.from_ashworth("3"),
        ),
    ),
    WearerScenario(
        "cuffs_misaligned",
        "today's default wearer as their own thigh and shank in spring-damper cuffs, the human "
        "knee axis 2 cm anterior of the exoskeleton's",
        cuffs=CuffConfig(misalignment_m=(0.02, 0.0)),
    ),
    WearerScenario(
        "cuffs_1cm",
        "as cuffs_misaligned with the human knee axis 1 cm anterior of the exoskeleton's "
        "(a training wearer: cuffs_misaligned's 2 cm stays held out)",
        cuffs=CuffConfig(misalignment_m=(0.01, 0.0)),
    ),
    WearerScenario(
        "cuffs_3cm",
        "as cuffs_misaligned with the human knee axis 3 cm anterior of the exoskeleton's "
        "(a training wearer)",
        cuffs=CuffConfig(misalignment_m=(0.03, 0.0)),
    ),
)

#: Every scenario by name (read-only).
SCENARIOS: Mapping[str, WearerScenario] = MappingProxyType({s.name: s for s in _BUILTIN})


def scenario_names() -> tuple[str, ...]:
    """The valid scenario names, in definition order."""
    return tuple(SCENARIOS)


def get_scenario(name: str) -> WearerScenario:
    """The scenario called ``name``.

    Raises:
        ParameterError: an unknown name (the message lists the valid ones).
    """
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ParameterError(
            f"wearer scenario {name!r} is not known; expected one of {list(SCENARIOS)}"
        )
    return SCENARIOS[name]


def apply_scenario(config: EnvConfig, name: str) -> EnvConfig:
    """``config`` with scenario ``name``'s wearer (:meth:`WearerScenario.apply`)."""
    return get_scenario(name).apply(config)
