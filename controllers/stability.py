"""Certified stability of the scaled PD loop: the largest scale the sampled loop tolerates.

The adapter's torque is ``tau = a * (Kp e + Kd e_dot)`` per joint, computed at 500 Hz and held
over each control period (zero-order hold). Linearised about a slow motion, the leg is
``M(q) e_ddot = -tau - D e_dot`` (gravity, Coriolis and the wearer's passive torques act at gait
frequencies and do not move the high-frequency limit; ``D`` is the device's viscous friction).
Discretised exactly (matrix exponential over one period), with ``d`` periods of
read-compute-write delay and the velocity the controller actually uses (the measured one, or the
finite difference of the encoder angles), the loop is the linear map ``z[k+1] = F(a, M) z[k]``
with state ``z = (e, e_dot[, e_prev], c[k-1], ..., c[k-d])``; it is stable when the spectral
radius ``rho(F) < 1``. The bound is the largest scale with ``rho < 1`` for every ``M(q)`` on a
grid over the range of motion, from the model a device would have (nominal or identified), for a
leg whose inertia may be ``margin`` lighter than that model (``M`` scaled by ``1 - margin``).
The algebra, the closed form for one joint (``a < 2 m / (Kd dt)`` without delay) and the figures
are in ``docs/stability.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm

from exo_pin.conventions import CONTROL_RATE, JOINTS, N_JOINTS, PAPER_KD, PAPER_KP
from exo_pin.exceptions import ParameterError
from exo_pin.model.leg import ExoLegModel

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: Velocity signals the controller may use.
VELOCITY_SIGNALS = ("measured", "difference")
#: Default margin for model error: the leg's inertia may be 20 % below the model's.
DEFAULT_MARGIN = 0.2
#: Default grid over the range of motion (hip points, knee points).
GRID_POINTS = (3, 37)
#: Smallest scale considered: the loop is marginal (rho = 1) at a = 0 without gravity.
MIN_SCALE = 0.05
#: Largest scale searched.
MAX_SCALE = 100.0


@dataclass(frozen=True)
class LoopModel:
    """The sampled PD loop as the device runs it.

    Attributes:
        dt: Control period [s].
        kp: Proportional gains (hip, knee) [N m/rad].
        kd: Derivative gains (hip, knee) [N m s/rad].
        delay_steps: Read-compute-write delay [control periods]: 1 on a real device (the command
            computed from the samples of step ``k`` acts during step ``k + 1``), 0 in the
            simulator (:class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` applies it at once).
        velocity: ``"measured"`` (the velocity signal of the observation, as in the simulator) or
            ``"difference"`` (``(q[k] - q[k-1]) / dt`` from the encoders).
        damping: Viscous joint friction of the device (hip, knee) [N m s/rad].
    """

    dt: float = 1.0 / CONTROL_RATE
    kp: tuple[float, float] = PAPER_KP
    kd: tuple[float, float] = PAPER_KD
    delay_steps: int = 1
    velocity: str = "measured"
    damping: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt={self.dt!r} must be a finite period > 0 [s]")
        for name in ("kp", "kd", "damping"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(
                    f"{name}={getattr(self, name)!r} must be two finite values >= 0 (hip, knee)"
                )
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= 10:
            raise ParameterError(f"delay_steps={d!r} must be an integer in [0, 10]")
        if self.velocity not in VELOCITY_SIGNALS:
            raise ParameterError(f"velocity={self.velocity!r} must be one of {VELOCITY_SIGNALS}")

    @classmethod
    def simulator(cls, **changes: Any) -> LoopModel:
        """The loop of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`: no delay, measured v."""
        return cls(**{"delay_steps": 0, **changes})


def inertia_grid(
    model: ExoLegModel, points: tuple[int, int] = GRID_POINTS, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """``M(q)`` on a grid over the model's range of motion, times ``1 - margin``.

    Returns:
        The angles (N, 2) [rad] and the inertia matrices (N, 2, 2) [kg m^2].
    """
    if not 0.0 <= margin < 1.0:
        raise ParameterError(f"margin={margin!r} must be in [0, 1)")
    lim = model.limits
    axes = [np.linspace(lim.lower[j], lim.upper[j], int(points[j])) for j in range(N_JOINTS)]
    qs = np.array([(h, k) for h in axes[0] for k in axes[1]])
    inertias = np.array([model.mass_matrix(q) for q in qs]) * (1.0 - margin)
    return qs, inertias


#: Plants kept by :func:`_discretise` (the oldest is dropped first).
_CACHE_SIZE = 8
_CACHE: dict[tuple[bytes, float, tuple[float, ...]], tuple[np.ndarray, np.ndarray]] = {}


def _discretise(inertias: np.ndarray, loop: LoopModel) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``M e_ddot = u - D e_dot``: ``(Ad, Bd)``.

    Independent of the scale, so the last few are kept (a bisection asks for the same plant).
    """
    key = (inertias.tobytes(), float(loop.dt), tuple(float(x) for x in loop.damping))
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    n = inertias.shape[0]
    minv = np.linalg.inv(inertias)
    if not any(loop.damping):  # the double integrator in closed form
        dt = loop.dt
        ad = np.tile(np.eye(4), (n, 1, 1))
        ad[:, 0:2, 2:4] = dt * np.eye(2)
        out = (ad, np.concatenate([0.5 * dt * dt * minv, dt * minv], axis=1))
    else:
        cont = np.zeros((n, 6, 6))
        cont[:, 0:2, 2:4] = np.eye(2)
        cont[:, 2:4, 2:4] = -minv @ np.diag(loop.damping)
        cont[:, 2:4, 4:6] = minv
        big = expm(cont * loop.dt)
        out = (big[:, 0:4, 0:4], big[:, 0:4, 4:6])
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = out
    return out


def closed_loop_matrices(scale: Any, inertias: np.ndarray, loop: LoopModel) -> np.ndarray:
    """``F(a, M)`` for each inertia matrix: (N, n, n), ``n = 4 (+2) + 2 d`` (module docstring).

    Args:
        scale: The PD scale ``a`` (hip, knee) [-].
        inertias: ``M(q)`` (N, 2, 2) [kg m^2].
        loop: The loop.
    """
    a = np.asarray(scale, dtype=np.float64).reshape(N_JOINTS)
    ad, bd = _discretise(inertias, loop)
    kp = np.diag(a * np.asarray(loop.kp))
    kd = np.diag(a * np.asarray(loop.kd))
    diff = loop.velocity == "difference"
    d = loop.delay_steps
    nx = 4 + (2 if diff else 0)
    size = nx + 2 * d
    n = inertias.shape[0]
    # the command c[k] = -(Kp e[k] + Kd v_hat[k]) as a row block over z
    gain = np.zeros((2, size))
    gain[:, 0:2] = -kp
    if diff:
        gain[:, 0:2] -= kd / loop.dt
        gain[:, 4:6] = kd / loop.dt
    else:
        gain[:, 2:4] = -kd
    f = np.zeros((n, size, size))
    f[:, 0:4, 0:4] = ad
    if d == 0:
        f[:, 0:4, :] += bd @ gain
    else:
        f[:, 0:4, size - 2 : size] = bd  # the command computed d periods ago acts now
        f[:, nx : nx + 2, :] = gain  # newest buffered command
        for i in range(1, d):
            lo = nx + 2 * i
            f[:, lo : lo + 2, lo - 2 : lo] = np.eye(2)
    if diff:
        f[:, 4:6, 0:2] = np.eye(2)  # e_prev[k+1] = e[k]
    return f


def spectral_radius(scale: Any, inertias: np.ndarray, loop: LoopModel) -> float:
    """Largest ``rho(F(a, M))`` over the inertia matrices (the worst posture)."""
    eig = np.linalg.eigvals(closed_loop_matrices(scale, inertias, loop))
    return float(np.max(np.abs(eig)))


def _largest_stable(rho: Any, hi: float = MAX_SCALE, tol: float = 1e-4) -> float:
    """The largest ``t`` in ``[MIN_SCALE, hi]`` with ``rho(s) < 1`` for the scanned ``s <= t``.

    Scans upward in steps of 10 % (so an unstable band above a stable one is found first), then
    bisects the first crossing to ``tol`` (relative).
    """
    if rho(MIN_SCALE) >= 1.0:
        return 0.0
    lo = MIN_SCALE
    while lo < hi:
        nxt = min(lo * 1.1, hi)
        if rho(nxt) >= 1.0:
            top = nxt
            while top - lo > tol * lo:
                mid = 0.5 * (lo + top)
                lo, top = (mid, top) if rho(mid) < 1.0 else (lo, mid)
            return lo
        lo = nxt
    return hi


@dataclass(frozen=True)
class StabilityBound:
    """The bound and how it was obtained.

    Attributes:
        per_joint: The bound per joint (hip, knee): the loop is stable for every pair of scales
            in ``[MIN_SCALE, per_joint[0]] x [MIN_SCALE, per_joint[1]]`` on every posture of the
            grid, with the margin. It is the square of side :attr:`common` (the joints are
            coupled through ``M(q)``, so one joint's limit depends on the other's scale; the
            square is checked on a 3 x 3 grid of scales, :func:`box_radius`).
        common: The largest common scale ``a = a_hip = a_knee`` with the margin.
        common_unmargined: The same for the model itself (no margin).
        per_joint_unmargined: :attr:`per_joint` for the model itself.
        margin: The model-error margin used [-].
        delay_steps: The loop's delay [control periods].
        worst_q: The posture (hip, knee) [rad] of largest spectral radius at ``common``.
    """

    per_joint: tuple[float, float]
    common: float
    common_unmargined: float
    per_joint_unmargined: tuple[float, float]
    margin: float
    delay_steps: int
    worst_q: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, per-joint values keyed by joint."""
        return {
            "per_joint": dict(zip(JOINTS, self.per_joint, strict=True)),
            "common": self.common,
            "common_unmargined": self.common_unmargined,
            "per_joint_unmargined": dict(zip(JOINTS, self.per_joint_unmargined, strict=True)),
            "margin": self.margin,
            "delay_steps": self.delay_steps,
            "worst_q_deg": [float(np.degrees(v)) for v in self.worst_q],
        }


def common_bound(inertias: np.ndarray, loop: LoopModel) -> float:
    """Largest common scale with ``rho < 1`` over ``inertias`` (:func:`spectral_radius`)."""
    return _largest_stable(lambda s: spectral_radius((s, s), inertias, loop))


def box_radius(corner: Any, inertias: np.ndarray, loop: LoopModel, n: int = 3) -> float:
    """Largest spectral radius over an ``n x n`` grid of scales in ``[MIN_SCALE, corner]``."""
    axes = [np.linspace(MIN_SCALE, max(float(c), MIN_SCALE), n) for c in corner]
    return max(spectral_radius((h, k), inertias, loop) for h in axes[0] for k in axes[1])


def stability_bound(
    model: ExoLegModel,
    loop: LoopModel | None = None,
    margin: float = DEFAULT_MARGIN,
    points: tuple[int, int] = GRID_POINTS,
) -> StabilityBound:
    """The certified scale bound of the PD loop on ``model`` (module docstring).

    Args:
        model: The model a device would have of its wearer (nominal or identified; never the
            simulator's truth).
        loop: The loop (default :class:`LoopModel`: one period of delay, measured velocity).
        margin: The leg's inertia may be this fraction below the model's [-], in [0, 1).
        points: Grid over the range of motion (hip, knee).
    """
    loop = loop if loop is not None else LoopModel()
    qs, raw = inertia_grid(model, points)
    _, inertias = inertia_grid(model, points, margin)
    common = common_bound(inertias, loop)
    eig = np.linalg.eigvals(closed_loop_matrices((common, common), inertias, loop))
    worst = qs[int(np.argmax(np.max(np.abs(eig), axis=1)))]
    side = common
    while side > MIN_SCALE and box_radius((side, side), inertias, loop) >= 1.0:
        side *= 0.99  # the square's inner grid points are stable too (never seen to shrink)
    raw_common = common_bound(raw, loop)
    return StabilityBound(
        per_joint=(side, side),
        common=common,
        common_unmargined=raw_common,
        per_joint_unmargined=(raw_common, raw_common),
        margin=float(margin),
        delay_steps=loop.delay_steps,
        worst_q=(float(worst[0]), float(worst[1])),
    )


def driven_chain(env: ExoLeaderFollowerEnv) -> ExoLegModel:
    """The chain the actuators drive in the env's current episode: the leg (the rigid wearer) or,
    with cuffs, the exoskeleton's own links and armature (the person's segments hang on soft
    straps): the model whose loop a bound certifies."""
    cuffed = env.episode.cuffed
    return env.episode.model if cuffed is None else cuffed.exo


#: Bounds computed by :func:`episode_bound`, per wearer and loop (the oldest dropped first).
_BOUNDS: dict[tuple[Any, ...], tuple[float, float]] = {}
_BOUNDS_SIZE = 256


def episode_bound(
    env: ExoLeaderFollowerEnv,
    kp: Any,
    kd: Any,
    delay_steps: int = 0,
    nominal: ExoLegModel | None = None,
) -> np.ndarray:
    """The certified per-joint scale bound of the env's current wearer (hip, knee) [-].

    :func:`controllers.stability.stability_bound` of the episode's leg (the model a device has
    after identifying the wearer), the simulator's loop (no delay, the measured velocity) with
    the gains ``kp``, ``kd``, :data:`DEFAULT_MARGIN`; as ``controllers.suite_run.condition_bound``
    computes it. With cuffs (``EnvConfig.cuffs``) the actuators drive the exoskeleton's own links
    and armature, and at the loop's high frequencies the person's segments hang on soft straps:
    the bound is the exoskeleton chain's (``episode.cuffed.exo``), far below the rigid leg's (1.21
    against 1.70 on the default wearer; without it the safe adapter chattered in cuffs). With
    ``delay_steps`` the loop's read-compute-write delay (a device's bus latency, 1 on a real
    device): about half the delay-free bound (0.93 against 1.86 on the default wearer). Cached
    per model and delay. With ``nominal`` (a fixed model of the wearer, e.g. an identified URDF)
    that model's leg instead of the episode's; on the rigid wearer only.
    """
    if nominal is not None and env.episode.cuffed is not None:
        raise ParameterError(
            "a fixed nominal model of the wearer is a rigid leg; with cuffs the bound is the "
            "exoskeleton chain's, which comes from the episode"
        )
    dt = float(env.config.control_dt)
    kp_t = (float(kp[0]), float(kp[1]))
    kd_t = (float(kd[0]), float(kd[1]))
    model = driven_chain(env) if nominal is None else nominal
    armature = tuple(float(a) for a in model.model.armature)
    key = (env.episode.cuffed is None, model.parameters, armature, dt, kp_t, kd_t, int(delay_steps))
    if key not in _BOUNDS:
        if len(_BOUNDS) >= _BOUNDS_SIZE:
            del _BOUNDS[next(iter(_BOUNDS))]
        loop = LoopModel(dt=dt, kp=kp_t, kd=kd_t, delay_steps=int(delay_steps))
        _BOUNDS[key] = stability_bound(model, loop, DEFAULT_MARGIN).per_joint
    return np.array(_BOUNDS[key])
