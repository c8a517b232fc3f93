"""Named evaluation conditions (wearer, stride, wearer scenario): the benchmark suite's registry.

A :class:`Condition` is a frozen description of where controllers are compared; :func:`condition`
looks one up by name and :meth:`Condition.env_config` builds its evaluation env. The default
condition draws randomised subjects (the evaluation seeds' :class:`SubjectDistribution`); a
corner fixes the wearer's body mass and height (Winter's table, no segment scatter), so one
episode per corner is one wearer. :meth:`Condition.key` hashes everything a result depends on,
for caches on disk. The safe-adaptation suite (issue 16) extends the registry with
:func:`register_condition`.

    DEFAULT            the default scenario: 55-95 kg, 1.55-1.90 m, stride 1.1 s
    45kg_1.50m ...     the wearer corners 45 / 120 kg x 1.50 / 1.95 m (stride 1.1 s)
    stride_1.0s/1.3s   the default wearers at a 1.0 s and a 1.3 s stride

The benchmark suite's further conditions (:data:`SUITE_CONDITIONS`; ``python -m
tools.bench_suite``, ``docs/suite.md``) vary the wearer scenario, the gait shape and the walk; they
use the fields after ``description`` (``reference``, ``scenario``, ``delay``, ``duration``,
``source``), whose defaults keep every condition above and its key as it was.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

from controllers.evaluation import evaluation_config
from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION
from exo_pin.exceptions import ParameterError
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.scenarios import DEFAULT_SCENARIO, get_scenario
from exo_pin.sim.wearer import HumanConfig

#: Version of the conditions' meaning; part of every key (bump it when a definition changes).
SUITE_VERSION = 1
#: Derived gait shapes by name (``Condition.reference = "derived:<name>"``): committed CSV cycles
#: written by :func:`controllers.suite_run.derived_slow_cycle` (``docs/suite.md``).
DERIVED_GAITS: dict[str, Path] = {
    "slow_stance": Path(__file__).resolve().parents[1]
    / "exo_pin"
    / "data"
    / "gait"
    / "derived_slow_stance_cycle.csv",
    "crouch": Path(__file__).resolve().parents[1]
    / "exo_pin"
    / "data"
    / "gait"
    / "synthetic_crouch_cycle.csv",
}


@dataclass(frozen=True)
class Condition:
    """One evaluation condition.

    Attributes:
        name: Registry name.
        body_mass: Wearer's body mass [kg]; ``None``: drawn from the default distribution.
        height: Wearer's height [m]; ``None``: drawn from the default distribution.
        cycle_duration: Stride (gait cycle) duration [s].
        residual_fraction: Wearer's residual voluntary torque, as a fraction of the inverse
            dynamics (the default scenario's 0.3).
        description: One line for reports.
        reference: The leader's motion: ``"gait"`` (bundled cycle), ``"eq8"`` (the paper's eq. 8,
            feasibility ``"fit"``), ``"walk:<profile>"`` (:mod:`exo_pin.gait.walks`) or
            ``"derived:<name>"`` (:data:`DERIVED_GAITS`; the CSV's own cycle length).
        scenario: Wearer scenario (:mod:`exo_pin.sim.scenarios`); one other than ``"oracle"``
            sets the wearer whole, so ``residual_fraction`` must stay at its default there.
        delay: The reference's delay: ``"fixed"`` (half a cycle) or ``"phase"``.
        duration: Episode duration [s]; ``None``: the caller's (``env_config``'s argument).
        source: Where the condition's values come from (citation), for reports.
    """

    name: str
    body_mass: float | None = None
    height: float | None = None
    cycle_duration: float = CYCLE_DURATION
    residual_fraction: float = 0.3
    description: str = ""
    reference: str = "gait"
    scenario: str = DEFAULT_SCENARIO
    delay: str = "fixed"
    duration: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if (self.body_mass is None) != (self.height is None):
            raise ParameterError(
                f"condition {self.name!r}: body_mass={self.body_mass!r} and "
                f"height={self.height!r} must both be set or both be None"
            )
        if not (math.isfinite(self.cycle_duration) and self.cycle_duration > 0.0):
            raise ParameterError(
                f"condition {self.name!r}: cycle_duration={self.cycle_duration!r} s must be > 0"
            )
        if not 0.0 <= self.residual_fraction <= 1.0:
            raise ParameterError(
                f"condition {self.name!r}: residual_fraction={self.residual_fraction!r} "
                "must be in [0, 1]"
            )
        get_scenario(self.scenario)  # an unknown name lists the known ones
        if self.scenario != DEFAULT_SCENARIO and self.residual_fraction != 0.3:
            raise ParameterError(
                f"condition {self.name!r}: scenario {self.scenario!r} sets the wearer; "
                f"residual_fraction={self.residual_fraction!r} must stay at its default 0.3"
            )
        if self.delay not in ("fixed", "phase"):
            raise ParameterError(
                f"condition {self.name!r}: delay={self.delay!r}; expected 'fixed' or 'phase'"
            )
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ParameterError(
                f"condition {self.name!r}: duration={self.duration!r} s must be > 0 or None"
            )
        name = self.reference.removeprefix("derived:")
        if self.reference.startswith("derived:") and name not in DERIVED_GAITS:
            raise ParameterError(
                f"condition {self.name!r}: unknown derived gait {self.reference!r}; expected "
                f"one of {[f'derived:{k}' for k in DERIVED_GAITS]}"
            )

    @property
    def source_path(self) -> str:
        """The reference source the env reads (a derived gait's CSV path, else ``reference``)."""
        if self.reference.startswith("derived:"):
            return str(DERIVED_GAITS[self.reference.removeprefix("derived:")])
        return self.reference

    @property
    def subjects(self) -> SubjectDistribution:
        """The subjects drawn: the default distribution, or one fixed wearer (no scatter)."""
        if self.body_mass is None or self.height is None:
            return SubjectDistribution()
        return SubjectDistribution(
            body_mass=(self.body_mass, self.body_mass),
            height=(self.height, self.height),
            scatter=0.0,
        )

    def env_config(self, episode_duration: float = EPISODE_DURATION) -> EnvConfig:
        """The evaluation env of this condition (default scenario otherwise; bundled gait).

        ``episode_duration`` [s] applies unless the condition fixes its own :attr:`duration`.
        """
        duration = episode_duration if self.duration is None else self.duration
        human = None
        if self.scenario == DEFAULT_SCENARIO:
            human = replace(
                HumanConfig.default_scenario(), residual_fraction=self.residual_fraction
            )
        return evaluation_config(
            self.source_path,
            episode_duration=duration,
            cycle_duration=self.cycle_duration,
            human=human,
            subjects=self.subjects,
            delay=self.delay,
            wearer_scenario=self.scenario,
        )

    def key(self, *extra: object) -> str:
        """A hash of the condition's env and ``extra`` (e.g. controller, seeds) [20 hex digits]."""
        h = hashlib.sha256()
        h.update(repr((SUITE_VERSION, self.body_mass, self.height)).encode())
        h.update(repr((self.cycle_duration, self.residual_fraction, extra)).encode())
        later = (self.reference, self.scenario, self.delay, self.duration)
        if later != ("gait", DEFAULT_SCENARIO, "fixed", None):  # older keys stay as they were
            h.update(repr(later).encode())
        return h.hexdigest()[:20]


_REGISTRY: dict[str, Condition] = {}


def register_condition(cond: Condition) -> Condition:
    """Add ``cond`` to the registry; a name already taken is refused."""
    if cond.name in _REGISTRY:
        raise ParameterError(f"condition {cond.name!r} is already registered")
    _REGISTRY[cond.name] = cond
    return cond


def condition(name: str) -> Condition:
    """The registered condition ``name``; an unknown name lists the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ParameterError(
            f"unknown condition {name!r}; expected one of {sorted(_REGISTRY)}"
        ) from None


def condition_names() -> tuple[str, ...]:
    """Registered names, in registration order."""
    return tuple(_REGISTRY)


DEFAULT = register_condition(
    Condition("default", description="randomised wearers 55-95 kg, 1.55-1.90 m; 1.1 s stride")
)
for _mass in (45.0, 120.0):
    for _height in (1.50, 1.95):
        register_condition(
            Condition(
                f"{_mass:g}kg_{_height:.2f}m",
                body_mass=_mass,
                height=_height,
                description=f"wearer {_mass:g} kg, {_height:.2f} m; 1.1 s stride",
            )
        )
for _cycle in (1.0, 1.3):
    register_condition(
        Condition(
            f"stride_{_cycle:.1f}s",
            cycle_duration=_cycle,
            description=f"randomised wearers; {_cycle:.1f} s stride",
        )
    )

#: The default condition and the corners (wearers, strides) the floor is reported on.
CORNERS = tuple(n for n in condition_names() if n != "default")

# --- the benchmark suite's further conditions (issue 16, item 4; docs/suite.md) -----------------
_WINTER = "segment masses and lengths from body mass and height (Winter's table, no scatter)"
for _mass, _height in ((60.0, 1.60), (90.0, 1.85)):
    register_condition(
        Condition(
            f"{_mass:g}kg_{_height:.2f}m",
            body_mass=_mass,
            height=_height,
            description=f"wearer {_mass:g} kg, {_height:.2f} m (inside the training range); 1.1 s",
            source=_WINTER,
        )
    )
for _res in (0.0, 0.6):
    register_condition(
        Condition(
            f"residual_{_res:.1f}",
            residual_fraction=_res,
            description=f"randomised wearers; oracle wearer, residual voluntary torque {_res:.0%}",
            source="exo_pin.sim.wearer oracle (residual share of the desired inverse dynamics)",
        )
    )
for _scen in ("intent_mild", "intent_severe"):
    register_condition(
        Condition(
            _scen,
            scenario=_scen,
            description=f"randomised wearers; wearer scenario {_scen} (own intent, spasticity)",
            source="exo_pin.sim.scenarios (docs/wearer.md)",
        )
    )
register_condition(
    Condition(
        "walk_stop_and_go",
        reference="walk:stop_and_go",
        delay="phase",
        duration=10.0,
        description="randomised wearers; walk:stop_and_go (stop, stand, restart), phase delay, "
        "10 s",
        source="exo_pin.gait.walks (Grieve 1968 stride time, Lelas et al. 2003 range vs speed)",
    )
)
register_condition(
    Condition(
        "eq8",
        reference="eq8",
        cycle_duration=1.6,
        description="randomised wearers; the paper's eq. 8 cycle (feasibility 'fit'); 1.6 s "
        "(at 1.1-1.5 s its velocity is over the device limit)",
        source="the paper's eq. (8) (docs/reference.md)",
    )
)
register_condition(
    Condition(
        "slow_stance",
        reference="derived:slow_stance",
        cycle_duration=1.3,
        description="randomised wearers; derived slow-walk shape (stance 60 -> 65 %, "
        "range at 0.86 m/s); 1.3 s",
        source="derived, not measured: the bundled cycle time-warped (docs/suite.md)",
    )
)

register_condition(
    Condition(
        "crouch",
        reference="derived:crouch",
        cycle_duration=1.3,
        description="randomised wearers; synthetic crouch-like cycle (hip 17-64 deg, knee "
        "37-72 deg: gravity-dominated); 1.3 s",
        source="synthetic, not measured: two cosines spanning issue 17's crouch ranges "
        "(controllers.suite_run.derived_crouch_cycle)",
    )
)

register_condition(
    Condition(
        "cuffs_misaligned",
        scenario="cuffs_misaligned",
        description="randomised wearers as their own thigh and shank in spring-damper cuffs, the "
        "knee axis 2 cm anterior of the exo's; errors on the human joints",
        source="exo_pin.sim.scenarios, docs/cuffs.md (Schiele & van der Helm 2006: cm offsets)",
    )
)

for _cm in (1, 3):
    register_condition(
        Condition(
            f"cuffs_{_cm}cm",
            scenario=f"cuffs_{_cm}cm",
            description="randomised wearers as their own thigh and shank in spring-damper cuffs, "
            f"the knee axis {_cm} cm anterior of the exo's; errors on the human joints (training: "
            "cuffs_misaligned's 2 cm is held out between them)",
            source="exo_pin.sim.scenarios, docs/cuffs.md",
        )
    )

#: The suite's split (condition names): train on part of the wearer and gait space, report the
#: held-out wearers (outside the training masses and heights) and gait shapes separately.
SPLITS: dict[str, tuple[str, ...]] = {
    "train": (
        "default",
        "60kg_1.60m",
        "90kg_1.85m",
        "stride_1.0s",
        "stride_1.3s",
        "residual_0.0",
        "residual_0.6",
        "intent_mild",
        "intent_severe",
        "walk_stop_and_go",
    ),
    "heldout_wearers": ("45kg_1.50m", "45kg_1.95m", "120kg_1.50m", "120kg_1.95m"),
    "heldout_gaits": ("eq8", "slow_stance", "crouch"),
    "heldout_wearer_models": ("cuffs_misaligned",),
}
#: The condition sets a training run can draw its episodes from (``TaskConfig.conditions``):
#: the suite's training part (every shipped adapter's), that part plus the cuffed wearers at
#: 1 and 3 cm of misalignment, and those two alone. ``cuffs_misaligned`` (2 cm) is in none:
#: it stays held out between them.
TRAINING_SETS: dict[str, tuple[str, ...]] = {
    "train": SPLITS["train"],
    "train_cuffs": (*SPLITS["train"], "cuffs_1cm", "cuffs_3cm"),
    "cuffs": ("cuffs_1cm", "cuffs_3cm"),
}
#: The training part's wearer ranges (the default distribution's): body mass [kg], height [m].
TRAINING_BODY_MASS = SubjectDistribution().body_mass
TRAINING_HEIGHT = SubjectDistribution().height

__all__ = [
    "CORNERS",
    "Condition",
    "DEFAULT",
    "DERIVED_GAITS",
    "SPLITS",
    "TRAINING_SETS",
    "SUITE_VERSION",
    "TRAINING_BODY_MASS",
    "TRAINING_HEIGHT",
    "condition",
    "condition_names",
    "register_condition",
]
