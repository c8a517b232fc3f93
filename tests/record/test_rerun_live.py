"""``exo run --live``: the runtime's signals streamed to a real Rerun viewer process while it runs.

The viewer is Rerun's own (``rerun --test-receive --save FILE``: a headless viewer that writes
what it receives); the file is read back with ``rerun.chunk.RrdReader``.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from controllers.evaluation import evaluation_config, evaluation_seed
from controllers.runtime.session import run_virtual, standard_supervisor
from exo_pin.exceptions import ParameterError
from exo_pin.record.rerun_layout import ROOT
from exo_pin.record.rerun_live import LIVE_EVERY, LiveView
from exo_pin.record.rerun_read import read_time_series
from tools.cli import main

RERUN = Path(sys.executable).with_name("rerun")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _receiver(path: Path, port: int) -> subprocess.Popen[bytes]:
    """A headless Rerun viewer on ``port`` that saves what it receives; waits until it listens."""
    proc = subprocess.Popen(
        [str(RERUN), "--test-receive", "--save", str(path), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return proc
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"the Rerun viewer did not listen on port {port} within 30 s")


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.mark.skipif(not RERUN.exists(), reason="the rerun viewer executable is not installed")
def test_the_live_view_streams_the_runs_signals_to_a_viewer(tmp_path: Path) -> None:
    """Every tenth cycle's desired and measured angles and commanded and sent torques reach the
    viewer, on the run's time, in the recordings' layout; the run is the one without a view."""
    port, saved = _free_port(), tmp_path / "live.rrd"
    viewer = _receiver(saved, port)
    try:
        config = evaluation_config(episode_duration=0.4, encoder_bits=14)
        kwargs = dict(latency=0.002, supervisor=standard_supervisor)
        run = run_virtual(
            "pd", config, evaluation_seed(0, 0), live=f"rerun+http://127.0.0.1:{port}/proxy",
            **kwargs,
        )  # fmt: skip
        time.sleep(1.0)  # the viewer writes what it has received
    finally:
        _stop(viewer)
    series = read_time_series(saved)
    torque = series[f"{ROOT}/run_pd/hip/torque"]
    angle = series[f"{ROOT}/run_pd/knee/angle"]
    cycles = run["loop"]["cycles"]
    logged = np.arange(0, cycles, LIVE_EVERY)
    assert len(torque[0]) == len(logged) == len(angle[0])
    np.testing.assert_array_equal(torque[0], np.round(logged * 2e-3 * 1e9).astype(np.int64))
    sent = run["signals"]["tau_sent"][logged]
    np.testing.assert_allclose(torque[1][:, 1], sent[:, 0], atol=1e-12)  # [command, applied]
    np.testing.assert_allclose(
        torque[1][:, 0], run["signals"]["tau_controller"][logged][:, 0], atol=1e-12
    )
    q_des = run["rollout"].q_des[logged, 1]
    # [q_des, q]: the runtime's reference is rebuilt from leader frames of 1e-4 rad resolution
    np.testing.assert_allclose(angle[1][:, 0], q_des, atol=5e-4)
    assert np.all(np.abs(angle[1][:, 1] - run["rollout"].q[logged, 1]) < np.radians(2.0))
    quiet = run_virtual("pd", config, evaluation_seed(0, 0), **kwargs)
    np.testing.assert_array_equal(quiet["signals"]["tau_sent"], run["signals"]["tau_sent"])


def test_a_bad_live_address_is_refused_before_the_run(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ParameterError, match=r"live view address 'localhost:9876'"):
        LiveView("localhost:9876", "pd")
    assert main(["run", "--duration", "0.1", "--live", "http://x"]) == 2
    assert "expected a Rerun gRPC URL" in capsys.readouterr().err
