"""``exo identify``: identify a subject's leg from an excitation run and write it as a URDF.

On the simulated subject (default): design an exciting trajectory for the nominal model, run it on
the subject (2 kHz physics, 500 Hz computed-torque tracking, encoder quantisation and noise), fit,
and validate on a second, different trajectory. With ``--log`` a real device log (CSV, see
``docs/identification.md``) is fitted instead, and validated on ``--validation-log`` or, without
one, on the log's last 30 % (the fit then uses the first 70 %).

Examples::

    exo identify --output out/identified.urdf                 # perturbed default subject, seed 0
    exo identify --subject my_subject.toml --seed 3 --duration 30 --encoder-noise 3e-4
    exo identify --log run.csv --validation-log run2.csv --output out/subject.urdf

An identified leg whose base parameters or masses are more than 2.5x above or below the prior's
(``exo_pin.sysid.checks.far_from_prior``; e.g. torques logged on the motor side, a
transmission ratio too small) is refused with exit code 2, naming the parameters and the likely
cause; ``--accept-far-from-prior`` writes it anyway, with a warning.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from exo_pin.exceptions import ExoPinError, IdentificationError, ParameterError
from exo_pin.io import atomic_path, check_output, is_stdout, write_text_output
from exo_pin.model.leg import ExoLegModel, load_model
from exo_pin.model.parameter_files import load_parameters
from exo_pin.model.parameters import DeviceParameters, LegParameters, default_subject
from exo_pin.sysid.base_parameters import (
    AXIAL_NAMES,
    JointFriction,
    base_parameters,
    perturbed_subject,
    with_lengths,
)
from exo_pin.sysid.checks import FAR_FROM_PRIOR_FACTOR, far_from_prior
from exo_pin.sysid.device_log import DeviceLog, SensorNoise
from exo_pin.sysid.excitation import design_excitation
from exo_pin.sysid.filtering import FilterSettings
from exo_pin.sysid.identification import identify, validate
from exo_pin.sysid.simulate import simulate_excitation
from tools.arguments import MAX_IDENTIFY_DURATION, Parser, bounded_int, finite_float
from tools.errors import main_for

SIM_DURATION = finite_float(0.0, MAX_IDENTIFY_DURATION, low_open=True, unit="s")


def _leg_and_device(path: Path) -> tuple[LegParameters, DeviceParameters]:
    """Leg and device of a parameters file (.toml/.yaml) or a URDF."""
    if path.suffix == ".urdf":
        model = load_model(path)
        return model.parameters, model.device
    params = load_parameters(path)
    return params.leg, params.device


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or Parser(prog="exo identify", description=__doc__.splitlines()[0])
    add = parser.add_argument
    add(
        "--subject",
        type=Path,
        default=None,
        help="simulated subject: parameters file or URDF (default: the default subject perturbed "
        "by --perturb, parameters the identification never sees)",
    )
    add(
        "--perturb",
        type=finite_float(0.0, 0.9),
        default=0.15,
        help="relative perturbation of the default subject (default 0.15)",
    )
    add("--log", type=Path, default=None, help="real device log CSV to identify instead")
    add("--validation-log", type=Path, default=None, help="device log CSV to validate on")
    add(
        "--prior",
        type=Path,
        default=None,
        help="nominal subject (parameters file or URDF) giving the device, the mass split and "
        "the controller's model; default: the default subject (with --log: the committed URDF)",
    )
    add("--output", "-o", type=Path, default=None, help="URDF to write ('-': standard output)")
    add("--save-log", type=Path, default=None, help="write the simulated excitation log (CSV)")
    add(
        "--seed",
        type=bounded_int(0),
        default=0,
        help="seed of subject, design and noise (default 0)",
    )
    add("--duration", type=SIM_DURATION, default=20.0, help="simulated run length [s] (default 20)")
    add(
        "--base-frequency",
        type=finite_float(0.0, 50.0, low_open=True, unit="Hz"),
        default=0.2,
        help="excitation base frequency [Hz]",
    )
    add("--harmonics", type=bounded_int(2, 50), default=5, help="excitation harmonics (default 5)")
    add(
        "--encoder-counts",
        type=bounded_int(0, 2**32),
        default=2**14,
        help="encoder counts/rev (default 2^14)",
    )
    add(
        "--encoder-noise",
        type=finite_float(0.0, 1.0, unit="rad"),
        default=1e-4,
        help="encoder noise std [rad]",
    )
    add(
        "--torque-noise",
        type=finite_float(0.0, 1000.0, unit="N m"),
        default=0.05,
        help="torque noise std [N m]",
    )
    add(
        "--viscous",
        type=finite_float(0.0, 1000.0, unit="N m s/rad"),
        nargs=2,
        default=(0.3, 0.2),
        metavar=("HIP", "KNEE"),
        help="simulated viscous friction [N m s/rad]",
    )
    add(
        "--coulomb",
        type=finite_float(0.0, 1000.0, unit="N m"),
        nargs=2,
        default=(0.4, 0.3),
        metavar=("HIP", "KNEE"),
        help="simulated Coulomb friction [N m]",
    )
    add(
        "--cutoff",
        type=finite_float(0.0, 1000.0, low_open=True, unit="Hz"),
        default=3.0,
        help="low-pass cut-off [Hz] (default 3)",
    )
    add("--lateral", action="store_true", help="also fit the lateral first moments")
    add("--json", action="store_true", help="print a JSON report instead of text")
    add(
        "--accept-far-from-prior",
        action="store_true",
        help="write the URDF even when identified parameters are more than "
        f"{FAR_FROM_PRIOR_FACTOR:g}x off the prior's (default: refuse, naming them)",
    )
    return parser


def _simulated(args: argparse.Namespace) -> tuple[DeviceLog, DeviceLog, ExoLegModel, dict]:
    """Excitation and validation logs of the simulated subject, the nominal model, the truth."""
    if args.subject is not None:
        true_leg, device = _leg_and_device(args.subject)
    else:
        true_leg = perturbed_subject(default_subject(), args.perturb, args.seed)
        device = DeviceParameters()
    prior_leg = _leg_and_device(args.prior)[0] if args.prior else default_subject()
    subject = load_model(true_leg, device)
    nominal = load_model(with_lengths(prior_leg, true_leg.l_t, true_leg.l_s), subject.device)
    friction = JointFriction(tuple(args.viscous), tuple(args.coulomb))
    noise = SensorNoise(args.encoder_counts, args.encoder_noise, args.torque_noise)
    runs = []
    for k, frequency in enumerate((args.base_frequency, 0.75 * args.base_frequency)):
        design = design_excitation(
            nominal, base_frequency=frequency, harmonics=args.harmonics, seed=args.seed + k
        )
        run = simulate_excitation(
            design.trajectory,
            subject,
            nominal=nominal,
            friction=friction,
            duration=args.duration,
            noise=noise,
            seed=args.seed + 100 + k,
        )
        runs.append((design, run))
    truth = {
        "leg": true_leg.as_dict(),
        "base": dict(zip(AXIAL_NAMES, base_parameters(true_leg).tolist(), strict=True)),
        "friction": {"viscous": list(friction.viscous), "coulomb": list(friction.coulomb)},
        "design_condition_number": runs[0][0].condition_number,
        "tracking_rmse_rad": runs[0][1].tracking_rmse.tolist(),
    }
    return runs[0][1].log, runs[1][1].log, nominal, truth


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse bad ``--output`` / ``--save-log`` targets before any work (:mod:`exo_pin.io`)."""
    inputs = [args.subject, args.log, args.validation_log, args.prior]
    if args.output is not None:
        check_output(args.output, inputs=inputs, what="--output URDF", allow_stdout=True)
    if args.save_log is not None:
        check_output(args.save_log, inputs=[*inputs, args.output], what="--save-log")
        if args.log is not None:
            raise ParameterError("--save-log writes the simulated run's log: not with --log")


def run(args: argparse.Namespace) -> int:
    check_outputs(args)
    try:
        truth: dict = {}
        if args.log is not None:
            log = DeviceLog.from_csv(args.log)
            if args.prior:
                leg, device = _leg_and_device(args.prior)
                nominal = load_model(leg, device)
            else:
                nominal = load_model()
            if args.validation_log is not None:
                check = DeviceLog.from_csv(args.validation_log)
            else:
                split = int(0.7 * len(log))
                log, check = log.slice(0, split), log.slice(split, len(log))
        else:
            log, check, nominal, truth = _simulated(args)
            if args.save_log is not None:
                with atomic_path(args.save_log) as tmp:
                    log.to_csv(tmp)
        settings = FilterSettings(cutoff=args.cutoff)
        result = identify(log, nominal, settings=settings, lateral=args.lateral)
        validation = validate(result, check, settings)
        far = far_from_prior(result.base, result.leg, nominal.parameters, nominal.device)
        if far and not args.accept_far_from_prior:
            raise IdentificationError(
                f"identified parameters are far from the prior (more than "
                f"{FAR_FROM_PRIOR_FACTOR:g}x): {'; '.join(far)}. Nothing written; fix the log, "
                "or pass --prior, or --accept-far-from-prior to write it anyway"
            )
        for line in far:
            print(f"warning: {line} (accepted: --accept-far-from-prior)", file=sys.stderr)
        text = result.urdf(nominal.device, command="exo identify", source=str(log.source))
        if args.output is not None:
            load_model(text)  # the URDF written must load
            write_text_output(args.output, text)
    except ExoPinError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = {
        "parameters": dict(zip(result.names, result.estimate.tolist(), strict=True)),
        "std_error": dict(zip(result.names, result.std_error.tolist(), strict=True)),
        "condition_number": result.condition_number,
        "constrained": result.constrained,
        "leg": result.leg.as_dict(),
        "validation_rel_rms": validation.rel_rms.tolist(),
        "validation_rel_rms_total": validation.rel_rms_total,
        "validation_source": check.source,
        "far_from_prior": far,
        "output": str(args.output) if args.output else None,
        "truth": truth or None,
    }
    # with --output -, stdout carries the URDF: the report goes to stderr
    stream = sys.stderr if is_stdout(args.output) else sys.stdout
    if args.json:
        print(json.dumps(report, indent=2), file=stream)
        return 0
    print(result.summary(), file=stream)
    if truth:
        print("  truth (simulated subject):", file=stream)
        for name, value in truth["base"].items():
            found = result.base[name]
            err = 100 * (found - value) / value
            line = f"    {name:9s} = {value:+.5f}  (identified {found:+.5f}, {err:+.2f} %)"
            print(line, file=stream)
    print(
        f"validation on {check.source}: relative RMS torque error hip "
        f"{100 * validation.rel_rms[0]:.2f} %, knee {100 * validation.rel_rms[1]:.2f} %, "
        f"both {100 * validation.rel_rms_total:.2f} %",
        file=stream,
    )
    if args.output is not None and not is_stdout(args.output):
        print(f"wrote {args.output}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return main_for("exo identify", build_parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
