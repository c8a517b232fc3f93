"""Mesh paths in a URDF are confined (issue 11, probe rows 89, 90, 144): a viewer opens only meshes
inside the URDF's folder, the package's folders or example-robot-data's, and refuses any other
path with one clear line, exit 2."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from exo_pin.exceptions import ModelError
from exo_pin.model.leg import DEFAULT_URDF, load_model
from exo_pin.model.meshes import ERD_PACKAGE, _erd_share, resolve_mesh, visual_geometry
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
PELVIS = '<sphere radius="0.07"/>'
ERD_MESH = f"package://{ERD_PACKAGE}/robots/human_description/meshes/pelvis_mesh.STL"
needs_erd = pytest.mark.skipif(_erd_share() is None, reason="example-robot-data not installed")


def _urdf(folder: Path, filename: str, name: str = "u_mesh.urdf") -> Path:
    text = DEFAULT_URDF.read_text()
    assert PELVIS in text
    mesh = f'<mesh filename="{filename}" scale="0.006 0.006 0.006"/>'
    path = folder / name
    path.write_text(text.replace(PELVIS, mesh, 1))
    return path


def _refused(capsys, argv: list[str], *parts: str) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # refused at the argument parser
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error: " in lines[0], err
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


@pytest.mark.parametrize(
    ("filename", "resolved"),
    [("file:///etc/passwd", "/etc/passwd"), ("../../../../../../../../etc/passwd", "/etc/passwd")],
)
def test_view_refuses_a_mesh_outside_the_allowed_folders(tmp_path, capsys, filename, resolved):
    """Rows 89, 90: the viewer handed /etc/passwd to assimp (a traceback, after opening it)."""
    urdf = _urdf(tmp_path, filename)
    html = tmp_path / "x.html"
    line = _refused(
        capsys,
        ["view", "--urdf", str(urdf), "--html", str(html)],
        f"mesh {filename!r} resolves to {resolved!r}, outside the folders meshes may come from",
        "refusing to open it",
        str(tmp_path),
    )
    assert str(ROOT / "exo_pin" / "data") in line
    assert not html.exists()
    # The same URDF is refused wherever a model is loaded (info, playback's 3D leg).
    _refused(capsys, ["info", "--urdf", str(urdf)], "outside the folders meshes may come from")


def test_a_symbolic_link_out_of_the_folder_is_followed_and_refused(tmp_path, capsys) -> None:
    (tmp_path / "leg.stl").symlink_to("/etc/passwd")
    urdf = _urdf(tmp_path, "leg.stl")
    _refused(capsys, ["info", "--urdf", str(urdf)], "'leg.stl' resolves to '/etc/passwd'")


def test_unknown_packages_schemes_and_missing_files_are_refused(tmp_path) -> None:
    with pytest.raises(ModelError, match=r"names package 'secret'; only package://example-robot"):
        resolve_mesh("package://secret/x.stl", tmp_path)
    with pytest.raises(ModelError, match=r"'http://example.com/x.stl' has an unsupported URL"):
        resolve_mesh("http://example.com/x.stl", tmp_path)
    with pytest.raises(ModelError, match=r"'x.stl' is a relative path, but a URDF given as text"):
        resolve_mesh("x.stl", None)
    with pytest.raises(ModelError, match=r"mesh 'gone.stl' \(.*gone.stl'\) does not exist"):
        resolve_mesh("gone.stl", tmp_path)
    text = _urdf(tmp_path, "leg.stl").read_text()
    with pytest.raises(ModelError, match=r"a URDF given as text has no folder"):
        load_model(text)


@needs_erd
def test_meshes_beside_the_urdf_and_from_example_robot_data_are_drawn(tmp_path) -> None:
    share = _erd_share()
    assert share is not None
    stl = share / "robots" / "human_description" / "meshes" / "pelvis_mesh.STL"
    (tmp_path / "meshes").mkdir()
    shutil.copy(stl, tmp_path / "meshes" / "pelvis.stl")
    for filename, expected in (("meshes/pelvis.stl", tmp_path / "meshes" / "pelvis.stl"),
                               (ERD_MESH, stl.resolve())):  # fmt: skip
        leg = load_model(_urdf(tmp_path, filename))
        geometry = visual_geometry(leg.model, leg.urdf, leg.urdf_dir, leg.source)
        paths = [o.meshPath for o in geometry.geometryObjects if o.meshPath.startswith("/")]
        assert paths == [str(expected)], paths


def test_an_allowed_file_that_is_no_mesh_gives_a_clear_error(tmp_path, capsys) -> None:
    (tmp_path / "leg.stl").write_text("this is not a mesh\n")
    urdf = _urdf(tmp_path, "leg.stl")
    _refused(
        capsys,
        ["view", "--urdf", str(urdf), "--html", str(tmp_path / "x.html")],
        "Pinocchio could not build the visual geometry: Could not load resource",
        "Failed to determine STL storage representation",
    )


def test_view_refuses_a_pose_outside_the_range_of_motion(tmp_path, capsys) -> None:
    """Row 144: --q 1000 1000 (degrees) wrote a page of a leg folded 2.8 turns, exit 0.

    Beyond +-360 deg the parser refuses (``tests/tools/test_cli_errors.py``); within it, the
    leg's own range of motion.
    """
    html = tmp_path / "v.html"
    _refused(
        capsys,
        ["view", "--q", "200", "200", "--html", str(html)],
        "pose (hip, knee) = (200, 200) deg is outside the leg's range of motion: "
        "hip [-10, 110] deg, knee [0, 135] deg",
    )
    assert not html.exists()


def test_the_real_command_exits_2_with_one_line(tmp_path) -> None:
    urdf = _urdf(tmp_path, "file:///etc/passwd")
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "view", "--urdf", str(urdf), "--html", "x.html"],
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "resolves to '/etc/passwd', outside the folders" in lines[0]
    assert not (tmp_path / "x.html").exists()
