"""Reading device logs (issue 11, probe rows 147-152): numpy parses a log in one pass with memory a
small multiple of its numbers; every error still names the line, the column and the value, and the
line-by-line reader used for them reads what numpy reads."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from exo_pin.exceptions import IdentificationError
from exo_pin.sysid.device_log import CSV_COLUMNS, DeviceLog, _read_lines, _read_numbers
from tools.cli import main

HEADER = ",".join(CSV_COLUMNS)


def _log(n: int) -> DeviceLog:
    t = np.arange(n) * 0.002
    q = np.column_stack([0.3 * np.sin(t), 0.5 + 0.4 * np.cos(t)])
    tau = np.column_stack([10 * np.sin(2 * t), 5 * np.cos(3 * t)])
    return DeviceLog(t, q, tau, source="synthetic")


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> tuple[DeviceLog, Path]:
    log = _log(100_000)
    path = tmp_path_factory.mktemp("logs") / "long.csv"
    log.to_csv(path)
    return log, path


def test_a_long_log_is_read_with_memory_a_small_multiple_of_its_numbers(long_log) -> None:
    """Row 152: 2 million rows took 1.66 GB (a Python list of floats per row). The numbers of
    100,000 rows are 4 MB; the old reader peaked at ~36 MB under tracemalloc, this one at ~10."""
    log, path = long_log
    tracemalloc.start()
    try:
        back = DeviceLog.from_csv(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_allclose(back.q, log.q, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(back.tau, log.tau, rtol=1e-8, atol=1e-12)
    numbers = len(log) * len(CSV_COLUMNS) * 8
    assert peak < 4 * numbers, f"peak {peak / 1e6:.1f} MB for {numbers / 1e6:.1f} MB of numbers"


def test_both_readers_read_the_same_numbers(long_log) -> None:
    _, path = long_log
    fast = _read_numbers(path)
    assert fast is not None
    np.testing.assert_array_equal(fast, _read_lines(path))


def test_comments_blank_lines_and_python_number_forms_are_still_read(tmp_path) -> None:
    """What numpy refuses in one pass (a comment among the data, a line of spaces, '1_0') falls
    back to the line reader, which accepts what the reader always accepted."""
    text = (
        f"# device 7\n\n{HEADER}\r\n0,0.1,0.2,1,2\r\n# pause\n   \n"
        "0.002,0.1,0.2,1_0,2\n0.004, 0.1 ,0.2,1e1,2\n"
    )
    path = tmp_path / "mixed.csv"
    path.write_text(text)
    assert _read_numbers(path) is None
    log = DeviceLog.from_csv(path)
    np.testing.assert_array_equal(log.time, [0.0, 0.002, 0.004])
    np.testing.assert_array_equal(log.tau[:, 0], [1.0, 10.0, 10.0])


@pytest.mark.parametrize(
    ("tail", "match"),
    [
        ("199.998,0.1,0.2,nan,2\n", r"long_bad.csv:100002: hip_torque_nm='nan' is not finite"),
        ("199.998,45.0,0.2,1,2\n", r"long_bad.csv:100002: hip_rad=45.0 exceeds 2 pi"),
        ("199.998,0.1,x,1,2\n", r"long_bad.csv:100002: knee_rad='x' is not a number"),
        ("199.998,0.1,0.2,1\n", r"long_bad.csv:100002: 4 fields in '199.998,0.1,0.2,1'"),
    ],
)
def test_an_error_at_the_end_of_a_long_log_names_its_line(tmp_path, long_log, tail, match):
    _, path = long_log
    bad = tmp_path / "long_bad.csv"
    bad.write_text(path.read_text() + tail)
    with pytest.raises(IdentificationError, match=match):
        DeviceLog.from_csv(bad)


def test_a_non_utf8_log_names_the_line_and_byte(tmp_path, capsys) -> None:
    """Row 151: a Latin-1 byte ended `exo identify --log` in a UnicodeDecodeError traceback."""
    path = tmp_path / "d_latin1.csv"
    path.write_bytes(f"{HEADER}\n0,0.1,0.2,1,2\n0.002,0.1,0.2,1,2 \xe9t\xe9\n".encode("latin-1"))
    with pytest.raises(IdentificationError, match=r"d_latin1.csv:3: not UTF-8 text \(byte 0xe9 at"):
        DeviceLog.from_csv(path)
    assert main(["identify", "--log", str(path), "--output", str(tmp_path / "x.urdf")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "d_latin1.csv:3: not UTF-8 text (byte 0xe9 at column" in err
    assert not (tmp_path / "x.urdf").exists()
