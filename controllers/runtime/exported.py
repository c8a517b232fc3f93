"""``exported:DIR`` (or ``exported:onnx:DIR``): an exported adapter as a controller.

The folder ``exo export`` wrote, run by :class:`exo_pin.device.policy.ExportedPolicy` (NumPy by
default, onnxruntime with ``onnx:``) inside :class:`controllers.adapter.PDAdapter` with the
contract's PD gains, bounds and decision period (and, for a safe adapter, its certified bound and
scale filter: the contract's ``safety``). ``exo evaluate`` and ``exo run`` know the
prefix through :data:`controllers.registry.PLUGINS`.
"""

from __future__ import annotations

from controllers.adapter import RESIDUAL_CUTOFF_HZ, AdapterConfig, PDAdapter
from controllers.base import Controller
from controllers.registry import register_controller
from exo_pin.device.policy import ExportedPolicy
from exo_pin.exceptions import ParameterError


def exported_adapter(folder: str, backend: str = "numpy") -> PDAdapter:
    """The adapter an export folder holds, as a :class:`~controllers.adapter.PDAdapter`."""
    policy = ExportedPolicy(folder, backend)
    gains = policy.contract["pd_gains"]
    safety = policy.contract.get("safety")
    config = None
    if safety is not None:  # a safe adapter: its bound and scale filter, as trained
        config = AdapterConfig.for_task(
            safety["mode"], "pdg" if bool(safety.get("gravity", False)) else "pd"
        )
        assert config is not None
        residual = safety.get("residual_cutoff_hz", RESIDUAL_CUTOFF_HZ)
        if config.residual and residual != RESIDUAL_CUTOFF_HZ:
            raise ParameterError(
                f"{folder}: contract residual_cutoff_hz={residual!r}; this runtime's residual "
                f"adapter filters at {RESIDUAL_CUTOFF_HZ} Hz"
            )
        if config.scale_cutoff_hz != safety["scale_cutoff_hz"]:
            raise ParameterError(
                f"{folder}: contract scale_cutoff_hz={safety['scale_cutoff_hz']!r}; this "
                f"runtime's safe adapter filters at {config.scale_cutoff_hz} Hz"
            )
    return PDAdapter(
        policy,
        policy.bounds,
        tuple(gains["kp_nm_per_rad"]),
        tuple(gains["kd_nm_s_per_rad"]),
        name="exported" if backend == "numpy" else "exported:onnx",
        hold_steps=int(policy.contract["rates"]["hold_steps"]),
        config=config,
    )


def _exported(arg: str | None) -> Controller:
    if not arg:
        raise ParameterError("'exported' needs a folder: exported:DIR or exported:onnx:DIR")
    if arg.startswith("onnx:"):
        return exported_adapter(arg[len("onnx:") :], "onnx")
    return exported_adapter(arg)


register_controller("exported", _exported)
