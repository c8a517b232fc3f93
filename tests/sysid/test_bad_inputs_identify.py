"""Device logs with the wrong convention or units through ``exo identify`` (issue 11, finding 7).

One simulated excitation log is written by the real command (``exo identify --save-log``), then
turned into the probe's bad logs (rows 148-150 of ``shared/reliability/bad-inputs-2026-12.tsv``):
torques on the motor side (divided by the transmission ratios), zero torques, time in
milliseconds. Before the fix the motor-side log wrote a URDF with a 1.49 kg shank (exit 0), the
zero-torque log printed a RuntimeWarning and "inf %", and the millisecond log only said
"cutoff=3.0 Hz must be in (0, 0.25) Hz".
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from exo_pin.model.leg import load_model
from tools.cli import main

HEADER = "time_s,hip_rad,knee_rad,hip_torque_nm,knee_torque_nm"
#: The default device's transmission ratios (hip, knee).
RATIOS = (4.90, 4.44)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> np.ndarray:
    path = tmp_path_factory.mktemp("log") / "d.csv"
    assert main(["identify", "--save-log", str(path), "--duration", "8"]) == 0
    return np.loadtxt(path, delimiter=",", skiprows=1)


def _write(tmp_path: Path, name: str, data: np.ndarray) -> Path:
    path = tmp_path / name
    np.savetxt(path, data, delimiter=",", header=HEADER, comments="", fmt="%.9g")
    return path


def _identify(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["identify", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_good_log_is_written(tmp_path, capsys, log):
    out = tmp_path / "ok.urdf"
    rc, _, err = _identify(capsys, "--log", str(_write(tmp_path, "d.csv", log)), "-o", str(out))
    assert rc == 0, err
    assert "far from the prior" not in err
    assert load_model(out).parameters.m_s == pytest.approx(5.575, rel=0.3)


def test_motor_side_torques_are_refused_naming_the_transmission_ratio(tmp_path, capsys, log):
    """Row 149: torque / ratio gave a 1.49 kg shank and wrote the URDF."""
    motor = log.copy()
    motor[:, 3:] /= RATIOS
    path = _write(tmp_path, "d_motortorque.csv", motor)
    out = tmp_path / "motor.urdf"
    rc, _, err = _identify(capsys, "--log", str(path), "-o", str(out))
    assert rc == 2
    assert (
        err.startswith("error: identified parameters are far from the prior")
        and err.count("\n") == 1
    )
    assert "m_s=" in err and "MZ_shank=" in err
    assert "motor-side torques" in err and "4.90 hip, 4.44 knee" in err
    assert "--accept-far-from-prior" in err
    assert not out.exists()
    # the explicit override writes it, with a warning
    rc, _, err = _identify(capsys, "--log", str(path), "-o", str(out), "--accept-far-from-prior")
    assert rc == 0 and out.is_file()
    assert "warning: m_s=" in err


def test_zero_torque_log_is_refused_without_warnings(tmp_path, capsys, log):
    """Row 148: a RuntimeWarning (divide by zero) and 'inf %' before."""
    zero = log.copy()
    zero[:, 3:] = 0.0
    path = _write(tmp_path, "d_zerotorque.csv", zero)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc, _, err = _identify(capsys, "--log", str(path))
    assert rc == 2
    assert "the hip torque is zero in every sample" in err
    assert "inf" not in err


def test_time_in_milliseconds_is_named(tmp_path, capsys, log):
    """Row 150: 'cutoff=3.0 Hz must be in (0, 0.25) Hz' before."""
    ms = log.copy()
    ms[:, 0] *= 1000.0
    rc, _, err = _identify(capsys, "--log", str(_write(tmp_path, "d_ms.csv", ms)))
    assert rc == 2
    assert "time step is 2 s (0.5 Hz)" in err and "milliseconds?" in err
