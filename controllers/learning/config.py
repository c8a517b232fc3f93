"""Training configurations grouped by concern, as torchrl's ``config.yaml`` groups them.

A trainer's configuration (``TD3Config``, ``PPOConfig``) is a frozen dataclass of run-level
fields (``seed``, ``threads``, ``checkpoint_every``) and frozen groups: ``task`` (the adapter task,
:class:`TaskConfig`, shared), ``collector``, ``optim``, ``network`` (the algorithm's own) and
``evaluation`` (:class:`EvaluationConfig`, shared). Every field name is unique across the groups,
so a field is named either by its path (``optim.gamma``, the documented name) or by its leaf
(``gamma``, the name of the flat configurations before the grouping). Both work in the
constructor, :meth:`TrainingConfig.from_dict` and ``exo train --set``; reading ``config.gamma``
is a read-only alias of ``config.optim.gamma``.

``as_dict()`` is the JSON record checkpoint sidecars and resume states keep: every field by its
bare name, flat as before the grouping (old and new sidecars read alike); ``from_dict()`` reads
it back into the groups, and also reads a nested ``{"optim": {...}, ...}`` form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, Field, asdict, dataclass, fields, is_dataclass, replace
from functools import cache
from typing import TYPE_CHECKING, Any, Self

from controllers.wearer_share import STRAP_COMPLIANCE, check_strap_gain
from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION, PAPER_KD, PAPER_KP
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.gait.trajectory import DELAY_MODES
from exo_pin.sim.config import TRACKING_JOINTS, EnvConfig, SubjectDistribution
from exo_pin.sim.scenarios import DEFAULT_SCENARIO, apply_scenario, get_scenario

__all__ = [
    "BASES",
    "CONDITION_SETS",
    "OMITTED_AT_DEFAULT",
    "RESIDUAL_FIELDS",
    "SAFETY_MODES",
    "SAFE_TASK_FIELDS",
    "EvaluationConfig",
    "TaskConfig",
    "TrainingConfig",
    "check_ints",
    "check_nonnegative",
]

#: Fields added after the shipped adapters were trained -> the value every older record means.
#: ``as_dict()`` leaves such a field out while it holds that value (the record of a run that does
#: not use it stays byte-identical); reading a record, a missing one is that value.
OMITTED_AT_DEFAULT: dict[str, Any] = {
    "delay": "fixed",
    "scenario": DEFAULT_SCENARIO,
    "safety": "none",
    "smoothness_weight": 0.0,
    "conditions": "",
    "base": "pd",
    "tracking_joints": "device",
    "interaction_weight": 0.0,
    "strap_lead": STRAP_COMPLIANCE,
    "cuff_force_budget": 0.0,
}


#: The safe task's fields, the same for every trainer (``exo train td3 --safe``, ``exo train ppo
#: --safe``; :mod:`controllers.learning.safe_task`): the scale in ``[0.3, 2]`` clipped to the
#: episode wearer's certified bound and low-passed, the smoothness penalty, the suite's training
#: split. Each trainer's preset adds its own noises, rates and validation.
SAFE_TASK_FIELDS: dict[str, object] = {
    "task.safety": "bound",
    "task.bounds": (0.3, 2.0),
    "task.conditions": "train",
    "task.smoothness_weight": 1.0,
}
#: What ``--residual`` changes in the safe task: the action a residual torque in ``[-0.3, 0.3]``
#: of the torque limit over PD (:attr:`controllers.adapter.AdapterConfig.residual`); TD3's preset
#: widens it to ``[-0.45, 0.45]`` (:data:`controllers.learning.td3_config.RESIDUAL_TASK`).
RESIDUAL_FIELDS: dict[str, object] = {"task.safety": "residual", "task.bounds": (-0.3, 0.3)}

#: ``task.safety`` values: ``"none"`` (the paper's task), ``"bound"``, ``"fraction"`` or
#: ``"residual"`` (the safe task, :mod:`controllers.learning.safe_task`).
SAFETY_MODES = ("none", "bound", "fraction", "residual")
#: ``task.conditions`` values: ``""`` (the task's own env) or a split of the benchmark suite.
CONDITION_SETS = ("", "train", "train_cuffs", "cuffs")
#: ``task.base`` values: the torque the scale multiplies (``"pdg"`` adds the model's gravity,
#: ``"ct"`` the model's whole feed-forward on the desired trajectory, as computed torque's,
#: ``"ctw"`` that less the wearer's share estimated online, as ``ctw``'s; ``"ctw_cuffs_est"``
#: ``ctw_cuffs``'s with a cuffed wearer, ``ctw``'s without).
BASES = ("pd", "pdg", "ct", "ctw", "ctw_est", "ctw_cuffs_est")
#: How many values a base adds to the policy's observation: ``"ctw_est"`` is ``"ctw"`` with its
#: estimator's state after the observation (:meth:`controllers.wearer_share.WearerShareCT.
#: estimator_inputs`: the wearer's estimated share and the fit's bias, per joint), and
#: ``"ctw_cuffs_est"`` the same base leading the straps.
BASE_INPUTS = {"ctw_est": 4, "ctw_cuffs_est": 4}
#: The bases over computed torque's feed-forward, those of them that estimate the wearer's
#: share of it, and those that also lead a cuffed wearer's straps
#: (:meth:`controllers.wearer_share.WearerShareCT.strap_lead`, by ``task.strap_lead``).
FEEDFORWARD_BASES = ("ct", "ctw", "ctw_est", "ctw_cuffs_est")
SHARE_BASES = ("ctw", "ctw_est", "ctw_cuffs_est")
STRAP_BASES = ("ctw_cuffs_est",)


def check_nonnegative(name: str, value: Any, unit: str) -> None:
    """Raise :class:`ParameterError` naming ``name`` unless ``value`` is a finite number >= 0
    (``unit``: what it counts, for the message)."""
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and value >= 0.0):
        raise ParameterError(f"{name}={value!r} must be a finite number >= 0 {unit}")


def check_ints(group: Any, names: tuple[str, ...]) -> None:
    """Raise :class:`ParameterError` naming the first of ``names`` that is not an int >= 1."""
    for name in names:
        value = getattr(group, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ParameterError(f"{name}={value!r} must be an integer >= 1")


@dataclass(frozen=True)
class TaskConfig:
    """The adapter task a policy is trained on (the environment and the adapter wrapped on it).

    Attributes:
        bounds: ``(low, high)`` of the PD scale (TD3: the paper's ``(-0.1, 2)``; PPO: ``(0, 2)``).
        reward: ``"sparse"`` (one reward per 10 actions, on the leader's IMU samples: the
            paper's best) or ``"dense"`` (every control step).
        episode_duration: Length of a training episode [s].
        reference: Leader reference source (``"gait"``, ``"eq8"``, ``"walk[:profile[:seed]]"``,
            a CSV path or a recording).
        delay: The reference's delay mode (:class:`~exo_pin.gait.reference.ReferenceConfig`):
            ``"fixed"`` (the paper's half nominal cycle, the shipped adapters') or ``"phase"``
            (half the leader's estimated current stride, for walks). Left out of the JSON record
            while ``"fixed"`` (:data:`OMITTED_AT_DEFAULT`), so records written before this field
            and the shipped adapters' records read, and compare, unchanged.
        cycle_duration: Gait cycle duration [s] (the phase mode's initial guess).
        body_mass: Range of the randomised subjects' body mass [kg].
        height: Range of the randomised subjects' height [m].
        scatter: Relative spread of each segment parameter around the anthropometric table.
        reward_scale: Reward per radian of tracking error (the env's ``reward_scale``).
        kp: PD proportional gains (hip, knee) [N m/rad] (eq. 7).
        kd: PD derivative gains (hip, knee) [N m s/rad].
        scenario: The wearer (:mod:`exo_pin.sim.scenarios`): ``"oracle"`` (the shipped
            adapters') or a person scenario (``"intent_mild"``, ``"intent_severe"``). Left out of
            the JSON record while ``"oracle"`` (:data:`OMITTED_AT_DEFAULT`).
        safety: ``"none"`` (the paper's task: the action is the scale itself), ``"bound"``
            (:mod:`controllers.learning.safe_task`: the action is the scale, clipped to the
            episode wearer's certified stability bound and low-passed, with the smoothness
            penalty; ``bounds`` must have ``low >= 0``) or ``"fraction"`` (the same, the action
            a fraction of the bound; ``bounds`` within ``[0, 1]``) or ``"residual"`` (PD at
            ``min(1, b)`` plus a residual torque, the action times the torque limit, low-passed;
            ``bounds`` within ``[-1, 1]``; :attr:`controllers.adapter.AdapterConfig.residual`).
        smoothness_weight: Reward per (N m)^2 of applied torque above 25 Hz, per control step
            (``safety="bound"`` only; :class:`~controllers.learning.safe_task.SafeAdapterWrapper`).
        conditions: ``""`` (this task's own env) or a condition set of
            ``controllers.suite.TRAINING_SETS``: each episode draws one of its conditions
            (``"train"``: the suite's training split, every shipped adapter's; ``"train_cuffs"``:
            it plus the cuffed wearers at 1 and 3 cm of misalignment; ``"cuffs"``: those two).
        base: ``"pd"`` (``tau = a tau_PD``), ``"pdg"`` (``tau = a tau_PD + G(q)``, the
            gravity of the wearer's identified model unscaled: the model-aware base of issue
            17) or ``"ct"`` (``tau = a tau_PD + tau_ff``, ``tau_ff`` computed torque's
            feed-forward on the desired trajectory, ``RNEA(q_d, v_d, a_d)`` plus the device's
            friction, from the same identified model, unscaled) or ``"ctw"`` (the same less the
            share of it the wearer is estimated to give, :mod:`controllers.wearer_share`) or
            ``"ctw_est"`` (``"ctw"`` whose policy also reads the share estimator's state,
            :data:`BASE_INPUTS`; TD3 only) or ``"ctw_cuffs_est"`` (``"ctw_est"`` that, with a
            cuffed wearer, also leads the straps as ``ctw_cuffs`` does, :data:`STRAP_BASES`);
            a model-aware base needs a safe task.
        tracking_joints: Whose joints the reward tracks (:attr:`EnvConfig.tracking_joints
            <exo_pin.sim.config.EnvConfig.tracking_joints>`): ``"device"`` (the shipped
            adapters' until 2026-12-21) or ``"person"`` (in cuffs, the person's own joints; the
            same joints elsewhere). Left out of the JSON record while ``"device"``.
        interaction_weight: The reward's cuff-force weight per newton
            (:attr:`EnvConfig.interaction_weight <exo_pin.sim.config.EnvConfig.
            interaction_weight>`: tracking traded against interaction force; nothing without
            cuffs). Left out of the JSON record while 0.
        strap_lead: With a base of :data:`STRAP_BASES`, the share of the straps' stretch the
            base leads a cuffed wearer by (:attr:`controllers.wearer_share.WearerShareCT.
            strap_compliance`), in ``(0, 1]``; ``ctw_cuffs``'s default
            (:data:`~controllers.wearer_share.STRAP_COMPLIANCE`, ``td3_cuffs``'s) is left out
            of the JSON record, and no other base takes another value.
    """

    bounds: tuple[float, float]
    reward: str = "sparse"
    episode_duration: float = EPISODE_DURATION
    reference: str = "gait"
    delay: str = "fixed"
    cycle_duration: float = CYCLE_DURATION
    body_mass: tuple[float, float] = (55.0, 95.0)
    height: tuple[float, float] = (1.55, 1.90)
    scatter: float = 0.1
    reward_scale: float = 10.0
    kp: tuple[float, float] = PAPER_KP
    kd: tuple[float, float] = PAPER_KD
    scenario: str = DEFAULT_SCENARIO
    safety: str = "none"
    smoothness_weight: float = 0.0
    conditions: str = ""
    base: str = "pd"
    tracking_joints: str = "device"
    interaction_weight: float = 0.0
    strap_lead: float = STRAP_COMPLIANCE

    def __post_init__(self) -> None:
        if self.tracking_joints not in TRACKING_JOINTS:
            raise ParameterError(
                f"tracking_joints={self.tracking_joints!r} must be one of {TRACKING_JOINTS}"
            )
        check_nonnegative("interaction_weight", self.interaction_weight, "[1/N of cuff force]")
        if self.safety not in SAFETY_MODES:
            raise ParameterError(f"safety={self.safety!r} must be one of {SAFETY_MODES}")
        if self.conditions not in CONDITION_SETS:
            raise ParameterError(f"conditions={self.conditions!r} must be one of {CONDITION_SETS}")
        weight = self.smoothness_weight
        if isinstance(weight, bool) or not isinstance(weight, int | float) or not weight >= 0.0:
            raise ParameterError(f"smoothness_weight={weight!r} must be a number >= 0")
        if self.safety == "none" and weight != 0.0:
            raise ParameterError(
                f"smoothness_weight={weight!r} needs safety='bound', 'fraction' or 'residual' "
                "(the penalty is part of the safe task)"
            )
        if self.safety == "fraction" and not 0.0 <= self.bounds[0] < self.bounds[1] <= 1.0:
            raise ParameterError(
                f"bounds={self.bounds!r}: with safety='fraction' the action is a fraction of "
                "the certified bound; expected 0 <= low < high <= 1"
            )
        if self.safety == "residual" and not -1.0 <= self.bounds[0] < self.bounds[1] <= 1.0:
            raise ParameterError(
                f"bounds={self.bounds!r}: with safety='residual' the action is a residual torque "
                "as a fraction of the torque limit; expected -1 <= low < high <= 1"
            )
        if self.safety == "bound" and not self.bounds[0] >= 0.0:
            raise ParameterError(
                f"bounds={self.bounds!r}: with safety='bound' the scale is clipped to the "
                "certified bound and must not be negative; expected 0 <= low < high"
            )
        if self.base not in BASES:
            raise ParameterError(f"base={self.base!r} must be one of {BASES}")
        check_strap_gain("strap_lead", self.strap_lead)
        if self.strap_lead == 0.0:
            raise ParameterError(
                "strap_lead=0 leads nothing: the base without the lead is 'ctw_est'; expected a "
                "share in (0, 1]"
            )
        if self.strap_lead != STRAP_COMPLIANCE and self.base not in STRAP_BASES:
            raise ParameterError(
                f"strap_lead={self.strap_lead!r} needs a base that leads the straps, one of "
                f"{STRAP_BASES} (base={self.base!r})"
            )
        if self.base != "pd" and self.safety == "none":
            raise ParameterError(
                f"base={self.base!r} needs safety='bound', 'fraction' or 'residual' (the "
                "model-aware base is trained on the safe task)"
            )
        if self.conditions and self.scenario != DEFAULT_SCENARIO:
            raise ParameterError(
                f"scenario={self.scenario!r} with conditions={self.conditions!r}: the "
                "conditions set each episode's wearer scenario"
            )
        get_scenario(self.scenario)  # an unknown name raises, listing the valid ones
        if self.reward not in ("dense", "sparse"):
            raise ParameterError(f"reward={self.reward!r} must be 'dense' or 'sparse'")
        if self.delay not in DELAY_MODES:
            raise ParameterError(f"delay={self.delay!r} must be one of {DELAY_MODES}")
        if not self.reward_scale > 0.0:
            raise ParameterError(f"reward_scale={self.reward_scale!r} must be > 0")
        lo, hi = self.bounds
        if not lo < hi:
            raise ParameterError(f"bounds={self.bounds!r} must satisfy low < high")

    def env_config(self) -> EnvConfig:
        """The training environment: this wearer scenario, randomised subjects, this reward."""
        config = EnvConfig(
            reference=ReferenceConfig(
                source=self.reference, cycle_duration=self.cycle_duration, delay=self.delay
            ),
            subjects=SubjectDistribution(self.body_mass, self.height, self.scatter),
            reward_mode=self.reward,
            reward_scale=self.reward_scale,
            episode_duration=self.episode_duration,
            tracking_joints=self.tracking_joints,
            interaction_weight=self.interaction_weight,
        )
        return apply_scenario(config, self.scenario)


@dataclass(frozen=True)
class EvaluationConfig:
    """When and how the deterministic policy is validated during a run.

    Attributes:
        eval_every: Validate every this many batches (TD3: episodes; PPO: iterations), and
            after the last one.
        eval_episodes: Validation episodes per validation (randomised, unseen subjects).
        cuff_force_budget: Keep as the best policy only a validation whose cuff force RMS (the
            two cuffs' summed over the cuffed validation episodes) is at most this many times
            PD's on the same episodes (issue 13's 1.1); 0: no force rule. Left out of the
            record at 0.
    """

    eval_every: int = 10
    eval_episodes: int = 4
    cuff_force_budget: float = 0.0

    def __post_init__(self) -> None:
        check_ints(self, ("eval_every", "eval_episodes"))
        check_nonnegative("cuff_force_budget", self.cuff_force_budget, "(times PD's; 0: off)")


def _tupled(value: Any) -> Any:
    """JSON lists back to the tuples the dataclasses hold."""
    return tuple(value) if isinstance(value, list) else value


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return list(value) if isinstance(value, tuple) else value


def _default(f: Field[Any]) -> Any:
    if f.default is not MISSING:
        return f.default
    factory = f.default_factory
    if not callable(factory):
        raise TypeError(f"configuration field {f.name!r} has no default")
    return factory()


@dataclass(frozen=True, init=False)
class TrainingConfig:
    """Base of a trainer's grouped configuration (module docstring).

    Construct it with any mix of group instances or mappings (``optim={...}``), paths
    (``**{"optim.gamma": 0.9}``) and leaf names (``gamma=0.9``); a path or leaf overrides its
    group's value. Unknown names raise :class:`ParameterError` naming them.

    Attributes:
        seed: Run seed: network initialisation, exploration, sampling and the training
            episodes' env seeds.
        threads: Torch intra-op threads (1 keeps runs bit-reproducible and the cost honest).
        checkpoint_every: Write the resume state every this many resumable points (TD3: batches;
            PPO: synchronised episodes).
        task: The adapter task.
        evaluation: The validation schedule.
    """

    seed: int = 0
    threads: int = 1
    checkpoint_every: int = 1
    task: TaskConfig = TaskConfig(bounds=(0.0, 2.0))
    evaluation: EvaluationConfig = EvaluationConfig()

    def __init__(self, **values: Any) -> None:
        cls = type(self)
        paths = cls.field_paths()
        unknown = sorted(k for k in values if k not in paths and k not in cls._top_names())
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} fields {unknown}")
        overrides: dict[str, dict[str, Any]] = {}
        for key, value in values.items():
            if key in paths and paths[key][0]:
                group, leaf = paths[key]
                if leaf in overrides.setdefault(group, {}):
                    raise ParameterError(f"{cls.__name__} field {group}.{leaf} is given twice")
                overrides[group][leaf] = _tupled(value)
        for f in fields(cls):
            default = _default(f)
            value = values.get(f.name, default)
            if is_dataclass(default):
                if isinstance(value, Mapping):
                    value = cls._group_from(f.name, default, value)
                value = replace(value, **overrides.get(f.name, {}))
            object.__setattr__(self, f.name, _tupled(value))
        self.__post_init__()

    def __post_init__(self) -> None:
        check_ints(self, ("threads", "checkpoint_every"))

    @classmethod
    def _group_from(cls, name: str, default: Any, data: Mapping[str, Any]) -> Any:
        known = {f.name for f in fields(default)}
        unknown = sorted(f"{name}.{k}" for k in data if k not in known)
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} fields {unknown}")
        return replace(default, **{k: _tupled(v) for k, v in data.items()})

    @classmethod
    def _top_names(cls) -> frozenset[str]:
        return frozenset(f.name for f in fields(cls))

    @classmethod
    @cache
    def field_paths(cls) -> dict[str, tuple[str, str]]:
        """Every settable name -> ``(group, leaf)`` (``group`` empty for a run-level field).

        Holds the paths (``"optim.gamma"``), the leaves (``"gamma"``) and the run-level names.
        """
        out: dict[str, tuple[str, str]] = {}
        for f in fields(cls):
            default = _default(f)
            if not is_dataclass(default):
                out[f.name] = ("", f.name)
                continue
            for leaf in fields(default):
                if leaf.name in out:
                    raise TypeError(f"{cls.__name__}: field name {leaf.name!r} is not unique")
                out[leaf.name] = out[f"{f.name}.{leaf.name}"] = (f.name, leaf.name)
        return out

    @classmethod
    def documented_names(cls) -> list[str]:
        """The names to document: run-level fields and ``group.leaf`` paths, in order."""
        return [k for k, (group, _) in cls.field_paths().items() if not group or "." in k]

    if not TYPE_CHECKING:

        def __getattr__(self, name: str) -> Any:
            path = type(self).field_paths().get(name)
            if path is None or not path[0]:
                raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
            return getattr(object.__getattribute__(self, path[0]), path[1])

    def env_config(self) -> EnvConfig:
        """The training environment (:meth:`TaskConfig.env_config`)."""
        return self.task.env_config()

    @property
    def frames_per_batch(self) -> int:
        """Transitions (frames) in one collector batch (each trainer defines it)."""
        raise NotImplementedError

    @property
    def total_batches(self) -> int:
        """Collector batches of the whole run (each trainer defines it)."""
        raise NotImplementedError

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of every field by its bare name (tuples as lists).

        The record checkpoints and resume states keep: flat, as before the grouping, so old and
        new sidecars read alike (``config["kp"]``); :meth:`from_dict` restores the groups.
        """
        out: dict[str, Any] = {}
        for name, value in asdict(self).items():
            out.update(_jsonable(value) if isinstance(value, dict) else {name: _jsonable(value)})
        for name, default in type(self).omitted_at_default().items():
            if out.get(name) == default:
                del out[name]
        return out

    @classmethod
    def omitted_at_default(cls) -> dict[str, Any]:
        """This configuration's fields of :data:`OMITTED_AT_DEFAULT` (a trainer may add its
        own) -> the value every older record means."""
        leaves = cls.field_paths()
        return {k: v for k, v in OMITTED_AT_DEFAULT.items() if k in leaves}

    @classmethod
    def flatten(cls, data: Mapping[str, Any]) -> dict[str, Any]:
        """Leaf name -> value of a recorded configuration, nested or flat; other keys dropped."""
        paths = cls.field_paths()
        out: dict[str, Any] = {}
        for key, value in data.items():  # the groups first: a record may repeat a leaf beside
            if key in cls._top_names() and isinstance(value, Mapping):
                out.update({k: v for k, v in value.items() if k in paths})
        for key, value in data.items():
            if key in paths and not isinstance(value, Mapping):
                out.setdefault(paths[key][1], value)
        return out

    def differing_fields(self, recorded: Mapping[str, Any]) -> list[str]:
        """Leaf names whose value in ``recorded`` (nested or flat) differs from this one.

        A field of :data:`OMITTED_AT_DEFAULT` missing on either side is its default value.
        """
        omitted = type(self).omitted_at_default()
        mine = {**omitted, **self.as_dict()}
        theirs = {**omitted, **type(self).flatten(recorded)}
        return sorted(k for k in mine if _jsonable(theirs.get(k)) != mine[k])

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        """Inverse of :meth:`as_dict`; also reads the flat form (unknown keys raise, named)."""
        return cls(**{k: _tupled(v) for k, v in data.items()})
