"""Fixed-step integrators of the leg's dynamics on Pinocchio's ABA.

The simulation uses classical 4th-order Runge-Kutta on the state ``(q, v)`` with the joint torque
held constant over the step (zero-order hold, as a motor driver does between commands). At the
default 2 kHz physics rate it conserves the energy of the unactuated leg to better than 1e-6 J over
10 s (``tests/test_identities.py``). Semi-implicit (symplectic) Euler is offered for comparison.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from exo_pin.exceptions import ParameterError

#: Names accepted by :func:`get_integrator`.
INTEGRATORS = ("rk4", "semi_implicit_euler")

Step = Callable[
    [pin.Model, pin.Data, np.ndarray, np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]
]


def rk4_step(
    model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of ``q' = v, v' = aba(q, v, tau)`` (4 ABA calls). Returns new ``(q, v)``."""
    aba = pin.aba
    a1 = aba(model, data, q, v, tau).copy()
    q2 = q + 0.5 * dt * v
    v2 = v + 0.5 * dt * a1
    a2 = aba(model, data, q2, v2, tau).copy()
    q3 = q + 0.5 * dt * v2
    v3 = v + 0.5 * dt * a2
    a3 = aba(model, data, q3, v3, tau).copy()
    q4 = q + dt * v3
    v4 = v + dt * a3
    a4 = aba(model, data, q4, v4, tau)
    q_next = q + (dt / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_next = v + (dt / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return q_next, v_next


def semi_implicit_euler_step(
    model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One semi-implicit Euler step (1 ABA call): ``v += dt a(q, v)``, then ``q += dt v``."""
    v_next = v + dt * pin.aba(model, data, q, v, tau)
    return q + dt * v_next, v_next


#: ABA calls each integrator makes per step.
ABA_CALLS = {"rk4": 4, "semi_implicit_euler": 1}


def get_integrator(name: str) -> Step:
    """Return the step function called ``name`` (one of :data:`INTEGRATORS`)."""
    if name == "rk4":
        return rk4_step
    if name == "semi_implicit_euler":
        return semi_implicit_euler_step
    raise ParameterError(f"integrator={name!r} is unknown; expected one of {INTEGRATORS}")
