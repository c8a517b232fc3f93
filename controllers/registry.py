"""Controllers by specification: ``make_controller("td3:PATH")`` and the registry behind it.

``pd``, ``ct[:E]``, ``pdg[:E]``, ``ctw[:E]``, ``td3[:PATH]``, ``const:A[/B]``,
``transparent[:G]`` and ``guarded:SPEC`` (the oscillation guard of :mod:`controllers.guard`
around ``SPEC``) are built in; ``ppo``, ``floor``, ``mpc`` and ``exported`` (an ``exo export``
folder) register themselves when their module is first needed (:data:`PLUGINS`); anything else with
:func:`register_controller`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import Controller
from exo_pin.exceptions import ParameterError

if TYPE_CHECKING:
    from controllers.adapter import AdapterConfig

#: The shipped TD3 adapter.
SHIPPED_TD3 = Path(__file__).resolve().parent / "checkpoints" / "td3_sparse.pt"
#: The shipped safe adapters (``td3_safe[:sparse|dense]``, ``docs/safe_adaptation.md``).
SHIPPED_SAFE = {
    variant: Path(__file__).resolve().parent / "checkpoints" / f"td3_safe_{variant}.pt"
    for variant in ("sparse", "dense")
}
#: The shipped residual adapter (``td3_residual``: PD plus a bounded, filtered residual torque,
#: ``docs/safe_adaptation.md``).
SHIPPED_RESIDUAL = Path(__file__).resolve().parent / "checkpoints" / "td3_residual_sparse.pt"
#: The shipped model-aware residual adapter (``td3_ctw``: ``ctw``'s feed-forward and PD plus a
#: bounded, filtered residual torque decided from the observation and ``ctw``'s estimate of the
#: wearer, the whole command bent below the limit; ``task.base="ctw_est"``, issue 17,
#: ``docs/controllers.md``).
SHIPPED_RESIDUAL_CTW = (
    Path(__file__).resolve().parent / "checkpoints" / "td3_residual_ctw_est_sparse.pt"
)
#: The shipped adapter for cuffed wearers (``td3_cuffs``: the same residual over ``ctw_cuffs``'s
#: strap-leading command at a lead of 0.4 of the straps' stretch, trained on the training split
#: plus cuffs at 1 and 3 cm with the person's joints in the reward, seed 2 of three by its
#: validation; ``task.base="ctw_cuffs_est"``, ``task.strap_lead=0.4``, ``docs/cuffs.md``).
SHIPPED_RESIDUAL_CUFFS = (
    Path(__file__).resolve().parent / "checkpoints" / "td3_residual_ctw_cuffs_est_sparse.pt"
)


_FACTORIES: dict[str, Callable[[str | None], Controller]] = {}
#: Prefixes whose factory is registered by importing a module (imported on first use).
PLUGINS: dict[str, str] = {
    "ppo": "controllers.learning.ppo_policy",
    "ppo_safe": "controllers.learning.ppo_policy",
    "ppo_residual": "controllers.learning.ppo_policy",
    "floor": "controllers.optimal.floor",
    "mpc": "controllers.optimal.mpc",
    "exported": "controllers.runtime.exported",
}


def register_controller(prefix: str, factory: Callable[[str | None], Controller]) -> None:
    """Make ``make_controller("<prefix>")`` / ``("<prefix>:<arg>")`` call ``factory(arg)``.

    Args:
        prefix: Name before the optional ``:`` (letters, digits, ``_``), e.g. ``"ppo"``.
        factory: Called with the text after ``:`` (``None`` when absent); returns a controller.
    """
    if not prefix or not prefix.replace("_", "").isalnum():
        raise ParameterError(f"prefix={prefix!r} must be letters, digits or '_'")
    _FACTORIES[prefix] = factory


def registered_controllers() -> list[str]:
    """The registered prefixes (and those of :data:`PLUGINS`)."""
    return sorted(set(_FACTORIES) | set(PLUGINS))


def _pd(arg: str | None) -> Controller:
    from controllers.pd import PD

    if arg is not None:
        raise ParameterError(f"'pd' takes no argument; got 'pd:{arg}'")
    return PD()


#: Suffixes of a nominal model file in ``ct:PATH`` / ``pdg:PATH``.
MODEL_SUFFIXES = (".urdf", ".toml", ".yaml", ".yml")


def _nominal(prefix: str, arg: str | None) -> dict[str, Any]:
    """``ct`` / ``pdg`` keyword arguments from the text after ``:``: a model error or a file."""
    if arg is None:
        return {}
    try:
        return {"model_error": float(arg)}
    except ValueError:
        pass
    path = Path(arg)
    if path.suffix not in MODEL_SUFFIXES:
        raise ParameterError(
            f"'{prefix}:{arg}': expected {prefix}:<model error>, e.g. {prefix}:0.2 for a "
            f"20 %-wrong nominal model, or {prefix}:<model file> ({', '.join(MODEL_SUFFIXES)}), "
            "e.g. an identified URDF"
        )
    if not path.is_file():
        raise ParameterError(f"'{prefix}:{arg}': nominal model file {arg!r} does not exist")
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.episode import resolve_subject

    return {"nominal": resolve_subject(path, EnvConfig()), "name": f"{prefix}:{path.stem}"}


def _ct(arg: str | None) -> Controller:
    from controllers.computed_torque import ComputedTorque

    return ComputedTorque(**_nominal("ct", arg))


def _ctw(arg: str | None) -> Controller:
    from controllers.wearer_share import WearerShareCT

    return WearerShareCT(**_nominal("ctw", arg))


def _ctw_cuffs(arg: str | None) -> Controller:
    from controllers.wearer_share import STRAP_COMPLIANCE, WearerShareCT

    if arg is None:
        gain = STRAP_COMPLIANCE
    else:
        try:
            gain = float(arg)
        except ValueError:
            raise ParameterError(
                f"'ctw_cuffs:{arg}': expected ctw_cuffs:<gain in [0, 1]>, e.g. ctw_cuffs:0.15"
            ) from None
    return WearerShareCT(
        strap_compliance=gain, name="ctw_cuffs" if arg is None else f"ctw_cuffs:{arg}"
    )


def _pdg(arg: str | None) -> Controller:
    from controllers.gravity import PDGravity

    return PDGravity(**_nominal("pdg", arg))


def _td3(arg: str | None) -> Controller:
    return td3_adapter(None if arg is None else Path(arg))


def td3_adapter(
    path: Path | None = None,
    config: AdapterConfig | None = None,
    name: str | None = None,
    nominal: Any = None,
) -> Controller:
    """The TD3 adapter of checkpoint ``path`` (default the shipped one), with ``config``.

    The policy decides every ``hold_steps`` control steps, as it was trained (the checkpoint
    records it).

    Args:
        path: A scale-policy checkpoint; ``None``: :data:`SHIPPED_TD3` (named ``"td3"``).
        config: The adapter's safety options (:class:`controllers.adapter.AdapterConfig`).
        name: Label for reports; default ``"td3"`` or ``"td3:<checkpoint stem>"``.
        nominal: A fixed model of the wearer for a safe-task checkpoint
            (:class:`~controllers.adapter.PDAdapter`'s ``nominal``); ``None``: each episode's.
    """
    from controllers.adapter import AdapterConfig, PDAdapter, scale_policy_from_checkpoint

    policy, meta = scale_policy_from_checkpoint(SHIPPED_TD3 if path is None else path)
    cfg = meta["config"]
    safety = cfg.get("safety", "none")
    if safety != "none":
        safe = AdapterConfig.for_task(safety, cfg.get("base", "pd"), cfg.get("strap_lead"))
        if config is not None and config != safe:
            raise ParameterError(
                f"checkpoint {str(path)!r} was trained on the safe task (safety={safety!r}); "
                f"it runs with the options it was trained with only, {safe}"
            )
        config = safe
    return PDAdapter(
        policy,
        policy.bounds,
        tuple(cfg["kp"]),
        tuple(cfg["kd"]),
        name=name if name is not None else ("td3" if path is None else f"td3:{path.stem}"),
        hold_steps=meta["hold_steps"],
        config=config,
        nominal=nominal,
    )


def _shipped(name: str, path: Path, what: str) -> Callable[[str | None], Controller]:
    """The factory of a shipped checkpoint that takes no argument (``what``: its description
    for the error message)."""

    def factory(arg: str | None) -> Controller:
        if arg is not None:
            raise ParameterError(
                f"'{name}:{arg}': expected {name} ({what}); another checkpoint runs as td3:PATH"
            )
        return td3_adapter(path, name=name)

    return factory


_td3_residual = _shipped("td3_residual", SHIPPED_RESIDUAL, "the shipped residual adapter")
_td3_cuffs = _shipped("td3_cuffs", SHIPPED_RESIDUAL_CUFFS, "the shipped adapter for cuffed wearers")


def _td3_ctw(arg: str | None) -> Controller:
    """``td3_ctw`` (the episode's identified model) or ``td3_ctw:FILE`` (a fixed one)."""
    if arg is None:
        return td3_adapter(SHIPPED_RESIDUAL_CTW, name="td3_ctw")
    path = Path(arg)
    if path.suffix not in MODEL_SUFFIXES:
        raise ParameterError(
            f"'td3_ctw:{arg}': expected td3_ctw (the shipped model-aware residual adapter) or "
            f"td3_ctw:<model file> ({', '.join(MODEL_SUFFIXES)}), e.g. an identified URDF; "
            "another checkpoint runs as td3:PATH"
        )
    nominal = _nominal("td3_ctw", arg)
    return td3_adapter(SHIPPED_RESIDUAL_CTW, name=nominal["name"], nominal=nominal["nominal"])


def _td3_safe(arg: str | None) -> Controller:
    variant = arg or "sparse"
    if variant not in SHIPPED_SAFE:
        raise ParameterError(
            f"'td3_safe:{arg}': expected td3_safe, td3_safe:sparse or td3_safe:dense (the "
            "shipped safe adapters); another safe checkpoint runs as td3:PATH"
        )
    name = "td3_safe" if arg is None else f"td3_safe:{variant}"
    return td3_adapter(SHIPPED_SAFE[variant], name=name)


def _transparent(arg: str | None) -> Controller:
    from controllers.transparent import Transparent

    if arg is None:
        return Transparent()
    try:
        gain = float(arg)
    except ValueError:
        raise ParameterError(
            f"'transparent:{arg}': expected transparent:<cuff force gain>, e.g. transparent:2"
        ) from None
    return Transparent(force_gain=gain, name=f"transparent:{gain:g}")


def _constant(arg: str | None) -> Controller:
    from controllers.adapter import PDAdapter

    try:
        values = [float(x) for x in (arg or "").split("/")]
        scale = np.array(values * 2 if len(values) == 1 else values, dtype=np.float64)
    except ValueError:
        scale = np.zeros(0)
    if scale.shape != (2,):
        raise ParameterError(
            f"'const:{arg}': expected const:<a> or const:<a_hip>/<a_knee>, e.g. const:2/1.5"
        )
    label = "/".join(f"{v:g}" for v in scale)
    lo, hi = min(-0.1, float(scale.min())), max(2.0, float(scale.max()))
    return PDAdapter(lambda obs: scale, (lo, hi), name=f"const:{label}")


def _guarded(arg: str | None) -> Controller:
    from controllers.guard import GuardedController

    if not arg:
        raise ParameterError(
            "'guarded' needs the controller it guards: guarded:<spec>, e.g. guarded:td3"
        )
    return GuardedController(make_controller(arg))


for _prefix, _factory in (
    ("pd", _pd),
    ("ct", _ct),
    ("pdg", _pdg),
    ("ctw", _ctw),
    ("ctw_cuffs", _ctw_cuffs),
    ("td3", _td3),
    ("td3_safe", _td3_safe),
    ("td3_residual", _td3_residual),
    ("td3_ctw", _td3_ctw),
    ("td3_cuffs", _td3_cuffs),
    ("const", _constant),
    ("transparent", _transparent),
    ("guarded", _guarded),
):
    register_controller(_prefix, _factory)


def make_controller(spec: str) -> Controller:
    """Build a controller from its specification.

    ``pd`` (eq. 7), ``ct`` (computed torque, true model), ``ct:E`` (nominal masses and inertias
    ``1 + E`` times the true ones), ``ct:FILE`` (a fixed nominal model: a URDF, e.g. an
    identified one, or a parameters file), ``pdg`` / ``pdg:E`` / ``pdg:FILE`` (PD plus the
    nominal model's gravity torque, :mod:`controllers.gravity`), ``ctw`` / ``ctw:E`` /
    ``ctw:FILE`` (computed torque that leaves the wearer the share of the feed-forward it
    estimates they give, :mod:`controllers.wearer_share`), ``td3`` (the shipped adapter),
    ``td3:PATH`` (a checkpoint; one trained on the safe task runs with
    :meth:`~controllers.adapter.AdapterConfig.safe`), ``td3_safe`` / ``td3_safe:dense`` (the
    shipped safe adapters, trained on the benchmark suite's training split with the certified
    bound and smoothness in the loop), ``td3_residual`` (the shipped residual adapter: PD plus a
    bounded, low-passed residual torque), ``td3_ctw`` / ``td3_ctw:FILE`` (the shipped model-aware
    residual adapter: the same residual over ``ctw``'s feed-forward, its model the episode's
    identified one or a fixed file), ``td3_cuffs`` (the shipped adapter for cuffed wearers:
    the same over ``ctw_cuffs``'s strap-leading command), ``ppo_safe`` / ``ppo_residual``
    (PPO's), ``const:A`` or ``const:A_HIP/A_KNEE`` (PD with a constant scale),
    ``guarded:SPEC`` (``SPEC`` with the oscillation guard,
    :class:`controllers.guard.GuardedController`), and any prefix added with
    :func:`register_controller` (e.g. ``ppo``).

    Raises:
        ParameterError: unknown prefix or bad argument.
        CheckpointError: a checkpoint that is missing or does not match.
    """
    text = spec.strip()
    prefix, sep, arg = text.partition(":")
    if prefix not in _FACTORIES and prefix in PLUGINS:
        import importlib

        importlib.import_module(PLUGINS[prefix])  # registers the prefix
    if prefix not in _FACTORIES:
        raise ParameterError(
            f"unknown controller {spec!r}; expected one of {registered_controllers()} "
            "(with ':ARG' where it takes one)"
        )
    return _FACTORIES[prefix](arg if sep else None)
