"""Export a trained adapter for a device: ONNX, plain NumPy weights and a contract.

:func:`export_policy` writes into a folder (each file atomically, ``exo_pin.io``):

* ``policy.onnx`` (``torch.onnx.export``, opset 17, batch axis dynamic), checked with
  ``onnx.checker`` and run once with onnxruntime against torch;
* ``weights.npz`` (:func:`controllers.learning.networks.policy_arrays`);
* ``contract.json``: the observation (layout version, components with names, units, and the
  feature scaling), the PD gains, the scale bounds, the device's limits (torque, velocity, range
  of motion: the "stability limits" a runtime must hold the scaled PD inside), the decision and
  control rates, and the SHA-256 of the checkpoint, its sidecar, and each written file.

:class:`exo_pin.device.policy.ExportedPolicy` loads the folder with NumPy or onnxruntime alone.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from controllers.adapter import RESIDUAL_CUTOFF_HZ, AdapterConfig, scale_policy_from_checkpoint
from controllers.learning.checkpoint import sidecar_path
from controllers.learning.config import FEEDFORWARD_BASES
from controllers.learning.networks import (
    ACCELERATION_SCALE,
    ANGLE_ERROR_SCALE,
    ANGLE_SCALE,
    VELOCITY_ERROR_SCALE,
    VELOCITY_SCALE,
    ScalePolicy,
    policy_arrays,
)
from controllers.registry import SHIPPED_TD3
from exo_pin.conventions import CONTROL_RATE, IMU_RATE, JOINTS, ObservationLayout
from exo_pin.device.policy import (
    CONTRACT_FILE,
    CONTRACT_FORMAT,
    CONTRACT_VERSION,
    ONNX_FILE,
    WEIGHTS_FILE,
)
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.io import atomic_write_bytes, atomic_write_text, sha256_file
from exo_pin.model.parameters import DeviceParameters

#: ONNX opset of the export.
OPSET = 17
#: Units of each observation component.
UNITS = {"q": "rad", "v": "rad/s", "a": "rad/s^2", "q_des": "rad", "v_des": "rad/s"}


def checkpoint_of(spec: str) -> Path:
    """The checkpoint a ``td3[:CKPT]``, ``td3_safe[:REWARD]`` or ``td3_residual``
    specification names."""
    from controllers.registry import SHIPPED_RESIDUAL, SHIPPED_SAFE

    prefix, sep, arg = spec.strip().partition(":")
    if prefix == "td3_residual" and not sep:
        return SHIPPED_RESIDUAL
    if prefix == "td3_safe":
        if arg and arg not in SHIPPED_SAFE:
            raise ParameterError(
                f"controller {spec!r}: expected td3_safe, td3_safe:sparse or td3_safe:dense"
            )
        return SHIPPED_SAFE[arg or "sparse"]
    if prefix != "td3":
        raise ParameterError(
            f"controller {spec!r}: only td3[:CKPT], td3_safe[:REWARD] and td3_residual adapters "
            "can be exported"
        )
    return Path(arg) if sep and arg else SHIPPED_TD3


def observation_contract(layout: ObservationLayout) -> dict[str, Any]:
    """The observation's layout with per-element names, units and the feature scaling."""
    components = []
    offsets = (
        [""] if layout.preview_points == 1 else [f"[{i}]" for i in range(layout.preview_points)]
    )
    for name, size in layout.components:
        per_joint = size == len(JOINTS)
        names = (
            [f"{name}.{j}" for j in JOINTS]
            if per_joint
            else [f"{name}{o}.{j}" for o in offsets for j in JOINTS]
        )
        sl = layout.slices[name]
        components.append(
            {"name": name, "size": size, "start": sl.start, "unit": UNITS[name], "elements": names}
        )
    return {
        **layout.as_dict(),
        "components": [{"name": c["name"], "size": c["size"]} for c in components],
        "elements": components,
        "dtype": "float32",
        "scaling": {
            "angle": {"formula": "q / s", "s_rad": ANGLE_SCALE},
            "velocity": {"formula": "v / s", "s_rad_per_s": VELOCITY_SCALE},
            "acceleration": {"formula": "asinh(a / s)", "s_rad_per_s2": ACCELERATION_SCALE},
            "preview_angle_error": {"formula": "(q_des[i] - q) / s", "s_rad": ANGLE_ERROR_SCALE},
            "preview_velocity_error": {
                "formula": "(v_des[i] - v) / s",
                "s_rad_per_s": VELOCITY_ERROR_SCALE,
            },
            "pd_torque": {"formula": "(Kp (q_des[0] - q) + Kd (v_des[0] - v)) / torque_limit"},
        },
    }


def _asinh(g: Any, x: Any) -> Any:  # ONNX has Asinh (opset 9); torch's exporter lacks it
    return g.op("Asinh", x)


def _onnx_bytes(policy: ScalePolicy, size: int) -> bytes:
    torch.onnx.register_custom_op_symbolic("aten::asinh", _asinh, 9)
    buffer = io.BytesIO()
    with warnings.catch_warnings():  # the TorchScript exporter is deprecated, and what we need
        warnings.simplefilter("ignore", DeprecationWarning)
        _export(policy, size, buffer)
    return buffer.getvalue()


def _export(policy: ScalePolicy, size: int, buffer: io.BytesIO) -> None:
    torch.onnx.export(
        policy,
        (torch.zeros(1, size),),
        buffer,  # type: ignore[arg-type]
        input_names=["observation"],
        output_names=["scale"],
        dynamic_axes={"observation": {0: "batch"}, "scale": {0: "batch"}},
        opset_version=OPSET,
        dynamo=False,
    )


def _check_onnx(data: bytes, policy: ScalePolicy, size: int) -> float:
    import onnx
    import onnxruntime

    onnx.checker.check_model(onnx.load_from_string(data))
    session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
    obs = torch.linspace(-1.0, 1.0, 4 * size, dtype=torch.float32).reshape(4, size)
    with torch.inference_mode():
        want = policy(obs).numpy()
    got = session.run(None, {"observation": obs.numpy()})[0]
    return float(np.max(np.abs(got - want)))


def export_policy(spec: str, out: str | Path) -> dict[str, Any]:
    """Export the ``td3[:CKPT]`` adapter into the folder ``out`` (created if missing).

    Returns:
        The contract written.

    Raises:
        CheckpointError: the checkpoint is missing or inconsistent, or ONNX disagrees with torch
            by more than 1e-5.
        ParameterError: a specification other than ``td3[:CKPT]``.
    """
    ckpt = checkpoint_of(spec)
    policy, meta = scale_policy_from_checkpoint(ckpt)
    base = meta["config"].get("base", "pd")
    if base in FEEDFORWARD_BASES:  # checked before anything is written
        raise ParameterError(
            f"checkpoint {str(ckpt)!r} was trained over computed torque's feed-forward "
            f"(task.base={base!r}), which needs the desired acceleration and the nominal "
            "model's inverse dynamics at every step; the exported contract and the runtime carry "
            "neither: export an adapter on the 'pd' or 'pdg' base"
        )
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    layout = policy.features.layout
    data = _onnx_bytes(policy, layout.size)
    error = _check_onnx(data, policy, layout.size)
    if error > 1e-5:
        raise CheckpointError(f"{ckpt}: the ONNX export differs from torch by {error:.3g} > 1e-5")
    arrays, layers = policy_arrays(policy)
    npz = io.BytesIO()
    named = {**arrays}
    for i, (w, b) in enumerate(layers):
        named[f"layer_{i}_weight"], named[f"layer_{i}_bias"] = w, b
    np.savez(npz, **named)  # type: ignore[arg-type]
    written = {ONNX_FILE: data, WEIGHTS_FILE: npz.getvalue()}
    for name, blob in written.items():
        atomic_write_bytes(folder / name, blob)
    config = meta["config"]
    device = DeviceParameters()
    hold = int(meta["hold_steps"])
    contract = {
        "format": CONTRACT_FORMAT,
        "version": CONTRACT_VERSION,
        "controller": "td3" if ckpt == SHIPPED_TD3 else f"td3:{ckpt.stem}",
        "observation": observation_contract(layout),
        "action": {"name": "scale", "size": 2, "elements": [f"scale.{j}" for j in JOINTS]},
        "torque": "tau = scale * (Kp (q_des[0] - q) + Kd (v_des[0] - v)) per joint [N m]",
        "pd_gains": {"kp_nm_per_rad": list(config["kp"]), "kd_nm_s_per_rad": list(config["kd"])},
        "bounds": list(policy.bounds),
        "limits": {
            "torque_nm": [float(x) for x in config["policy"]["torque_limit"]],
            "velocity_rad_per_s": list(device.max_velocity),
            "rom_lower_rad": list(device.rom_lower),
            "rom_upper_rad": list(device.rom_upper),
            "effective_kp_max_nm_per_rad": [float(k) * policy.bounds[1] for k in config["kp"]],
            "effective_kd_max_nm_s_per_rad": [float(k) * policy.bounds[1] for k in config["kd"]],
        },
        "rates": {
            "control_hz": CONTROL_RATE,
            "decision_hz": CONTROL_RATE / hold,
            "hold_steps": hold,
            "imu_hz": IMU_RATE,
        },
        "network": {
            "hidden": [int(h) for h in config["policy"]["hidden"]],
            "layers": len(layers),
            "activation": "relu",
            "output": "low + (high - low) (tanh(x) + 1) / 2",
            "onnx_opset": OPSET,
            "onnx_max_error_vs_torch": error,
        },
        "source": {
            "checkpoint": ckpt.name,
            "checkpoint_sha256": sha256_file(ckpt),
            "sidecar_sha256": sha256_file(sidecar_path(ckpt)),
        },
        "sha256": {name: hashlib.sha256(blob).hexdigest() for name, blob in written.items()},
    }
    safety = config.get("safety", "none")
    if safety != "none":  # the safe task's adapter (docs/safe_adaptation.md)
        safe = AdapterConfig.for_task(safety, config.get("base", "pd"), config.get("strap_lead"))
        assert safe is not None
        if safe.residual:
            scale = (
                "tau = min(1, b) tau_PD [+ G] + r; r: the output times torque_limit, through the "
                "filter below at residual_cutoff_hz, from rest at 0"
            )
        else:
            scale = "scale * b" if safe.scale_relative else "min(scale, b)"
        contract["safety"] = {
            "mode": safety,
            "scale": scale,
            "gravity": safe.gravity,
            "bound": "b: the certified per-joint bound of the wearer's identified model "
            "(controllers.stability.stability_bound), the simulator's loop (no delay), margin "
            f"{safe.stability_margin}; a device loop with one period of delay needs its own",
            "stability_loop": safe.stability_loop,
            "stability_margin": safe.stability_margin,
            "scale_interpolation": safe.scale_interpolation,
            "scale_cutoff_hz": safe.scale_cutoff_hz,
            **({"residual_cutoff_hz": RESIDUAL_CUTOFF_HZ} if safe.residual else {}),
            "filter": "y1 += alpha (target - y1); y2 += alpha (y1 - y2) every control step, "
            "alpha = 1 - exp(-2 pi f_c / control_hz), at rest at the first decision",
        }
    atomic_write_text(folder / CONTRACT_FILE, json.dumps(contract, indent=2) + "\n")
    return contract
