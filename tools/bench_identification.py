"""Benchmark of subject identification on simulated subjects the fit never sees.

For each subject (the default subject perturbed by ``--perturb``, seeds 0..N-1): design the
excitation on the nominal (default) model, run it on the subject with encoder quantisation and
noise, identify, and validate on a second, different trajectory. Prints JSON with, per subject
and worst case over subjects: the relative RMS torque error on the validation log (the issue's
target: <= 2 %), the identified model's torque error against the true model on the true states,
the condition numbers, the base-parameter and friction errors, and wall times. With ``--ct`` it
also runs the computed-torque controller (``controllers.ComputedTorque``) in the leader-follower
env (``controllers.evaluate_controller``) on each subject with the true, the identified and the
nominal model (target: the identified model's tracking RMSE within 10 % of the true model's).

    python -m tools.bench_identification [--subjects 3] [--duration 20] [--ct]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from typing import Any

import numpy as np

from controllers.model_tracking import tracking_rmse
from exo_pin.model.leg import load_model
from exo_pin.model.parameters import DeviceParameters, default_subject
from exo_pin.sysid.base_parameters import (
    AXIAL_NAMES,
    JointFriction,
    base_parameters,
    perturbed_subject,
)
from exo_pin.sysid.device_log import SensorNoise
from exo_pin.sysid.excitation import design_excitation
from exo_pin.sysid.identification import identify, relative_rms, validate
from exo_pin.sysid.simulate import simulate_excitation

#: Joint friction of the simulated subjects (viscous [N m s/rad], Coulomb [N m]).
FRICTION = JointFriction((0.3, 0.2), (0.4, 0.3))


def bench_subject(seed: int, args: argparse.Namespace) -> dict[str, Any]:
    true_leg = perturbed_subject(default_subject(), args.perturb, seed)
    device = DeviceParameters(damping=FRICTION.viscous)
    subject = load_model(true_leg, device)
    nominal = load_model(default_subject(), device)
    noise = SensorNoise(2**14, args.encoder_noise, args.torque_noise)
    t0 = time.perf_counter()
    design = design_excitation(nominal, seed=seed)
    check_design = design_excitation(nominal, seed=seed + 1000, base_frequency=0.15)
    t1 = time.perf_counter()
    run_on_subject = functools.partial(
        simulate_excitation,
        subject=subject,
        nominal=nominal,
        friction=FRICTION,
        duration=args.duration,
        noise=noise,
    )
    fit_run = run_on_subject(design.trajectory, seed=seed)
    check_run = run_on_subject(check_design.trajectory, seed=seed + 1000)
    t2 = time.perf_counter()
    result = identify(fit_run.log, nominal)
    t3 = time.perf_counter()
    validation = validate(result, check_run.log)
    step = slice(0, len(check_run.q), 5)
    q, v, a = check_run.q[step], check_run.v[step], check_run.a[step]
    true_tau = np.array([subject.inverse_dynamics(q[i], v[i], a[i]) for i in range(len(q))])
    model_error = relative_rms(result.predict_torque(q, v, a), true_tau + FRICTION.torque(v))
    truth = base_parameters(true_leg)
    out: dict[str, Any] = {
        "seed": seed,
        "validation_rel_rms": validation.rel_rms.tolist(),
        "model_rel_rms_on_true_states": model_error.rel_rms.tolist(),
        "design_condition_number": design.condition_number,
        "identification_condition_number": result.condition_number,
        "constrained": result.constrained,
        "base_rel_error": {
            n: (result.base[n] - t) / t for n, t in zip(AXIAL_NAMES, truth, strict=True)
        },
        "viscous_abs_error": (np.subtract(result.friction.viscous, FRICTION.viscous)).tolist(),
        "coulomb_abs_error": (np.subtract(result.friction.coulomb, FRICTION.coulomb)).tolist(),
        "tracking_rmse_excitation_rad": fit_run.tracking_rmse.tolist(),
        "wall_s": {"design_2": t1 - t0, "simulate_2": t2 - t1, "identify": t3 - t2},
    }
    if args.ct:
        identified = result.model(device)
        for clean in (True, False):
            key = "clean" if clean else "default_scenario"
            r_true = tracking_rmse(subject, true_leg, device, clean=clean)
            r_id = tracking_rmse(identified, true_leg, device, clean=clean)
            r_nom = tracking_rmse(nominal, true_leg, device, clean=clean)
            out[f"ct_{key}"] = {
                "rmse_true_model_rad": r_true.tolist(),
                "rmse_identified_model_rad": r_id.tolist(),
                "rmse_nominal_model_rad": r_nom.tolist(),
                "ratio_identified_to_true": (r_id / r_true).tolist(),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_identification", description=__doc__)
    parser.add_argument("--subjects", type=int, default=3, help="subjects (seeds 0..N-1)")
    parser.add_argument("--duration", type=float, default=20.0, help="run length [s]")
    parser.add_argument("--perturb", type=float, default=0.15, help="subject perturbation")
    parser.add_argument("--encoder-noise", type=float, default=1e-4, help="[rad]")
    parser.add_argument("--torque-noise", type=float, default=0.05, help="[N m]")
    parser.add_argument("--ct", action="store_true", help="computed-torque comparison in the env")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    subjects = [bench_subject(seed, args) for seed in range(args.subjects)]
    worst: dict[str, Any] = {
        "validation_rel_rms": max(max(s["validation_rel_rms"]) for s in subjects),
        "model_rel_rms_on_true_states": max(
            max(s["model_rel_rms_on_true_states"]) for s in subjects
        ),
        "base_rel_error": max(abs(e) for s in subjects for e in s["base_rel_error"].values()),
        "identification_condition_number": max(
            s["identification_condition_number"] for s in subjects
        ),
    }
    if args.ct:
        for key in ("ct_clean", "ct_default_scenario"):
            worst[f"{key}_ratio"] = max(max(s[key]["ratio_identified_to_true"]) for s in subjects)
    report = {
        "target_validation_rel_rms": 0.02,
        "target_ct_ratio": 1.10,
        "worst": worst,
        "subjects": subjects,
        "settings": vars(args),
        "wall_s_total": time.perf_counter() - t0,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
