"""A terminated episode is a failure everywhere (issue 11, finding 1; probe rows 50, 51).

Each case runs the real ``exo evaluate`` (``tools.cli.main``) on a small subject file written
here, and checks the exit code, the table and the JSON. Before the fix, ``hip_rom_deg = [0, 60]``
printed RMSE 0.000 / 0.000 after one step with exit 0 (the reference was built for the default
device), and an episode that left the range of motion still produced an RMSE that ranked.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controllers.evaluation import metrics_from_rollouts, run_episode
from controllers.registry import make_controller
from controllers.study import claims, summarize
from controllers.targets import targets
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from tools.cli import main

#: Control steps of a 1.1 s episode at 500 Hz.
STEPS = 550

#: The documented exit code of `exo evaluate` / `exo demo` when a controller failed.
EXIT_FAILED = 3


def _subject(tmp_path: Path, hip: tuple[float, float]) -> Path:
    path = tmp_path / "r.toml"
    path.write_text(
        "[subject]\nbody_mass = 75.0\nheight = 1.75\n"
        f"[device]\nhip_rom_deg = [{hip[0]}, {hip[1]}]\n"
    )
    return path


def _evaluate(tmp_path: Path, *options: str) -> tuple[int, dict]:
    out = tmp_path / "e.json"
    rc = main(["evaluate", "--subjects", "1", "--duration", "1.1", "--json", str(out), *options])
    return rc, json.loads(out.read_text()) if out.is_file() else {}


def test_restricted_rom_subject_gets_a_reference_inside_its_own_range(tmp_path, capsys):
    """Row 51: the reference now uses the subject's device; the episode runs to its end."""
    rc, result = _evaluate(
        tmp_path, "--controllers", "pd", "--subject", str(_subject(tmp_path, (0.0, 60.0)))
    )
    assert rc == 0, capsys.readouterr()
    pd = result["controllers"]["pd"]
    assert pd["steps"] == STEPS  # it ended at step 1 before
    assert pd["rmse_deg"]["hip"] > 0.5  # a real tracking error, not the 0.000 of one step
    assert pd["status"] == "ok" and pd["failed_episodes"] == []


def test_rom_in_radians_in_a_degree_field_is_refused(tmp_path, capsys):
    """Row 50: hip_rom_deg = [-1, 2] (radians written as degrees): a clear error, exit 2."""
    rc, _ = _evaluate(
        tmp_path, "--controllers", "pd", "--subject", str(_subject(tmp_path, (-1.0, 2.0)))
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert "spans only 3 deg" in err and "radians?" in err


def test_terminated_episode_is_reported_failed_in_table_and_json(tmp_path, capsys):
    """A controller that leaves the range of motion fails: FAILED row, exit 3, no RMSE."""
    figures = tmp_path / "figs"
    rc, result = _evaluate(
        tmp_path, "--controllers", "pd,const:-5", "--subjects", "2", "--plots", str(figures)
    )
    out, err = capsys.readouterr()
    assert rc == EXIT_FAILED
    assert "const:-5/-5 failed" in err
    row = next(line for line in out.splitlines() if line.startswith("const:-5/-5"))
    assert "FAILED" in row
    assert "left the range of motion at step 19" in out
    assert result["status"] == "failed" and result["failed_controllers"] == ["const:-5/-5"]
    bad, pd = result["controllers"]["const:-5/-5"], result["controllers"]["pd"]
    assert bad["status"] == "failed" and bad["rmse_deg"] is None
    assert [(f["episode"], f["step"]) for f in bad["failed_episodes"]] == [(0, 19), (1, 19)]
    assert bad["failed_episodes"][0]["reason"] == "left the range of motion"
    assert bad["failed_episodes"][0]["time_s"] == pytest.approx(19 * 0.002)
    assert bad["completed_episodes"] == 0 and bad["rmse_completed_deg"] is None
    assert pd["status"] == "ok" and pd["rmse_deg"]["hip"] > 0.0
    assert (figures / "fig5_tracking_error.png").stat().st_size > 0  # outputs are still written


def test_demo_exits_3_when_a_controller_fails(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(
        ["demo", "--controllers", "pd,const:-5", "--subjects", "1", "--no-rrd", "--out", str(out)]
    )
    assert rc == EXIT_FAILED
    assert "FAILED" in capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["failed_controllers"] == ["const:-5/-5"]


def test_failed_episode_is_not_averaged_with_the_completed_ones():
    """Real rollouts: one completed (PD), one terminated (negative gains) for one controller."""
    config = EnvConfig(episode_duration=0.3)
    env = ExoLeaderFollowerEnv(config)
    good = run_episode(env, make_controller("pd"), seed=3)
    bad = run_episode(env, make_controller("const:-5"), seed=3)
    assert bad.meta["terminated"] and len(bad) < bad.meta["planned_steps"] == len(good)
    metrics = metrics_from_rollouts([good, bad])
    alone = metrics_from_rollouts([good])
    assert metrics["status"] == "failed" and metrics["rmse_deg"] is None
    assert metrics["rmse_completed_deg"] == alone["rmse_deg"]
    assert metrics["max_abs_err_deg"] == alone["max_abs_err_deg"]
    assert metrics["episode_rmse_deg"][1] is None
    assert metrics["failed_episodes"] == [
        {
            "episode": 1,
            "seed": 3,
            "step": len(bad),
            "time_s": pytest.approx(len(bad) * 0.002),
            "reason": "left the range of motion",
        }
    ]


def _ok(rmse: float) -> dict:
    return {
        "status": "ok",
        "rmse_deg": {"hip": rmse, "knee": rmse},
        "rom_violations": 0,
        "velocity_clips": 0,
    }


def _failed() -> dict:
    return {"status": "failed", "rmse_deg": None, "rom_violations": 1, "velocity_clips": 0}


def test_a_failed_learned_adapter_never_ranks_in_the_study():
    """A TD3 sparse seed that failed: its group fails and no claim names it the best."""
    from controllers.study import Run

    runs = [
        Run(a, s, Path(f"{a}{s}.pt"), {"wall_time_s": 1.0, "frames": 10})
        for a in ("ppo", "td3_dense", "td3_sparse")
        for s in (0, 1)
    ]
    controllers = {"pd": _ok(3.0)}
    for run in runs:
        controllers[run.label] = _ok(2.5)
    controllers["td3_sparse/s1"] = _failed()  # it "would" have been best with any number
    rows = summarize(controllers, runs, [])
    assert rows["td3_sparse"]["status"] == "failed"
    assert rows["td3_sparse"]["failed_controllers"] == ["td3_sparse/s1"]
    assert rows["td3_sparse"]["rmse_sum_deg"] is None and rows["td3_sparse"]["ratio_to_pd"] is None
    assert rows["td3_dense"]["status"] == "ok"
    text = " ".join(claims(rows))
    assert "TD3 sparse failed" in text and "not checked" in text
    assert "tracks best" not in text


def test_a_failed_td3_meets_no_benchmark_target():
    rows = {"pd": _ok(3.0), "best_constant": _ok(2.9), "td3": _failed()}
    for row in rows.values():
        row["rmse_sum_deg"] = None if row["rmse_deg"] is None else 2 * row["rmse_deg"]["hip"]
    result = targets(rows)
    assert not any(t["met"] for t in result.values())
    assert result["td3_rmse_sum_at_most_0.7x_pd"]["ratio"] is None


def test_reference_device_is_the_subjects_own(tmp_path):
    """The committed URDF reads back the default device within 1e-12 rad: the configuration's
    exact device is used (figures unchanged bit for bit); a narrower subject device is used."""
    from exo_pin.model.leg import load_model
    from exo_pin.model.parameter_files import load_parameters
    from exo_pin.sim.episode import reference_device

    config = EnvConfig()
    assert reference_device(load_model().device, config.device) is config.device
    params = load_parameters(_subject(tmp_path, (0.0, 60.0)))
    narrow = load_model(params.leg, params.device).device
    assert reference_device(narrow, config.device) is narrow
