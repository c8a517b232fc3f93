"""Helpers of the ``exo`` command tests: results, the subprocess environment, assertions."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Result:
    """Exit code and captured output of one ``exo`` command."""

    rc: int
    out: str
    err: str

    @property
    def lines(self) -> list[str]:
        """The non-empty lines of stderr."""
        return [line for line in self.err.splitlines() if line.strip()]


def exo_env(**extra: str) -> dict[str, str]:
    """The environment of a subprocess ``python -m tools.cli``: this worktree's packages."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    env.pop("EXO_DEBUG", None)
    env.update(extra)
    return env


def exo_command(*args: str | os.PathLike[str]) -> list[str]:
    """The argv of ``python -m tools.cli ARGS``."""
    return [sys.executable, "-m", "tools.cli", *map(str, args)]


def assert_one_line_error(result: Result, *fragments: str, rc: int = 2) -> None:
    """Exit code ``rc``, no traceback, and an ``error:`` line holding every fragment."""
    assert result.rc == rc, f"exit code {result.rc}, expected {rc}; stderr:\n{result.err}"
    assert "Traceback" not in result.err, result.err
    errors = [line for line in result.lines if "error:" in line]
    assert errors, f"no error line in stderr:\n{result.err}"
    for fragment in fragments:
        assert any(fragment in line for line in errors), (
            f"{fragment!r} not in the error line(s):\n{result.err}"
        )


def leftovers(folder: Path) -> list[str]:
    """Temporary files left in ``folder`` (:mod:`exo_pin.io`'s ``.NAME.XXXX.tmp.SUFFIX`` and the
    old ``NAME.tmp``)."""
    return sorted(p.name for p in folder.rglob("*") if ".tmp" in p.name)
