"""``exo playback``: saved rollouts become a recording; bad files fail clearly, writing nothing."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from exo_pin.model.leg import load_model
from exo_pin.model.parameters import subject_from_anthropometry
from exo_pin.record.pd_rollout import simulate_pd_rollout
from exo_pin.record.rerun_log import ROOT, time_ns
from exo_pin.record.rerun_read import read_time_series, recorded_rmse_deg
from exo_pin.record.rollout import Rollout
from tools import cli, playback


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, tuple[Rollout, object]]:
    folder = tmp_path_factory.mktemp("runs")
    model = load_model()
    out = {}
    for name, adaptive in (("pd", False), ("adaptive", True)):
        rollout = simulate_pd_rollout(0.5, model=model, seed=3, adaptive=adaptive, controller=name)
        out[name] = (rollout, rollout.save(folder / f"{name}_run.npz"))
    return out


@pytest.fixture()
def headless(monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def test_playback_turns_saved_rollouts_into_one_recording(tmp_path, saved, headless, capsys):
    out = tmp_path / "compare.rrd"
    paths = [str(p) for _, p in saved.values()]
    assert cli.main(["playback", *paths, "--rrd", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    series = read_time_series(out)
    for name, (rollout, _) in saved.items():
        times, values = series[f"{ROOT}/{name}/knee/angle"]
        assert np.array_equal(times, time_ns(rollout))
        np.testing.assert_array_equal(values, np.stack([rollout.q_des[:, 1], rollout.q[:, 1]], 1))
        np.testing.assert_allclose(recorded_rmse_deg(out, name), rollout.rmse_deg(), rtol=1e-12)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["compare.rrd"]


def test_headless_without_rrd_writes_next_to_the_first_rollout(saved, headless) -> None:
    _, path = saved["pd"]
    target = path.with_suffix(".rrd")
    assert playback.main([str(path)]) == 0
    assert target.is_file()
    assert f"{ROOT}/pd/hip/torque" in read_time_series(target)


def test_names_fall_back_to_the_file_name_and_are_unique(tmp_path, saved, headless) -> None:
    rollout, _ = saved["pd"]
    anonymous = Rollout(**{**rollout.__dict__, "meta": {"control_dt": 0.002}})
    a = anonymous.save(tmp_path / "trial 1.npz")
    out = tmp_path / "out.rrd"
    assert playback.main([str(a), str(a), "--rrd", str(out)]) == 0
    names = {k.split("/")[2] for k in read_time_series(out)}
    assert names == {"trial_1", "trial_1_2"}


def test_each_rollout_is_drawn_with_its_own_subject(tmp_path, saved, headless, capsys) -> None:
    rollout, _ = saved["pd"]
    tall = subject_from_anthropometry(95.0, 1.98)
    params = {k: v for k, v in tall.as_dict().items() if k != "name"}
    own = Rollout(**{**rollout.__dict__, "meta": {**rollout.meta, "subject_parameters": params}})
    a = own.save(tmp_path / "own.npz")
    out = tmp_path / "own.rrd"
    assert playback.main([str(a), str(saved["adaptive"][1]), "--rrd", str(out)]) == 0
    knees = read_time_series(out, "Transform3D:translation")
    knee = knees[f"{ROOT}/pd/leg/thigh/shank"][1][0]
    np.testing.assert_allclose(knee, [0.0, 0.0, -tall.l_t], atol=1e-6)
    default = knees[f"{ROOT}/adaptive/leg/thigh/shank"][1][0]
    np.testing.assert_allclose(default, [0.0, 0.0, -load_model().parameters.l_t], atol=1e-6)
    broken = Rollout(**{**rollout.__dict__, "meta": {"subject_parameters": {"m_t": 9.0}}})
    b = broken.save(tmp_path / "broken.npz")
    _assert_fails([str(b), "--rrd", str(tmp_path / "b.rrd")], capsys, "subject_parameters")
    assert not (tmp_path / "b.rrd").exists()


def test_display_detection(headless, monkeypatch) -> None:
    assert not playback.has_display()
    assert playback.has_display({"DISPLAY": ":0"})
    assert playback.has_display({"WAYLAND_DISPLAY": "wayland-0"})
    assert not playback.has_display({"DISPLAY": ""})


def _assert_fails(args: list[str], capsys, *fragments: str) -> None:
    assert playback.main(args) == 2
    err = capsys.readouterr().err
    for fragment in fragments:
        assert fragment in err, err


def test_missing_file_fails_with_exit_2_and_writes_nothing(tmp_path, saved, headless, capsys):
    out = tmp_path / "x.rrd"
    good = str(saved["pd"][1])
    _assert_fails(
        [good, str(tmp_path / "nope.npz"), "--rrd", str(out)],
        capsys,
        "error: rollout file",
        "nope.npz",
        "does not exist",
    )
    assert list(tmp_path.iterdir()) == []


def test_truncated_file_fails_with_exit_2_and_writes_nothing(tmp_path, saved, headless, capsys):
    data = saved["pd"][1].read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 3])
    out = tmp_path / "x.rrd"
    _assert_fails([str(cut), "--rrd", str(out)], capsys, "cut.npz", "truncated or not an NPZ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.npz"]


def test_wrong_schema_fails_with_exit_2(tmp_path, saved, headless, capsys) -> None:
    rollout, _ = saved["pd"]
    lacking = tmp_path / "lacking.npz"
    arrays = {"time": rollout.time, "q": rollout.q, "meta": np.array(json.dumps({}))}
    np.savez(lacking, **arrays)
    _assert_fails([str(lacking), "--no-spawn"], capsys, "lacking.npz", "lacks arrays", "'q_des'")
    future = tmp_path / "future.npz"
    rollout.save(future)
    with zipfile.ZipFile(future) as zf:
        contents = {n: zf.read(n) for n in zf.namelist()}
    np.save(tmp_path / "meta.npy", np.array(json.dumps({"schema_version": 99})))
    contents["meta.npy"] = (tmp_path / "meta.npy").read_bytes()
    with zipfile.ZipFile(future, "w") as zf:
        for name, blob in contents.items():
            zf.writestr(name, blob)
    _assert_fails([str(future)], capsys, "schema_version=99", "expected 1")
    full = {k: getattr(rollout, k) for k in ("time", "q_des", "v_des", "q", "v", "a", "tau_cmd")}
    full.update({k: getattr(rollout, k) for k in ("tau_applied", "tau_human", "tau_dist")})
    full.update(scale=rollout.scale, reward=rollout.reward, rom_exit=rollout.rom_exit)
    full.update(velocity_clip=rollout.velocity_clip, meta=np.array(json.dumps(["x"])))
    listed = tmp_path / "listed.npz"
    np.savez(listed, **full)
    _assert_fails([str(listed)], capsys, "listed.npz", "'meta' is a JSON list")
    full.update(q=np.zeros((len(rollout), 3)), meta=np.array(json.dumps({"schema_version": 1})))
    shaped = tmp_path / "shaped.npz"
    np.savez(shaped, **full)
    _assert_fails([str(shaped)], capsys, "shaped.npz", "'q' has shape", "expected")
    assert not (tmp_path / "future.rrd").exists() and not (tmp_path / "lacking.rrd").exists()


def test_contradictory_flags_and_a_bad_urdf(tmp_path, saved, headless, capsys) -> None:
    good = str(saved["pd"][1])
    _assert_fails([good, "--spawn", "--no-spawn"], capsys, "contradict")
    _assert_fails(
        [good, "--urdf", str(tmp_path / "none.urdf"), "--rrd", str(tmp_path / "o.rrd")],
        capsys,
        "none.urdf",
        "does not exist",
    )
    assert not (tmp_path / "o.rrd").exists()
