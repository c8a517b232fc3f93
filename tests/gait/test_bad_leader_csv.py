"""Bad leader CSVs (issue 11, probe rows 1-38): each through ``exo evaluate`` and the library.

Each case rebuilds the probe's file from the bundled gait cycle (one 1.1 s cycle, 248 rows with
the closing row) and runs ``exo evaluate --controllers pd --subjects 1 --duration 1.1
--reference FILE``: an expected failure is exit code 2 with one line naming the cause.
"""

from __future__ import annotations

import csv
import math
import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from exo_pin import LeaderReferenceError
from exo_pin.gait import validate
from exo_pin.gait.leader import DENSE_PER_SAMPLE, leader_motion, load_gait_cycle, read_leader_csv
from exo_pin.gait.reference import ReferenceConfig, build_reference
from tools.cli import main

HEADER = ("time_s", "hip_rad", "knee_rad")
T = 1.1


def cycle_rows(period: float = T, t0: float = 0.0) -> list[list[float]]:
    """The bundled cycle as CSV rows ``[time, hip, knee]``, closing row included (248 rows)."""
    samples = load_gait_cycle()
    n = len(samples)
    return [
        [t0 + i * period / n, float(samples[i % n, 0]), float(samples[i % n, 1])]
        for i in range(n + 1)
    ]


def write(path: Path, rows: list[list[object]], header=HEADER, prefix: str = "") -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        f.write(prefix)
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows([[repr(x) if isinstance(x, float) else x for x in r] for r in rows])
    return path


def walk(path: Path, seconds: float, rate: float = 225.0) -> Path:
    """A steady walk at 1.1 s strides sampled at ``rate`` [Hz] (whole cycles)."""
    gait = leader_motion("gait", T, None)
    t = np.arange(round(round(seconds / T) * T * rate) + 1) / rate
    data = np.column_stack([t, gait(t)])
    np.savetxt(path, data, delimiter=",", header=",".join(HEADER), comments="", fmt="%.9f")
    return path


def evaluate(capsys, path: Path, *extra: str) -> tuple[int, str, str]:
    argv = ["evaluate", "--controllers", "pd", "--subjects", "1", "--duration", "1.1"]
    code = main([*argv, "--reference", str(path), *extra])
    out, err = capsys.readouterr()
    return code, out, err


def table_row(out: str) -> str:
    return next(line for line in out.splitlines() if line.startswith("pd "))


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> str:
    """The pd row of ``exo evaluate`` on the plain one-cycle CSV."""
    path = write(tmp_path_factory.mktemp("base") / "c_ok.csv", cycle_rows())
    code = main(
        ["evaluate", "--controllers", "pd", "--subjects", "1", "--duration", "1.1"]
        + ["--reference", str(path)]
    )
    assert code == 0
    return str(path)


def degrees(rows):
    return [[t, math.degrees(h), math.degrees(k)] for t, h, k in rows]


def with_cell(rows, i: int, j: int, value: object):
    rows = [list(r) for r in rows]
    rows[i][j] = value
    return rows


# --- each probe row through the command -------------------------------------------------------
def _latin1(tmp: Path) -> Path:
    path = tmp / "c_latin1.csv"
    text = write(tmp / "plain.csv", cycle_rows()).read_bytes()
    path.write_bytes(text.replace(b"hip_rad", b"h\xe9p_rad"))
    return path


def _binary(tmp: Path) -> Path:
    path = tmp / "c_binary.csv"
    path.write_bytes(np.random.default_rng(3).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return path


def _rows(name: str, make) -> object:
    return lambda tmp: write(tmp / name, make(cycle_rows()))


#: Probe id -> (builder of the file in a folder, extra options, regex of the error line).
BAD = {
    "10 degrees": (
        _rows("c_degrees.csv", degrees),
        (),
        r"hip_rad ranges over \[-18.15, 29.64\].*look like degrees: hip_rad must be in radians",
    ),
    "11 degrees 3 s": (
        lambda tmp: write(tmp / "c_degrees_3s.csv", degrees(cycle_rows(period=3.0))),
        ("--duration", "3", "--cycle", "3"),
        r"hip_rad ranges over .*look like degrees",
    ),
    "12 far out": (
        _rows("c_farout.csv", lambda rows: [[t, h + 5.0, k - 4.0] for t, h, k in rows]),
        (),
        r"hip_rad ranges over \[4.683, 5.517\].*beyond 2.8 rad.*degrees, or offset",
    ),
    "22 latin-1": (_latin1, (), r"not UTF-8 text: line 1 holds byte 0xe9"),
    "23 binary": (_binary, (), r"not UTF-8 text: line \d+ holds byte 0x[0-9a-f]{2}"),
    "24 spike": (
        _rows("c_spike.csv", lambda rows: with_cell(rows, 100, 2, rows[100][2] + 3.0)),
        (),
        r"line 102, column 'knee_rad'.*outlier",
    ),
    "25 milliseconds": (
        _rows("c_ms.csv", lambda rows: [[1000.0 * t, h, k] for t, h, k in rows]),
        (),
        r"median sample interval of 4.453 s.*milliseconds",
    ),
    "26 underscore": (
        _rows("c_underscore.csv", lambda rows: with_cell(rows, 10, 1, "1_0")),
        (),
        r"line 12, column 'hip_rad': '1_0' is not a number",
    ),
    "37 8900 s": (
        lambda tmp: write(tmp / "c_huge_long.csv", [[0.1 * i, 0.2, 0.5] for i in range(89_001)]),
        (),
        r"spans 8900 s .*longer than the 7200 s",
    ),
    "38 1e300": (
        _rows("c_1e300.csv", lambda rows: with_cell(rows, 50, 1, "1e300")),
        (),
        r"line 52, column 'hip_rad': 1e\+300 rad is beyond any hip or knee angle",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_leader_csv_is_one_clear_line_and_exit_2(case, tmp_path, capsys):
    build, extra, message = BAD[case]
    code, out, err = evaluate(capsys, build(tmp_path), *extra)
    assert code == 2, (out, err)
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert re.search(message, err), err


def test_bom_is_accepted_and_gives_the_same_result(baseline, tmp_path, capsys):
    """Row 13: a UTF-8 BOM before the header (Excel's 'CSV UTF-8') is accepted."""
    code, out, err = evaluate(capsys, Path(baseline))
    plain = table_row(out)
    path = write(tmp_path / "c_bom.csv", cycle_rows(), prefix="\ufeff")
    assert path.read_bytes().startswith(b"\xef\xbb\xbf")
    code, out, err = evaluate(capsys, path)
    assert code == 0, err
    assert table_row(out) == plain


def test_time_offset_gives_the_same_result(baseline, tmp_path, capsys):
    """Row 27: a CSV whose time starts at 0.275 s is the same leader as one starting at 0."""
    _, out, _ = evaluate(capsys, Path(baseline))
    path = write(tmp_path / "c_offset.csv", cycle_rows(t0=0.275))
    code, shifted, err = evaluate(capsys, path)
    assert code == 0, err
    assert table_row(shifted) == table_row(out)


# --- the library ------------------------------------------------------------------------------
def test_leader_at_time_zero_is_the_first_row(tmp_path):
    """Row 27: the leader at t = 0 is the CSV's first row, whatever its time (not 2 t0 later)."""
    rows = cycle_rows(t0=0.275)
    path = write(tmp_path / "c_offset.csv", rows)
    time, angles = read_leader_csv(path)
    leader = leader_motion(str(path), T, None)
    np.testing.assert_allclose(leader(0.0), angles[0], rtol=0, atol=1e-12)
    # The bundled rows close exactly (last row = first): the spline passes through every row.
    np.testing.assert_allclose(leader(time - time[0]), angles, rtol=0, atol=1e-12)
    # Low-passed too, it is the same leader as the same rows starting at time 0.
    plain = leader_motion(str(write(tmp_path / "c_ok.csv", cycle_rows())), T, 6)
    t = np.linspace(-1.0, 2.0, 301)
    np.testing.assert_allclose(leader_motion(str(path), T, 6)(t), plain(t), rtol=0, atol=1e-9)


def test_spike_within_the_range_is_refused_with_its_line(tmp_path):
    """Row 24's other form: a one-sample jump of +1 rad (still a plausible angle)."""
    rows = cycle_rows()
    path = write(tmp_path / "c_spike1.csv", with_cell(rows, 100, 1, rows[100][1] + 1.0))
    with pytest.raises(
        LeaderReferenceError, match=r"line 102, column 'hip_rad': hip_rad jumps from .* spike"
    ):
        read_leader_csv(path)


def test_time_gap_is_refused_with_its_lines(tmp_path):
    rows = cycle_rows()
    rows = rows[:60] + [[t + 1.0, h, k] for t, h, k in rows[60:]]
    with pytest.raises(LeaderReferenceError, match=r"time_s jumps by 1.004 s .*line 61.*line 62"):
        read_leader_csv(write(tmp_path / "c_gap.csv", rows))


def test_too_many_rows_stops_reading(tmp_path, monkeypatch):
    monkeypatch.setattr("exo_pin.gait.leader.MAX_RECORDING_ROWS", 100)
    with pytest.raises(LeaderReferenceError, match=r"more than 100 rows \(line 102\)"):
        read_leader_csv(write(tmp_path / "c_long.csv", cycle_rows()))
    assert validate.MAX_RECORDING_ROWS / 500.0 == validate.MAX_RECORDING_SPAN  # 2 h at 500 Hz


def test_many_harmonics_on_a_grid_match_the_exact_series(tmp_path, monkeypatch):
    """A recording of 12 cycles (72 harmonics) is low-passed on a grid: equal to 1e-9 rad."""
    path = walk(tmp_path / "c_12cycles.csv", 12 * T, rate=150.0)
    gridded = leader_motion(str(path), T, 6)
    monkeypatch.setattr("exo_pin.gait.leader.SERIES_HARMONICS", 10**6)
    exact = leader_motion(str(path), T, 6)
    t = np.random.default_rng(0).uniform(-5.0, 20.0, 4000)
    for derivative, tol in ((0, 1e-9), (1, 1e-7), (2, 1e-4)):
        scale = np.abs(exact(t, derivative)).max()
        np.testing.assert_allclose(gridded(t, derivative), exact(t, derivative), atol=tol * scale)


@pytest.mark.parametrize("seconds", [60.0, 600.0])
def test_long_recording_builds_in_linear_memory(tmp_path, seconds):
    """Rows 35/37: 1 and 10 minutes of walking at 1.1 s strides (50 Hz) build a reference with
    check grids sized by the rows and a peak memory under 4 kB per row (was quadratic: 10 min
    asked for ~117 GB)."""
    path = walk(tmp_path / "walk.csv", seconds, rate=50.0)
    rows = round(round(seconds / T) * T * 50.0) + 1
    tracemalloc.start()
    try:
        leader = leader_motion(str(path), T, 6)
        ref = build_reference(ReferenceConfig(source=str(path), cycle_duration=T), 4.4, 0.0, None)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert leader.n_dense == DENSE_PER_SAMPLE * (rows - 1)
    assert leader.cycle_duration == pytest.approx(T)
    assert peak < 4000 * rows, peak
    # The bundled cycle, walked and sampled at 100 Hz: its range matches the cycle's to 1e-3 rad.
    gait = build_reference(ReferenceConfig(), 4.4, 0.0, None)
    np.testing.assert_allclose(ref.leader_min, gait.leader_min, rtol=0, atol=1e-3)
    np.testing.assert_allclose(ref.leader_max, gait.leader_max, rtol=0, atol=1e-3)


# --- the rows that were already clear or ok stay so (guards, not new behaviour) ---------------
def _text(name: str, text: str):
    def build(tmp: Path) -> Path:
        (tmp / name).write_text(text, encoding="utf-8", newline="")
        return tmp / name

    return build


CLEAR = {
    "1 empty": (_text("c_empty.csv", ""), r"missing column 'time_s'; found \[\]"),
    "2 header only": (_text("c_header.csv", "time_s,hip_rad,knee_rad\n"), r"0 rows is too few"),
    "3 wrong columns": (
        lambda tmp: write(tmp / "c_wrongcols.csv", cycle_rows(), header=("t", "hip", "knee")),
        r"missing column 'time_s'; found \['t', 'hip', 'knee'\]",
    ),
    "5 abc": (
        _rows("c_nonnum.csv", lambda rows: with_cell(rows, 10, 1, "abc")),
        r"line 12, column 'hip_rad': 'abc' is not a number",
    ),
    "6 nan": (
        _rows("c_nan.csv", lambda rows: with_cell(rows, 10, 2, "nan")),
        r"line 12, column 'knee_rad': value 'nan' is NaN or infinite",
    ),
    "7 inf": (
        _rows("c_inf.csv", lambda rows: with_cell(rows, 10, 2, "-inf")),
        r"line 12, column 'knee_rad': value '-inf' is NaN or infinite",
    ),
    "8 non-monotonic": (
        _rows("c_nonmono.csv", lambda rows: rows[:20] + [rows[21], rows[20]] + rows[22:]),
        r"time_s is not strictly increasing: line 23 has",
    ),
    "9 duplicate time": (
        _rows("c_duptime.csv", lambda rows: with_cell(rows, 21, 0, rows[20][0])),
        r"time_s is not strictly increasing: line 23 has",
    ),
    "15 semicolon": (
        _text("c_semicolon.csv", "time_s;hip_rad;knee_rad\n" + "0;0.1;0.2\n" * 9),
        r"missing column 'time_s'; found \['time_s;hip_rad;knee_rad'\]",
    ),
    "17 short": (
        _rows("c_short.csv", lambda rows: rows[:46]),
        r"spans 0.2004 s, not a whole number of cycles",
    ),
    "18 constant": (
        _rows("c_const.csv", lambda rows: [[t, 0.1, k] for t, _, k in rows]),
        r"hip does not move",
    ),
    "19 7 rows": (_rows("c_7rows.csv", lambda rows: rows[:7]), r"7 rows is too few samples"),
    "20 blank cell": (
        _rows("c_blankcell.csv", lambda rows: with_cell(rows, 10, 1, "")),
        r"line 12, column 'hip_rad': '' is not a number",
    ),
    "21 ragged": (
        _rows("c_ragged.csv", lambda rows: rows[:10] + [rows[10][:2]] + rows[11:]),
        r"line 12, column 'knee_rad': '' is not a number",
    ),
    "30 directory": (lambda tmp: tmp, r"is neither 'gait', 'eq8' nor an existing CSV file"),
    "31 missing": (lambda tmp: tmp / "nope.csv", r"is neither 'gait', 'eq8' nor an existing"),
    "34 /dev/null": (lambda tmp: Path("/dev/null"), r"'/dev/null' is neither 'gait', 'eq8'"),
}


@pytest.mark.parametrize("case", list(CLEAR))
def test_clear_rows_stay_clear(case, tmp_path, capsys):
    build, message = CLEAR[case]
    code, out, err = evaluate(capsys, build(tmp_path))
    assert code == 2, (out, err)
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert re.search(message, err), err


OK = {
    "4 extra column": lambda tmp: write(
        tmp / "c_extracols.csv", [[*r, 7.0] for r in cycle_rows()], header=(*HEADER, "x")
    ),
    "14 crlf": lambda tmp: _text(
        "c_crlf.csv", write(tmp / "lf.csv", cycle_rows()).read_text().replace("\n", "\r\n")
    )(tmp),
    "28 column order": lambda tmp: write(
        tmp / "c_colorder.csv",
        [[k, t, h] for t, h, k in cycle_rows()],
        header=("knee_rad", "time_s", "hip_rad"),
    ),
    "32 unicode path": lambda tmp: write(tmp / "ünïcødé 路径.csv", cycle_rows()),
}


@pytest.mark.parametrize("case", list(OK))
def test_ok_rows_give_the_same_result(case, baseline, tmp_path, capsys):
    _, out, _ = evaluate(capsys, Path(baseline))
    code, other, err = evaluate(capsys, OK[case](tmp_path))
    assert code == 0, err
    assert table_row(other) == table_row(out)


def test_110_s_recording_is_the_bundled_cycle(tmp_path, capsys):
    """Row 35: 100 strides of the bundled cycle at 225 Hz (24.75k rows; was 72 s and 8 GB) give
    the bundled cycle's result."""
    path = walk(tmp_path / "c_100cycles.csv", 110.0)
    # Its checks are sized by its rows (8 per row interval), not 4096 per cycle x 600 harmonics.
    assert leader_motion(str(path), T, 6).n_dense == DENSE_PER_SAMPLE * 24_750
    code, out, err = evaluate(capsys, path)
    assert code == 0, err
    argv = ["evaluate", "--controllers", "pd", "--subjects", "1", "--duration", "1.1"]
    assert main(argv) == 0
    assert table_row(out) == table_row(capsys.readouterr()[0])


def test_non_utf8_byte_is_located_by_line(tmp_path):
    """Row 22's other form: a Latin-1 'é' on line 150 (past the first decoded chunk's start)."""
    lines = write(tmp_path / "plain.csv", cycle_rows()).read_bytes().split(b"\n")
    lines[149] = lines[149].replace(b",", b",\xe9", 1)
    path = tmp_path / "c_latin1_row.csv"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(LeaderReferenceError, match=r"line 150 holds byte 0xe9, which is not"):
        read_leader_csv(path)
