"""Meshcat viewer: a real server on loopback, timeouts, the animation, a headless-Chromium page."""

from __future__ import annotations

import base64
import dataclasses
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from PIL import Image

from exo_pin.exceptions import ShapeError
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import subject_from_anthropometry
from exo_pin.record.meshcat_view import LegViewer, MeshcatServer, ViewerError, connect, export_html
from exo_pin.record.pd_rollout import simulate_pd_rollout
from tools import cli

CHROMIUM = shutil.which("chromium")
#: The URDF's "shell" material (0.2, 0.45, 0.8), which Meshcat shades.
LEG_BLUE = np.array([51, 115, 204])


@pytest.fixture(scope="module")
def server():
    with MeshcatServer(timeout=20.0) as running:
        yield running


@pytest.fixture(scope="module")
def rollout():
    return simulate_pd_rollout(0.4, seed=4)


def _commands(html: str) -> list[dict]:
    """The meshcat drawing commands embedded (base64 msgpack) in a static page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _screenshot(html: Path, png: Path, profile: Path) -> np.ndarray:
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--window-size=640,480",
        "--virtual-time-budget=3000",
        f"--screenshot={png}",
        html.as_uri(),
    ]
    subprocess.run(command, check=True, timeout=120, capture_output=True)
    return np.asarray(Image.open(png).convert("RGB"), dtype=int)


def _leg_pixels(image: np.ndarray) -> np.ndarray:
    """Mask of pixels of the leg's (shaded) blue: blue dominant and saturated."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (b > 120) & (b - r > 60) & (b - g > 35)


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run does)")
def test_headless_chromium_draws_the_leg_where_it_should_be(tmp_path, server) -> None:
    viewer = LegViewer(server.connect())
    pages = {}
    for name, q in (("hanging", [0.0, 0.0]), ("flexed", [1.2, 0.3])):
        viewer.show(q)
        pages[name] = viewer.static_html()
    viewer.visualizer["exo_leg"].delete()
    pages["empty"] = viewer.static_html()
    masks = {}
    for name, html in pages.items():
        (tmp_path / f"{name}.html").write_text(html)
        image = _screenshot(tmp_path / f"{name}.html", tmp_path / f"{name}.png", tmp_path / name)
        assert image.shape == (480, 640, 3)
        masks[name] = _leg_pixels(image)
    assert masks["empty"].sum() < 20, "the page without the leg has leg-coloured pixels"
    for name in ("hanging", "flexed"):
        assert masks[name].sum() > 800, f"{name}: only {masks[name].sum()} leg pixels drawn"
    rows, cols = np.nonzero(masks["hanging"])
    assert cols.max() - cols.min() < 0.4 * (rows.max() - rows.min())  # a vertical leg
    # Hip flexion swings the leg forward, which the side view shows to the right.
    assert np.nonzero(masks["flexed"])[1].mean() > cols.mean() + 40


def test_animation_keyframes_follow_forward_kinematics(server, rollout) -> None:
    viewer = LegViewer(server.connect())
    fps = 25.0
    animation = viewer.animate(rollout, fps=fps)
    n_frames = int(np.floor((rollout.time[-1] - rollout.time[0]) * fps + 1e-9)) + 1
    assert n_frames == 10
    model, geoms = viewer.leg.model, viewer.visual_model
    data, gdata = model.createData(), pin.GeometryData(geoms)
    shank = next(g for g in geoms.geometryObjects if g.name.startswith("shank"))
    clip = next(c for p, c in animation.clips.items() if str(p.lower()).endswith(shank.name))
    track = clip.tracks["position"]
    assert clip.fps == fps and track.frames == list(range(n_frames))
    for frame, position in zip(track.frames, track.values, strict=True):
        step = int(np.round(frame / fps / 0.002))
        pin.forwardKinematics(model, data, rollout.q[step])
        pin.updateGeometryPlacements(model, data, geoms, gdata)
        expected = gdata.oMg[geoms.getGeometryId(shank.name)].translation
        np.testing.assert_allclose(position, expected, atol=1e-12)
    commands = _commands(viewer.static_html())
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1 and animations[0]["options"]["play"] is True
    assert {a["clip"]["fps"] for a in animations[0]["animations"]} == {fps}
    with pytest.raises(ShapeError, match="must be 2 finite angles"):
        viewer.show([0.1, np.nan])


def test_export_html_writes_a_standalone_page(tmp_path, rollout) -> None:
    out = export_html(tmp_path / "leg.html", rollout, fps=10.0, model=load_model())
    html = out.read_text()
    assert html.lstrip().startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in html
    assert "http://" not in html.split("<script>")[0]  # nothing fetched from a server
    types = [c["type"] for c in _commands(html)]
    assert types.count("set_object") >= 3 and "set_animation" in types
    assert sorted(p.name for p in tmp_path.iterdir()) == ["leg.html"]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_an_unreachable_server_times_out_instead_of_hanging() -> None:
    url = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    with pytest.raises(ViewerError, match=rf"{url} did not answer within 0.5 s"):
        connect(url, timeout=0.5)
    assert time.monotonic() - start < 5.0


def test_a_server_that_dies_mid_session_gives_an_error(rollout) -> None:
    with MeshcatServer(timeout=20.0) as server:
        viewer = LegViewer(connect(server.zmq_url, timeout=0.5))
        server.stop()
        start = time.monotonic()
        with pytest.raises(ViewerError, match="did not answer"):
            viewer.show([0.3, 0.4])
        assert time.monotonic() - start < 5.0
        with pytest.raises(ViewerError, match="not running"):
            server.connect()


def test_the_server_process_is_stopped_even_after_an_error() -> None:
    with pytest.raises(RuntimeError, match="boom"), MeshcatServer(timeout=20.0) as server:
        proc = server.process
        assert proc is not None and proc.poll() is None
        assert server.zmq_url.startswith("tcp://127.0.0.1:")
        assert server.web_url.startswith("http://127.0.0.1:")
        raise RuntimeError("boom")
    assert proc.poll() is not None and server.process is None
    with pytest.raises(ProcessLookupError):
        os.kill(proc.pid, 0)


def test_a_server_that_does_not_start_in_time_is_killed() -> None:
    server = MeshcatServer(timeout=0.01)
    with pytest.raises(ViewerError, match="within 0.01 s"):
        server.start()
    assert server.process is None


def test_exo_view_cli(tmp_path, rollout, capsys) -> None:
    npz = rollout.save(tmp_path / "run.npz")
    out = tmp_path / "run.html"
    assert cli.main(["view", str(npz), "--html", str(out), "--fps", "10"]) == 0
    assert "set_animation" in [c["type"] for c in _commands(out.read_text())]
    assert cli.main(["view", "--q", "30", "60", "--html", str(tmp_path / "pose.html")]) == 0
    capsys.readouterr()
    assert cli.main(["view", str(tmp_path / "missing.npz"), "--html", str(out)]) == 2
    assert "missing.npz' does not exist" in capsys.readouterr().err
    assert cli.main(["view", str(npz), "--q", "1", "2"]) == 2
    assert "not both" in capsys.readouterr().err
    broken = dataclasses.replace(rollout, meta={"subject_parameters": {"m_t": -1.0}})
    bad = broken.save(tmp_path / "bad_subject.npz")
    assert cli.main(["view", str(bad), "--html", str(tmp_path / "bad.html")]) == 2
    assert "subject_parameters" in capsys.readouterr().err
    assert not (tmp_path / "bad.html").exists()


def test_a_rollout_is_shown_on_its_own_subject(tmp_path, server, rollout) -> None:
    tall = subject_from_anthropometry(95.0, 1.98)
    params = {k: v for k, v in tall.as_dict().items() if k != "name"}
    own = dataclasses.replace(rollout, meta={**rollout.meta, "subject_parameters": params})
    assert own.subject() == dataclasses.replace(tall, name=str(rollout.meta["subject"]))
    viewer = LegViewer(server.connect(), model=load_model(own.subject()))
    shank = next(n for n in viewer.node_transforms(np.zeros(2)) if n.endswith("shank_0"))
    centre = viewer.node_transforms(np.zeros(2))[shank][:3, 3]
    np.testing.assert_allclose(centre, [0.0, 0.0, -tall.l_t - tall.l_s / 2], atol=1e-9)
    assert rollout.subject() is None  # simulate_pd_rollout stores no subject_parameters
