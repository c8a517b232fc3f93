"""Reading an untrusted rollout ``.npz``: bounded, lazy, and checked before it is believed.

An NPZ is a zip archive of ``.npy`` members. :func:`read_npz_members` opens only the members it is
asked for, one at a time: it checks the uncompressed size the zip header declares against a limit
and the ``.npy`` header (dtype, shape, no Python objects, the data the shape needs are present)
before it reads the data into one buffer of exactly that size. Members it is not asked for are
never decompressed (only their ``.npy`` header is read, to refuse pickled object arrays), so a
small file holding a huge ignored array costs nothing.

:func:`check_rollout_values` then refuses values no rollout can hold: NaN or infinite signals
(``scale`` is NaN by design when the controller has none), time that does not strictly increase,
magnitudes beyond the physical bounds of :data:`SIGNAL_BOUNDS`, and a stored subject that is not a
valid leg. Every error is a :class:`~exo_pin.exceptions.CheckpointError` naming the file, the array
and the problem.
"""

from __future__ import annotations

import io
import math
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from exo_pin.exceptions import CheckpointError

#: Largest ``meta`` JSON string accepted [bytes of the stored array].
MAX_META_BYTES = 2**20
#: Largest magnitude of each signal, ``|value| <= bound`` (unit): far beyond anything a leg, a
#: device or a simulation of them produces, so only a corrupt or forged file exceeds it.
SIGNAL_BOUNDS: dict[str, tuple[float, str]] = {
    "time": (1e7, "s"),  # 116 days
    "q_des": (2 * math.pi, "rad"),  # one turn: no hip or knee turns further
    "q": (2 * math.pi, "rad"),
    "v_des": (1e3, "rad/s"),  # device limits are ~8 rad/s
    "v": (1e3, "rad/s"),
    "a": (1e6, "rad/s^2"),
    "tau_cmd": (1e4, "N m"),  # the device gives ~34 N m, a knee ~300 N m
    "tau_applied": (1e4, "N m"),
    "tau_human": (1e4, "N m"),
    "tau_dist": (1e4, "N m"),
    "scale": (1e3, ""),  # adapter scales lie in [-0.1, 2]
    "reward": (1e9, ""),
}
#: Largest stored leg parameter (mass [kg], length [m], inertia [kg m^2]) accepted: 1000; a
#: plausible subject is checked by :class:`~exo_pin.model.parameters.LegParameters` itself.
MAX_LEG_PARAMETER = 1e3
_NPY_MAGIC = b"\x93NUMPY"


def _human(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} B"  # pragma: no cover


def _open_archive(path: Path, where: str) -> zipfile.ZipFile:
    with path.open("rb") as handle:
        head = handle.read(len(_NPY_MAGIC))
    if head == _NPY_MAGIC:
        raise CheckpointError(
            f"{where} is a single .npy array, not an .npz archive of the rollout's arrays "
            "(Rollout.save writes .npz)"
        )
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{where} is truncated or not an NPZ: {exc}") from exc


def _read_header(member: IO[bytes], key: str, where: str) -> tuple[tuple, bool, np.dtype]:
    try:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(member)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(member)
    except (ValueError, EOFError, SyntaxError, zipfile.BadZipFile, zlib.error) as exc:
        raise CheckpointError(f"{where}: array {key!r} has no valid .npy header: {exc}") from exc
    raise CheckpointError(f"{where}: array {key!r} has .npy format version {version}; expected 1.0")


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, limit: int, where: str
) -> np.ndarray:
    if info.file_size > limit:
        raise CheckpointError(
            f"{where}: array {key!r} is {_human(info.file_size)} uncompressed, more than the "
            f"{_human(limit)} limit (MAX_ARRAY_BYTES); refusing to read it"
        )
    with archive.open(info) as member:
        shape, fortran, dtype = _read_header(member, key, where)
        if dtype.hasobject:
            raise CheckpointError(
                f"{where}: array {key!r} holds Python objects ({dtype}); rollouts hold numbers "
                "and one JSON string, and pickles are never loaded"
            )
        count = math.prod(shape)
        need = count * dtype.itemsize
        have = info.file_size - member.tell()
        if need > have:
            raise CheckpointError(
                f"{where}: array {key!r} declares shape {shape} {dtype} ({_human(need)}) but the "
                f"archive holds {_human(max(have, 0))} for it (truncated or forged)"
            )
        buffer = bytearray(need)
        try:
            got = cast(io.BufferedIOBase, member).readinto(buffer)
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
            raise CheckpointError(f"{where}: array {key!r} is truncated or corrupt: {exc}") from exc
    if got != need:
        raise CheckpointError(f"{where}: array {key!r} is truncated: {got} of {need} bytes")
    array = np.frombuffer(buffer, dtype=dtype, count=count)
    return array.reshape(shape, order="F" if fortran else "C")


def _refuse_objects(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, where: str) -> None:
    """Refuse a member outside the schema that holds pickled objects (reading its header only)."""
    try:
        with archive.open(info) as member:
            dtype = _read_header(member, key, where)[2]
    except (CheckpointError, NotImplementedError, zipfile.BadZipFile, zlib.error, OSError):
        return  # an unreadable member the schema does not use is ignored, never decompressed
    if dtype.hasobject:
        raise CheckpointError(
            f"{where}: array {key!r} holds Python objects ({dtype}); rollouts hold numbers and "
            "one JSON string, and pickles are never loaded"
        )


def read_npz_members(path: Path, keys: Sequence[str], limit: int) -> dict[str, np.ndarray]:
    """Read the arrays ``keys`` (and nothing else) of the NPZ at ``path``.

    Args:
        path: The archive.
        keys: Names of the arrays to read (members ``<key>.npy``).
        limit: Largest uncompressed member accepted [bytes] (``meta`` has its own
            :data:`MAX_META_BYTES`).

    Returns:
        ``{key: array}``, each array writable and of the stored dtype and shape.

    Raises:
        CheckpointError: not an NPZ (e.g. a renamed ``.npy``), truncated, lacking one of ``keys``,
            a member over the limit, a header that does not match its data, or object arrays.
    """
    where = f"rollout file {str(path)!r}"
    with _open_archive(path, where) as archive:
        members = {
            info.filename[: -len(".npy")]: info
            for info in archive.infolist()
            if info.filename.endswith(".npy")
        }
        missing = sorted(set(keys) - set(members))
        if missing:
            raise CheckpointError(f"{where} lacks arrays {missing} (schema v1)")
        for key in sorted(set(members) - set(keys)):
            _refuse_objects(archive, members[key], key, where)
        out = {}
        for key in keys:
            size_limit = MAX_META_BYTES if key == "meta" else limit
            try:
                out[key] = _read_member(archive, members[key], key, size_limit, where)
            except NotImplementedError as exc:  # an unsupported compression method
                raise CheckpointError(f"{where}: array {key!r}: {exc}") from exc
    meta = out.get("meta")
    if meta is not None and (meta.dtype.kind != "U" or meta.shape != ()):
        raise CheckpointError(
            f"{where}: 'meta' is a {meta.dtype} array of shape {meta.shape}; expected one string"
        )
    for key, array in out.items():
        if key != "meta" and array.dtype.kind not in "biuf":
            raise CheckpointError(
                f"{where}: array {key!r} has dtype {array.dtype}; expected real numbers"
            )
    return out


def _first_bad(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def check_rollout_values(
    arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any], where: str
) -> None:
    """Refuse values no rollout holds: NaN/inf, non-increasing time, beyond :data:`SIGNAL_BOUNDS`,
    an invalid stored subject or ``control_dt``.

    Args:
        arrays: The rollout's arrays by name (at least ``time`` and those of
            :data:`SIGNAL_BOUNDS`).
        meta: The rollout's metadata.
        where: The file, for messages.

    The stored subject's values are checked here; whether they make a valid leg is
    ``Rollout.subject()``'s check (called by ``Rollout.load`` after this).

    Raises:
        CheckpointError: naming the array, the first bad index and its value.
    """
    for key, (bound, unit) in SIGNAL_BOUNDS.items():
        values = arrays[key]
        bad_nan = np.isnan(values) if key != "scale" else np.zeros(values.shape, bool)
        if np.any(bad_nan):
            at = _first_bad(bad_nan)
            raise CheckpointError(f"{where}: array {key!r} is NaN at index {list(at)}")
        too_big = np.abs(values) > bound  # inf included; NaN compares False
        if np.any(too_big):
            at = _first_bad(too_big)
            unit = f" {unit}" if unit else ""
            raise CheckpointError(
                f"{where}: array {key!r} holds {float(values[at])!r}{unit} at index {list(at)}, "
                f"beyond any physical value (|{key}| <= {bound:g}{unit})"
            )
    time = arrays["time"]
    steps = np.diff(time)
    if np.any(steps <= 0.0):
        k = int(np.flatnonzero(steps <= 0.0)[0])
        raise CheckpointError(
            f"{where}: array 'time' is not strictly increasing: time[{k + 1}]="
            f"{float(time[k + 1])!r} s after time[{k}]={float(time[k])!r} s"
        )
    control_dt = meta.get("control_dt")
    if control_dt is not None and not (
        isinstance(control_dt, int | float)
        and not isinstance(control_dt, bool)
        and 0.0 < control_dt <= 1.0
    ):
        raise CheckpointError(
            f"{where}: meta['control_dt']={control_dt!r} must be a number in (0, 1] s"
        )
    params = meta.get("subject_parameters")
    if params is not None:
        if not isinstance(params, dict):
            raise CheckpointError(
                f"{where}: meta['subject_parameters'] is a JSON {type(params).__name__} "
                f"({str(params)[:60]!r}); expected an object of leg parameters"
            )
        for name, value in params.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CheckpointError(
                    f"{where}: meta['subject_parameters'][{name!r}]={value!r} is not a number"
                )
            if not 0.0 < value <= MAX_LEG_PARAMETER:
                raise CheckpointError(
                    f"{where}: meta['subject_parameters'][{name!r}]={value!r} is impossible for "
                    f"a leg (expected 0 < value <= {MAX_LEG_PARAMETER:g} kg, m or kg m^2)"
                )
