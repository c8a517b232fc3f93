"""Every ``exo`` failure is one clear line and an exit code, no traceback (issue 11, finding 5).

Numeric options are refused at the parser with the bound in the message (rows 132-146), ``--set``
names the field and the type it expects (row 146), unreadable text inputs and ``OSError`` become
one line with exit code 2, and an unexpected exception says where to report it (traceback only
with ``--debug`` or ``EXO_DEBUG=1``).
"""

from __future__ import annotations

import re

import pytest
from _exo import ROOT, assert_one_line_error

EVAL = ("evaluate", "--controllers", "pd", "--subjects", "1")


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        # row 134: OverflowError before; rows 135-136: terabytes / MemoryError before
        ((*EVAL, "--duration", "inf"), ("--duration", "'inf' is not finite", "(0, 600] s")),
        ((*EVAL, "--duration", "1e9"), ("--duration", "out of range", "(0, 600] s")),
        (
            (*EVAL, "--duration", "1e5"),
            (
                "--duration",
                "out of range",
            ),
        ),
        ((*EVAL, "--duration", "nan"), ("--duration", "not finite")),
        # row 139: an 11.6-day stride was accepted
        ((*EVAL, "--cycle", "1e6"), ("--cycle", "out of range", "[0.5, 7] s")),
        # row 132: the message spoke of 'episode=10000'
        (("evaluate", "--subjects", "1000000000"), ("--subjects", "[1, 10000]")),
        ((*EVAL, "--push-rate", "inf"), ("--push-rate", "not finite")),
        ((*EVAL, "--noise", "0.1", "nan"), ("--noise", "not finite")),
        # row 142: 119 GiB allocated before
        (("reference", "--harmonics", "1000000000"), ("--harmonics", "[1, 50]")),
        (("reference", "--harmonics", "1e9"), ("--harmonics", "not an integer")),
        (("reference", "--cycle", "inf"), ("--cycle", "not finite")),
        (("view", "--fps", "1e9", "--html", "v.html"), ("--fps", "(0, 1000] frames/s")),
        # row 144: --q 1000 1000 drew a meaningless pose
        (("view", "--q", "1000", "1000", "--html", "v.html"), ("--q", "[-360, 360] deg")),
        (("identify", "--duration", "inf"), ("--duration", "not finite")),
        (("identify", "--harmonics", "1000000"), ("--harmonics", "[2, 50]")),
        (("identify", "--cutoff", "nan"), ("--cutoff", "not finite")),
        (("train", "td3", "--steps", "1e9", "--out", "x"), ("--steps", "not an integer")),
        (("demo", "--subjects", "0"), ("--subjects", "[1, 10000]")),
        (("study", "--td3-steps", "-5"), ("--td3-steps", "out of range")),
    ],
)
def test_numeric_options_are_refused_at_the_parser_with_the_bound(exo, args, fragments):
    result = exo(*args)
    assert_one_line_error(result, *fragments)


def test_view_pose_outside_the_range_of_motion_is_refused(exo, tmp_path):
    result = exo("view", "--q", "100", "300", "--html", tmp_path / "v.html")
    assert_one_line_error(result, "(hip, knee) = (100, 300) deg", "knee [0, 135] deg")
    assert not (tmp_path / "v.html").exists()


@pytest.mark.parametrize(
    ("item", "fragment"),
    [
        ("gamma=abc", "gamma expects a finite number (float); got str 'abc'"),  # row 146
        ("lr_actor=nan", "lr_actor expects a finite number (float)"),  # row 146
        ("lr_actor=NaN", "lr_actor expects a finite number (float); got float nan"),
        ("tau=Infinity", "tau expects a finite number (float)"),
        ("batch_size=2.5", "batch_size expects an integer; got float 2.5"),
        ("threads=true", "threads expects an integer; got bool True"),
        ("bounds=[0, 1, 2]", "bounds expects 2 values"),
        ("actor_hidden=[8.5]", "actor_hidden expects an integer"),
        ("bogus=1", "expected FIELD=VALUE with FIELD one of"),
    ],
)
def test_train_set_names_the_field_and_the_type_expected(exo, tmp_path, item, fragment):
    result = exo("train", "td3", "--set", item, "--out", tmp_path / "run", "--no-progress")
    assert_one_line_error(result, "--set", fragment)
    assert not (tmp_path / "run").exists(), "a refused request created the run folder"


def test_train_pipelined_given_twice_is_refused(exo, tmp_path):
    result = exo(
        "train", "td3", "--pipelined", "--set", "pipelined=false", "--out", tmp_path / "run"
    )
    assert_one_line_error(result, "pipelined is given twice (--pipelined and --set)")
    assert not (tmp_path / "run").exists(), "a refused request created the run folder"


def test_train_set_keeps_accepting_well_typed_values():
    from controllers.learning.overrides import parse_set
    from controllers.learning.td3 import TD3Config

    got = parse_set(
        ["gamma=0.9", "bounds=[0, 2]", "actor_hidden=[8, 8]", "reference=eq8"], TD3Config
    )
    assert got == {"gamma": 0.9, "bounds": (0.0, 2.0), "actor_hidden": (8, 8), "reference": "eq8"}
    assert isinstance(got["bounds"][0], float)
    TD3Config(**got)


@pytest.mark.parametrize(
    "command", ["info --urdf", "urdf --params", "evaluate --reference", "identify --log"]
)
def test_a_non_utf8_text_input_is_one_line(exo, tmp_path, command):
    """Rows 22, 23, 65, 93 and 151: a UnicodeDecodeError traceback before."""
    names = {"info": "bad.urdf", "urdf": "bad.toml", "evaluate": "bad.csv", "identify": "d.csv"}
    name = names[command.split()[0]]
    bad = tmp_path / name
    header = b"time_s,hip_rad,knee_rad"
    if name == "d.csv":  # a device log's header, so the reader gets to the bad bytes
        header += b",hip_torque_nm,knee_torque_nm"
    bad.write_bytes(header + b"\n0.0,caf\xe9,\xff\xfe\n")
    extra = ("-o", tmp_path / "x.urdf") if command.startswith("urdf") else ()
    extra += ("--controllers", "pd", "--subjects", "1") if command.startswith("evaluate") else ()
    result = exo(*command.split(), bad, *extra)
    assert result.rc == 2, result.err
    assert "Traceback" not in result.err and "utf-8" in result.err.lower(), result.err
    assert len(result.lines) == 1, result.err


def test_an_os_error_names_the_path(exo, tmp_path, monkeypatch):
    from exo_pin.model import parameter_files

    def unreadable(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(parameter_files, "load_parameters", unreadable)
    monkeypatch.setattr("tools.urdf.load_parameters", unreadable)
    result = exo("urdf", "--params", tmp_path / "locked.toml", "-o", tmp_path / "x.urdf")
    assert_one_line_error(result, "Permission denied", "locked.toml")


def _boom(*args, **kwargs):
    raise ZeroDivisionError("an unexpected failure deep inside")


def test_an_internal_error_is_one_line_and_says_where_to_report_it(exo, monkeypatch):
    monkeypatch.setattr("tools.info.load_model", _boom)
    result = exo("info")
    assert result.rc == 1
    assert "Traceback" not in result.err
    assert result.lines[0] == (
        "exo info: internal error: ZeroDivisionError: an unexpected failure deep inside"
    )
    assert "please report it" in result.lines[1] and "--debug" in result.lines[1]
    assert len(result.lines) == 2


def test_debug_prints_the_traceback_of_an_internal_error(exo, monkeypatch):
    monkeypatch.setattr("tools.info.load_model", _boom)
    result = exo("info", "--debug")
    assert result.rc == 1
    assert "Traceback (most recent call last)" in result.err and "_boom" in result.err
    monkeypatch.setenv("EXO_DEBUG", "1")
    assert "Traceback (most recent call last)" in exo("info").err
    monkeypatch.setenv("EXO_DEBUG", "0")
    assert "Traceback" not in exo("info").err


def test_each_tool_main_handles_errors_as_the_exo_command_does(monkeypatch, capsys):
    from tools.info import main

    monkeypatch.setattr("tools.info.load_model", _boom)
    assert main([]) == 1
    err = capsys.readouterr().err
    assert "exo info: internal error" in err and "Traceback" not in err


def test_ctrl_c_is_one_line_and_exit_130(exo, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("tools.info.load_model", interrupt)
    result = exo("info")
    assert result.rc == 130 and result.lines == ["exo info: interrupted"]


def test_memory_error_is_one_line(exo, monkeypatch):
    def out_of_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 183. GiB")

    monkeypatch.setattr("tools.info.load_model", out_of_memory)
    result = exo("info")
    assert_one_line_error(result, "out of memory", "183. GiB")


def test_clear_errors_stay_clear(exo, tmp_path):
    """Rows that were already clear keep their message and exit code."""
    assert_one_line_error(exo("urdf", "--params", tmp_path / "none.toml"), "does not exist")
    assert_one_line_error(exo(*EVAL, "--controllers", "nope"), "unknown controller 'nope'")
    assert_one_line_error(exo("evaluate", "--seed", "-1"), "--seed", "out of range")
    good = exo("urdf", "--check")
    assert good.rc == 0 and "up to date" in good.out, good.err
    assert (ROOT / "urdf" / "exo_leg.urdf").is_file()


def _help_commands() -> list[tuple[str, ...]]:
    from tools.cli import SUBCOMMANDS

    return [(name,) for name in SUBCOMMANDS] + [("train", "td3"), ("train", "ppo")]


@pytest.mark.parametrize("command", _help_commands(), ids=" ".join)
def test_every_command_prints_its_help(exo, command):
    # `exo evaluate --help` raised a TypeError: a scenario's "30 %" read as a format
    result = exo(*command, "--help")
    assert result.rc == 0, result.err
    if command == ("train",):  # the trainers the parametrisation covers, and no other
        listed = re.findall(r"^    (\w+) ", result.out, flags=re.MULTILINE)
        assert listed == ["td3", "ppo"]
    assert "usage: " in result.out and "Traceback" not in result.err
