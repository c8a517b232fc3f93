"""Durations, cadences and filter sizes beyond any walking experiment are refused before any work
(issue 11, probe rows 134-139 and 142): one clear line naming the value and the limit, exit 2."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from exo_pin.conventions import CYCLE_DURATION_RANGE, MAX_EPISODE_DURATION
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import build_reference
from exo_pin.gait.trajectory import MAX_HARMONICS, ReferenceConfig
from exo_pin.sim.config import EnvConfig
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
EVALUATE = ["evaluate", "--controllers", "pd", "--subjects", "1"]


def _exit_code(args: list[str]) -> int | str | None:
    """The exit code of ``exo ARGS`` (a parser refusal exits through ``SystemExit``)."""
    try:
        return main(args)
    except SystemExit as exc:
        return exc.code


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error: " in lines[0], err
    return lines[0]


@pytest.mark.parametrize(
    ("duration", "shown"),
    [("1e5", "100000.0"), ("1e9", "1000000000.0"), ("inf", "inf"), ("601", "601.0")],
)
def test_evaluate_refuses_an_episode_longer_than_the_limit(capsys, duration, shown) -> None:
    """Rows 134-136: inf was an OverflowError, 1e9 a 3.64 TiB allocation, 1e5 a MemoryError."""
    assert _exit_code([*EVALUATE, "--duration", duration]) == 2
    line = _error_line(capsys)  # refused at the parser, with the library's limit
    assert "argument --duration" in line and "(0, 600] s" in line, line
    with pytest.raises(ParameterError, match=r"must be in \(0, 600\] s \(MAX_EPISODE_DURATION"):
        EnvConfig(episode_duration=float(shown))


def test_the_longest_episode_accepted_is_ten_minutes() -> None:
    assert MAX_EPISODE_DURATION == 600.0
    assert EnvConfig(episode_duration=MAX_EPISODE_DURATION).max_episode_steps == 300_000
    for bad in (600.001, float("nan"), float("inf"), 0.0, -1.0):
        with pytest.raises(ParameterError, match=r"episode_duration=.* must be in \(0, 600\] s"):
            EnvConfig(episode_duration=bad)
    with pytest.raises(ParameterError, match=r"episode_duration='4' must be a number"):
        EnvConfig(episode_duration="4")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"duration=1000.0 s is longer than MAX_EPISODE"):
        build_reference(ReferenceConfig(), 1000.0, 0.0, None)


@pytest.mark.parametrize("cycle", ["1e6", "0.01", "0.49", "7.5"])
def test_evaluate_refuses_a_cycle_no_one_walks(capsys, cycle) -> None:
    """Row 139: an 11.6-day stride (1e6 s) was accepted with exit 0."""
    assert _exit_code([*EVALUATE, "--duration", "0.2", "--cycle", cycle]) == 2
    line = _error_line(capsys)  # refused at the parser, with the library's range
    assert "argument --cycle" in line and "[0.5, 7] s" in line, line
    expected = f"cycle_duration={float(cycle)!r} s is not a walking stride: expected 0.5 to 7 s"
    with pytest.raises(ParameterError, match=re.escape(expected)):
        ReferenceConfig(cycle_duration=float(cycle))


def test_the_cycle_range_keeps_walking_and_the_papers_eq8() -> None:
    assert CYCLE_DURATION_RANGE == (0.5, 7.0)
    for cycle in (0.5, 0.8, 1.1, 3.0, 6.283185307179586, 7.0):
        assert ReferenceConfig(source="eq8", cycle_duration=cycle).cycle_duration == cycle


def test_reference_refuses_a_billion_harmonics(capsys) -> None:
    """Row 142: --harmonics 1000000000 tried to allocate 119 GiB."""
    assert _exit_code(["reference", "--harmonics", "1000000000"]) == 2
    line = _error_line(capsys)  # refused at the parser, with the library's limit
    assert "argument --harmonics" in line and "[1, 50]" in line, line
    with pytest.raises(ParameterError, match=re.escape("must be None or an integer in [1, 50]")):
        ReferenceConfig(harmonics=1_000_000_000)
    assert MAX_HARMONICS == 50
    assert ReferenceConfig(harmonics=MAX_HARMONICS).harmonics == 50
    with pytest.raises(ParameterError, match=r"harmonics=51 must be None or an integer in"):
        ReferenceConfig(harmonics=51)


def test_the_real_command_exits_2_with_one_line() -> None:
    """The same refusal through ``python -m tools.cli`` in a fresh interpreter."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", *EVALUATE, "--duration", "1e9"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "exo evaluate: error: argument --duration: '1e9' is out of range: expected a finite "
        "number in (0, 600] s (see exo evaluate --help)"
    ]
