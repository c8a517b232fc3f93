"""Read a Rerun recording back: the time series of :mod:`exo_pin.record.rerun_log`, and the RMSE.

Uses ``rerun.chunk.RrdReader``: every chunk on :data:`~exo_pin.record.rerun_layout.TIMELINE` holding
the requested component is collected per entity and sorted by time. A missing, truncated or foreign
file raises :class:`~exo_pin.exceptions.CheckpointError`.

Example::

    series = read_time_series("eval.rrd")
    times_ns, angles = series["/controllers/pd/hip/angle"]   # columns: desired, actual [rad]
    recorded_rmse_deg("eval.rrd", "pd")                      # == rollout.rmse_deg()
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import CheckpointError
from exo_pin.record.rerun_layout import ROOT, SCALARS, TIMELINE


def read_time_series(
    path: str | Path, component: str = SCALARS
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read every entity's ``component`` on :data:`TIMELINE` back from a recording.

    Args:
        path: An ``.rrd`` file.
        component: Component column, e.g. ``"Scalars:scalars"`` or ``"Transform3D:translation"``.

    Returns:
        ``{entity_path: (times [ns] int64, values (N, k))}`` sorted by time; values are float64
        for numeric components and Python strings otherwise (e.g. ``"TextLog:text"``).

    Raises:
        CheckpointError: the file is missing, truncated or not a Rerun recording.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"recording {str(path)!r} does not exist")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chunks = RrdReader(path).stream().to_chunks()
    except (RuntimeError, ValueError, OSError) as exc:
        raise CheckpointError(f"recording {str(path)!r} is truncated or not an .rrd: {exc}") from (
            exc
        )
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in chunks:
        if chunk.is_static or TIMELINE not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times = batch.column(TIMELINE).cast("int64").to_numpy()
        column = batch.column(component)
        keep = ~np.asarray(column.is_null().to_numpy(zero_copy_only=False))
        flat = column.filter(keep)
        while pa.types.is_list(flat.type) or pa.types.is_fixed_size_list(flat.type):
            flat = flat.flatten()
        numeric = pa.types.is_floating(flat.type) or pa.types.is_integer(flat.type)
        values = np.asarray(
            flat.to_numpy(zero_copy_only=False), dtype=np.float64 if numeric else object
        )
        parts.setdefault(chunk.entity_path, []).append(
            (times[keep], values.reshape(int(keep.sum()), -1))
        )
    series = {}
    for entity, pieces in parts.items():
        times = np.concatenate([t for t, _ in pieces])
        values = np.concatenate([v for _, v in pieces])
        order = np.argsort(times, kind="stable")
        series[entity] = (times[order], values[order])
    return series


def recorded_rmse_deg(path: str | Path, controller: str | Sequence[str]) -> np.ndarray:
    """RMS tracking error per joint [deg], recomputed from a recording's desired/actual angles.

    Args:
        path: An ``.rrd`` file written by :func:`~exo_pin.record.rerun_log.record_rollouts`.
        controller: A name under ``/controllers``, or several (e.g. every episode of one
            controller): their samples are pooled, as the evaluation pools its episodes.
    """
    names = [controller] if isinstance(controller, str) else list(controller)
    series = read_time_series(path)
    rmse = []
    for joint in JOINTS:
        errors = []
        for name in names:
            key = f"{ROOT}/{name}/{joint}/angle"
            if key not in series:
                present = sorted({k.split("/")[2] for k in series if k.startswith(ROOT + "/")})
                raise CheckpointError(
                    f"recording {str(path)!r} has no {key!r}; controllers in it: {present}"
                )
            angles = series[key][1]
            errors.append(angles[:, 0] - angles[:, 1])
        rmse.append(np.degrees(np.sqrt(np.mean(np.concatenate(errors) ** 2))))
    return np.array(rmse)
