"""Checkpoints: weights only (a plain tensor state dict) plus a JSON sidecar.

``save_checkpoint("x.pt", ...)`` writes

* ``x.pt``: ``torch.save`` of ``{name: tensor}`` only (no modules, no pickled objects), read back
  with ``torch.load(..., weights_only=True)``, which refuses arbitrary pickles;
* ``x.json``: ``{"format", "version", "sha256", "tensors": {name: {"shape", "dtype"}},
  "observation_layout", "config": ..., "metrics": ...}``, the training configuration and
  metrics, human-readable; ``observation_layout`` is the policy's observation
  (:meth:`exo_pin.conventions.ObservationLayout.as_dict`: version, preview size, component names
  and sizes).

:func:`load_checkpoint` checks the file exists, is complete (its SHA-256 matches the sidecar's),
and matches what the caller expects: tensor names and shapes, the action bounds and the
observation layout. Every failure is a :class:`~exo_pin.exceptions.CheckpointError` naming the
file, the tensor, bound or layout, and the value found against the value expected.

A sidecar written before layouts were recorded (the shipped ``td3_sparse`` and ``ppo``
adapters) has no ``observation_layout``: it means the version-1 layout
(:func:`version_one_layout`) of the policy's preview size, which the tensor shapes confirm.
"""

from __future__ import annotations

import json
import math
import pickle
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from exo_pin.conventions import N_JOINTS, ObservationLayout
from exo_pin.exceptions import CheckpointError
from exo_pin.io import atomic_path, atomic_write_text, read_versioned_json, sha256_file

#: Identifies the sidecar format.
FORMAT = "exo-pin-checkpoint"
VERSION = 1


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes:
        path: The weights file.
        state_dict: Tensors by name.
        config: The training configuration recorded with it.
        metrics: The metrics recorded with it.
        layout: The observation layout recorded with it (``None`` for an older sidecar).
    """

    path: Path
    state_dict: dict[str, torch.Tensor]
    config: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    layout: dict[str, Any] | None = None


def version_one_layout(preview_points: int) -> dict[str, Any]:
    """The observation of version 1 as ``ObservationLayout.as_dict`` records it.

    Written out, not derived from :class:`~exo_pin.conventions.ObservationLayout`: it is what a
    sidecar without ``observation_layout`` meant when it was written, whatever the layout
    becomes later.
    """
    joints, preview = N_JOINTS, N_JOINTS * preview_points
    sizes = {"q": joints, "v": joints, "a": joints, "q_des": preview, "v_des": preview}
    return {
        "version": 1,
        "preview_points": preview_points,
        "components": [{"name": name, "size": size} for name, size in sizes.items()],
    }


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar of a weights file (``x.pt`` -> ``x.json``)."""
    return Path(path).with_suffix(".json")


def _json_default(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, torch.Tensor):
        return value.tolist()
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def save_checkpoint(
    path: str | Path,
    state_dict: Mapping[str, torch.Tensor],
    config: Mapping[str, Any],
    metrics: Mapping[str, Any],
    *,
    layout: ObservationLayout | None = None,
) -> Path:
    """Write weights and their JSON sidecar (both atomically: temporary file, then rename).

    Args:
        path: The weights file (``.pt``); the sidecar goes beside it with ``.json``.
        state_dict: Tensors by name (e.g. ``module.state_dict()``); copied to CPU, detached.
        config: Training configuration (JSON-serialisable; paths and arrays are converted).
        metrics: Metrics (JSON-serialisable).
        layout: The observation the policy reads (recorded; ``None`` for weights that are not
            a policy).

    Returns:
        The weights path.

    Raises:
        CheckpointError: a value is not a tensor, the directory does not exist, or config /
            metrics are not JSON-serialisable.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise CheckpointError(
            f"cannot write {str(path)!r}: directory {str(path.parent)!r} does not exist"
        )
    tensors: dict[str, torch.Tensor] = {}
    for name, value in state_dict.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(
                f"state_dict[{name!r}] is a {type(value).__name__}; only tensors are stored"
            )
        tensors[str(name)] = value.detach().to("cpu").clone()
    try:
        meta_text = json.dumps(
            {"config": dict(config), "metrics": dict(metrics)},
            default=_json_default,
            allow_nan=True,
        )
    except TypeError as exc:
        raise CheckpointError(f"config/metrics for {str(path)!r} are not JSON: {exc}") from exc
    # unique temporary files, fsync, rename (exo_pin.io): the sidecar is renamed first, then the
    # weights; a kill between the two leaves a pair whose sha256 disagrees, refused on load
    with atomic_path(path) as tmp:
        # through a file object: torch.save names the archive's records after a path it is
        # given (here a random temporary name), so the same tensors would hash differently
        with tmp.open("wb") as handle:
            torch.save(tensors, handle)
        sidecar = {
            "format": FORMAT,
            "version": VERSION,
            "sha256": sha256_file(tmp),
            "tensors": {
                k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in tensors.items()
            },
            **({} if layout is None else {"observation_layout": layout.as_dict()}),
            **json.loads(meta_text),
        }
        text = json.dumps(sidecar, indent=2, default=_json_default) + "\n"
        atomic_write_text(sidecar_path(path), text)
    return path


def _read_sidecar(path: Path) -> dict[str, Any]:
    side = sidecar_path(path)
    if not side.is_file():
        raise CheckpointError(
            f"checkpoint {str(path)!r} has no JSON sidecar {str(side)!r} (configuration, "
            "metrics and checksum); write checkpoints with save_checkpoint"
        )
    what = f"sidecar {str(side)!r}"
    return read_versioned_json(side, FORMAT, VERSION, what, "file", "is truncated or not JSON")


def _check_bounds(
    path: Path,
    state_dict: Mapping[str, torch.Tensor],
    config: Mapping[str, Any],
    bounds: Sequence[float],
) -> None:
    want = (float(bounds[0]), float(bounds[1]))
    got = config.get("bounds")
    if got is None:
        raise CheckpointError(f"checkpoint {str(path)!r} records no 'bounds'; expected {want}")
    got_pair = (float(got[0]), float(got[1]))
    if any(
        not math.isclose(g, w, rel_tol=0.0, abs_tol=1e-6)
        for g, w in zip(got_pair, want, strict=True)
    ):
        raise CheckpointError(
            f"checkpoint {str(path)!r} was trained with scale bounds {list(got_pair)}; "
            f"expected {list(want)}"
        )
    for key, index in (("low", 0), ("high", 1)):
        for name, tensor in state_dict.items():
            if name == key or name.endswith("." + key):
                values = tensor.flatten().tolist()
                if any(abs(v - want[index]) > 1e-6 for v in values):
                    raise CheckpointError(
                        f"checkpoint {str(path)!r}: tensor {name!r} = {values} disagrees with the "
                        f"expected bound {key}={want[index]}"
                    )


def load_checkpoint(
    path: str | Path,
    expected: Mapping[str, torch.Tensor | Sequence[int]] | None = None,
    *,
    bounds: Sequence[float] | None = None,
    layout: ObservationLayout | None = None,
) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`, with the safe loader.

    Args:
        path: The weights file.
        expected: Tensor names and shapes the caller needs (a ``state_dict`` of the module to
            load into, or ``{name: shape}``); ``None`` skips the check.
        bounds: The scale bounds ``(low, high)`` the caller needs; checked against the
            configuration's ``"bounds"`` and against ``low`` / ``high`` tensors if present.
        layout: The observation the caller's environment gives; ``None``: the layout of the
            preview size the checkpoint's policy records (``config["policy"]
            ["preview_points"]``), if it records one. Checked against the sidecar's
            ``observation_layout`` (:func:`version_one_layout` when it has none).

    Raises:
        CheckpointError: the file or its sidecar is missing, truncated, altered (checksum), not a
            plain tensor dict, or its tensors, bounds or observation layout differ from
            ``expected`` / ``bounds`` / ``layout`` (the message names both layouts).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    meta = _read_sidecar(path)
    digest = sha256_file(path)
    if digest != meta.get("sha256"):
        raise CheckpointError(
            f"checkpoint {str(path)!r} is truncated or altered: SHA-256 {digest[:16]}... differs "
            f"from the sidecar's {str(meta.get('sha256'))[:16]}..."
        )
    try:
        loaded = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, ValueError, OSError) as exc:
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read safely: {exc}") from exc
    if not isinstance(loaded, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in loaded.items()
    ):
        raise CheckpointError(f"checkpoint {str(path)!r} is not a plain {{name: tensor}} dict")
    if expected is not None:
        want = {
            k: tuple(v.shape) if isinstance(v, torch.Tensor) else tuple(int(x) for x in v)
            for k, v in expected.items()
        }
        missing = sorted(set(want) - set(loaded))
        extra = sorted(set(loaded) - set(want))
        if missing or extra:
            raise CheckpointError(
                f"checkpoint {str(path)!r} does not match the network: missing tensors {missing}, "
                f"unexpected tensors {extra}"
            )
        for name, shape in want.items():
            got = tuple(loaded[name].shape)
            if got != shape:
                raise CheckpointError(
                    f"checkpoint {str(path)!r}: tensor {name!r} has shape {list(got)}; expected "
                    f"{list(shape)}"
                )
    config = dict(meta.get("config", {}))
    if bounds is not None:
        _check_bounds(path, loaded, config, bounds)
    recorded = meta.get("observation_layout")
    _check_layout(path, config, recorded, layout)
    return Checkpoint(path, loaded, config, dict(meta.get("metrics", {})), recorded)


def _check_layout(
    path: Path,
    config: Mapping[str, Any],
    recorded: dict[str, Any] | None,
    layout: ObservationLayout | None,
) -> None:
    policy = config.get("policy")
    preview = policy.get("preview_points") if isinstance(policy, dict) else None
    try:
        own = None if preview is None else ObservationLayout.of(int(preview))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint {str(path)!r}: bad policy preview_points {preview!r}: {exc}"
        ) from exc
    expected = layout or own
    if expected is None:
        return  # not a policy, and the caller needs no layout: nothing reads an observation
    if recorded is None:  # written before layouts were recorded
        recorded = version_one_layout((own or expected).preview_points)
    expected.check_matches(recorded, f"checkpoint {str(path)!r}")
