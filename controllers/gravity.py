"""PD with gravity compensation: the paper's eq. (7) plus the nominal model's ``G(q)``.

    tau = Kp (q_goal - q) + Kd (v_goal - v) + G_nominal(q) [+ D v + F tanh(v / s)]

the standard baseline of exoskeleton control. A scaled PD (``tau = a * tau_PD``) can hold a
posture against gravity only with a tracking error large enough to make the holding torque;
adding the model's gravity torque at the *measured* angles removes that error (zero steady-state
error on a static posture when the model is right and nothing else acts on the leg). The goal is
the first preview sample, exactly as :class:`~controllers.pd.PD` uses it.

``G_nominal`` comes from the same nominal model as computed torque
(:class:`~controllers.computed_torque.ComputedTorque`): the true model of each episode, a fixed
nominal or identified model, or a mis-weighed one (``model_error = e``: masses and inertias
``1 + e`` times the true ones, so ``G`` is scaled by exactly ``1 + e``). With ``friction=True``
the device's viscous and Coulomb friction is compensated at the measured velocity as well.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from controllers.computed_torque import ComputedTorque
from exo_pin.conventions import PAPER_KD, PAPER_KP
from exo_pin.model.parameters import FRICTION_SMOOTHING
from exo_pin.sim.wrappers import pd_torque

if TYPE_CHECKING:
    from exo_pin.model.leg import ExoLegModel
    from exo_pin.model.parameters import LegParameters
    from exo_pin.sim.env import ExoLeaderFollowerEnv


class PDGravity(ComputedTorque):
    """Eq. (7) PD feedback plus gravity (and optionally friction) from a nominal model.

    It shares computed torque's nominal-model handling (which model, model error, read at
    :meth:`reset`), and replaces its feed-forward on the desired trajectory with the gravity
    torque at the measured angles.

    Args:
        nominal: The nominal model: ``None`` uses the true model of each episode; an
            :class:`~exo_pin.model.leg.ExoLegModel` (e.g. an identified URDF loaded with
            :func:`~exo_pin.model.leg.load_model`) or
            :class:`~exo_pin.model.parameters.LegParameters` is used for every episode.
        kp: Proportional gains (hip, knee) [N m/rad]; default the paper's.
        kd: Derivative gains (hip, knee) [N m s/rad].
        model_error: Relative error of the nominal masses and inertias, in (-1, 10].
        friction: Also compensate the device's joint friction at the measured velocity.
        name: Label for reports; default ``"pdg"`` or ``"pdg:<e>"``.

    Raises:
        ParameterError: a gain or ``model_error`` is invalid, or ``nominal`` has the wrong type.
    """

    def __init__(
        self,
        nominal: ExoLegModel | LegParameters | None = None,
        kp: tuple[float, float] = PAPER_KP,
        kd: tuple[float, float] = PAPER_KD,
        model_error: float = 0.0,
        friction: bool = False,
        name: str | None = None,
    ) -> None:
        super().__init__(nominal, kp, kd, model_error, name="pdg")
        self.friction = bool(friction)
        if name is not None:
            self.name = name
        elif self.model_error != 0.0:
            self.name = f"pdg:{self.model_error:g}"

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The nominal model's gravity torque ``G(q)`` at the angles ``q`` [N m]."""
        return np.asarray(pin.computeGeneralizedGravity(self._pin_model, self._pin_data, q))

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        obs = self._check_obs(obs)
        if self._model is None:
            raise RuntimeError(f"{self.name}: call reset(env) before the first step")
        q, v = obs[0:2], obs[2:4]
        tau = np.asarray(pd_torque(obs, self.preview_points, self.kp, self.kd)) + self.gravity(q)
        if self.friction:
            tau = tau + self._damping * v + self._friction * np.tanh(v / FRICTION_SMOOTHING)
        return tau


def feedback_budget(
    env: ExoLeaderFollowerEnv,
    kp: tuple[float, float] = PAPER_KP,
    kd: tuple[float, float] = PAPER_KD,
) -> dict[str, Any]:
    """What PD's feedback is left to make, with and without ``G``, on the episode just reset.

    Were the leg on the reference, the device would have to supply
    ``u = T - tau_w - tau_dist``, ``T = RNEA(q_d, v_d, a_d) + D v_d + F tanh(v_d / s)`` of the
    episode's true model, ``tau_w`` the oracle wearer's torque there, ``tau_dist`` the episode's
    disturbances. PD makes all of ``u`` from its error; ``pdg`` adds ``G(q_d)`` and leaves
    ``u - G``. Through the PD loop, linearised per joint at the leg's mean inertia along the
    reference (``m e'' + Kd e' + Kp e = d``), each leftover gives the error it costs; the ratio
    of their summed RMS predicts ``pdg``'s error against PD's before either is run.

    Returns:
        ``left_rms_nm`` and ``predicted_rmse_deg`` per controller (``"pd"``, ``"pdg"``; hip,
        knee), ``predicted_ratio`` (``pdg`` / ``pd``, summed RMSE) and ``gravity_rms_nm``.

    Raises:
        ParameterError: the episode's wearer is a person or cuffed (no torque along the
            reference to evaluate; the oracle wearer on the rigid leg only).
    """
    from scipy.signal import lsim

    from exo_pin.exceptions import ParameterError

    episode = env.episode
    if episode.person is not None or episode.cuffed is not None:
        raise ParameterError(
            "feedback_budget needs the oracle wearer on the rigid leg; this episode's wearer "
            "is a person or cuffed"
        )
    ct = ComputedTorque()  # the episode's true model
    ct.reset(env)
    model = episode.model.model
    data = model.createData()
    ref = episode.reference
    n = int(episode.tau_dist.shape[0])
    q, v, a = ref.q[:n], ref.v[:n], ref.a[:n]
    need = np.array([ct.feedforward(q[k], v[k], a[k]) for k in range(n)])
    wearer = np.array([episode.human.torque(k, q[k], v[k]) for k in range(n)])
    gravity = np.array([pin.computeGeneralizedGravity(model, data, q[k]) for k in range(n)])
    mass = np.mean([np.diag(pin.crba(model, data, q[k])) for k in range(n)], axis=0)
    left_pd = need - wearer - episode.tau_dist
    left = {"pd": left_pd, "pdg": left_pd - gravity}
    dt = float(env.config.control_dt)
    t = np.arange(n) * dt
    predicted: dict[str, list[float]] = {}
    for key, d in left.items():
        errors = []
        for j in range(2):
            loop = ([1.0], [float(mass[j]), float(kd[j]), float(kp[j])])
            _, e, _ = lsim(loop, d[:, j], t)
            errors.append(float(np.degrees(np.sqrt(np.mean(e**2)))))
        predicted[key] = errors
    return {
        "left_rms_nm": {k: np.sqrt(np.mean(d**2, axis=0)).tolist() for k, d in left.items()},
        "gravity_rms_nm": np.sqrt(np.mean(gravity**2, axis=0)).tolist(),
        "predicted_rmse_deg": predicted,
        "predicted_ratio": sum(predicted["pdg"]) / sum(predicted["pd"]),
    }
