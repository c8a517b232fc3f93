"""The leader-follower Gymnasium environment on Pinocchio (the paper's section 3.1 platform)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pinocchio as pin

from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.parameters import FRICTION_SMOOTHING, LegParameters
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.cuffed_step import CuffedStepper, cuff_info
from exo_pin.sim.episode import Episode, EpisodeFactory
from exo_pin.sim.person_torque import SingleLegPerson
from exo_pin.sim.render import draw_leg
from exo_pin.sim.reward import RewardTerms, reward_terms
from exo_pin.sim.spaces import action_bounds, measure, observation_bounds, observation_layout

Pair = tuple[float, float]


class StepLimits(NamedTuple):
    """The device's limits and joint friction as (hip, knee) float pairs (read on the hot path)."""

    torque: Pair
    velocity: Pair
    lower: Pair
    upper: Pair
    damping: Pair
    friction: Pair


class PassiveWearer(NamedTuple):
    """The wearer's passive joint stiffness, rest angle and damping as (hip, knee) pairs."""

    stiffness: Pair
    rest_angle: Pair
    damping: Pair


_NO_REWARD = RewardTerms(0.0, 0.0, 0.0)
#: The cuffs' work over the step (:meth:`CuffedStepper.advance`'s ``work``) reported after reset:
#: no step yet, no work done.
_NO_WORK = (0.0,) * 6


def _step_info(
    c0: float, c1: float, u0: float, u1: float, hum0: float, hum1: float, dist0: float,
    dist1: float, clip0: bool, clip1: bool, rom_exit: bool,
) -> dict[str, Any]:  # fmt: skip
    """The step's torques and limit flags under their ``info`` keys."""
    return {
        "tau_cmd": np.array([c0, c1]),
        "tau_applied": np.array([u0, u1]),
        "tau_human": np.array([hum0, hum1]),
        "tau_dist": np.array([dist0, dist1]),
        "velocity_clip": np.array([clip0, clip1]),
        "rom_exit": rom_exit,
    }


class ExoLeaderFollowerEnv(gym.Env[np.ndarray, np.ndarray]):
    """The exoskeleton leg (follower) tracking the healthy leg (leader) half a gait cycle later.

    ## Description
    A planar two-joint leg (hip and knee flexion) simulated with Pinocchio's ABA and RK4 at 2 kHz
    (4 physics substeps per 500 Hz control step, torque held over the control step). The desired
    trajectory is the leader's IMU-sampled motion (50 Hz), delayed by half a gait cycle, made
    feasible for the device, and interpolated to 500 Hz (:mod:`exo_pin.gait.reference`). The leg
    also feels the wearer's torque and disturbances (the ``tau_human + tau_dist`` of eq. 3).

    ## Action space
    `Box(-max_torque, max_torque, (2,), float32)`: the actuator torque command [N m] for (hip,
    knee); Table 1 gives 33.8 / 30.6 N m. A command beyond the limit is saturated at it, as the
    motor driver does; ``info["tau_cmd"]`` and ``info["tau_applied"]`` report the torque asked for
    and the torque applied. With ``action_mode="normalized"`` the action is
    `Box(-1, 1, (2,), float32)`, the fraction of the maximum torque (Gymnasium's recommended form
    for learning; the same physics).

    ## Observation space
    `Box(float32)` of size ``6 + 4 P`` (``P = preview_points``, default 6), laid out by
    :class:`exo_pin.conventions.ObservationLayout`:

    | slice | name | meaning |
    |---|---|---|
    | 0:2 | `q` | joint angles as the encoders measure them [rad] (quantised, noisy if configured) |
    | 2:4 | `v` | joint velocities [rad/s] (noisy if configured) |
    | 4:6 | `a` | mean joint acceleration over the last control step [rad/s^2] (0 after reset) |
    | 6:6+2P | `q_des` | desired angles at the preview offsets, (offset, joint) row-major [rad] |
    | 6+2P:6+4P | `v_des` | desired velocities at the preview offsets [rad/s] |

    The same components, unflattened, are in ``info``.

    ## Rewards
    ``-reward_scale * (|e_hip| + |e_knee|)`` with ``e = q_des - q`` [rad] after the step; in
    ``"sparse"`` mode only on the steps where a leader IMU sample is due (every 10th step),
    scaled by 10. Plus ``velocity_penalty`` (-100) for each joint whose velocity limit is hit in
    the step (the velocity is clipped at the limit), and ``rom_penalty`` (-1000) when an angle
    leaves the range of motion, which ends the episode. The terms come from
    :func:`exo_pin.sim.reward.reward_terms` (shared with the vector env) and are reported in
    ``info`` as ``reward_tracking``, ``reward_velocity_limit`` and ``reward_range_of_motion``.

    ## Starting state
    On the desired trajectory at t = 0 (plus ``initial_angle_noise``).

    ## Episode end
    Terminated when the range of motion is left; truncated by Gymnasium's ``TimeLimit`` after
    ``max_episode_steps`` (``episode_duration / control_dt``; 2200 by default).

    ## Arguments
    ``config`` (:class:`~exo_pin.sim.config.EnvConfig`) or keyword overrides of its fields, and
    ``render_mode`` (``"rgb_array"``). ``reset(options={"subject": ...})`` runs one episode on a
    given subject (``LegParameters`` or a URDF / parameters path).

    ## Version history
    * v0: first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        if config is None:
            config = EnvConfig(**overrides)
        elif overrides:
            from dataclasses import replace

            config = replace(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}; expected one of {self.metadata['render_modes']}"
            )
        self.config = config
        self.render_mode = render_mode
        self._factory = EpisodeFactory(config)
        device = self._factory.device
        self.action_space = action_bounds(config, device)
        self.observation_space = observation_bounds(config, device)
        self._normalized = config.action_mode == "normalized"
        self._layout = observation_layout(config)
        self._slices = self._layout.slices
        self._episode: Episode | None = None
        self._k = 0
        #: The person wearer (config.person); None: the oracle wearer alone.
        self._person = (
            None
            if config.person is None
            else SingleLegPerson(config.person, config.control_dt, self._factory.n_steps)
        )

    # --- episode -----------------------------------------------------------------------------
    @property
    def episode(self) -> Episode:
        """The current episode's inputs (after :meth:`reset`)."""
        if self._episode is None:
            raise RuntimeError("call reset() before using the environment")
        return self._episode

    @property
    def person(self) -> SingleLegPerson | None:
        """The person wearer (``config.person``, ``docs/wearer.md``); ``None``: the oracle."""
        return self._person

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.config.control_dt

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        subject: LegParameters | str | Path | None = (options or {}).get("subject")
        ep = self._factory.sample(self.np_random, subject)
        self._episode = ep
        model = ep.model
        self._model, self._data = model.model, model.data
        dev = model.device
        self._tau_buf = np.zeros(2)
        self._q_buf = np.zeros(2)
        self._v_buf = np.zeros(2)
        self._limits = StepLimits(
            torque=(float(dev.torque_limit[0]), float(dev.torque_limit[1])),
            velocity=(float(dev.velocity_limit[0]), float(dev.velocity_limit[1])),
            lower=(float(dev.rom_lower[0]), float(dev.rom_lower[1])),
            upper=(float(dev.rom_upper[0]), float(dev.rom_upper[1])),
            damping=(float(dev.damping[0]), float(dev.damping[1])),
            friction=(float(dev.friction[0]), float(dev.friction[1])),
        )
        h = ep.human
        self._residual: np.ndarray = h.residual
        self._human = PassiveWearer(
            stiffness=(float(h.config.stiffness[0]), float(h.config.stiffness[1])),
            rest_angle=(float(h.config.rest_angle[0]), float(h.config.rest_angle[1])),
            damping=(float(h.config.damping[0]), float(h.config.damping[1])),
        )
        self._q = [float(ep.q0[0]), float(ep.q0[1])]
        self._v = [float(ep.v0[0]), float(ep.v0[1])]
        self._a = [0.0, 0.0]
        if self._person is not None:
            if ep.person is None:
                raise RuntimeError("a person wearer's episode carries no intended motion")
            # with cuffs the person is the human chain, which starts at its own rest posture
            q_person = ep.q0 if ep.q0_human is None else ep.q0_human
            self._person.install(ep.person, q_person, ep.v0)
        self._k = 0
        self._last = {
            "tau_cmd": np.zeros(2),
            "tau_applied": np.zeros(2),
            "tau_human": np.zeros(2),
            "tau_dist": np.zeros(2),
            "velocity_clip": np.zeros(2, dtype=bool),
            "rom_exit": False,
            **_NO_REWARD.info(),
        }
        self._stepper: CuffedStepper | None = None
        if ep.cuffed is not None and ep.q0_human is not None:
            lim = self._limits
            self._stepper = CuffedStepper(
                ep.cuffed, self.config.cuffs,  # type: ignore[arg-type]
                lim.velocity, lim.lower, lim.upper, lim.damping, lim.friction,
                self.config.physics_dt, self.config.physics_substeps,
            )  # fmt: skip
            self._state = [*self._q, *self._v, float(ep.q0_human[0]), float(ep.q0_human[1]),
                           *self._v]  # fmt: skip
            self._cuff = cuff_info(self._stepper, self._state, _NO_WORK)
            self._last.update(self._cuff)
        return self._observation(), self._info()

    def set_wearer_torque(
        self,
        residual: np.ndarray,
        stiffness: Pair = (0.0, 0.0),
        rest_angle: Pair = (0.0, 0.0),
        damping: Pair = (0.0, 0.0),
    ) -> None:
        """Replace this episode's oracle wearer torque from the next step on (until the next
        :meth:`reset`): ``residual[k] - K (q - q_rest) - D v`` on the wearer's joints (the human
        chain's with cuffs). The person (``config.person``) still adds theirs. Changing
        ``episode.human`` after :meth:`reset` does nothing: the env reads it at reset.

        Args:
            residual: Torque per control step (hip, knee) [N m], finite, one row per sample of
                the episode's reference (``episode.reference.q``'s shape).
            stiffness: ``K`` (hip, knee) [N m/rad], >= 0.
            rest_angle: ``q_rest`` (hip, knee) [rad].
            damping: ``D`` (hip, knee) [N m s/rad], >= 0.

        Raises:
            RuntimeError: before the first :meth:`reset`.
            ShapeError: ``residual`` not of the reference's shape, or not finite.
            ParameterError: a negative or non-finite stiffness or damping, a non-finite rest angle.
        """
        if self._episode is None:
            raise RuntimeError("call reset() before set_wearer_torque()")
        res = np.asarray(residual, dtype=np.float64)
        shape = self._residual.shape
        if res.shape != shape or not np.all(np.isfinite(res)):
            raise ShapeError(
                f"residual has shape {res.shape}; expected {shape} finite torques [N m], one "
                "(hip, knee) pair per sample of the episode's reference"
            )
        pairs = {}
        for name, value, low in (
            ("stiffness", stiffness, 0.0),
            ("rest_angle", rest_angle, -math.inf),
            ("damping", damping, 0.0),
        ):
            pair = tuple(float(x) for x in value)
            if len(pair) != 2 or not all(math.isfinite(x) and x >= low for x in pair):
                expected = "two finite angles [rad]" if low < 0 else "two finite values >= 0"
                raise ParameterError(f"{name}={value!r}: expected {expected} (hip, knee)")
            pairs[name] = (pair[0], pair[1])
        self._residual = res.copy()
        self._human = PassiveWearer(**pairs)

    # --- stepping ----------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep = self.episode
        k = self._k
        if k >= self._factory.n_steps:
            raise RuntimeError(
                f"episode is over after {self._factory.n_steps} steps (episode_duration="
                f"{self.config.episode_duration} s); call reset()"
            )
        act = np.asarray(action, dtype=np.float64)
        if act.shape != (2,):
            raise ShapeError(
                f"action has shape {act.shape}; expected (2,) torques (hip, knee) [N m]"
            )
        c0, c1 = float(act[0]), float(act[1])
        if not (np.isfinite(c0) and np.isfinite(c1)):
            raise ShapeError(f"action={act.tolist()} contains non-finite values")
        l0, l1 = self._limits.torque
        if self._normalized:
            c0, c1 = c0 * l0, c1 * l1
        u0 = min(max(c0, -l0), l0)
        u1 = min(max(c1, -l1), l1)
        if self._stepper is not None:
            return self._step_cuffed(self._stepper, c0, c1, u0, u1)
        q0, q1 = self._q
        v0, v1 = self._v
        hum0, hum1 = self._wearer_torque(k, q0, q1, v0, v1)
        dist0 = float(ep.tau_dist[k, 0])
        dist1 = float(ep.tau_dist[k, 1])
        t0 = u0 + hum0 + dist0
        t1 = u1 + hum1 + dist1
        self._advance(q0, q1, v0, v1, t0, t1)
        q0, q1 = self._q
        v_end0, v_end1 = self._v
        clip0, clip1 = self._velocity_clip
        rom_exit = self._rom_exit
        dt = self.config.control_dt
        self._a = [(v_end0 - v0) / dt, (v_end1 - v1) / dt]
        self._k = k = k + 1
        cfg = self.config
        q_des = ep.reference.q
        e0 = float(q_des[k, 0]) - q0
        e1 = float(q_des[k, 1]) - q1
        terms = reward_terms(
            cfg, abs(e0) + abs(e1), bool(ep.sparse_mask[k]), clip0 + clip1, rom_exit
        )
        self._last = _step_info(c0, c1, u0, u1, hum0, hum1, dist0, dist1, clip0, clip1, rom_exit)
        self._last.update(terms.info())
        return self._observation(), float(terms.total), bool(rom_exit), False, self._info()

    def _wearer_torque(
        self, k: int, q0: float, q1: float, v0: float, v1: float
    ) -> tuple[float, float]:
        """The wearer's torque (hip, knee) [N m] at step ``k`` for the joint state at its start
        (angles [rad], velocities [rad/s]): the oracle's (:meth:`HumanTorque.torque
        <exo_pin.sim.wearer.HumanTorque.torque>` on floats) plus the person's (``config.person``,
        ``docs/wearer.md``)."""
        residual, human = self._residual, self._human
        k0, k1 = human.stiffness
        r0, r1 = human.rest_angle
        hd0, hd1 = human.damping
        hum0 = float(residual[k, 0]) - k0 * (q0 - r0) - hd0 * v0
        hum1 = float(residual[k, 1]) - k1 * (q1 - r1) - hd1 * v1
        person = self._person
        if person is not None:
            p0, p1 = person.torque_floats(k, q0, q1, v0, v1)
            hum0, hum1 = hum0 + p0, hum1 + p1
        return hum0, hum1

    def _step_cuffed(
        self, stepper: CuffedStepper, c0: float, c1: float, u0: float, u1: float
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """:meth:`step` with the cuffed wearer (``config.cuffs``): the wearer's torque acts on
        the human joints, the actuators and disturbances on the exo's, the cuffs between them."""
        ep, k, cfg = self.episode, self._k, self.config
        state = self._state
        hum0, hum1 = self._wearer_torque(k, *state[4:8])  # on the human joints
        dist0, dist1 = float(ep.tau_dist[k, 0]), float(ep.tau_dist[k, 1])
        v_start0, v_start1 = state[2], state[3]
        state, clip0, clip1, rom_exit, work = stepper.advance(
            state, u0 + dist0, u1 + dist1, hum0, hum1
        )
        self._state = state
        self._q, self._v = [state[0], state[1]], [state[2], state[3]]
        dt = cfg.control_dt
        self._a = [(state[2] - v_start0) / dt, (state[3] - v_start1) / dt]
        self._k = k = k + 1
        self._cuff = cuff_info(stepper, state, work)
        q_des = ep.reference.q
        j = 4 if cfg.tracking_joints == "person" else 0  # the person's joints, or the exo's
        e0, e1 = float(q_des[k, 0]) - state[j], float(q_des[k, 1]) - state[j + 1]
        magnitude = self._cuff["cuff_force_magnitude"]  # |F_thigh|, |F_shank| (>= 0)
        force = float(magnitude[0] + magnitude[1])
        terms = reward_terms(
            cfg, abs(e0) + abs(e1), bool(ep.sparse_mask[k]), clip0 + clip1, rom_exit, force
        )
        self._last = _step_info(c0, c1, u0, u1, hum0, hum1, dist0, dist1, clip0, clip1, rom_exit)
        self._last.update(terms.info())
        self._last.update(self._cuff)
        return self._observation(), float(terms.total), bool(rom_exit), False, self._info()

    def _advance(self, q0: float, q1: float, v0: float, v1: float, t0: float, t1: float) -> None:
        """Advance the state one control step: RK4 substeps on Python floats.

        The costly part is Pinocchio's ABA, 4 calls a substep. Joint friction (viscous ``D v``
        and Coulomb ``F tanh(v / v_s)``) is evaluated at each RK4 stage; the torques are held
        over the control step. After each substep the velocity is clipped at the device limit and
        the range of motion is checked. Sets ``_q``, ``_v`` (the state at the end of the step),
        ``_velocity_clip`` (per joint) and ``_rom_exit`` (whether the limits were met on the way).

        Args:
            q0: Hip angle at the start of the step [rad].
            q1: Knee angle [rad].
            v0: Hip velocity [rad/s].
            v1: Knee velocity [rad/s].
            t0: Hip torque held over the step (actuator, wearer, disturbance) [N m].
            t1: Knee torque [N m].
        """
        model, data, aba = self._model, self._data, pin.aba
        qb, vb, tb = self._q_buf, self._v_buf, self._tau_buf
        lim = self._limits
        (vm0, vm1), (lo0, lo1), (up0, up1) = lim.velocity, lim.lower, lim.upper
        (d0, d1), (f0, f1) = lim.damping, lim.friction
        tanh, vs = math.tanh, FRICTION_SMOOTHING
        dt = self.config.physics_dt
        h = 0.5 * dt
        s = dt / 6.0
        clip0 = clip1 = rom_exit = False
        for _ in range(self.config.physics_substeps):
            qb[0], qb[1], vb[0], vb[1] = q0, q1, v0, v1
            tb[0] = t0 - d0 * v0 - f0 * tanh(v0 / vs)
            tb[1] = t1 - d1 * v1 - f1 * tanh(v1 / vs)
            a10, a11 = aba(model, data, qb, vb, tb).tolist()
            w0, w1 = v0 + h * a10, v1 + h * a11
            qb[0], qb[1], vb[0], vb[1] = q0 + h * v0, q1 + h * v1, w0, w1
            tb[0] = t0 - d0 * w0 - f0 * tanh(w0 / vs)
            tb[1] = t1 - d1 * w1 - f1 * tanh(w1 / vs)
            a20, a21 = aba(model, data, qb, vb, tb).tolist()
            x0, x1 = v0 + h * a20, v1 + h * a21
            qb[0], qb[1], vb[0], vb[1] = q0 + h * w0, q1 + h * w1, x0, x1
            tb[0] = t0 - d0 * x0 - f0 * tanh(x0 / vs)
            tb[1] = t1 - d1 * x1 - f1 * tanh(x1 / vs)
            a30, a31 = aba(model, data, qb, vb, tb).tolist()
            y0, y1 = v0 + dt * a30, v1 + dt * a31
            qb[0], qb[1], vb[0], vb[1] = q0 + dt * x0, q1 + dt * x1, y0, y1
            tb[0] = t0 - d0 * y0 - f0 * tanh(y0 / vs)
            tb[1] = t1 - d1 * y1 - f1 * tanh(y1 / vs)
            a40, a41 = aba(model, data, qb, vb, tb).tolist()
            q0 += s * (v0 + 2.0 * (w0 + x0) + y0)
            q1 += s * (v1 + 2.0 * (w1 + x1) + y1)
            v0 += s * (a10 + 2.0 * (a20 + a30) + a40)
            v1 += s * (a11 + 2.0 * (a21 + a31) + a41)
            if v0 > vm0 or v0 < -vm0:
                v0 = vm0 if v0 > 0 else -vm0
                clip0 = True
            if v1 > vm1 or v1 < -vm1:
                v1 = vm1 if v1 > 0 else -vm1
                clip1 = True
            if q0 < lo0 or q0 > up0 or q1 < lo1 or q1 > up1:
                rom_exit = True
                break
        self._q = [q0, q1]
        self._v = [v0, v1]
        self._velocity_clip = (clip0, clip1)
        self._rom_exit = rom_exit

    # --- observation -------------------------------------------------------------------------
    def _measured(self) -> np.ndarray:
        noise = self.episode.obs_noise
        state = np.array([*self._q, *self._v, *self._a])
        return measure(state, None if noise is None else noise[self._k], self.config)

    def _observation(self) -> np.ndarray:
        ep = self.episode
        idx = self._k + self._factory.preview_offsets
        obs = np.empty(self._layout.size, dtype=np.float32)
        obs[: self._layout.measured_size] = self._measured()
        sl = self._slices
        obs[sl["q_des"]] = ep.reference.q[idx].ravel()
        obs[sl["v_des"]] = ep.reference.v[idx].ravel()
        if self.config.cuff_sensor:
            return np.concatenate([obs, self._cuff["cuff_sensor"].astype(np.float32)])
        return obs

    def _info(self) -> dict[str, Any]:
        ep = self.episode
        k = self._k
        idx = k + self._factory.preview_offsets
        q = np.array(self._q)
        return {
            "time": k * self.config.control_dt,
            "step": k,
            "q": q,
            "v": np.array(self._v),
            "a": np.array(self._a),
            "q_des": np.array(ep.reference.q[k]),
            "v_des": np.array(ep.reference.v[k]),
            "a_des": np.array(ep.reference.a[k]),
            "preview_q_des": ep.reference.q[idx].copy(),
            "preview_v_des": ep.reference.v[idx].copy(),
            "error": ep.reference.q[k] - q,
            **self._last,
        }

    # --- rendering ---------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        ep = self.episode
        model = ep.model
        return draw_leg(model.points(np.array(self._q)), model.points(ep.reference.q[self._k]))
