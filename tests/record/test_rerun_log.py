"""Rerun recordings: what is written is read back unchanged with ``rerun.chunk.RrdReader``."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from rerun.chunk import RrdReader

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import default_subject, subject_from_anthropometry
from exo_pin.model.urdf_gen import generate_urdf
from exo_pin.record.pd_rollout import simulate_pd_rollout
from exo_pin.record.rerun_layout import (
    LEG_RATE,
    LEG_SPACING,
    PAIR_SERIES,
    ROOT,
    TIMELINE,
    TORQUE_SERIES,
)
from exo_pin.record.rerun_log import leg_steps, record_rollouts, time_ns
from exo_pin.record.rerun_read import read_time_series, recorded_rmse_deg
from exo_pin.record.rollout import Rollout


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def rollouts(model) -> dict[str, Rollout]:
    pd = simulate_pd_rollout(1.0, model=model, seed=1, controller="pd")
    adaptive = simulate_pd_rollout(1.0, model=model, seed=2, adaptive=True, controller="adaptive")
    # Limit events at known steps (the rollout is data: the recording must reproduce it).
    clip = pd.velocity_clip.copy()
    clip[100:105, 0] = True
    clip[300, 1] = True
    rom = pd.rom_exit.copy()
    rom[-1] = True
    applied = pd.tau_applied.copy()
    applied[50:53, 1] = 0.5 * applied[50:53, 1] + 1.0
    pd = dataclasses.replace(pd, velocity_clip=clip, rom_exit=rom, tau_applied=applied)
    return {"pd": pd, "adaptive": adaptive}


@pytest.fixture(scope="module")
def recording(tmp_path_factory, rollouts, model):
    path = tmp_path_factory.mktemp("rec") / "two.rrd"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Rerun warns (RerunWarning) about ambiguous input
        record_rollouts(rollouts, path, model=model)
    return path


@pytest.fixture(scope="module")
def series(recording):
    return read_time_series(recording)


def test_every_signal_is_read_back_unchanged_on_the_same_times(series, rollouts) -> None:
    groups = {
        "angle": ("q_des", "q"),
        "velocity": ("v_des", "v"),
        "torque": ("tau_cmd", "tau_applied", "tau_human", "tau_dist"),
    }
    assert groups["angle"] == tuple({"desired": "q_des", "actual": "q"}[s] for s in PAIR_SERIES)
    assert len(TORQUE_SERIES) == len(groups["torque"])
    for name, rollout in rollouts.items():
        ns = time_ns(rollout)
        assert np.array_equal(ns, np.round(rollout.time * 1e9).astype(np.int64))
        for j, joint in enumerate(JOINTS):
            for group, keys in groups.items():
                times, values = series[f"{ROOT}/{name}/{joint}/{group}"]
                assert np.array_equal(times, ns), (name, joint, group)
                assert values.shape == (len(rollout), len(keys))
                for column, key in enumerate(keys):
                    np.testing.assert_array_equal(values[:, column], getattr(rollout, key)[:, j])
        times, values = series[f"{ROOT}/{name}/error"]  # columns hip, knee
        assert np.array_equal(times, ns)
        np.testing.assert_array_equal(values, rollout.q_des - rollout.q)
        times, values = series[f"{ROOT}/{name}/reward"]
        assert np.array_equal(times, ns)
        np.testing.assert_array_equal(values[:, 0], rollout.reward)
    seconds = series[f"{ROOT}/pd/hip/angle"][0] / 1e9
    assert np.allclose(seconds, rollouts["pd"].time, rtol=0, atol=1e-12)


def test_scale_is_recorded_only_where_finite(series, rollouts) -> None:
    adaptive = rollouts["adaptive"]
    for j, joint in enumerate(JOINTS):
        times, values = series[f"{ROOT}/adaptive/{joint}/scale"]
        assert np.array_equal(times, time_ns(adaptive))
        np.testing.assert_array_equal(values[:, 0], adaptive.scale[:, j])
        assert f"{ROOT}/pd/{joint}/scale" not in series  # all NaN: no series at all


def test_rmse_recomputed_from_the_recording_equals_the_rollouts(recording, series, rollouts):
    for name, rollout in rollouts.items():
        np.testing.assert_allclose(
            recorded_rmse_deg(recording, name), rollout.rmse_deg(), rtol=1e-12, atol=0
        )
        # Independently, from the recorded error series.
        errors = series[f"{ROOT}/{name}/error"][1]
        np.testing.assert_allclose(
            np.degrees(np.sqrt(np.mean(errors**2, axis=0))), rollout.rmse_deg(), rtol=1e-12
        )
    assert not np.allclose(rollouts["pd"].rmse_deg(), rollouts["adaptive"].rmse_deg())
    pooled = np.vstack([r.error for r in rollouts.values()])  # as the evaluation pools episodes
    np.testing.assert_allclose(
        recorded_rmse_deg(recording, ["pd", "adaptive"]),
        np.degrees(np.sqrt(np.mean(pooled**2, axis=0))),
        rtol=1e-12,
    )
    with pytest.raises(CheckpointError, match=r"controllers in it: \['adaptive', 'pd'\]"):
        recorded_rmse_deg(recording, "td3")


def test_limit_events_are_markers_at_their_times(recording, series, rollouts) -> None:
    pd = rollouts["pd"]
    ns = time_ns(pd)
    times, values = series[f"{ROOT}/pd/hip/velocity/clip"]
    assert np.array_equal(times, ns[100:105])
    np.testing.assert_array_equal(values[:, 0], pd.v[100:105, 0])
    times, values = series[f"{ROOT}/pd/knee/velocity/clip"]
    assert np.array_equal(times, ns[[300]])
    for j, joint in enumerate(JOINTS):
        times, values = series[f"{ROOT}/pd/{joint}/angle/rom_exit"]
        assert np.array_equal(times, ns[[-1]])
        assert values[0, 0] == pd.q[-1, j]
    times, values = series[f"{ROOT}/pd/knee/torque/limited"]
    assert np.array_equal(times, ns[50:53])
    np.testing.assert_array_equal(values[:, 0], pd.tau_applied[50:53, 1])
    assert f"{ROOT}/pd/hip/torque/limited" not in series
    assert not any(k.startswith(f"{ROOT}/adaptive") and k.endswith("clip") for k in series)
    log = read_time_series(recording, "TextLog:text")[f"{ROOT}/pd/events"]
    assert np.array_equal(log[0], ns[[100, 300, len(pd) - 1]])  # clip onsets, then the ROM exit
    assert log[1][0, 0].startswith("hip velocity clipped")
    assert log[1][1, 0].startswith("knee velocity clipped")
    assert log[1][2, 0].startswith("range of motion left")


def _rotate(quaternion: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Rotate vectors (T, 3) by unit quaternions (T, 4) xyzw."""
    u, w = quaternion[:, :3], quaternion[:, 3:]
    t = 2.0 * np.cross(u, vector)
    return vector + w * t + np.cross(u, t)


def test_leg_link_poses_give_pinocchio_forward_kinematics(recording, rollouts, model) -> None:
    translations = read_time_series(recording, "Transform3D:translation")
    quaternions = read_time_series(recording, "Transform3D:quaternion")
    ankle_in_shank = np.array([0.0, 0.0, -model.parameters.l_s])
    for name, rollout in rollouts.items():
        steps = leg_steps(rollout, LEG_RATE)
        assert steps[1] == 5 and steps[-1] == len(rollout) - 1  # 100 Hz of a 500 Hz rollout
        for part, q in (("leg", rollout.q), ("leg_desired", rollout.q_des)):
            thigh, shank = f"{ROOT}/{name}/{part}/thigh", f"{ROOT}/{name}/{part}/thigh/shank"
            assert np.array_equal(translations[thigh][0], time_ns(rollout)[steps])
            q_thigh, q_shank = quaternions[thigh][1], quaternions[shank][1]
            knee = translations[thigh][1] + _rotate(q_thigh, translations[shank][1])
            ankle_local = _rotate(q_shank, np.broadcast_to(ankle_in_shank, knee.shape))
            ankle = knee + _rotate(q_thigh, ankle_local)
            expected = np.array([model.points(qk) for qk in q[steps]])  # (T, 3 points, (x, z))
            np.testing.assert_allclose(knee[:, [0, 2]], expected[:, 1], atol=2e-6)
            np.testing.assert_allclose(ankle[:, [0, 2]], expected[:, 2], atol=2e-6)
            np.testing.assert_allclose(ankle[:, 1], 0.0, atol=1e-6)
        assert f"{ROOT}/{name}/leg" not in translations  # the side-by-side offset is static
    static = {c.entity_path: c for c in RrdReader(recording).stream().to_chunks() if c.is_static}
    legs = [static[f"{ROOT}/{n}/leg"].to_record_batch() for n in rollouts]
    xs = [b.column("Transform3D:translation").to_pylist()[0][0][0] for b in legs]
    assert xs == pytest.approx([0.0, LEG_SPACING])
    # The URDF's shapes sit on the link entities: the hip sphere on the root, cylinders below.
    assert legs[0].column("Ellipsoids3D:half_sizes").to_pylist()[0] == [pytest.approx([0.07] * 3)]
    for link, length in (("thigh", model.parameters.l_t), ("thigh/shank", model.parameters.l_s)):
        cylinder = static[f"{ROOT}/pd/leg/{link}"].to_record_batch()
        assert cylinder.column("Cylinders3D:lengths").to_pylist()[0] == [pytest.approx(length)]
        centre = cylinder.column("Cylinders3D:centers").to_pylist()[0][0]
        assert centre == pytest.approx([0.0, 0.0, -length / 2])


def test_the_leg_can_be_posed_at_every_sample(tmp_path, rollouts) -> None:
    pd = rollouts["pd"]
    path = record_rollouts({"pd": pd}, tmp_path / "all.rrd", leg_rate=None, desired_leg=False)
    times = read_time_series(path, "Transform3D:quaternion")[f"{ROOT}/pd/leg/thigh/shank"][0]
    assert np.array_equal(times, time_ns(pd))
    with pytest.raises(ParameterError, match="leg_rate=0"):
        record_rollouts({"pd": pd}, tmp_path / "bad.rrd", leg_rate=0)
    assert not (tmp_path / "bad.rrd").exists()


def test_styling_is_static_and_the_blueprint_is_stored(recording) -> None:
    reader = RrdReader(recording)
    assert len(reader.blueprints()) == 1
    assert reader.recordings()[0].application_id == "exo_pin"
    chunks = reader.stream().to_chunks()
    styled = {
        c.entity_path: c.to_record_batch().column("SeriesLines:names").to_pylist()[0]
        for c in chunks
        if c.is_static and "SeriesLines:names" in c.to_record_batch().schema.names
    }
    assert styled[f"{ROOT}/pd/hip/angle"] == ["pd desired", "pd actual"]
    assert styled[f"{ROOT}/adaptive/knee/torque"] == [f"adaptive {s}" for s in TORQUE_SERIES]
    timed = [c for c in chunks if not c.is_static]
    assert all(c.timeline_names == [TIMELINE] for c in timed)
    meta = next(c for c in chunks if c.entity_path == f"{ROOT}/pd/meta").to_record_batch()
    assert json.loads(meta.column("TextDocument:text").to_pylist()[0][0])["controller"] == "pd"


def test_sequence_names_come_from_meta_and_are_made_unique(tmp_path, rollouts) -> None:
    path = record_rollouts(
        [rollouts["pd"], rollouts["pd"], rollouts["adaptive"]],
        tmp_path / "seq.rrd",
        desired_leg=False,
    )
    names = {k.split("/")[2] for k in read_time_series(path)}
    assert names == {"pd", "pd_2", "adaptive"}
    assert not any("leg_desired" in k for k in read_time_series(path, "Transform3D:quaternion"))


def test_bad_arguments_are_refused_and_leave_no_file(tmp_path, rollouts, model) -> None:
    out = tmp_path / "bad.rrd"
    with pytest.raises(ParameterError, match="controller name 'my pd'"):
        record_rollouts({"my pd": rollouts["pd"]}, out)
    with pytest.raises(ParameterError, match="empty"):
        record_rollouts([], out)
    with pytest.raises(ParameterError, match=r"rollouts\['x'\] is a dict; expected Rollout"):
        record_rollouts({"x": {}}, out)
    with pytest.raises(ParameterError, match="not both"):
        record_rollouts(rollouts, out, model=model, urdf_text=model.urdf)
    with pytest.raises(CheckpointError, match="does not exist"):
        record_rollouts(rollouts, tmp_path / "missing_dir" / "x.rrd")
    assert list(tmp_path.iterdir()) == []


def test_another_urdf_draws_another_leg(tmp_path, rollouts) -> None:
    tall = subject_from_anthropometry(90.0, 1.95)
    assert tall.l_t != default_subject().l_t
    path = record_rollouts(
        {"pd": rollouts["pd"]}, tmp_path / "tall.rrd", urdf_text=generate_urdf(tall)
    )
    knee = read_time_series(path, "Transform3D:translation")[f"{ROOT}/pd/leg/thigh/shank"][1]
    np.testing.assert_allclose(knee[0], [0.0, 0.0, -tall.l_t], atol=1e-6)


def test_each_rollout_can_have_its_own_leg(tmp_path, rollouts, model) -> None:
    tall = load_model(subject_from_anthropometry(90.0, 1.95))
    path = record_rollouts(
        rollouts, tmp_path / "two_legs.rrd", model={"pd": model, "adaptive": tall}
    )
    knees = read_time_series(path, "Transform3D:translation")
    for name, leg in (("pd", model), ("adaptive", tall)):
        knee = knees[f"{ROOT}/{name}/leg/thigh/shank"][1][0]
        np.testing.assert_allclose(knee, [0.0, 0.0, -leg.parameters.l_t], atol=1e-6)
    path = record_rollouts(list(rollouts.values()), tmp_path / "seq.rrd", model=[tall, model])
    knee = read_time_series(path, "Transform3D:translation")[f"{ROOT}/pd/leg/thigh/shank"][1][0]
    np.testing.assert_allclose(knee, [0.0, 0.0, -tall.parameters.l_t], atol=1e-6)
    with pytest.raises(ParameterError, match=r"model has no leg for \['adaptive'\]"):
        record_rollouts(rollouts, tmp_path / "x.rrd", model={"pd": model})
    with pytest.raises(ParameterError, match="model has 1 legs for 2 rollouts"):
        record_rollouts(rollouts, tmp_path / "x.rrd", model=[model])
    with pytest.raises(ParameterError, match="model is a str; expected ExoLegModel"):
        record_rollouts(rollouts, tmp_path / "x.rrd", model={"pd": model, "adaptive": "tall"})
    assert not (tmp_path / "x.rrd").exists()


def test_truncated_or_foreign_rrd_gives_a_clear_error(tmp_path, recording) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"cut\.rrd' is truncated or not an \.rrd"):
        read_time_series(cut)
    other = tmp_path / "other.rrd"
    other.write_bytes(b"not a recording at all")
    with pytest.raises(CheckpointError, match="truncated or not an .rrd"):
        read_time_series(other)
    with pytest.raises(CheckpointError, match="does not exist"):
        read_time_series(tmp_path / "nothing.rrd")


def test_the_residual_adapters_added_torque_is_recorded_and_read_back(tmp_path, model) -> None:
    """``exo evaluate --rrd`` of the residual adapter: its residual torque ``r`` (the rollout's
    ``residual`` extra) under ``<joint>/residual``, equal to what the adapter added; PD has none."""
    from controllers.evaluation import run_episode
    from controllers.registry import make_controller
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.4))
    adapter = make_controller("td3_residual")
    residual = run_episode(env, adapter, 3)
    pd = run_episode(env, make_controller("pd"), 3)
    r = residual.extras["residual"]
    assert r.shape == (len(residual), 2) and "residual" not in pd.extras
    limit = np.asarray(env.config.device.torque_limit)
    bound = adapter.bounds[1]  # type: ignore[attr-defined]  # the residual's, x the limit
    assert bound == pytest.approx(0.45)
    assert np.all(np.abs(r) <= bound * limit + 1e-9) and np.abs(r).max() > 0.1
    path = tmp_path / "residual.rrd"
    record_rollouts({"td3_residual": residual, "pd": pd}, path, model=model)
    series = read_time_series(path)
    for j, joint in enumerate(JOINTS):
        times, values = series[f"{ROOT}/td3_residual/{joint}/residual"]
        assert np.array_equal(times, time_ns(residual))
        np.testing.assert_allclose(values[:, 0], r[:, j], rtol=1e-6, atol=1e-6)
        assert f"{ROOT}/pd/{joint}/residual" not in series
