"""The floor: the best tracking found for a whole episode under the device's torque limits.

:func:`solve_floor` builds the episode's whole-horizon :class:`~controllers.optimal.problem.
TrackingProblem` (the subject's true Pinocchio model, knots at the control rate or every
``knot_steps`` control steps, the device's torque limits as hard bounds, the wearer's residual
feed-forward as a known torque per knot and his passive stiffness and damping plus the device's
joint friction inside the dynamics) and solves it with ``SolverBoxFDDP`` from several initial
guesses:

* ``zero``: zero torque, the desired states as the (infeasible) state guess;
* ``pd``: a rollout of the paper's PD (eq. 7) on the problem's dynamics;
* ``ct``: a rollout of computed torque (true model) on the problem's dynamics.

DDP is local: the lowest cost is kept, and it is **the best found**, an upper bound on the
optimum, not the optimum. By default the episode's random torques (noise, pushes: fixed by the
env seed) are in the problem as known torques, an oracle that knows them in advance: the floor is
then the best tracking found for exactly this episode, and no causal controller can beat the
optimum. With ``disturbance="unknown"`` they are not: the plan is made on the noise-free parts
and meets the noise and pushes in the replay; a plan that rides the torque limit has no margin
left (BoxFDDP's gains are zero on saturated controls) and drifts, so that variant measures
fragility rather than a floor (``docs/optimal_control.md``).

:class:`FloorController` replays the solution in the env through the common controller interface,
``u = u*_k - K_k (x - x*_k)`` with Crocoddyl's feedback gains ``K_k`` (``solver.K``), so the
random disturbances the plan did not know are rejected as the optimal local policy would; its
metrics are the env's, like every other controller's. It is registered as ``floor`` (and
``floor:open`` for the open-loop replay, ``floor:unknown`` for the plan without the disturbances).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import crocoddyl
import numpy as np
import pinocchio as pin

from controllers.base import Controller
from controllers.optimal.problem import PassiveTorque, TrackingProblem, TrackingWeights
from controllers.registry import register_controller
from exo_pin.conventions import PAPER_KD, PAPER_KP
from exo_pin.exceptions import ParameterError
from exo_pin.model.parameters import FRICTION_SMOOTHING

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv
    from exo_pin.sim.episode import Episode

#: Initial guesses :func:`solve_floor` knows.
GUESSES = ("zero", "pd", "ct")


@dataclass(frozen=True)
class FloorConfig:
    """How the floor is solved.

    Attributes:
        knot_steps: Control steps per knot (2: 1100 knots at 250 Hz for the default 4.4 s
            episode, each torque held over two control steps; 1: knots at the 500 Hz control
            rate, the env's hold exactly, about 2.3x the compute for the same tracking).
        weights: Cost weights.
        max_iterations: BoxFDDP iterations of the best guess, in all.
        screen_iterations: BoxFDDP iterations every guess gets before the best is chosen.
        stop_threshold: Crocoddyl's stopping criterion (``th_stop``).
        guesses: Initial guesses tried, from :data:`GUESSES`.
        disturbance: ``"known"`` (default: the episode's torque noise and pushes are in the
            problem as a known torque per knot, an oracle: the floor is then the best tracking
            found for exactly this episode) or ``"unknown"`` (they are not: the plan meets them
            in the replay, where only its feedback gains can answer them).
    """

    knot_steps: int = 2
    weights: TrackingWeights = field(default_factory=TrackingWeights)
    max_iterations: int = 80
    guesses: tuple[str, ...] = GUESSES
    disturbance: str = "known"
    screen_iterations: int = 15
    stop_threshold: float = 1e-4

    def __post_init__(self) -> None:
        if isinstance(self.knot_steps, bool) or not isinstance(self.knot_steps, int):
            raise ParameterError(f"knot_steps={self.knot_steps!r} must be an integer >= 1")
        if self.knot_steps < 1:
            raise ParameterError(f"knot_steps={self.knot_steps!r} must be an integer >= 1")
        if not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ParameterError(f"max_iterations={self.max_iterations!r} must be an integer >= 1")
        unknown = [g for g in self.guesses if g not in GUESSES]
        if not self.guesses or unknown:
            raise ParameterError(
                f"guesses={self.guesses!r}: expected a non-empty subset of {GUESSES}"
            )
        if self.disturbance not in ("unknown", "known"):
            raise ParameterError(f"disturbance={self.disturbance!r}; expected 'unknown' or 'known'")


@dataclass
class FloorSolution:
    """The best solution found for an episode.

    Attributes:
        xs: Planned states ``(q, v)`` at the knots (N + 1, 4) [rad, rad/s].
        us: Device torques (N, 2) [N m], within the limits.
        gains: Feedback gains ``K`` (N, 2, 4): ``u = u* - K (x - x*)``.
        knot_steps: Control steps per knot.
        cost: Its cost.
        guess: The initial guess it came from.
        costs: Cost reached from each guess.
        iterations: BoxFDDP iterations from each guess.
        wall_s: Wall time of the whole solve, all guesses [s].
        planned_rmse_deg: RMSE of the planned angles against the desired ones (hip, knee) [deg]
            (the floor on the problem's own, noise-free dynamics).
        cpu_s: CPU time of this process during the solve [s] (on shared cores, less than
            ``wall_s``).
    """

    xs: np.ndarray
    us: np.ndarray
    gains: np.ndarray
    knot_steps: int
    cost: float
    guess: str
    costs: dict[str, float]
    iterations: dict[str, int]
    wall_s: float
    planned_rmse_deg: tuple[float, float]
    cpu_s: float = 0.0

    def save(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {k: v for k, v in asdict(self).items() if k not in ("xs", "us", "gains")}
        np.savez(path, xs=self.xs, us=self.us, gains=self.gains, meta=np.array(repr(meta)))
        return path

    @classmethod
    def load(cls, path: Path) -> FloorSolution:
        import ast

        with np.load(path) as f:
            meta = ast.literal_eval(str(f["meta"]))
            return cls(xs=f["xs"], us=f["us"], gains=f["gains"], **meta)


def _known_torque(episode: Episode, config: FloorConfig) -> np.ndarray:
    """The known torque per control step (N, 2) [N m]: the wearer's residual (+ disturbance)."""
    n = episode.tau_dist.shape[0]
    known = np.array(episode.human.residual[:n], dtype=np.float64)
    if config.disturbance == "known":
        known += episode.tau_dist
    return known


def floor_problem(episode: Episode, config: FloorConfig) -> TrackingProblem:
    """The episode's whole-horizon problem (module docstring)."""
    n = episode.tau_dist.shape[0]
    s = config.knot_steps
    if n % s:
        raise ParameterError(f"knot_steps={s} does not divide the episode's {n} control steps")
    ref, h, device = episode.reference, episode.human, episode.model.device
    dt = float(ref.control_dt) * s
    known = _known_torque(episode, config).reshape(n // s, s, 2).mean(axis=1)
    passive = PassiveTorque.of(device, h.stiffness, h.rest_angle, h.damping)
    return TrackingProblem(
        episode.model.model,
        device,
        passive,
        ref.q[: n + 1 : s],
        ref.v[: n + 1 : s],
        known,
        dt,
        config.weights,
        x0=np.concatenate([episode.q0, episode.v0]),
    )


def _guess(
    name: str, tp: TrackingProblem, episode: Episode, config: FloorConfig
) -> tuple[list, list]:
    ref, s = episode.reference, config.knot_steps
    q_des, v_des, a_des = ref.q[::s], ref.v[::s], ref.a[::s]
    kp, kd = np.asarray(PAPER_KP), np.asarray(PAPER_KD)
    if name == "zero":
        xs = np.hstack([q_des[: tp.horizon + 1], v_des[: tp.horizon + 1]])
        xs[0] = tp.problem.x0
        return list(xs), [np.zeros(2) for _ in range(tp.horizon)]
    if name == "pd":
        return tp.rollout(lambda i, x: kp * (q_des[i] - x[:2]) + kd * (v_des[i] - x[2:]))
    model, data = episode.model.model, episode.model.model.createData()
    dev = episode.model.device
    damping, coulomb = np.asarray(dev.damping), np.asarray(dev.friction)

    def ct(i: int, x: np.ndarray) -> np.ndarray:
        ff = pin.rnea(model, data, q_des[i], v_des[i], a_des[i])
        ff = ff + damping * v_des[i] + coulomb * np.tanh(v_des[i] / FRICTION_SMOOTHING)
        return np.asarray(ff + kp * (q_des[i] - x[:2]) + kd * (v_des[i] - x[2:]))

    return tp.rollout(ct)


def _solver(tp: TrackingProblem, config: FloorConfig) -> crocoddyl.SolverBoxFDDP:
    solver = crocoddyl.SolverBoxFDDP(tp.problem)
    solver.th_stop = config.stop_threshold
    return solver


def solve_floor(episode: Episode, config: FloorConfig | None = None) -> FloorSolution:
    """Solve the episode's floor from each initial guess and keep the lowest cost.

    Every guess gets ``screen_iterations`` BoxFDDP iterations; the lowest-cost one then goes on
    to ``max_iterations`` in all (or until Crocoddyl's stopping criterion is below
    ``stop_threshold``).

    Args:
        episode: The env's episode (``env.episode`` after ``reset``).
        config: How to solve it.

    Returns:
        The best solution found (an upper bound on the optimum).
    """
    config = config if config is not None else FloorConfig()
    t0, c0 = time.perf_counter(), time.process_time()
    tp = floor_problem(episode, config)
    screened: dict[str, tuple[float, list, list]] = {}
    costs, iterations = {}, {}
    for name in config.guesses:
        solver = _solver(tp, config)
        xs, us = _guess(name, tp, episode, config)
        solver.solve(xs, us, min(config.screen_iterations, config.max_iterations), False)
        costs[name], iterations[name] = float(solver.cost), int(solver.iter)
        screened[name] = (float(solver.cost), list(solver.xs), list(solver.us))
    guess = min(screened, key=lambda g: screened[g][0])
    _, xs, us = screened[guess]
    solver = _solver(tp, config)
    solver.solve(xs, us, max(config.max_iterations - iterations[guess], 1), False)
    iterations[guess] += int(solver.iter)
    xs_arr, us_arr = np.array(solver.xs), np.array(solver.us)
    cost = float(tp.problem.calc(list(xs_arr), list(us_arr)))
    s = config.knot_steps
    err = episode.reference.q[: len(xs_arr) * s : s] - xs_arr[:, :2]
    rmse = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    costs[guess] = cost
    gains = np.array(solver.K)
    return FloorSolution(
        xs=xs_arr,
        us=us_arr,
        gains=gains,
        knot_steps=s,
        cost=cost,
        guess=guess,
        costs=costs,
        iterations=iterations,
        wall_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        planned_rmse_deg=(float(rmse[0]), float(rmse[1])),
    )


def episode_key(episode: Episode, config: FloorConfig) -> str:
    """A hash of everything the floor depends on (the cache key)."""
    n = episode.tau_dist.shape[0]
    h = hashlib.sha256()
    for arr in (
        episode.model.dynamic_parameters(),
        episode.reference.q[: n + 1],
        episode.reference.v[: n + 1],
        _known_torque(episode, config),
        episode.q0,
        episode.v0,
        np.asarray(episode.human.stiffness),
        np.asarray(episode.human.rest_angle),
        np.asarray(episode.human.damping),
    ):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    h.update(repr(episode.model.device).encode())
    h.update(repr(config).encode())
    h.update(crocoddyl.__version__.encode())
    return h.hexdigest()[:20]


class FloorController(Controller):
    """Replays the episode's floor through the common interface (module docstring).

    Args:
        config: How the floor is solved.
        feedback: Apply Crocoddyl's feedback gains (``False``: the open-loop torques).
        cache_dir: Folder of solved floors (``<hash>.npz``, :func:`episode_key`); ``None``: no
            disk cache.
        name: Label for reports.
    """

    def __init__(
        self,
        config: FloorConfig | None = None,
        feedback: bool = True,
        cache_dir: Path | None = None,
        name: str = "floor",
    ) -> None:
        self.config = config if config is not None else FloorConfig()
        self.feedback = bool(feedback)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.name = name
        self.last_scale = None
        self.solution: FloorSolution | None = None
        #: Solve wall and CPU time of each episode [s] (0 when read from the cache).
        self.solve_times: list[float] = []
        self.solve_cpu_times: list[float] = []
        #: Per episode: planned RMSE (hip, knee) [deg], the guess kept, each guess's cost.
        self.planned_rmse: list[tuple[float, float]] = []
        self.best_guesses: list[str] = []
        self.guess_costs: list[dict[str, float]] = []

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        super().reset(env)
        episode = env.episode
        path = None
        if self.cache_dir is not None:
            path = self.cache_dir / f"{episode_key(episode, self.config)}.npz"
            if path.is_file():
                self.solution = FloorSolution.load(path)
                self._record(self.solution, cached=True)
                return
        self.solution = solve_floor(episode, self.config)
        self._record(self.solution, cached=False)
        if path is not None:
            self.solution.save(path)

    def _record(self, sol: FloorSolution, cached: bool) -> None:
        self.solve_times.append(0.0 if cached else sol.wall_s)
        self.solve_cpu_times.append(0.0 if cached else sol.cpu_s)
        self.planned_rmse.append(sol.planned_rmse_deg)
        self.best_guesses.append(sol.guess)
        self.guess_costs.append(dict(sol.costs))

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        obs = self._check_obs(obs)
        sol = self.solution
        if sol is None:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        k = int(info["step"])
        i = min(k // sol.knot_steps, len(sol.us) - 1)
        u = sol.us[i]
        if not self.feedback:
            return np.array(u)
        frac = (k - i * sol.knot_steps) / sol.knot_steps
        x_plan = (1.0 - frac) * sol.xs[i] + frac * sol.xs[i + 1]
        return np.asarray(u - sol.gains[i] @ (obs[0:4] - x_plan))


def _floor(arg: str | None) -> Controller:
    if arg is None:
        return FloorController()
    if arg == "open":
        return FloorController(feedback=False, name="floor:open")
    if arg == "unknown":
        return FloorController(FloorConfig(disturbance="unknown"), name="floor:unknown")
    raise ParameterError(f"'floor:{arg}': expected floor, floor:open or floor:unknown")


register_controller("floor", _floor)
__all__ = ["FloorConfig", "FloorController", "FloorSolution", "floor_problem", "solve_floor"]
