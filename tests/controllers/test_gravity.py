"""PD with gravity compensation (``pdg``): its torque, its model error, and a held posture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from controllers import PD, PDGravity, make_controller
from controllers.evaluation import run_episode
from exo_pin.conventions import PAPER_KP
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.model.parameters import FRICTION_SMOOTHING, DeviceParameters, default_subject
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv
from tests.conftest import assert_close

POSTURE = (0.5, 0.6)  # hip and knee flexion held [rad]


def _state(env: ExoLeaderFollowerEnv) -> tuple[np.ndarray, dict]:
    obs, info = env.reset(seed=3)
    for _ in range(7):
        obs, _, _, _, info = env.step(np.array([3.0, -2.0]))
    return obs, info


def _gravity(env: ExoLeaderFollowerEnv, q: np.ndarray) -> np.ndarray:
    model = env.episode.model.model
    return np.asarray(pin.computeGeneralizedGravity(model, model.createData(), q))


def test_pdg_is_pd_plus_the_gravity_torque_at_the_measured_angles() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2, initial_angle_noise=0.05))
    obs, info = _state(env)
    pd, pdg, heavy = PD(), PDGravity(), PDGravity(model_error=0.2)
    for c in (pd, pdg, heavy):
        c.reset(env)
    q = obs[0:2].astype(np.float64)
    gravity = _gravity(env, q)
    assert np.abs(gravity).min() > 1.0, "the state must load the joints for the test"
    assert_close(pdg(obs, info), pd(obs, info) + gravity, atol=1e-9, what="pdg torque")
    # masses and inertias x1.2 scale G by exactly 1.2 (G is linear in the masses)
    assert_close(heavy(obs, info), pd(obs, info) + 1.2 * gravity, atol=1e-9, what="pdg:0.2")
    assert (pdg.name, heavy.name, pdg.last_scale) == ("pdg", "pdg:0.2", None)


def test_pdg_compensates_the_device_friction_only_when_asked() -> None:
    device = DeviceParameters(damping=(0.4, 0.2), friction=(1.0, 0.5))
    env = ExoLeaderFollowerEnv(EnvConfig(subject=default_subject(), device=device))
    obs, info = _state(env)
    plain, with_friction = PDGravity(), PDGravity(friction=True)
    plain.reset(env)
    with_friction.reset(env)
    v = obs[2:4].astype(np.float64)
    expected = np.array([0.4, 0.2]) * v + np.array([1.0, 0.5]) * np.tanh(v / FRICTION_SMOOTHING)
    got = with_friction(obs, info) - plain(obs, info)
    assert_close(got, expected, atol=1e-9, what="friction compensation")


@pytest.fixture
def hold_env(tmp_path: Path) -> ExoLeaderFollowerEnv:
    """A leader that holds one posture; no wearer, no disturbance, no friction."""
    path = tmp_path / "hold.csv"
    rows = [f"{t:.2f},{POSTURE[0]},{POSTURE[1]}" for t in np.arange(0.0, 1.1 + 1e-9, 0.02)]
    path.write_text("time_s,hip_rad,knee_rad\n" + "\n".join(rows) + "\n")
    reference = ReferenceConfig(source=str(path), feasibility="none")
    return ExoLeaderFollowerEnv(EnvConfig.clean(reference=reference, episode_duration=4.4))


def test_pdg_holds_a_static_posture_with_zero_steady_state_error(hold_env) -> None:
    assert hold_env.config.device.friction == (0.0, 0.0) == hold_env.config.device.damping
    pd = run_episode(hold_env, PD(), seed=0)
    pdg = run_episode(hold_env, PDGravity(), seed=0)
    assert_close(pdg.q_des[-1], np.array(POSTURE), atol=1e-9, what="held posture")
    pdg_error = np.abs(pdg.q_des[-500:] - pdg.q[-500:]).max()
    assert pdg_error < 1e-6, pdg_error
    # PD needs an error to make the holding torque: Kp e = G(q) at rest
    pd_error = pd.q_des[-1] - pd.q[-1]
    gravity = _gravity(hold_env, pd.q[-1])
    assert_close(np.array(PAPER_KP) * pd_error, gravity, atol=1e-3, what="PD holding error")
    assert pd_error[0] > 0.05, pd_error
    # a 20 % too heavy model over-compensates: an error of the other sign, smaller than PD's
    heavy = run_episode(hold_env, PDGravity(model_error=0.2), seed=0)
    heavy_error = heavy.q_des[-1] - heavy.q[-1]
    assert -pd_error[0] < heavy_error[0] < 0.0, (heavy_error, pd_error)


def test_pdg_specs() -> None:
    assert isinstance(make_controller("pdg"), PDGravity)
    assert make_controller("pdg:-0.3").model_error == pytest.approx(-0.3)
    with pytest.raises(ParameterError, match=r"'pdg:heavy': expected pdg:<model error>"):
        make_controller("pdg:heavy")
    with pytest.raises(ParameterError, match=r"model_error=-2\.0 must be finite and in"):
        make_controller("pdg:-2")


def test_nominal_model_files_in_specs(tmp_path: Path) -> None:
    with pytest.raises(
        ParameterError, match=r"nominal model file '.*nothere\.urdf' does not exist"
    ):
        make_controller(f"pdg:{tmp_path / 'nothere.urdf'}")
    with pytest.raises(ParameterError, match=r"'ct:me\.csv': expected ct:<model error>.*\.urdf"):
        make_controller("ct:me.csv")


def test_identified_model_gives_the_true_model_results(tmp_path: Path, capsys) -> None:
    """The identification flow: identify a wearer, then run ct, pdg, ctw (the model-aware
    adaptive controller) and td3_ctw (the model-aware learned adapter) on its identified URDF."""
    import json

    from exo_pin.model.parameters import LegParameters
    from tools.cli import main

    true = default_subject()
    heavier = {"m_t": 1.4 * true.m_t, "m_s": 1.3 * true.m_s, "I_t": 1.4 * true.I_t}
    true = LegParameters(**{**true.as_dict(), **heavier})
    subject = tmp_path / "true.toml"
    keys = ("m_t", "m_s", "l_t", "l_s", "l_ct", "l_cs", "I_t", "I_s")
    subject.write_text(
        "[subject]\n" + "".join(f"{k} = {getattr(true, k)!r}\n" for k in keys) + 'name = "true"\n'
    )
    urdf = tmp_path / "me.urdf"
    assert (
        main(["identify", "--subject", str(subject), "--output", str(urdf), "--duration", "10"])
        == 0
    )
    out = tmp_path / "e.json"
    prior = Path(__file__).resolve().parents[2] / "urdf" / "exo_leg.urdf"  # the default subject
    specs = f"ct,ct:{urdf},pdg,pdg:{urdf},pdg:{prior},ctw,ctw:{urdf},td3_ctw,td3_ctw:{urdf}"
    specs += f",td3_ctw:{prior}"
    args = ["evaluate", "--controllers", specs, "--subject", str(subject), "--subjects", "1"]
    assert main([*args, "--duration", "2.2", "--json", str(out)]) == 0
    capsys.readouterr()
    results = json.loads(out.read_text())["controllers"]
    for name in ("ct", "pdg", "ctw", "td3_ctw"):
        true_rmse = results[name]["rmse_deg"]
        identified = results[f"{name}:me"]["rmse_deg"]
        for joint in ("hip", "knee"):
            assert identified[joint] == pytest.approx(true_rmse[joint], rel=0.05), (name, joint)
    # the test can fail: the prior's (wrong) model is more than 5 % off
    wrong = results["pdg:exo_leg"]["rmse_deg"]["hip"] / results["pdg"]["rmse_deg"]["hip"]
    assert abs(wrong - 1.0) > 0.05, wrong
    # td3_ctw runs on the file's model (its share estimate absorbs most of the prior's error:
    # 0.7 % at the hip)
    wrong = results["td3_ctw:exo_leg"]["rmse_deg"]["hip"] / results["td3_ctw"]["rmse_deg"]["hip"]
    assert abs(wrong - 1.0) > 1e-3, wrong


def test_the_feedback_budget_is_gravity_on_a_held_posture_and_predicts_pdg_on_level_walking(
    hold_env,
) -> None:
    """``feedback_budget``: on a held posture without wearer or friction PD's feedback must make
    exactly ``G`` and ``pdg``'s nothing; on the bundled level walk the torque left with ``G`` is
    the larger, and the error ratio it predicts is on the side of 1 that the runs show."""
    from controllers.gravity import feedback_budget

    hold_env.reset(seed=0)
    held = feedback_budget(hold_env)
    gravity = np.abs(_gravity(hold_env, np.array(POSTURE)))
    assert_close(np.array(held["left_rms_nm"]["pd"]), gravity, atol=1e-6, what="PD's leftover")
    assert np.max(held["left_rms_nm"]["pdg"]) < 1e-6
    assert np.max(held["predicted_rmse_deg"]["pdg"]) < 1e-6
    # the linear loop settles to G / Kp from the reference (time constant about Kd / Kp = 0.5 s
    # of the 4.4 s): its RMS is below that offset and above 85 % of it
    steady = np.degrees(gravity / np.array(PAPER_KP))
    predicted = np.array(held["predicted_rmse_deg"]["pd"])
    assert np.all(predicted < steady) and np.all(predicted > 0.85 * steady)
    walk = ExoLeaderFollowerEnv(EnvConfig(episode_duration=2.2))
    walk.reset(seed=0)
    budget = feedback_budget(walk)
    assert np.all(np.array(budget["left_rms_nm"]["pdg"]) > np.array(budget["left_rms_nm"]["pd"]))
    pd = run_episode(walk, PD(), seed=0)
    pdg = run_episode(walk, PDGravity(), seed=0)

    def summed(ro) -> float:  # type: ignore[no-untyped-def]
        return float(np.sqrt(np.mean((ro.q_des - ro.q) ** 2, axis=0)).sum())

    assert budget["predicted_ratio"] > 1.1 and summed(pdg) > 1.1 * summed(pd)
    from exo_pin.sim.scenarios import apply_scenario

    person = ExoLeaderFollowerEnv(apply_scenario(EnvConfig(episode_duration=0.2), "intent_mild"))
    person.reset(seed=0)
    with pytest.raises(ParameterError, match=r"feedback_budget needs the oracle wearer"):
        feedback_budget(person)
