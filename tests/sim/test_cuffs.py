"""The cuffed wearer: the rigid limit, energy bookkeeping, the cuff law, reproducibility, errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controllers.pd import PD
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.cuffs import CuffConfig, CuffGeometry, cuff_state
from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Identity tolerance: stiff (1 MN/m) aligned cuffs vs the rigid leg, same torques, over 1 s [rad].
IDENTITY_TOL_RAD = 2e-3


def _energy(env: ExoLeaderFollowerEnv, info: dict) -> float:
    leg = env.episode.cuffed
    assert leg is not None
    chains = leg.chain_energy(info["q"], info["v"], info["q_human"], info["v_human"])
    return float(chains + info["cuff_spring_energy"].sum())


def test_stiff_aligned_cuffs_reproduce_the_rigid_leg() -> None:
    """The rigid run's PD commands replayed open loop on stiff, aligned cuffs: same motion."""
    base = EnvConfig(physics_substeps=16, episode_duration=1.0)
    rigid = ExoLeaderFollowerEnv(base)
    obs, info = rigid.reset(seed=3)
    pd = PD()
    pd.reset(rigid)
    actions, q_rigid, hum_rigid = [], [], []
    for _ in range(base.max_episode_steps):
        act = pd(obs, info)
        obs, _, term, _, info = rigid.step(act)
        assert not term
        actions.append(act)
        q_rigid.append(info["q"])
        hum_rigid.append(info["tau_human"])
    cuffed = ExoLeaderFollowerEnv(replace(base, cuffs=CuffConfig.stiff()))
    cuffed.reset(seed=3)
    q_exo, q_human, hum = [], [], []
    for act in actions:
        *_, info = cuffed.step(act)
        q_exo.append(info["q"])
        q_human.append(info["q_human"])
        hum.append(info["tau_human"])
    err_exo = np.abs(np.array(q_exo) - q_rigid).max()
    err_human = np.abs(np.array(q_human) - q_rigid).max()
    assert err_exo < IDENTITY_TOL_RAD, err_exo
    assert err_human < IDENTITY_TOL_RAD, err_human
    # the wearer's torque is the same model on (nearly) the same joint state
    np.testing.assert_allclose(hum, hum_rigid, atol=0.05)
    # and soft cuffs do not reproduce it: the test can fail
    soft = ExoLeaderFollowerEnv(replace(base, cuffs=CuffConfig(stiffness=2000.0)))
    soft.reset(seed=3)
    q_soft = [soft.step(act)[4]["q_human"] for act in actions[:300]]
    assert np.abs(np.array(q_soft) - q_rigid[:300]).max() > 5 * IDENTITY_TOL_RAD


@pytest.mark.parametrize("misalignment", [(0.0, 0.0), (0.02, 0.01)])
def test_undamped_cuffs_conserve_energy(misalignment: tuple[float, float]) -> None:
    cuffs = CuffConfig(damping=0.0, misalignment_m=misalignment)
    env = ExoLeaderFollowerEnv(EnvConfig.clean(cuffs=cuffs, episode_duration=0.3))
    _, info = env.reset(seed=0)
    e0 = _energy(env, info)
    energies, stored = [], []
    for _ in range(env.config.max_episode_steps):
        *_, term, _, info = env.step(np.zeros(2))
        assert not info["velocity_clip"].any()
        if term:
            break
        energies.append(_energy(env, info))
        stored.append(info["cuff_spring_energy"].sum())
    drift = np.abs(np.array(energies) - e0).max()
    assert drift < 1e-6 * max(1.0, abs(e0)), drift
    assert max(stored) > 1e-4  # the springs did work: the test is not vacuous


def test_damped_cuffs_only_dissipate_and_the_books_balance() -> None:
    """Stored energy change + work on both chains + dissipation = 0 each step; E never rises."""
    cuffs = CuffConfig(damping=200.0, misalignment_m=(0.02, 0.0))
    env = ExoLeaderFollowerEnv(EnvConfig.clean(cuffs=cuffs, episode_duration=0.3))
    _, info = env.reset(seed=1)
    energy, spring = _energy(env, info), info["cuff_spring_energy"].copy()
    dissipated = 0.0
    for _ in range(env.config.max_episode_steps):
        *_, term, _, info = env.step(np.zeros(2))
        if term:
            break
        d_spring = info["cuff_spring_energy"] - spring
        balance = (
            d_spring + info["cuff_work_human"] + info["cuff_work_exo"] + info["cuff_dissipated"]
        )
        np.testing.assert_allclose(balance, 0.0, atol=1e-9)
        assert np.all(info["cuff_dissipated"] >= 0.0)
        new = _energy(env, info)
        assert new <= energy + 1e-9
        dissipated += float(info["cuff_dissipated"].sum())
        energy, spring = new, info["cuff_spring_energy"].copy()
    assert dissipated > 1e-4


def test_float_cuff_law_equals_the_batched_law() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(cuffs=CuffConfig(misalignment_m=(0.02, 0.01))))
    env.reset(seed=4)
    stepper, leg = env._stepper, env.episode.cuffed
    assert stepper is not None and leg is not None
    geometry = CuffGeometry.of([leg])
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = rng.uniform(-1, 1, 8)
        r = stepper.reading(s.tolist())
        b = cuff_state(
            geometry, stepper.k, stepper.c, s[None, 0:2], s[None, 2:4], s[None, 4:6], s[None, 6:8]
        )
        np.testing.assert_allclose(b.tau_exo[0], [r.tau_e0, r.tau_e1], atol=1e-12)
        np.testing.assert_allclose(b.tau_human[0], [r.tau_h0, r.tau_h1], atol=1e-12)
        np.testing.assert_allclose(b.force[0].ravel(), [r.fx_t, r.fz_t, r.fx_s, r.fz_s], atol=1e-12)
        np.testing.assert_allclose(b.power_human[0], [r.power_human_t, r.power_human_s], atol=1e-12)
        np.testing.assert_allclose(b.spring_energy[0], [r.energy_t, r.energy_s], atol=1e-12)


def test_cuffed_episodes_are_seeded() -> None:
    cfg = EnvConfig(cuffs=CuffConfig(misalignment_m=(0.02, 0.0)), episode_duration=0.2)
    runs = []
    for _ in range(2):
        env = ExoLeaderFollowerEnv(cfg)
        obs, info = env.reset(seed=7)
        pd = PD()
        pd.reset(env)
        trace = []
        for _ in range(cfg.max_episode_steps):
            obs, _, _, _, info = env.step(pd(obs, info))
            trace.append(np.concatenate([info["q_human"], info["cuff_force"].ravel()]))
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_rigid_env_is_untouched_by_the_new_fields() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig())
    _, info = env.reset(seed=0)
    assert "q_human" not in info and "cuff_force" not in info
    assert env.observation_space.shape == (6 + 4 * env.config.preview_points,)


def test_cuff_sensor_extends_the_observation() -> None:
    cfg = EnvConfig(cuffs=CuffConfig(), cuff_sensor=True, episode_duration=0.1)
    env = ExoLeaderFollowerEnv(cfg)
    obs, info = env.reset(seed=0)
    size = 6 + 4 * cfg.preview_points
    assert obs.shape == (size + 4,) and env.observation_space.contains(obs)
    obs, *_, info = env.step(np.array([5.0, -5.0]))
    # the load cells feel the opposite of the force on the human, in the exo link's frame
    np.testing.assert_allclose(obs[size:], -info["cuff_link_force"].ravel(), rtol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stiffness": 0.5}, r"stiffness=0.5 N/m must be in \[1, 1e\+07\] N/m"),
        ({"stiffness": True}, r"stiffness=True must be a real number"),
        ({"damping": -1.0}, r"damping=-1.0 N s/m must be in \[0, 100000\]"),
        ({"misalignment_m": (2.0, 0.0)}, r"misalignment_m=\(2.0, 0.0\) must be two finite"),
        ({"misalignment_m": 0.02}, r"misalignment_m=0.02 must be \(anterior, distal\)"),
        ({"shank_cuff": 0.0}, r"shank_cuff=0.0 must be a fraction of the segment"),
        ({"armature": (0.0, 2.0)}, r"armature=\(0.0, 2.0\) must be two reflected inertias"),
    ],
)
def test_bad_cuff_parameters_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        CuffConfig(**kwargs)


def test_bad_env_cuff_options_are_named() -> None:
    with pytest.raises(ParameterError, match=r"cuff_sensor=True needs cuffs"):
        EnvConfig(cuff_sensor=True)
    with pytest.raises(ParameterError, match=r"interaction_weight=-1.0 must be a finite number"):
        EnvConfig(interaction_weight=-1.0)
    with pytest.raises(ParameterError, match=r"cuffs=0.02 must be None or a CuffConfig"):
        EnvConfig(cuffs=0.02)  # type: ignore[arg-type]


@pytest.mark.parametrize("value", ["no", 1, None])
def test_cuff_sensor_must_be_a_bool(value: object) -> None:
    # a truthy non-bool used to switch the sensor on silently (or blame cuff_sensor=True)
    with pytest.raises(ParameterError, match=rf"cuff_sensor={value!r} must be True or False"):
        EnvConfig(cuffs=CuffConfig(), cuff_sensor=value)  # type: ignore[arg-type]


@pytest.mark.parametrize("tracking", ["device", "person"])
def test_vector_env_matches_single_env_with_cuffs(tracking: str) -> None:
    from exo_pin.sim.config import SubjectDistribution
    from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv

    cfg = EnvConfig(
        cuffs=CuffConfig(misalignment_m=(0.02, 0.005)),
        cuff_sensor=True,
        subjects=SubjectDistribution(),
        interaction_weight=0.01,
        episode_duration=0.4,
        tracking_joints=tracking,
    )
    n, seed = 3, 5
    vec = ExoLeaderFollowerVectorEnv(n, cfg)
    obs_v, _ = vec.reset(seed=seed)
    singles = [ExoLeaderFollowerEnv(cfg) for _ in range(n)]
    obs_s = np.array([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_allclose(obs_v, obs_s, rtol=1e-5, atol=1e-4)
    rng = np.random.default_rng(2)
    for _ in range(cfg.max_episode_steps):
        actions = rng.uniform(-10, 10, (n, 2))
        obs_v, rew_v, term_v, _, info_v = vec.step(actions)
        for i, env in enumerate(singles):
            obs, rew, term, _, info = env.step(actions[i])
            np.testing.assert_allclose(info_v["q"][i], info["q"], atol=1e-8)
            np.testing.assert_allclose(info_v["q_human"][i], info["q_human"], atol=1e-8)
            np.testing.assert_allclose(info_v["cuff_force"][i], info["cuff_force"], atol=1e-5)
            np.testing.assert_allclose(obs_v[i], obs, rtol=1e-5, atol=1e-4)
            assert rew_v[i] == pytest.approx(rew, rel=1e-6, abs=1e-6)
            assert info_v["reward_interaction"][i] == pytest.approx(info["reward_interaction"])
            assert term_v[i] == term
        if term_v.any():
            break


@pytest.mark.parametrize("tracking", ["device", "person"])
def test_the_tracking_reward_measures_the_chosen_joints(tracking: str) -> None:
    """``tracking_joints``: the reward's tracking term is the device's error or, in cuffs, the
    person's (2 cm misalignment: the two differ by degrees); the observation is the device's
    either way, and without cuffs the choice changes nothing."""
    cfg = EnvConfig(
        cuffs=CuffConfig(misalignment_m=(0.02, 0.0)),
        episode_duration=0.3,
        reward_mode="dense",
        tracking_joints=tracking,
    )
    env = ExoLeaderFollowerEnv(cfg)
    env.reset(seed=3)
    controller = PD()
    controller.reset(env)
    obs, info = env.reset(seed=3)
    gaps = []
    for k in range(cfg.max_episode_steps):
        obs, _, terminated, _, info = env.step(controller(obs, info))
        q_des = env.episode.reference.q[k + 1]
        joints = info["q_human"] if tracking == "person" else info["q"]
        expected = -cfg.reward_scale * float(np.abs(q_des - joints).sum())
        assert info["reward_tracking"] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        np.testing.assert_array_equal(obs[:2], np.asarray(info["q"], dtype=obs.dtype))
        gaps.append(float(np.abs(np.asarray(info["q"]) - info["q_human"]).max()))
        assert not terminated
    assert max(gaps) > np.radians(0.5)  # the two measures really differ here
    rigid = [
        ExoLeaderFollowerEnv(replace(cfg, cuffs=None, tracking_joints=t))
        for t in ("device", tracking)
    ]
    rewards: list[list[float]] = []
    for env in rigid:
        obs, info = env.reset(seed=3)
        controller.reset(env)
        rewards.append([])
        for _ in range(20):
            obs, reward, _, _, info = env.step(controller(obs, info))
            rewards[-1].append(reward)
    assert rewards[0] == rewards[1]


def test_tracking_joints_must_be_named() -> None:
    with pytest.raises(ParameterError, match=r"tracking_joints='human' must be one of"):
        EnvConfig(tracking_joints="human")


def test_the_stage_torques_equal_the_full_cuff_state() -> None:
    from exo_pin.sim.cuffs import cuff_torques

    env = ExoLeaderFollowerEnv(EnvConfig(cuffs=CuffConfig(misalignment_m=(0.03, -0.01))))
    env.reset(seed=2)
    assert env.episode.cuffed is not None
    geometry = CuffGeometry.of([env.episode.cuffed] * 6)
    q, v, p, w = np.random.default_rng(3).uniform(-1, 1, (4, 6, 2))
    full = cuff_state(geometry, 5000.0, 50.0, q, v, p, w)
    tau_e, tau_h = cuff_torques(geometry, 5000.0, 50.0, q, v, p, w)
    np.testing.assert_allclose(tau_e, full.tau_exo, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(tau_h, full.tau_human, rtol=1e-12, atol=1e-10)


def test_the_cuffed_vector_env_refuses_a_backend_it_would_not_use():
    from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv

    config = EnvConfig(cuffs=CuffConfig())
    with pytest.raises(ParameterError, match=r"backend='pinocchio' with cuffs: .*'analytic'"):
        ExoLeaderFollowerVectorEnv(2, config, backend="pinocchio")
    with pytest.raises(ParameterError, match=r"backend='fast'; expected one of"):
        ExoLeaderFollowerVectorEnv(2, EnvConfig(), backend="fast")


@pytest.mark.parametrize("cuffs", [None, CuffConfig(misalignment_m=(0.02, 0.0))])
def test_the_own_motion_wearer_is_the_torque_the_env_applies(cuffs: CuffConfig | None) -> None:
    import pinocchio as pin

    from exo_pin.sim.own_motion import OWN_MOTION_DAMPING, OWN_MOTION_STIFFNESS, OwnMotionWearer

    config = EnvConfig(episode_duration=0.2, cuffs=cuffs)
    env = ExoLeaderFollowerEnv(config)
    obs, info = env.reset(seed=4)
    wearer = OwnMotionWearer(env, 0.05)
    wearer.install()
    k_, d_ = np.array(OWN_MOTION_STIFFNESS), np.array(OWN_MOTION_DAMPING)
    pd = PD()
    pd.reset(env)
    for k in range(20):
        # the wearer's joints: the human chain's with cuffs, else the leg's
        q, v = (info["q_human"], info["v_human"]) if cuffs is not None else (info["q"], info["v"])
        expected = wearer.feedforward[k] + k_ * (wearer.q[k] - q) + d_ * (wearer.v[k] - v)
        obs, _, _, _, info = env.step(pd(obs, info))
        np.testing.assert_allclose(info["tau_human"], expected, rtol=1e-9, atol=1e-9)
    # the person's own dynamics: the human chain's with cuffs (lighter than the whole leg's)
    person = env.episode.cuffed.human if cuffs is not None else env.episode.model
    data = person.model.createData()
    i = len(wearer.q) // 2
    np.testing.assert_allclose(
        wearer.feedforward[i],
        pin.rnea(person.model, data, wearer.q[i], wearer.v[i], env.episode.reference.a[i - 25]),
        atol=1e-9,
    )


def test_set_wearer_torque_refuses_bad_input() -> None:
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.2))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before set_wearer_torque"):
        env.set_wearer_torque(np.zeros((10, 2)))
    env.reset(seed=0)
    n = len(env.episode.reference.q)
    with pytest.raises(ShapeError, match=rf"residual has shape \(10, 2\); expected \({n}, 2\)"):
        env.set_wearer_torque(np.zeros((10, 2)))
    with pytest.raises(ParameterError, match=r"stiffness=\(-1.0, 0.0\): expected two finite"):
        env.set_wearer_torque(np.zeros((n, 2)), stiffness=(-1.0, 0.0))
    with pytest.raises(ParameterError, match=r"rest_angle=\(nan, 0.0\): expected two finite"):
        env.set_wearer_torque(np.zeros((n, 2)), rest_angle=(float("nan"), 0.0))
