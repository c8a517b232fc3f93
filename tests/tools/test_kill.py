"""Kill ``exo evaluate`` and ``exo train`` at seeded random points: no output is ever half-written.

After every ``SIGKILL`` or ``SIGTERM`` each output is absent, or the previous content, or a complete
and valid new file (the JSON parses and holds the run's numbers, the ``.rrd`` gives back the
reported RMSE, the PNGs and NPZs load, the checkpoint's weights match its sidecar). A ``SIGTERM``
also leaves no temporary file (the command turns it into an exception and cleans up, exit 143);
a ``SIGKILL`` can only leave hidden ``.NAME.XXXX.tmp.SUFFIX`` files, which never replace a target.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from _exo import exo_command, exo_env

from exo_pin.record.rerun_read import recorded_rmse_deg
from exo_pin.record.rollout import Rollout

PNG_END = b"IEND\xaeB`\x82"


def _io_temporaries(folder: Path) -> list[Path]:
    """Temporary files of :mod:`exo_pin.io` (``.NAME.XXXXXXXX.tmp.SUFFIX``) under ``folder``."""
    return [p for p in folder.rglob(".*") if ".tmp" in p.name]


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        exo_command(*args),
        env=exo_env(PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _kill_after(proc: subprocess.Popen[str], delay: float, sig: signal.Signals) -> str:
    """Send ``sig`` ``delay`` seconds from now (if still running); return the child's stderr."""
    try:
        proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    return err


# --- exo evaluate ------------------------------------------------------------------------------
def _check_evaluate_outputs(out: Path, reference: dict, old_json: dict) -> str:
    """Every output is the old one or a complete new one; returns which the JSON is."""
    data = json.loads((out / "eval.json").read_text())
    if data != old_json:
        assert data["controllers"] == reference["controllers"]
    rmse = reference["controllers"]["pd"]["rmse_deg"]
    recorded = recorded_rmse_deg(out / "eval.rrd", ["pd_ep00", "pd_ep01"])
    np.testing.assert_allclose(recorded, [rmse["hip"], rmse["knee"]], rtol=1e-9)
    for png in ("fig4_tracking.png", "fig5_tracking_error.png"):
        blob = (out / "plots" / png).read_bytes()
        assert blob.startswith(b"\x89PNG\r\n\x1a\n") and blob.endswith(PNG_END), png
    for i in range(2):
        assert len(Rollout.load(out / "ro" / f"pd_{i:03d}.npz")) > 0
    return "old" if data == old_json else "new"


@pytest.mark.slow
def test_killing_exo_evaluate_never_leaves_a_half_written_output(tmp_path: Path) -> None:
    rng = random.Random(20261215)
    out = tmp_path
    args = [
        "evaluate",
        "--controllers",
        "pd",
        "--subjects",
        "2",
        "--duration",
        "0.3",
        "--json",
        str(out / "eval.json"),
        "--rrd",
        str(out / "eval.rrd"),
        "--plots",
        str(out / "plots"),
        "--rollouts",
        str(out / "ro"),
    ]
    # a complete run: the reference numbers, and the time its writes take
    proc = _start(args)
    assert proc.stdout is not None
    t0 = time.monotonic()
    t_table = None
    for line in proc.stdout:
        if line.startswith("pd ") and t_table is None:
            t_table = time.monotonic()
    assert proc.wait(timeout=300) == 0, proc.stderr.read() if proc.stderr else ""
    t_end = time.monotonic()
    assert t_table is not None
    reference = json.loads((out / "eval.json").read_text())
    old_json = {"old": "a previous run's result"}
    seen = set()
    for trial in range(4):
        (out / "eval.json").write_text(json.dumps(old_json))
        sig = (signal.SIGKILL, signal.SIGTERM)[trial % 2]
        # half of the kills in the writing phase (after the table), half anywhere
        if trial < 2:
            delay = (t_table - t0) + rng.uniform(0.0, 1.2 * (t_end - t_table))
        else:
            delay = rng.uniform(0.5, t_end - t0)
        err = _kill_after(_start(args), delay, sig)
        seen.add(_check_evaluate_outputs(out, reference, old_json))
        temporaries = _io_temporaries(out)
        if sig == signal.SIGTERM:
            assert not temporaries, (delay, [p.name for p in temporaries])
            assert "Traceback" not in err, err
        for tmp in temporaries:  # a SIGKILL's leftovers: hidden, never a target
            assert tmp.name.startswith("."), tmp
            tmp.unlink()
        (out / "eval.json").write_text(json.dumps(old_json))
    assert seen <= {"old", "new"}


def test_sigterm_during_a_write_exits_143_and_removes_the_temporary(tmp_path: Path) -> None:
    """A deterministic point: the command is inside ``atomic_path`` when SIGTERM arrives."""
    script = (
        "import os, signal, sys, time\n"
        "from pathlib import Path\n"
        "from exo_pin.io import atomic_path\n"
        "from tools.errors import call\n"
        "def work():\n"
        "    with atomic_path(Path(sys.argv[1])) as tmp:\n"
        "        tmp.write_text('half')\n"
        "        print('writing', flush=True)\n"
        "        time.sleep(60)\n"
        "    return 0\n"
        "sys.exit(call('exo test', work))\n"
    )
    target = tmp_path / "out.json"
    target.write_text('{"old": 1}')
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(target)],
        env=exo_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline() == "writing\n"
    assert len(_io_temporaries(tmp_path)) == 1
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err.strip() == "exo test: terminated"
    assert json.loads(target.read_text()) == {"old": 1}
    assert _io_temporaries(tmp_path) == []


# --- exo train ---------------------------------------------------------------------------------
TINY_TRAIN = {
    "init_random_frames": 10,
    "episode_duration": 0.2,
    "batch_size": 8,
    "buffer_size": 1000,
    "actor_hidden": [8],
    "critic_hidden": [8],
    "eval_every": 2,
    "eval_episodes": 1,
    "checkpoint_every": 1,
}


def _check_run_folder(out: Path) -> None:
    """Every file of a (possibly killed) training run folder is complete and valid."""
    from controllers.learning.checkpoint import load_checkpoint

    for path in out.rglob("*"):
        if path.name.startswith(".") or ".tmp" in path.parts[-1] or not path.is_file():
            continue
        if any(part.endswith((".tmp", ".old")) for part in path.relative_to(out).parts[:-1]):
            continue  # resume.tmp/ is being built; resume.old/ is the previous complete state
        if "buffer" in path.relative_to(out).parts:
            continue  # the replay buffer's memory maps (torchrl's own format)
        if path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".jsonl":
            for line in path.read_text().splitlines():
                json.loads(line)
        elif path.suffix == ".pt":
            torch.load(path, map_location="cpu", weights_only=True)
    if (out / "td3_sparse.pt").exists():
        load_checkpoint(out / "td3_sparse.pt")  # the weights match the sidecar's sha256


@pytest.mark.slow
def test_killing_exo_train_never_leaves_a_half_written_output(tmp_path: Path) -> None:
    """A complete tiny run gives its duration; then runs in fresh folders are killed at seeded
    random points of that duration (each kill can land in a checkpoint, resume or log write)."""
    rng = random.Random(7)
    sets = [x for k, v in TINY_TRAIN.items() for x in ("--set", f"{k}={json.dumps(v)}")]

    def command(out: Path) -> list[str]:
        return ["train", "td3", "--steps", "120", "--out", str(out), "--no-progress", *sets]

    t0 = time.monotonic()
    proc = _start(command(tmp_path / "complete"))
    _, err = proc.communicate(timeout=600)
    duration = time.monotonic() - t0
    assert proc.returncode == 0, err
    _check_run_folder(tmp_path / "complete")
    assert (tmp_path / "complete" / "td3_sparse.pt").is_file()
    for trial in range(4):
        out = tmp_path / f"killed{trial}"
        sig = (signal.SIGKILL, signal.SIGTERM)[trial % 2]
        err = _kill_after(_start(command(out)), rng.uniform(0.3, 1.0) * duration, sig)
        assert "Traceback" not in err, err
        _check_run_folder(out)
        if sig == signal.SIGTERM:
            assert not _io_temporaries(out), [p.name for p in _io_temporaries(out)]
