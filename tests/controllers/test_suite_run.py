"""The benchmark suite: its conditions, split, bound-limited grid, targets and a --quick run."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controllers.evaluation import evaluation_seed
from controllers.suite import (
    DERIVED_GAITS,
    SPLITS,
    TRAINING_BODY_MASS,
    TRAINING_HEIGHT,
    Condition,
    condition,
)
from controllers.suite_run import (
    BUNDLED_STANCE,
    SLOW_ROWS,
    SLOW_STANCE,
    check_split,
    condition_bound,
    constant_grid,
    derived_crouch_csv_text,
    derived_crouch_cycle,
    derived_slow_csv_text,
    derived_slow_cycle,
    grid_values,
    model_aware_checks,
    target_checks,
)
from exo_pin.exceptions import ParameterError
from exo_pin.gait.leader import leader_motion, read_leader_csv
from exo_pin.gait.walks import RANGE_SLOPE, REFERENCE_SPEED, speed_of
from exo_pin.sim.env import ExoLeaderFollowerEnv
from tools.bench_suite import main


def test_suite_conditions_are_registered_with_their_settings() -> None:
    assert condition("intent_severe").scenario == "intent_severe"
    assert condition("residual_0.6").residual_fraction == 0.6
    walk = condition("walk_stop_and_go")
    assert (walk.reference, walk.delay, walk.duration) == ("walk:stop_and_go", "phase", 10.0)
    assert walk.env_config().episode_duration == 10.0
    assert walk.env_config().reference.delay == "phase"
    eq8 = condition("eq8").env_config(0.1)
    assert (eq8.reference.source, eq8.reference.feasibility) == ("eq8", "fit")
    slow = condition("slow_stance").env_config(0.1)
    assert slow.reference.source == str(DERIVED_GAITS["slow_stance"])
    severe = condition("intent_severe").env_config(0.1)
    assert severe.person is not None and severe.human.residual_fraction == 0.0


def test_bad_suite_conditions_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"wearer scenario 'tired' is not known"):
        Condition("x", scenario="tired")
    with pytest.raises(ParameterError, match="sets the wearer; residual_fraction=0.5"):
        Condition("x", scenario="intent_mild", residual_fraction=0.5)
    with pytest.raises(ParameterError, match=r"unknown derived gait 'derived:fast'"):
        Condition("x", reference="derived:fast")
    with pytest.raises(ParameterError, match="delay='late'"):
        Condition("x", delay="late")
    with pytest.raises(ParameterError, match="duration=-1.0"):
        Condition("x", duration=-1.0)


def test_older_conditions_keep_their_keys() -> None:
    # the key as it was before the suite's fields: the new fields at their defaults add nothing
    c = condition("120kg_1.95m")
    h = hashlib.sha256()
    h.update(repr((1, 120.0, 1.95)).encode())
    h.update(repr((1.1, 0.3, ("floor",))).encode())
    assert c.key("floor") == h.hexdigest()[:20]
    assert condition("eq8").key() != Condition("eq8b", cycle_duration=1.6).key()


def test_split_is_a_partition_with_heldout_wearers_outside_the_training_ranges() -> None:
    check_split()
    names = [n for ns in SPLITS.values() for n in ns]
    assert len(names) == len(set(names))
    for name in SPLITS["heldout_wearers"]:
        c = condition(name)
        assert c.body_mass is not None and c.height is not None
        outside_mass = not TRAINING_BODY_MASS[0] <= c.body_mass <= TRAINING_BODY_MASS[1]
        outside_height = not TRAINING_HEIGHT[0] <= c.height <= TRAINING_HEIGHT[1]
        assert outside_mass and outside_height
    train_refs = {condition(n).reference for n in SPLITS["train"]}
    assert not train_refs & {condition(n).reference for n in SPLITS["heldout_gaits"]}
    with pytest.raises(ParameterError, match=r"'60kg_1.60m' \(60.0 kg, 1.6 m\) is not outside"):
        check_split({"train": ("default",), "heldout_wearers": ("60kg_1.60m",)})
    with pytest.raises(
        ParameterError,
        match=r"training condition '45kg_1.50m' \(45.0 kg, 1.5 m\) lies outside the training "
        r"ranges \(55.0, 95.0\) kg x \(1.55, 1.9\) m",
    ):
        check_split({"train": ("45kg_1.50m",)})
    with pytest.raises(ParameterError, match="in both 'train' and 'heldout_gaits'"):
        check_split({"train": ("eq8",), "heldout_gaits": ("eq8",)})
    with pytest.raises(ParameterError, match="is a training gait shape"):
        check_split({"train": ("walk_stop_and_go",), "heldout_gaits": ("default",)})


@pytest.mark.parametrize("bound", [0.42, 0.897, 1.0, 1.7029, 3.5038])
def test_grid_never_exceeds_the_bound(bound: float) -> None:
    values = grid_values(bound)
    assert max(values) <= bound and values == tuple(sorted(values))
    assert abs(max(values) - bound) <= 0.06  # the bound itself (2 decimals) is tried
    specs = constant_grid((bound, bound))
    assert len(specs) == len(values) ** 2
    with pytest.raises(ParameterError, match="bound=0.0"):
        grid_values(0.0)


def test_a_light_conditions_grid_stays_inside_its_bound() -> None:
    cond = condition("45kg_1.50m")
    seeds = [evaluation_seed(0, 0)]
    bound = condition_bound(cond, seeds)
    env = ExoLeaderFollowerEnv(cond.env_config(0.1))
    env.reset(seed=seeds[0])
    for spec in constant_grid((bound["per_joint"]["hip"], bound["per_joint"]["knee"])):
        a, b = (float(x) for x in spec.removeprefix("const:").split("/"))
        assert a <= bound["per_joint"]["hip"] and b <= bound["per_joint"]["knee"]
    assert bound["common"] < 1.0  # PD itself is above the certified bound of this wearer


def test_derived_slow_cycle_matches_its_definition_and_the_committed_file() -> None:
    assert DERIVED_GAITS["slow_stance"].read_text() == derived_slow_csv_text()
    time, angles = read_leader_csv(DERIVED_GAITS["slow_stance"])
    assert time[-1] == pytest.approx(1.3) and np.allclose(angles[0], angles[-1])
    t2, a2 = derived_slow_cycle()
    np.testing.assert_allclose(a2, angles, atol=1e-8)
    # the slow cycle at stance end (65 %) is the bundled cycle at its stance end (60 %),
    # excursion about the mean scaled by 1 + k (v - 1.2 m/s)
    # (the scaling keeps the warped cycle's mean)
    base = leader_motion("gait", 1.0, None)
    k = int(round(SLOW_STANCE * SLOW_ROWS))
    gain = 1.0 + np.asarray(RANGE_SLOPE) * (float(speed_of(1.3)) - REFERENCE_SPEED)
    mean_slow = a2[:-1].mean(axis=0)
    want = mean_slow + (base(np.array([BUNDLED_STANCE]))[0] - mean_slow) * gain
    np.testing.assert_allclose(a2[k], want, atol=1e-9)
    assert np.all(gain < 1.0)  # slower walking: a smaller range


def _pd_row(rmse_sum: float) -> dict[str, Any]:
    """A hand-made PD summary row (the figures :func:`target_checks` reads)."""
    return {
        "rmse_deg": {"hip": 2.0, "knee": 1.0},
        "rmse_sum_deg": rmse_sum,
        "torque_sign_flip_rate": {"hip": 0.02, "knee": 0.02},
        "torque_hf_fraction": {"hip": 0.01, "knee": 0.01},
        "chatter_events": 0,
        "rom_violations": 0,
    }


def test_target_checks_on_hand_made_rows() -> None:
    pd = _pd_row(3.0)
    ct = {**pd, "rmse_sum_deg": 1.5}  # ct reaches 0.5 PD: the 0.7 PD rule applies
    good = {**pd, "rmse_deg": {"hip": 1.2, "knee": 0.8}, "rmse_sum_deg": 2.0}
    assert target_checks(good, pd, ct)["all"] and target_checks(good, pd, ct)["rmse_rule"] == (
        "sum <= 0.7 PD"
    )
    flips = {**good, "torque_sign_flip_rate": {"hip": 0.02, "knee": 0.0401}}
    assert target_checks(flips, pd, ct)["flip_rate"] is False
    assert target_checks(pd, pd, ct)["rmse_sum"] is False  # PD is not 0.7 PD
    far = {**ct, "rmse_sum_deg": 2.9}  # ct cannot reach 0.7 PD: within 1.2 ct instead
    rule = target_checks(good, pd, far)
    assert rule["rmse_rule"] == "sum <= 1.2 ct" and rule["rmse_sum"] is True
    failed = {**good, "rmse_deg": None, "rmse_sum_deg": None, "rom_violations": 1}
    out = target_checks(failed, pd, ct)
    assert not out["no_joint_worse_than_pd"] and not out["no_rom_exit"] and not out["all"]


def test_model_aware_checks_on_hand_made_rows() -> None:
    pd = _pd_row(4.0)
    ct = {**pd, "rmse_sum_deg": 2.0}  # ct reaches 0.5 PD: the adapter must too
    at = {**pd, "rmse_sum_deg": 2.0}
    out = model_aware_checks(at, pd, ct)
    assert out["all"] and out["rmse_rule"] == "sum <= 0.5 PD"
    assert not model_aware_checks({**at, "rmse_sum_deg": 2.01}, pd, ct)["rmse_sum"]
    far = {**pd, "rmse_sum_deg": 3.0}  # ct at 0.75 PD: within 1.1 ct (3.3) instead
    rule = model_aware_checks({**at, "rmse_sum_deg": 3.3}, pd, far)
    assert rule["rmse_rule"] == "sum <= 1.1 ct" and rule["all"]
    assert not model_aware_checks({**at, "rmse_sum_deg": 3.31}, pd, far)["rmse_sum"]
    rough = {**at, "torque_hf_fraction": {"hip": 0.01, "knee": 0.0201}}
    assert not model_aware_checks(rough, pd, ct)["hf_fraction"]
    assert not model_aware_checks(rough, pd, ct)["all"]
    failed = {**at, "rmse_deg": None, "rmse_sum_deg": None}
    assert not model_aware_checks(failed, pd, ct)["all"]
    assert not model_aware_checks(at, pd, {**ct, "rmse_sum_deg": None})["rmse_sum"]


@pytest.mark.slow
def test_quick_run_json_structure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "suite.json"
    assert main(["--quick", "--no-floor", "--conditions", "45kg_1.50m", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["quick"] is True and report["episodes"] == 1
    cond = report["conditions"]["45kg_1.50m"]
    rows = cond["controllers"]
    adapters = set(report["splits"]["heldout_wearers"]["all_targets_met"])
    assert {
        "td3",
        "td3_bounded",
        "td3_safe",
        "td3_safe_dense",
        "td3_residual",
        "td3_ctw",
        "td3_cuffs",
        "ppo",
        "ppo_safe",
        "ppo_residual",
    } == adapters
    assert set(rows) - {"best_smooth_const"} == {"pd", "ct", "pdg", "ctw", *adapters, "best_const"}
    assert rows["pd"]["rmse_vs_pd"] == 1.0
    assert cond["episode_duration_s"] == 1.1
    best = rows["best_const"]
    a, b = (float(x) for x in best["spec"].removeprefix("const:").split("/"))
    assert max(a, b) <= cond["bound"]["common"]
    assert best["rmse_sum_deg"] == min(v for v in cond["grid_rmse_sum_deg"].values())
    assert set(cond["targets"]) - {"best_smooth_const"} == {
        "ct",
        "pdg",
        "ctw",
        *adapters,
        "best_const",
    }
    if "best_smooth_const" in rows:  # a constant whose torque meets the smoothness targets
        smooth = cond["targets"]["best_smooth_const"]
        assert smooth["flip_rate"] and smooth["hf_fraction"] and smooth["no_chatter"]
        assert rows["best_smooth_const"]["rmse_sum_deg"] >= best["rmse_sum_deg"]
    assert set(cond["targets"]["td3"]) >= {"all", "flip_rate", "hf_fraction", "rmse_sum"}
    assert set(cond["model_aware_targets"]) == {"pdg", "ctw", "td3_ctw", "td3_cuffs"}
    assert cond["pdg_vs_pd"]["asked"] is True  # the oracle wearer's 30 %
    beats = rows["pdg"]["rmse_sum_deg"] < rows["pd"]["rmse_sum_deg"]
    assert cond["pdg_vs_pd"]["beats_pd"] is beats
    budget = cond["pdg_vs_pd"]["budget"]  # the torque left to the feedback, and its prediction
    assert (budget["predicted_ratio"] > 1.0) is (not beats)
    assert f"| 45kg_1.50m | {cond['pdg_vs_pd']['measured_ratio']:.2f} |" in report["table_md"]
    assert report["splits"]["heldout_wearers"]["pdg_beats_pd"] == {"asked": 1, "met": int(beats)}
    assert "td3_ctw: issue 17" in report["table_md"]
    assert report["splits"]["heldout_wearers"]["conditions"] == ["45kg_1.50m"]
    assert "| heldout_wearers | 45kg_1.50m |" in report["table_md"]
    assert main(["--conditions", "nowhere", "--quick"]) == 2  # bad input
    assert "unknown condition 'nowhere'" in capsys.readouterr().err


def test_the_crouch_cycle_matches_its_definition_and_the_committed_file() -> None:
    assert DERIVED_GAITS["crouch"].read_text() == derived_crouch_csv_text()
    time, angles = read_leader_csv(DERIVED_GAITS["crouch"])
    assert time[-1] == pytest.approx(1.3) and np.allclose(angles[0], angles[-1])
    deg = np.degrees(derived_crouch_cycle()[1])
    np.testing.assert_allclose(deg.min(axis=0), [17.0, 37.0], atol=0.01)  # never straight
    np.testing.assert_allclose(deg.max(axis=0), [64.0, 72.0], atol=0.01)
    assert condition("crouch").env_config(0.1).reference.source == str(DERIVED_GAITS["crouch"])
    assert "crouch" in SPLITS["heldout_gaits"]


def test_the_cuffed_conditions_bound_is_the_exoskeleton_chains() -> None:
    """In cuffs the actuators drive the exo's own links: the grid stays inside that chain's
    bound (controllers.stability.episode_bound's), not the rigid leg's."""
    from controllers.stability import LoopModel, stability_bound
    from controllers.suite_run import BOUND_MARGIN

    seeds = [evaluation_seed(0, 0)]
    cuffed = condition_bound(condition("cuffs_misaligned"), seeds)
    rigid = condition_bound(condition("default"), seeds)
    env = ExoLeaderFollowerEnv(condition("cuffs_misaligned").env_config(0.1))
    env.reset(seed=seeds[0])
    assert env.episode.cuffed is not None
    loop = LoopModel.simulator(dt=env.config.control_dt)
    own = stability_bound(env.episode.cuffed.exo, loop, BOUND_MARGIN)
    assert cuffed["common"] == pytest.approx(own.common, rel=1e-12)
    assert cuffed["common"] < 0.8 * rigid["common"]
    assert condition("cuffs_misaligned").name in SPLITS["heldout_wearer_models"]


def test_the_suite_reports_the_persons_joints_and_the_cuff_forces() -> None:
    from controllers.evaluation import evaluate_controller
    from controllers.registry import make_controller
    from controllers.suite_run import person_summary, person_table

    cfg = condition("cuffs_misaligned").env_config(0.3)
    seeds = [evaluation_seed(0, 0)]
    res = evaluate_controller(make_controller("pd"), cfg, seeds)
    row = person_summary(res)
    assert row["rmse_basis"] == "human joints"
    assert row["interaction_force_rms_n"]["shank"] == round(
        res["interaction_force_rms_n"]["shank"], 2
    )
    assert row["exo_encoders_rmse_deg"]["knee"] == round(res["exo_encoders"]["rmse_deg"]["knee"], 4)
    assert row["exo_encoders_rmse_deg"]["knee"] != round(res["rmse_deg"]["knee"], 4)
    rmse = res["rmse_deg"]
    row.update(rmse_sum_deg=rmse["hip"] + rmse["knee"], rmse_vs_pd=1.0)
    report = {"conditions": {"cuffs_misaligned": {"controllers": {"pd": row}}}}
    lines = person_table(report, SPLITS, ("pd", "ct"))
    force = row["interaction_force_rms_n"]
    assert lines[2].startswith(f"| cuffs_misaligned | pd | {row['rmse_sum_deg']:.2f} (1.00) |")
    assert lines[2].endswith(f"{force['thigh']:.1f} / {force['shank']:.1f} (1.00) |")
    assert len(lines) == 4 and lines[-1] == ""  # header, rule, the one row, a blank line
    rigid = evaluate_controller(make_controller("pd"), condition("default").env_config(0.3), seeds)
    assert person_summary(rigid) == {}  # the rigid wearer's rows are unchanged
    assert person_table({"conditions": {"default": {"controllers": {"pd": {}}}}}, SPLITS, ()) == []
