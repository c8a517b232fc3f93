"""Run the real ``exo`` command, in this process (``tools.cli.main``) or as a subprocess."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from _exo import Result, exo_command, exo_env


@pytest.fixture
def exo(capsys: pytest.CaptureFixture[str]) -> Callable[..., Result]:
    """``exo(*args)``: run ``tools.cli.main(args)`` here; argparse's exit becomes the code."""
    from tools.cli import main

    def run(*args: str | os.PathLike[str]) -> Result:
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:
            rc = int(exc.code or 0)
        captured = capsys.readouterr()
        return Result(rc, captured.out, captured.err)

    return run


@pytest.fixture
def exo_subprocess() -> Callable[..., Result]:
    """``exo_subprocess(*args, cwd=, preexec_fn=, timeout=)``: ``python -m tools.cli``, a child."""

    def run(
        *args: str | os.PathLike[str],
        cwd: Path | None = None,
        preexec_fn: Callable[[], None] | None = None,
        timeout: float = 300,
        env: dict[str, str] | None = None,
    ) -> Result:
        proc = subprocess.run(
            exo_command(*args),
            cwd=cwd,
            env=env or exo_env(),
            capture_output=True,
            text=True,
            timeout=timeout,
            preexec_fn=preexec_fn,
        )
        return Result(proc.returncode, proc.stdout, proc.stderr)

    return run
