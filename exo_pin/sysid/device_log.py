"""What the device logs for identification, how its sensors err, and the CSV log format.

A log holds, at a constant rate (500 Hz on the device), the time, the encoder angles and the joint
torques. :class:`DeviceLog` validates it and reads and writes the CSV format documented in
``docs/identification.md``::

    time_s,hip_rad,knee_rad,hip_torque_nm,knee_torque_nm
    0,0.349065850,1.047197551,12.5,3.1
    ...

:class:`SensorNoise` models the sensors for simulated logs: encoder quantisation and noise, torque
noise.
"""

from __future__ import annotations

import math
import warnings
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exo_pin.exceptions import IdentificationError, ParameterError

#: Columns of the device log CSV, in order.
CSV_COLUMNS = ("time_s", "hip_rad", "knee_rad", "hip_torque_nm", "knee_torque_nm")


@dataclass(frozen=True)
class SensorNoise:
    """What the device's sensors add to the true signals.

    Attributes:
        counts_per_rev: Encoder resolution at the joint [counts/rev]; angles are rounded to
            ``2 pi / counts_per_rev`` (0: no quantisation).
        encoder_std: White noise added to the angle before quantisation [rad].
        torque_std: White noise on the logged joint torque [N m].
    """

    counts_per_rev: int = 2**14
    encoder_std: float = 1e-4
    torque_std: float = 0.05

    def __post_init__(self) -> None:
        if (
            isinstance(self.counts_per_rev, bool)
            or not isinstance(self.counts_per_rev, int)
            or (self.counts_per_rev < 0)
        ):
            raise ParameterError(f"counts_per_rev={self.counts_per_rev!r} must be an integer >= 0")
        for name in ("encoder_std", "torque_std"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not 0.0 <= value < math.inf:
                raise ParameterError(f"{name}={value!r} must be a finite number >= 0")

    def encoder(self, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Angle the encoder reports for the true angle ``q`` [rad]."""
        noisy = q + rng.normal(0.0, self.encoder_std, np.shape(q)) if self.encoder_std else q
        if not self.counts_per_rev:
            return np.array(noisy, dtype=np.float64)
        step = 2.0 * math.pi / self.counts_per_rev
        return np.round(noisy / step) * step


@dataclass(frozen=True)
class DeviceLog:
    """What the device logs at its control rate: time, encoder angles, joint torques.

    Attributes:
        time: Sample times, strictly increasing and uniform (within 1 %) (N,) [s].
        q: Encoder angles (N, 2) (hip, knee) [rad].
        tau: Joint (output-side) torques, motor torque times transmission ratio (N, 2) [N m].
        source: Where the log came from (a path or a description).
    """

    time: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    source: str = "<memory>"

    def __post_init__(self) -> None:
        time = np.array(self.time, dtype=np.float64)
        if time.ndim != 1:
            raise IdentificationError(f"{self.source}: time has shape {time.shape}; expected (N,)")
        n = time.shape[0]
        for name in ("q", "tau"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            if arr.shape != (n, 2):
                raise IdentificationError(
                    f"{self.source}: {name} has shape {arr.shape}; expected ({n}, 2) (hip, knee)"
                )
            if not np.all(np.isfinite(arr)):
                row = int(np.argwhere(~np.isfinite(arr))[0, 0])
                raise IdentificationError(
                    f"{self.source}: {name}[{row}]={arr[row].tolist()} is not finite"
                )
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if n >= 2:
            dt = np.diff(time)
            if not np.all(np.isfinite(time)) or np.any(dt <= 0):
                bad = int(np.argmax(~np.isfinite(dt) | (dt <= 0))) + 1
                raise IdentificationError(
                    f"{self.source}: time must be strictly increasing; sample {bad} has "
                    f"time_s={time[bad]!r} after {time[bad - 1]!r}"
                )
            median = float(np.median(dt))
            worst = int(np.argmax(np.abs(dt - median)))
            if abs(dt[worst] - median) > 0.01 * median:
                raise IdentificationError(
                    f"{self.source}: sampling is not uniform: step {worst + 1} is "
                    f"{dt[worst]:.6g} s, the median step is {median:.6g} s (expected within 1 %); "
                    "resample the log to a constant rate"
                )
        time.flags.writeable = False
        object.__setattr__(self, "time", time)

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def sample_rate(self) -> float:
        """Sampling rate [Hz] (from the median step)."""
        if len(self) < 2:
            raise IdentificationError(f"{self.source}: a log of {len(self)} samples has no rate")
        return 1.0 / float(np.median(np.diff(self.time)))

    def slice(self, start: int, stop: int) -> DeviceLog:
        """Samples ``start:stop`` as a new log."""
        return DeviceLog(
            self.time[start:stop],
            self.q[start:stop],
            self.tau[start:stop],
            f"{self.source}[{start}:{stop}]",
        )

    def to_csv(self, path: str | Path) -> None:
        """Write the log as CSV with the header :data:`CSV_COLUMNS`, 9 significant digits."""
        data = np.column_stack([self.time, self.q, self.tau])
        np.savetxt(path, data, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.9g")

    @classmethod
    def from_csv(cls, path: str | Path) -> DeviceLog:
        """Read a device log CSV (format in ``docs/identification.md``).

        Lines starting with ``#`` are comments. The first other line is the header, exactly the
        columns :data:`CSV_COLUMNS`; each following line holds five numbers. Time and memory are
        linear in the number of lines: numpy parses the numbers in one pass into one float64
        array; a file it cannot parse at once is read again line by line (streamed, 8 bytes per
        value), which gives the exact line, column and value of the first error.

        Raises:
            IdentificationError: the file is missing, empty, not UTF-8 text, has another header,
                a line with the wrong number of fields, a non-numeric or non-finite value, an angle
                beyond ``2 pi`` (degrees?), or non-increasing or non-uniform time.
        """
        path = Path(path)
        if not path.is_file():
            raise IdentificationError(f"log file {str(path)!r} does not exist")
        data = _read_numbers(path)
        if data is None or not _values_ok(data):
            data = _read_lines(path)  # raises at the first bad line
        return cls(data[:, 0], data[:, 1:3], data[:, 3:5], source=str(path))


def _values_ok(data: np.ndarray) -> bool:
    """Whether every value is finite and every angle within ``2 pi`` (the line reader's checks)."""
    return bool(np.all(np.isfinite(data)) and np.all(np.abs(data[:, 1:3]) <= 2.0 * math.pi))


def _read_numbers(path: Path) -> np.ndarray | None:
    """The log's numbers (N, 5) parsed by numpy in one pass, or ``None`` where it cannot (a comment
    or blank-with-spaces line among the data, a bad field, another encoding, ...)."""
    try:
        with path.open(encoding="utf-8") as handle:
            while True:
                raw = handle.readline()
                if not raw:
                    return None  # no header: the line reader says so
                line = raw.strip()
                if line and not line.startswith("#"):
                    break
            if tuple(f.strip() for f in line.split(",")) != CSV_COLUMNS:
                return None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                data = np.loadtxt(
                    handle, delimiter=",", dtype=np.float64, comments=None, ndmin=2, encoding=None
                )
    except (ValueError, UnicodeDecodeError):
        return None
    if data.size == 0:
        return np.empty((0, len(CSV_COLUMNS)))
    return data if data.shape[1] == len(CSV_COLUMNS) else None


def _read_lines(path: Path) -> np.ndarray:
    """Read the log line by line, raising at the first bad line (line, column and value named)."""
    values = array("d")
    header_seen = False
    # Undecodable bytes become lone surrogates (U+DC80..U+DCFF), found and reported per line.
    with path.open(encoding="utf-8", errors="surrogateescape") as handle:
        for number, raw in enumerate(handle, start=1):
            bad = next((i for i, c in enumerate(raw) if "\udc80" <= c <= "\udcff"), None)
            if bad is not None:
                raise IdentificationError(
                    f"{path}:{number}: not UTF-8 text (byte {ord(raw[bad]) - 0xDC00:#04x} at "
                    f"column {bad + 1}); is this a device log CSV?"
                )
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            fields = [f.strip() for f in line.split(",")]
            if not header_seen:
                if tuple(fields) != CSV_COLUMNS:
                    raise IdentificationError(
                        f"{path}:{number}: header {line!r}; expected {','.join(CSV_COLUMNS)}"
                    )
                header_seen = True
                continue
            if len(fields) != len(CSV_COLUMNS):
                raise IdentificationError(
                    f"{path}:{number}: {len(fields)} fields in {line!r}; expected "
                    f"{len(CSV_COLUMNS)} ({','.join(CSV_COLUMNS)})"
                )
            for column, text in zip(CSV_COLUMNS, fields, strict=True):
                values.append(_parse_field(path, number, column, text))
    if not header_seen:
        raise IdentificationError(
            f"{path}: empty log; expected the header {','.join(CSV_COLUMNS)} and data lines"
        )
    return np.frombuffer(values, dtype=np.float64).reshape(-1, len(CSV_COLUMNS)).copy()


def _parse_field(path: Path, number: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise IdentificationError(f"{path}:{number}: {column}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise IdentificationError(f"{path}:{number}: {column}={text!r} is not finite")
    if column.endswith("_rad") and abs(value) > 2.0 * math.pi:
        raise IdentificationError(
            f"{path}:{number}: {column}={value!r} exceeds 2 pi; angles must be in "
            "radians (is the column in degrees?)"
        )
    return value
