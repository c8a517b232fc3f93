"""Many leader-follower environments stepped at once (``gymnasium.vector.VectorEnv``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.batched import BACKENDS, BatchedDynamics
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.cuffs import (
    CuffGeometry,
    CuffState,
    cuff_state,
    cuff_torques,
    sensor_reading,
)
from exo_pin.sim.episode import Episode, EpisodeFactory
from exo_pin.sim.person_torque import PersonWearer
from exo_pin.sim.reward import RewardTerms, reward_terms
from exo_pin.sim.spaces import action_bounds, measure, observation_bounds, observation_layout


class ExoLeaderFollowerVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`, physics batched.

    Each sub-environment draws its episodes exactly as a single env does (same random stream for
    the same seed: ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``), so a sub-environment and a
    single env with the same seed and actions follow the same trajectory (to the rounding of the
    batched dynamics, 1e-9). Episodes end by termination (range of motion) or truncation after
    ``max_episode_steps`` (this class applies the time limit itself); finished sub-envs reset on the
    next step (``AutoresetMode.NEXT_STEP``: that step returns the first observation of the new
    episode with zero reward).

    Args:
        num_envs: Number of sub-environments.
        config: Environment configuration (the same for all sub-envs).
        backend: ``"analytic"`` (vectorised closed-form dynamics, per-env subjects) or
            ``"pinocchio"`` (``pin.abaInParallel``; one subject for all). The cuffed wearer
            (``config.cuffs``) steps its two chains in closed form: ``"analytic"`` only.
        num_threads: Threads for the ``"pinocchio"`` backend.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        config: EnvConfig | None = None,
        backend: str = "analytic",
        num_threads: int = 1,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ParameterError(f"num_envs={num_envs!r} must be an integer >= 1")
        self.config = config = config if config is not None else EnvConfig()
        self.num_envs = num_envs
        self._factory = EpisodeFactory(config)
        device = self._factory.device
        self.single_action_space = action_bounds(config, device)
        self.single_observation_space = observation_bounds(config, device)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        if backend not in BACKENDS:
            raise ParameterError(f"backend={backend!r}; expected one of {BACKENDS}")
        if config.cuffs is not None and backend != "analytic":
            raise ParameterError(
                f"backend={backend!r} with cuffs: the cuffed wearer's two chains are stepped "
                "in closed form; expected backend='analytic'"
            )
        self._backend = backend
        self._num_threads = num_threads
        self._layout = observation_layout(config)
        self._slices = self._layout.slices
        self._n = self._factory.n_steps
        self._rngs: list[np.random.Generator] = []
        self._dyn: BatchedDynamics | None = None

    # --- episodes ----------------------------------------------------------------------------
    def _allocate(self, episodes: list[Episode]) -> None:
        n, length = self.num_envs, episodes[0].reference.time.shape[0]
        self._ref_q = np.zeros((n, length, 2))
        self._ref_v = np.zeros((n, length, 2))
        self._residual = np.zeros((n, self._n, 2))
        self._dist = np.zeros((n, self._n, 2))
        self._sparse = np.zeros((n, self._n + 1), dtype=bool)
        self._stiff = np.zeros((n, 2))
        self._rest = np.zeros((n, 2))
        self._hdamp = np.zeros((n, 2))
        self._tau_lim = np.zeros((n, 2))
        self._vel_lim = np.zeros((n, 2))
        self._lower = np.zeros((n, 2))
        self._upper = np.zeros((n, 2))
        self._noise = None if episodes[0].obs_noise is None else np.zeros((n, self._n + 1, 6))
        self._q = np.zeros((n, 2))
        self._v = np.zeros((n, 2))
        self._a = np.zeros((n, 2))
        self._k = np.zeros(n, dtype=np.int64)
        self._done = np.zeros(n, dtype=bool)
        self._dyn = BatchedDynamics([e.model for e in episodes], self._backend, self._num_threads)
        person = self.config.person
        self._person = (
            None if person is None else PersonWearer(person, n, self.config.control_dt, self._n)
        )
        self._cuffed = episodes[0].cuffed is not None
        if self._cuffed:  # the two chains (closed form, per-env subjects) and the cuffs
            legs = [e.cuffed for e in episodes if e.cuffed is not None]
            self._dyn = BatchedDynamics([leg.exo for leg in legs], "analytic")
            self._dyn_human = BatchedDynamics([leg.human for leg in legs], "analytic")
            self._geometry = CuffGeometry.of(legs)
            self._qh = np.zeros((n, 2))
            self._vh = np.zeros((n, 2))

    def _install(self, i: int, ep: Episode) -> None:
        self._ref_q[i] = ep.reference.q
        self._ref_v[i] = ep.reference.v
        self._residual[i] = ep.human.residual[: self._n]
        self._dist[i] = ep.tau_dist
        self._sparse[i] = ep.sparse_mask
        hc = ep.human.config
        self._stiff[i], self._rest[i], self._hdamp[i] = hc.stiffness, hc.rest_angle, hc.damping
        dev = ep.model.device
        self._tau_lim[i], self._vel_lim[i] = dev.torque_limit, dev.velocity_limit
        self._lower[i], self._upper[i] = dev.lower, dev.upper
        if self._noise is not None:
            assert ep.obs_noise is not None
            self._noise[i] = ep.obs_noise
        self._q[i], self._v[i], self._a[i] = ep.q0, ep.v0, 0.0
        self._k[i] = 0
        self._done[i] = False
        if self._person is not None:
            if ep.person is None:
                raise RuntimeError("a person wearer's episode carries no intended motion")
            q_person = ep.q0 if ep.q0_human is None else ep.q0_human  # cuffs: the human chain
            self._person.install(i, ep.person, q_person, ep.v0)
        assert self._dyn is not None
        if ep.cuffed is not None and ep.q0_human is not None:
            self._dyn.set_leg(i, ep.cuffed.exo)
            self._dyn_human.set_leg(i, ep.cuffed.human)
            self._geometry.set_leg(i, ep.cuffed)
            self._qh[i], self._vh[i] = ep.q0_human, ep.v0
            return
        self._dyn.set_leg(i, ep.model)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            if len(seed) != self.num_envs:
                raise ParameterError(f"seed has {len(seed)} entries; expected {self.num_envs}")
            seeds = list(seed)
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        subject = (options or {}).get("subject")
        episodes = [self._factory.sample(rng, subject) for rng in self._rngs]
        self._allocate(episodes)
        for i, ep in enumerate(episodes):
            self._install(i, ep)
        self._last_applied = np.zeros((self.num_envs, 2))
        self._last_human = np.zeros((self.num_envs, 2))
        self._last_clip = np.zeros((self.num_envs, 2), dtype=bool)
        self._terms = RewardTerms(*(np.zeros(self.num_envs) for _ in RewardTerms._fields))
        if self._cuffed:
            self._cuff_now = self._cuff_state()
        return self._observation(), self._info()

    def _cuff_state(self) -> CuffState:
        """The cuffs at the current state of every sub-environment."""
        cuffs = self.config.cuffs
        if cuffs is None:
            raise RuntimeError("the rigid wearer has no cuffs")
        return cuff_state(
            self._geometry, cuffs.stiffness, cuffs.damping, self._q, self._v, self._qh, self._vh
        )

    # --- stepping ----------------------------------------------------------------------------
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._dyn is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != (self.num_envs, 2):
            raise ShapeError(f"actions has shape {act.shape}; expected ({self.num_envs}, 2) [N m]")
        if not np.all(np.isfinite(act)):
            raise ShapeError("actions contain non-finite values")
        cfg = self.config
        if cfg.action_mode == "normalized":
            act = act * self._tau_lim
        resetting = self._done.copy()
        for i in np.flatnonzero(resetting).tolist():
            self._install(i, self._factory.sample(self._rngs[i]))
        active = ~resetting
        rows = np.arange(self.num_envs)
        k = np.minimum(self._k, self._n - 1)
        applied = np.clip(act, -self._tau_lim, self._tau_lim)
        if self._cuffed:
            return self._step_cuffed(applied, k, active)
        human = self._wearer_torque(rows, k, self._q, self._v, active)
        tau = applied + human + self._dist[rows, k]
        q, v = self._q.copy(), self._v.copy()
        v_start = v.copy()
        clip = np.zeros((self.num_envs, 2), dtype=bool)
        exited = np.zeros(self.num_envs, dtype=bool)
        running = active.copy()
        dt = cfg.physics_dt
        h, s = 0.5 * dt, dt / 6.0
        acc = self._dyn.accelerations
        for _ in range(cfg.physics_substeps):
            a1 = acc(q, v, tau)
            w = v + h * a1
            a2 = acc(q + h * v, w, tau)
            x = v + h * a2
            a3 = acc(q + h * w, x, tau)
            y = v + dt * a3
            a4 = acc(q + dt * x, y, tau)
            q_new = q + s * (v + 2.0 * (w + x) + y)
            v_new = v + s * (a1 + 2.0 * (a2 + a3) + a4)
            over = np.abs(v_new) > self._vel_lim
            v_new = np.where(over, np.sign(v_new) * self._vel_lim, v_new)
            run = running[:, None]
            clip |= over & run
            q = np.where(run, q_new, q)
            v = np.where(run, v_new, v)
            out = np.any((q < self._lower) | (q > self._upper), axis=1) & running
            exited |= out
            running &= ~out
        self._q = np.where(active[:, None], q, self._q)
        self._v = np.where(active[:, None], v, self._v)
        self._a = np.where(active[:, None], (v - v_start) / cfg.control_dt, self._a)
        self._k = np.where(active, self._k + 1, self._k)
        kk = self._k
        err = np.abs(self._ref_q[rows, kk] - self._q).sum(axis=1)
        terms = reward_terms(cfg, err, self._sparse[rows, kk], clip.sum(axis=1), exited)
        self._terms = RewardTerms(*(np.where(active, term, 0.0) for term in terms))
        reward = np.where(active, terms.total, 0.0)
        terminated = exited & active
        truncated = (self._k >= self._n) & active & ~terminated
        self._done = terminated | truncated
        self._last_applied = np.where(active[:, None], applied, 0.0)
        self._last_human = np.where(active[:, None], human, 0.0)
        self._last_clip = clip
        return self._observation(), reward, terminated, truncated, self._info()

    def _step_cuffed(
        self, applied: np.ndarray, k: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The step of the cuffed wearer: exo and human chains, the cuffs between them (the
        single env's :mod:`~exo_pin.sim.cuffed_step` on ``(N, 2)`` arrays)."""
        cfg, n = self.config, self.num_envs
        rows = np.arange(n)
        th = self._wearer_torque(rows, k, self._qh, self._vh, active)  # on the human joints
        te = applied + self._dist[rows, k]
        geometry, stiff, damp = self._geometry, cfg.cuffs.stiffness, cfg.cuffs.damping  # type: ignore[union-attr]
        acc_e, acc_h = self._dyn.accelerations, self._dyn_human.accelerations  # type: ignore[union-attr]

        def f(
            q: np.ndarray, v: np.ndarray, p: np.ndarray, w: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray]:
            tau_e, tau_h = cuff_torques(geometry, stiff, damp, q, v, p, w)
            return acc_e(q, v, te + tau_e), acc_h(p, w, th + tau_h)

        q, v, p, w = self._q.copy(), self._v.copy(), self._qh.copy(), self._vh.copy()
        v_start = v.copy()
        clip = np.zeros((n, 2), dtype=bool)
        exited = np.zeros(n, dtype=bool)
        running = active.copy()
        dt = cfg.physics_dt
        h, s = 0.5 * dt, dt / 6.0
        for _ in range(cfg.physics_substeps):
            a1, b1 = f(q, v, p, w)
            v2, w2 = v + h * a1, w + h * b1
            a2, b2 = f(q + h * v, v2, p + h * w, w2)
            v3, w3 = v + h * a2, w + h * b2
            a3, b3 = f(q + h * v2, v3, p + h * w2, w3)
            v4, w4 = v + dt * a3, w + dt * b3
            a4, b4 = f(q + dt * v3, v4, p + dt * w3, w4)
            q_new = q + s * (v + 2.0 * (v2 + v3) + v4)
            p_new = p + s * (w + 2.0 * (w2 + w3) + w4)
            v_new = v + s * (a1 + 2.0 * (a2 + a3) + a4)
            w_new = w + s * (b1 + 2.0 * (b2 + b3) + b4)
            over = np.abs(v_new) > self._vel_lim
            v_new = np.where(over, np.sign(v_new) * self._vel_lim, v_new)
            run = running[:, None]
            clip |= over & run
            q, v = np.where(run, q_new, q), np.where(run, v_new, v)
            p, w = np.where(run, p_new, p), np.where(run, w_new, w)
            out = np.any((q < self._lower) | (q > self._upper), axis=1) & running
            exited |= out
            running &= ~out
        keep = active[:, None]
        self._q, self._v = np.where(keep, q, self._q), np.where(keep, v, self._v)
        self._qh, self._vh = np.where(keep, p, self._qh), np.where(keep, w, self._vh)
        self._a = np.where(keep, (v - v_start) / cfg.control_dt, self._a)
        self._k = np.where(active, self._k + 1, self._k)
        self._cuff_now = cuff = self._cuff_state()
        magnitude = np.sqrt((cuff.force**2).sum(axis=2)).sum(axis=1)
        kk = self._k
        tracked = self._qh if cfg.tracking_joints == "person" else self._q
        err = np.abs(self._ref_q[rows, kk] - tracked).sum(axis=1)
        terms = reward_terms(cfg, err, self._sparse[rows, kk], clip.sum(axis=1), exited, magnitude)
        self._terms = RewardTerms(*(np.where(active, term, 0.0) for term in terms))
        reward = np.where(active, terms.total, 0.0)
        terminated = exited & active
        truncated = (self._k >= self._n) & active & ~terminated
        self._done = terminated | truncated
        self._last_applied = np.where(keep, applied, 0.0)
        self._last_human = np.where(keep, th, 0.0)
        self._last_clip = clip
        return self._observation(), reward, terminated, truncated, self._info()

    def _wearer_torque(
        self, rows: np.ndarray, k: np.ndarray, q: np.ndarray, v: np.ndarray, active: np.ndarray
    ) -> np.ndarray:
        """The wearer's torque (N, 2) [N m] at steps ``k`` of ``rows`` for angles ``q`` [rad] and
        velocities ``v`` [rad/s]: the oracle's (:meth:`~exo_pin.sim.wearer.HumanTorque.torque`,
        batched) plus the person's (``config.person``; advances its state on ``active`` rows)."""
        human = self._residual[rows, k] - self._stiff * (q - self._rest) - self._hdamp * v
        if self._person is not None:
            human = human + self._person.torque(k, q, v, active)
        return human

    # --- observation -------------------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        cfg = self.config
        rows = np.arange(self.num_envs)
        meas = np.concatenate([self._q, self._v, self._a], axis=1)
        noise = None if self._noise is None else self._noise[rows, self._k]
        meas = measure(meas, noise, cfg)
        idx = self._k[:, None] + self._factory.preview_offsets[None, :]
        obs = np.empty((self.num_envs, self._layout.size), dtype=np.float32)
        obs[:, : self._layout.measured_size] = meas
        obs[:, self._slices["q_des"]] = self._ref_q[rows[:, None], idx].reshape(self.num_envs, -1)
        obs[:, self._slices["v_des"]] = self._ref_v[rows[:, None], idx].reshape(self.num_envs, -1)
        if cfg.cuff_sensor:
            reading = sensor_reading(self._cuff_now.link_force).astype(np.float32)
            return np.concatenate([obs, reading], axis=1)
        return obs

    def _info(self) -> dict[str, Any]:
        rows = np.arange(self.num_envs)
        values = {
            "q": self._q.copy(),
            "v": self._v.copy(),
            "q_des": self._ref_q[rows, self._k].copy(),
            "error": self._ref_q[rows, self._k] - self._q,
            "tau_applied": self._last_applied.copy(),
            "tau_human": self._last_human.copy(),
            "velocity_clip": self._last_clip.copy(),
            "step": self._k.copy(),
            **{key: np.array(value) for key, value in self._terms.info().items()},
        }
        if self._cuffed:
            values["q_human"] = self._qh.copy()
            values["v_human"] = self._vh.copy()
            values["cuff_force"] = self._cuff_now.force.copy()
        mask = np.ones(self.num_envs, dtype=bool)
        return {**values, **{f"_{key}": mask for key in values}}
