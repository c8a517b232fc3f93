"""Rollouts of the leg under the paper's PD controller: real physics for the recording's tests.

:func:`simulate_pd_rollout` tracks a gait-like sinusoid with RK4 at 2 kHz and PD plus
inverse-dynamics feedforward at 500 Hz (cheap, no reference pipeline; optionally with a varying
adapter scale); :func:`env_rollout` runs one episode of the Gymnasium environment under the
paper's PD (eq. 7). Both return a :class:`~exo_pin.record.rollout.Rollout`, as
``exo evaluate`` records them; ``tools.bench_recording`` times recording them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from exo_pin.conventions import CYCLE_DURATION, EPISODE_DURATION
from exo_pin.model.integrate import rk4_step
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.record.rollout import Rollout

#: Gait-like desired trajectory: mean, amplitude [rad], phase [rad], period [s].
_MEAN = np.array([0.30, 0.70])
_AMPLITUDE = np.array([0.35, 0.50])
_PHASE = np.array([0.0, -1.2])
_PERIOD = CYCLE_DURATION


def simulate_pd_rollout(
    duration: float = 4.0,
    *,
    model: ExoLegModel | None = None,
    seed: int = 0,
    control_dt: float = 0.002,
    substeps: int = 4,
    kp: tuple[float, float] = (150.0, 100.0),
    kd: tuple[float, float] = (8.0, 5.0),
    adaptive: bool = False,
    controller: str = "pd",
) -> Rollout:
    """Simulate the leg tracking a gait-like sinusoid with a PD controller (real physics).

    Each control step applies ``tau_cmd = kp e + kd de + rnea(q, v, a_des)`` (PD plus inverse
    dynamics feedforward) (times a varying scale ``a`` when
    ``adaptive``), clipped to the device's torque limit, plus a wearer torque and a random
    disturbance, for ``substeps`` RK4 steps; velocities beyond the device limit are clipped and
    flagged; leaving the range of motion ends the episode.

    Args:
        duration: Simulated time [s].
        model: The leg; default the committed URDF.
        seed: Seed of the disturbance torques.
        control_dt: Control period [s].
        substeps: Physics steps per control step.
        kp: Proportional gains [N m/rad].
        kd: Derivative gains [N m s/rad].
        adaptive: Scale the command by a slowly varying ``a`` (recorded in ``scale``).
        controller: Name stored in ``meta["controller"]``.
    """
    leg = model or load_model()
    rng = np.random.default_rng(seed)
    n = int(round(duration / control_dt))
    limits = leg.limits
    omega = 2 * np.pi / _PERIOD
    time_s = np.arange(n) * control_dt
    phase = omega * time_s[:, None] + _PHASE
    q_des = _MEAN + _AMPLITUDE * np.sin(phase)
    v_des = _AMPLITUDE * omega * np.cos(phase)
    a_des = -(omega**2) * (q_des - _MEAN)
    tau_human = np.outer(np.sin(omega * time_s), [2.0, 1.0])
    tau_dist = rng.normal(0.0, 0.5, size=(n, 2))
    rec = {k: np.zeros((n, 2)) for k in ("q", "v", "a", "tau_cmd", "tau_applied")}
    scale = np.full((n, 2), np.nan)
    velocity_clip = np.zeros((n, 2), dtype=bool)
    rom_exit = np.zeros(n, dtype=bool)
    q, v = q_des[0].copy(), v_des[0].copy()
    gains_p, gains_d = np.array(kp), np.array(kd)
    steps = n
    for k in range(n):
        feedforward = pin.rnea(leg.model, leg.data, q, v, a_des[k])
        cmd = gains_p * (q_des[k] - q) + gains_d * (v_des[k] - v) + feedforward
        if adaptive:
            scale[k] = 1.0 + 0.2 * np.sin(0.5 * time_s[k] + np.array([0.0, 1.0]))
            cmd = cmd * scale[k]
        applied = np.clip(cmd, -limits.effort, limits.effort)
        tau = applied + tau_human[k] + tau_dist[k]
        rec["q"][k], rec["v"][k] = q, v
        rec["a"][k] = pin.aba(leg.model, leg.data, q, v, tau)
        rec["tau_cmd"][k], rec["tau_applied"][k] = cmd, applied
        for _ in range(substeps):
            q, v = rk4_step(leg.model, leg.data, q, v, tau, control_dt / substeps)
            over = np.abs(v) > limits.velocity
            if over.any():
                velocity_clip[k] |= over
                v = np.clip(v, -limits.velocity, limits.velocity)
        if np.any(q < limits.lower) or np.any(q > limits.upper):
            rom_exit[k] = True
            steps = k + 1
            break
    error = q_des - rec["q"]
    s = slice(0, steps)
    return Rollout(
        time=time_s[s],
        q_des=q_des[s],
        v_des=v_des[s],
        q=rec["q"][s],
        v=rec["v"][s],
        a=rec["a"][s],
        tau_cmd=rec["tau_cmd"][s],
        tau_applied=rec["tau_applied"][s],
        tau_human=tau_human[s],
        tau_dist=tau_dist[s],
        scale=scale[s],
        reward=-np.sum(error[s] ** 2, axis=1),
        velocity_clip=velocity_clip[s],
        rom_exit=rom_exit[s],
        meta={
            "controller": controller,
            "subject": leg.parameters.name,
            "control_dt": control_dt,
            "seed": seed,
        },
    )


def env_rollout(
    duration: float = EPISODE_DURATION, *, seed: int = 0, controller: str = "pd"
) -> Rollout:
    """One episode of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` under the paper's PD (eq. 7).

    Row ``k`` holds the state and desired sample at the start of control step ``k`` and what the
    step applied and returned (torques, reward, limit flags).

    Args:
        duration: Episode length [s] (``EnvConfig.episode_duration``).
        seed: Seed of ``env.reset``.
        controller: Name stored in ``meta["controller"]``.
    """
    from exo_pin.conventions import PAPER_KD, PAPER_KP
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=duration))
    _, info = env.reset(seed=seed)
    kp, kd = np.array(PAPER_KP), np.array(PAPER_KD)
    keys = ("q_des", "v_des", "q", "v", "a", "tau_cmd", "tau_applied", "tau_human", "tau_dist")
    rows: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "velocity_clip")}
    time_s, rewards, rom = [], [], []
    for _ in range(env.config.max_episode_steps):
        before = {k: info[k] for k in ("q_des", "v_des", "q", "v", "a")}
        action = kp * (before["q_des"] - before["q"]) + kd * (before["v_des"] - before["v"])
        time_s.append(info["time"])
        _, reward, terminated, truncated, info = env.step(action)
        for key in keys:
            rows[key].append(before[key] if key in before else info[key])
        rows["velocity_clip"].append(info["velocity_clip"])
        rewards.append(reward)
        rom.append(info["rom_exit"])
        if terminated or truncated:
            break
    n = len(time_s)
    return Rollout(
        time=np.array(time_s),
        **{k: np.array(v) for k, v in rows.items()},
        scale=np.full((n, 2), np.nan),
        reward=np.array(rewards),
        rom_exit=np.array(rom),
        meta={"controller": controller, "control_dt": env.config.control_dt, "seed": seed},
    )
