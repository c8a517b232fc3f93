"""Hostile or broken rollout files (issue 11, probe rows 95-112): each is refused at load with one
clear line naming the array and the problem, exit 2, through ``exo playback`` and ``exo view``; a
huge array the schema does not use is never read."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from exo_pin.exceptions import CheckpointError
from exo_pin.record.pd_rollout import simulate_pd_rollout
from exo_pin.record.rollout import FLAG_ARRAYS, JOINT_ARRAYS, SCALAR_ARRAYS, Rollout
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def good() -> Rollout:
    return simulate_pd_rollout(0.2, seed=5, controller="pd")


@pytest.fixture()
def headless(monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def _arrays(rollout: Rollout, **meta: object) -> dict[str, np.ndarray]:
    arrays = {k: np.array(getattr(rollout, k)) for k in (*SCALAR_ARRAYS, *JOINT_ARRAYS)}
    arrays.update({k: np.array(getattr(rollout, k)) for k in FLAG_ARRAYS})
    arrays["meta"] = np.array(json.dumps({"schema_version": 1, **rollout.meta, **meta}))
    return arrays


def _write(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    np.savez_compressed(path, **arrays)
    return path


def _refused(capsys, argv: list[str], *parts: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: rollout file "), err
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def _both_commands(capsys, tmp_path: Path, path: Path, *parts: str) -> None:
    """``exo playback`` and ``exo view --html`` refuse the file and write nothing."""
    rrd, html = tmp_path / "out.rrd", tmp_path / "out.html"
    _refused(capsys, ["playback", str(path), "--rrd", str(rrd)], *parts)
    _refused(capsys, ["view", str(path), "--html", str(html)], *parts)
    assert not rrd.exists() and not html.exists()


def test_nan_is_refused_naming_the_array_and_index(tmp_path, good, headless, capsys) -> None:
    """Rows 101, 102: playback accepted it silently, view ended in a LinAlgError traceback."""
    arrays = _arrays(good)
    arrays["q"][7, 1] = np.nan
    path = _write(tmp_path / "n_nan.npz", arrays)
    _both_commands(capsys, tmp_path, path, "n_nan.npz", "array 'q' is NaN at index [7, 1]")


def test_nan_scale_is_the_documented_no_adapter_value(tmp_path, good) -> None:
    assert np.all(np.isnan(good.scale))
    loaded = Rollout.load(_write(tmp_path / "ok.npz", _arrays(good)))
    np.testing.assert_array_equal(loaded.q, good.q)
    arrays = _arrays(good)
    arrays["scale"][3, 0] = np.inf
    with pytest.raises(CheckpointError, match=r"array 'scale' holds inf at index \[3, 0\]"):
        Rollout.load(_write(tmp_path / "inf_scale.npz", arrays))


def test_angles_beyond_a_turn_are_refused(tmp_path, good, headless, capsys) -> None:
    """Row 103: q = 1e30 rad was played back silently."""
    arrays = _arrays(good)
    arrays["q"][:] = 1e30
    path = _write(tmp_path / "n_huge.npz", arrays)
    _both_commands(
        capsys,
        tmp_path,
        path,
        "array 'q' holds 1e+30 rad at index [0, 0], beyond any physical value (|q| <= 6.28319 rad)",
    )
    arrays = _arrays(good)
    arrays["tau_applied"][4, 0] = -2e4
    match = r"'tau_applied' holds -20000.0 N m at index \[4, 0\]"
    with pytest.raises(CheckpointError, match=match):
        Rollout.load(_write(tmp_path / "torque.npz", arrays))


def test_time_running_backwards_is_refused(tmp_path, good, headless, capsys) -> None:
    """Row 108: a reversed time axis was played back silently."""
    arrays = _arrays(good)
    arrays["time"] = arrays["time"][::-1].copy()
    path = _write(tmp_path / "n_timerev.npz", arrays)
    _both_commands(
        capsys,
        tmp_path,
        path,
        "array 'time' is not strictly increasing: time[1]=0.196 s after time[0]=0.198 s",
    )


def test_an_overflowing_subject_is_refused(tmp_path, good, headless, capsys) -> None:
    """Row 112: meta l_t = 1e300 ended in an OverflowError traceback."""
    params = {"m_t": 8.5, "m_s": 5.4, "l_t": 1e300, "l_s": 0.44}
    params.update({"l_ct": 0.18, "l_cs": 0.25, "I_t": 0.17, "I_s": 0.15})
    path = _write(tmp_path / "n_overflow.npz", _arrays(good, subject_parameters=params))
    _both_commands(
        capsys,
        tmp_path,
        path,
        "meta['subject_parameters']['l_t']=1e+300 is impossible for a leg (expected 0 < value",
    )


def test_a_subject_that_is_a_string_is_refused(tmp_path, good, headless, capsys) -> None:
    """Row 107: 'dictionary update sequence element #0' did not say what was wrong."""
    path = _write(tmp_path / "n_subjstr.npz", _arrays(good, subject_parameters="tall"))
    _both_commands(
        capsys,
        tmp_path,
        path,
        "meta['subject_parameters'] is a JSON str ('tall'); expected an object of leg parameters",
    )


def test_a_renamed_npy_is_named_as_such(tmp_path, good, headless, capsys) -> None:
    """Row 110: an .npy renamed .npz ended in 'TypeError: ... context manager'."""
    path = tmp_path / "n_isnpy.npz"
    with path.open("wb") as handle:
        np.save(handle, good.q)
    _both_commands(capsys, tmp_path, path, "is a single .npy array, not an .npz archive")


def test_an_ignored_huge_array_is_never_read(tmp_path, good) -> None:
    """Row 111: 4.1 GB of memory for a 'pad' array the schema does not have. Here a 64 MiB zero
    array: the load stays far below its size (the old load read every member)."""
    path = _write(tmp_path / "n_zipbomb.npz", {**_arrays(good), "pad": np.zeros(8 * 2**20)})
    assert path.stat().st_size < 2**20
    tracemalloc.start()
    try:
        loaded = Rollout.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(loaded.tau_cmd, good.tau_cmd)
    assert peak < 4 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_a_corrupt_ignored_member_does_not_matter(tmp_path, good, headless, capsys) -> None:
    """A member outside the schema is never decompressed: its broken data cannot fail the load."""
    path = _write(tmp_path / "extra.npz", _arrays(good))
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr("pad.npy", b"\x93NUMPY garbage that is no array at all")
    rrd = tmp_path / "extra.rrd"
    assert main(["playback", str(path), "--rrd", str(rrd)]) == 0
    assert rrd.is_file()


def test_a_header_that_promises_more_data_than_stored_is_refused(tmp_path, good, capsys) -> None:
    """A forged .npy header (16 TiB of 'q' in a few bytes) is refused before any allocation."""
    arrays = _arrays(good)
    path = _write(tmp_path / "forged.npz", arrays)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (2**40, 2)}
    )
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    members["q.npy"] = header.getvalue() + b"\0" * 64  # the header writer adds the magic
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    _refused(
        capsys,
        ["playback", str(path), "--no-spawn"],
        "array 'q' declares shape (1099511627776, 2) float64 (16.0 TiB)",
        "truncated or forged",
    )


def test_an_array_over_the_size_limit_is_refused(tmp_path, good) -> None:
    path = _write(tmp_path / "big.npz", _arrays(good))
    match = r"array 'q_des' is 1.7 KiB uncompressed, more than the 1.0 KiB limit"
    with pytest.raises(CheckpointError, match=match):
        Rollout.load(path, max_array_bytes=1024)
    assert len(Rollout.load(path)) == len(good)


def test_object_arrays_are_refused_without_unpickling(tmp_path, good) -> None:
    arrays = _arrays(good)
    arrays["reward"] = np.array([object()] * len(good), dtype=object)
    path = tmp_path / "objects.npz"
    np.savez(path, **arrays)
    with pytest.raises(CheckpointError, match=r"array 'reward' holds Python objects"):
        Rollout.load(path)


def test_the_real_command_exits_2_with_one_line(tmp_path, good) -> None:
    arrays = _arrays(good)
    arrays["v"][2, 0] = np.nan
    path = _write(tmp_path / "n_nan.npz", arrays)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "playback", str(path), "--no-spawn"],
        cwd=ROOT,
        env={**env, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: rollout file {str(path)!r}: array 'v' is NaN at index [2, 0]"
    ]


class _Evil:
    def __reduce__(self):  # what a pickle would run: never reached, pickles are not loaded
        return (os.system, ("echo PWNED",))


def _objects(good: Rollout, where: str) -> dict[str, np.ndarray]:
    arrays = _arrays(good)
    arrays[where] = np.array([_Evil()] * 3, dtype=object)
    return arrays


def _truncated(tmp_path: Path, good: Rollout) -> Path:
    data = good.save(tmp_path / "whole.npz").read_bytes()
    path = tmp_path / "n_trunc.npz"
    path.write_bytes(data[: len(data) // 2])
    return path


def _empty(tmp_path: Path, good: Rollout) -> Path:
    path = tmp_path / "n_empty.npz"
    with zipfile.ZipFile(path, "w"):
        pass
    return path


def _saved(name: str, change):  # type: ignore[no-untyped-def]
    def make(tmp_path: Path, good: Rollout) -> Path:
        arrays = _arrays(good)
        change(arrays, good)
        path = tmp_path / name
        np.savez(path, **arrays)
        return path

    return make


def _zero_len(arrays: dict[str, np.ndarray], good: Rollout) -> None:
    for key in list(arrays):
        if key != "meta":
            arrays[key] = arrays[key][:0]


@pytest.mark.parametrize(
    ("make", "parts"),
    [  # rows 95-100, 104-106, 109: clear before, clear still
        (_saved("n_objarray.npz", lambda a, g: a.update(q=_objects(g, "q")["q"])),
         ["array 'q' holds Python objects"]),
        (_saved("n_objextra.npz", lambda a, g: a.update(extra=_objects(g, "x")["x"])),
         ["array 'extra' holds Python objects", "pickles are never loaded"]),
        (_truncated, ["n_trunc.npz' is truncated or not an NPZ"]),
        (_empty, ["n_empty.npz' lacks arrays ['a', 'meta', 'q'"]),
        (_saved("n_missing.npz", lambda a, g: a.pop("tau_dist")), ["lacks arrays ['tau_dist']"]),
        (_saved("n_shape.npz", lambda a, g: a.update(q=np.zeros((len(g), 3)))),
         ["'q' has shape (100, 3); expected (100, 2)"]),
        (_saved("n_badmeta.npz", lambda a, g: a.update(meta=np.array("{no"))),
         ["'meta' is not JSON"]),
        (_saved("n_version.npz", lambda a, g: a.update(meta=np.array('{"schema_version": 2}'))),
         ["has schema_version=2; expected 1"]),
        (_saved("n_badsubject.npz", lambda a, g: a.update(meta=np.array(json.dumps(
            {"schema_version": 1, "subject_parameters": {"m_t": 8.0, "m_s": -1.0}})))),
         ["meta['subject_parameters']['m_s']=-1.0 is impossible for a leg"]),
    ],
)  # fmt: skip
def test_files_that_were_refused_clearly_still_are(tmp_path, good, headless, capsys, make, parts):
    path = make(tmp_path, good)
    _refused(capsys, ["playback", str(path), "--rrd", str(tmp_path / "x.rrd")], *parts)
    assert not (tmp_path / "x.rrd").exists()


def test_a_rollout_without_steps_is_refused(tmp_path, good, headless, capsys) -> None:
    """Row 109."""
    path = _saved("n_zero_len.npz", _zero_len)(tmp_path, good)
    assert main(["playback", str(path), "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert "rollout 'pd' has no steps; nothing to record" in capsys.readouterr().err
