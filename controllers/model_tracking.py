"""How well computed torque on a model tracks a subject: what an identified model is judged by.

``tools.bench_identification`` (and the identification tests) run the computed-torque controller
in the leader-follower environment on a simulated subject with the true, the identified and the
nominal model; the identified model's tracking should be close to the true model's.
"""

from __future__ import annotations

import numpy as np

from controllers.computed_torque import ComputedTorque
from controllers.evaluation import evaluate_controller
from exo_pin.model.leg import ExoLegModel
from exo_pin.model.parameters import DeviceParameters, LegParameters
from exo_pin.sim.config import EnvConfig


def tracking_rmse(
    nominal: ExoLegModel,
    subject: LegParameters,
    device: DeviceParameters,
    *,
    clean: bool,
    seeds: tuple[int, ...] = (0,),
) -> np.ndarray:
    """Tracking RMSE (hip, knee) [rad] of computed torque on ``nominal`` in the env on ``subject``.

    Args:
        nominal: The controller's model.
        subject: The simulated leg; ``device`` gives its limits and damping.
        device: Device of the env (its damping is the subject's viscous friction).
        clean: No wearer torque, disturbance or sensor noise (``EnvConfig.clean``); otherwise the
            env's default scenario.
        seeds: Episodes run, one per seed.
    """
    config = EnvConfig.clean(device=device) if clean else EnvConfig(device=device)
    metrics = evaluate_controller(ComputedTorque(nominal), config, seeds, subject)
    return np.radians([metrics["rmse_deg"]["hip"], metrics["rmse_deg"]["knee"]])
