"""Implausible subjects, devices and URDFs through the real ``exo`` commands (issue 11, finding 2).

Each case writes a small bad file into ``tmp_path`` (as the probe table
``shared/reliability/bad-inputs-2026-12.tsv`` describes it, row id in the parameter) and runs
``exo urdf --params`` or ``exo info --urdf`` through :func:`tools.cli.main`, asserting exit code 2
and a one-line error naming the value. Before the fix every one of them either exited 0 (the
value accepted: a URDF written, an evaluation run) or ended in a traceback.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from exo_pin.model.leg import DEFAULT_URDF
from tools.cli import main

SUBJECT = "[subject]\nbody_mass = 75.0\nheight = 1.75\n"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.err


def _params(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


PARAMS = [
    # (row, file name, content, expected words in the error)
    (
        46,
        "p_height_cm.toml",
        "[subject]\nbody_mass = 75.0\nheight = 175\n",
        ["height=175.0 m", "[1, 2.5] m", "centimetres"],
    ),
    (
        47,
        "p_mass_g.toml",
        "[subject]\nbody_mass = 75000\nheight = 1.75\n",
        ["body_mass=75000.0 kg", "[20, 250] kg", "grams"],
    ),
    (
        50,
        "p_romrad.toml",
        SUBJECT + "[device]\nhip_rom_deg = [-1, 2]\n",
        ["hip_rom_deg=[-1, 2]", "spans only 3 deg", "radians?"],
    ),
    (
        52,
        "p_rom_huge.toml",
        SUBJECT + "[device]\nknee_rom_deg = [0, 1350]\n",
        ["knee_rom_deg=[0, 1350]", "[-360, 360] deg"],
    ),
    (
        63,
        "p_radius.toml",
        SUBJECT + "[device]\nlink_radius = 1e9\n",
        ["link_radius=1000000000.0 m", "[0.001, 0.5] m"],
    ),
    (
        65,
        "p_latin1.toml",
        '[subject]\nname = "Jos\xe9"\nbody_mass = 75.0\nheight = 1.75\n'.encode("latin-1"),
        ["not UTF-8 text", "byte 0xe9 at offset 21"],
    ),
    (
        0,  # explicit subject: a thigh 175 m long (not in the table; the same class as row 46)
        "p_explicit_long.toml",
        "[subject]\nm_t = 9.0\nm_s = 5.6\nl_t = 43\nl_s = 0.43\nl_ct = 19\nl_cs = 0.25\n"
        "I_t = 0.17\nI_s = 0.16\n",
        ["l_t=43.0 m", "[0.01, 1.5] m"],
    ),
]


@pytest.mark.parametrize(("row", "name", "text", "words"), PARAMS, ids=[p[1] for p in PARAMS])
def test_implausible_parameters_file_is_refused(tmp_path, capsys, row, name, text, words):
    path = _params(tmp_path, name, text)
    out = tmp_path / "out.urdf"
    rc, err = _run(["urdf", "--params", str(path), "-o", str(out)], capsys)
    assert rc == 2, f"row {row}: {err}"
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for word in words:
        assert word in err, (word, err)
    assert not out.exists()


@pytest.mark.parametrize(
    ("mass", "height"), [(35.0, 1.40), (150.0, 2.10), (45.0, 1.50), (120.0, 1.95)]
)
def test_every_adult_stays_valid(tmp_path, capsys, mass, height):
    path = _params(tmp_path, "p.toml", f"[subject]\nbody_mass = {mass}\nheight = {height}\n")
    rc, err = _run(["urdf", "--params", str(path), "-o", str(tmp_path / "out.urdf")], capsys)
    assert rc == 0, err


def test_yaml_alias_bomb_is_refused_at_once(tmp_path, capsys):
    """Row 56: 392 B that expand to gigabytes (56 s, 4.8 GB, then MemoryError before)."""
    lines = ["&a [" + ",".join(['"lol"'] * 9) + "]"]
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"&{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    bomb = "subject:\n  body_mass: 75\n  height: 1.75\n  name:\n"
    bomb += "".join(f"    - {line}\n" for line in lines)
    assert len(bomb) < 600
    path = _params(tmp_path, "p_yaml_bomb2.yaml", bomb)
    start = time.perf_counter()
    rc, err = _run(["urdf", "--params", str(path), "-o", str(tmp_path / "out.urdf")], capsys)
    assert time.perf_counter() - start < 5.0  # a functional bound, not a benchmark: it was 56 s
    assert rc == 2
    assert "aliases are not accepted" in err and "alias *a" in err


def test_default_urdf_still_loads(capsys):
    rc, err = _run(["info"], capsys)
    assert rc == 0, err


URDFS = [
    # (row, name, (text in the default URDF, replacement), expected words in the error)
    (
        74,
        "u_npd_offdiag.urdf",
        ('ixx="0.163884780012" ixy="0"', 'ixx="0.163884780012" ixy="5"'),
        ["'shank'", "not positive definite"],
    ),
    (
        75,
        "u_triangle.urdf",
        ('izz="0.0163884780012"', 'izz="5"'),
        ["'shank'", "triangle inequality"],
    ),
    (
        76,
        "u_nan_mass.urdf",
        ('<mass value="5.575"/>', '<mass value="nan"/>'),
        ["'shank'", "<mass value>=nan"],
    ),
    (
        81,
        "u_lim_deg.urdf",
        ('upper="2.35619449019"', 'upper="135"'),
        ["'knee_flexion'", "<limit upper>=135.0 rad", "degrees?", "= 2.35619 rad"],
    ),
    (
        91,
        "u_hugecoord.urdf",
        ('<origin xyz="0 0 -0.42875" rpy="0 0 0"/>', '<origin xyz="0 0 -1e300" rpy="0 0 0"/>'),
        ["'knee_flexion'", "-1e300", "beyond 10 m"],
    ),
]


@pytest.mark.parametrize(("row", "name", "change", "words"), URDFS, ids=[u[1] for u in URDFS])
def test_implausible_urdf_is_refused(tmp_path, capsys, row, name, change, words):
    text = DEFAULT_URDF.read_text()
    assert text.count(change[0]) == 1, change[0]
    path = tmp_path / name
    path.write_text(text.replace(*change))
    rc, err = _run(["info", "--urdf", str(path)], capsys)
    assert rc == 2, f"row {row}: {err}"
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for word in words:
        assert word in err, (word, err)


def test_non_utf8_urdf_is_refused_in_one_line(tmp_path, capsys):
    """Row 93: a Latin-1 comment in a URDF (UnicodeDecodeError traceback before)."""
    text = DEFAULT_URDF.read_text().replace("<robot", "<!-- Jos\xe9 -->\n<robot", 1)
    path = tmp_path / "u_latin1.urdf"
    path.write_bytes(text.encode("latin-1"))
    rc, err = _run(["info", "--urdf", str(path)], capsys)
    assert rc == 2
    assert "is not UTF-8 text: byte 0xe9" in err and err.count("\n") == 1
