"""A person who walks the desired gait on their own: the wearer of transparency tests.

:class:`OwnMotionWearer` replaces an episode's oracle wearer (:mod:`exo_pin.sim.wearer`) through
``ExoLeaderFollowerEnv.set_wearer_torque`` (:mod:`exo_pin.sim.env`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from exo_pin.sim.wearer import _scalar

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv


#: The own-motion wearer's joint stiffness (hip, knee) [N m/rad] and damping [N m s/rad] about
#: their intended motion: a healthy leg's swing impedance (:class:`OwnMotionWearer`).
OWN_MOTION_STIFFNESS = (100.0, 60.0)
OWN_MOTION_DAMPING = (5.0, 3.0)


class OwnMotionWearer:
    """A person who walks the desired gait on their own, ``lag`` seconds late: the wearer of
    transparency tests (``controllers.transparent``, ``tools.bench_cuffs``).

    ``tau = RNEA_person(q_i, v_i, a_i) + K (q_i - q) + D (v_i - v)`` on the person's joints,
    ``q_i`` the episode's desired trajectory ``lag`` late (the first pose held until then), the
    inverse dynamics of the person's own segments (the human chain with cuffs, else the whole
    leg), ``K``, ``D`` :data:`OWN_MOTION_STIFFNESS`, :data:`OWN_MOTION_DAMPING`. :meth:`install`
    hands it to the env as ``residual - K q - D v`` (:meth:`ExoLeaderFollowerEnv.set_wearer_torque
    <exo_pin.sim.env.ExoLeaderFollowerEnv.set_wearer_torque>`), in place of the oracle wearer.

    Args:
        env: The env, after :meth:`reset` (its episode's reference and model).
        lag: The person's own lag [s], >= 0.

    Attributes:
        q: The intended angles per reference sample [rad]; ``v`` their velocities.
    """

    def __init__(self, env: ExoLeaderFollowerEnv, lag: float) -> None:
        lag = _scalar("lag", lag, 0.0, 1.0)
        ep = env.episode
        ref = ep.reference
        shift = int(round(lag / env.config.control_dt))
        idx = np.arange(len(ref.time)) - shift
        moving = idx >= 0  # before the lag has passed, the wearer holds the first pose
        idx = np.maximum(idx, 0)
        self.q = ref.q[idx]
        self.v = ref.v[idx] * moving[:, None]
        a = ref.a[idx] * moving[:, None]
        person = ep.cuffed.human if ep.cuffed is not None else ep.model
        model = person.model
        data = model.createData()
        self.feedforward = np.array(
            [pin.rnea(model, data, q, v, acc) for q, v, acc in zip(self.q, self.v, a, strict=True)]
        )
        self.env = env

    def install(self) -> None:
        """Make this the env's wearer for the rest of the episode."""
        k, d = np.array(OWN_MOTION_STIFFNESS), np.array(OWN_MOTION_DAMPING)
        self.env.set_wearer_torque(
            self.feedforward + k * self.q + d * self.v, OWN_MOTION_STIFFNESS, (0.0, 0.0),
            OWN_MOTION_DAMPING,
        )  # fmt: skip
