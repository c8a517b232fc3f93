"""An exported adapter policy, run with NumPy or onnxruntime only (no torch, no training code).

``exo export --controller td3 --out DIR`` (:mod:`controllers.learning.export`) writes

* ``policy.onnx``: observation ``(N, n)`` float32 -> scale ``(N, 2)`` (opset 17);
* ``weights.npz``: the same network as plain arrays (:data:`WEIGHT_NAMES`, then ``layer_<i>_weight``
  / ``layer_<i>_bias`` per linear layer, ReLU between them, ``tanh`` squashed into the bounds);
* ``contract.json``: the observation layout (names, units, scaling), the PD gains, the scale
  bounds, the limits, the rates, and the SHA-256 of every file.

:class:`ExportedPolicy` checks the files against the contract's checksums and layout before it
runs. :class:`MlpScalePolicy` is the arithmetic, shared with the training side's NumPy snapshot
(:class:`controllers.learning.networks.NumpyScalePolicy`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from exo_pin.conventions import N_JOINTS, ObservationLayout
from exo_pin.exceptions import CheckpointError
from exo_pin.io import read_versioned_json, sha256_file

#: Identifies a contract file.
CONTRACT_FORMAT = "exo-pin-policy"
CONTRACT_VERSION = 1
#: Files of an export folder.
CONTRACT_FILE = "contract.json"
ONNX_FILE = "policy.onnx"
WEIGHTS_FILE = "weights.npz"
#: The files a contract must hold the checksum of.
EXPORT_FILES = (ONNX_FILE, WEIGHTS_FILE)
#: The feature and bound arrays of ``weights.npz`` (besides the layers).
WEIGHT_NAMES = ("kp", "kd", "torque_limit", "scales", "low", "high")
BACKENDS = ("numpy", "onnx")


class MlpScalePolicy:
    """The adapter's arithmetic in float64: fixed features, a ReLU MLP, ``tanh`` into the bounds.

    The features (:meth:`features`) are linear in the observation except ``arcsinh`` of the
    acceleration, so the first layer is folded with them once: ``W_1 f(obs) = A obs + W_a
    arcsinh(a / s_a)``, and since ``A``'s acceleration columns are zero, ``W_a`` goes into them:
    the observation with its two accelerations replaced by ``arcsinh(a / s_a)`` (plain floats)
    times one matrix. Each layer's bias is its matrix's last column, on an input buffer that
    ends with a constant 1: a decision is one matrix-vector product per layer into reused
    buffers, two ReLUs and the output's ``tanh`` in floats (the same numbers to rounding,
    tested). That matters in the runtime,
    where a decision runs once every ten control periods after the loop's sleep: there each
    NumPy call costs several times its hot time (a 2-element product 5-8 us at p50 after a
    sleep-then-spin against 1.2 us hot), and plain float arithmetic does not.

    Args:
        preview_points: The observation's preview size ``P``.
        arrays: :data:`WEIGHT_NAMES` (``scales``: angle, velocity, acceleration, angle error,
            velocity error) and ``layers``, the ``(weight, bias)`` of each linear layer.
    """

    def __init__(
        self,
        preview_points: int,
        arrays: dict[str, np.ndarray],
        layers: list[tuple[np.ndarray, np.ndarray]],
    ) -> None:
        self.preview_points = preview_points
        self._slices = ObservationLayout.of(preview_points).slices
        self._kp, self._kd = arrays["kp"], arrays["kd"]
        self._limit, self._scales = arrays["torque_limit"], arrays["scales"]
        self._low, self._high = arrays["low"], arrays["high"]
        self._layers = layers
        self._fold()

    def _fold(self) -> None:
        """The folded first layer's matrix (class docstring)."""
        a_slice = self._slices["a"]
        # column i of the linear part is the features of the i-th unit observation; the
        # acceleration's columns are left zero (it enters through arcsinh only, as the features
        # 2 * N_JOINTS onwards: after the angles and the velocities)
        size = ObservationLayout.of(self.preview_points).size
        basis = np.eye(size)
        basis[:, a_slice] = 0.0
        linear = np.stack([self.features(column) for column in basis], axis=1)
        weight, bias = self._layers[0]
        first = 2 * N_JOINTS
        # the one matrix of the first layer: A, whose (zero) acceleration columns hold W_a;
        # inputs after the observation (extra_inputs) pass through to their own columns
        features = linear.shape[0]
        folded = np.hstack([weight[:, :features] @ linear, weight[:, features:]])
        folded[:, a_slice] = weight[:, first : first + N_JOINTS]
        self.extra_inputs = weight.shape[1] - features
        # each layer with its bias as a last column, on inputs that end with a constant 1
        # (buffers reused across decisions: three products and two ReLUs, nothing else)
        self._augmented = [np.hstack([folded, bias[:, None]])] + [
            np.hstack([w, b[:, None]]) for w, b in self._layers[1:]
        ]
        self._inputs = [np.ones(m.shape[1]) for m in self._augmented]
        self._a_index = tuple(range(a_slice.start, a_slice.stop))
        self._a_scale = float(self._scales[2])
        self._out = [
            (float(lo), float(hi - lo)) for lo, hi in zip(self._low, self._high, strict=True)
        ]

    def features(self, obs: np.ndarray) -> np.ndarray:
        """The normalised features of one flat observation (and the values after it, as they
        are: the policy's extra inputs)."""
        p, s, sl = self.preview_points, self._scales, self._slices
        q, v, a = obs[sl["q"]], obs[sl["v"]], obs[sl["a"]]
        q_des = obs[sl["q_des"]].reshape(p, N_JOINTS)
        v_des = obs[sl["v_des"]].reshape(p, N_JOINTS)
        tau_pd = self._kp * (q_des[0] - q) + self._kd * (v_des[0] - v)
        return np.concatenate(
            [
                q / s[0],
                v / s[1],
                np.arcsinh(a / s[2]),
                ((q_des - q) / s[3]).ravel(),
                ((v_des - v) / s[4]).ravel(),
                tau_pd / self._limit,
                obs[sl["v_des"].stop :],
            ]
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        inputs, layers = self._inputs, self._augmented
        x = inputs[0]
        x[:-1] = obs  # the input buffer (its last entry is the bias's 1)
        s = self._a_scale
        for i in self._a_index:
            x[i] = math.asinh(float(x[i]) / s)
        for k in range(1, len(layers)):
            h = inputs[k][:-1]  # the next layer's input buffer, before its 1
            np.matmul(layers[k - 1], x, out=h)
            np.maximum(h, 0.0, out=h)
            x = inputs[k]
        h = layers[-1] @ x
        (lo0, span0), (lo1, span1) = self._out
        return np.array(
            [
                lo0 + span0 * (math.tanh(float(h[0])) + 1.0) * 0.5,
                lo1 + span1 * (math.tanh(float(h[1])) + 1.0) * 0.5,
            ]
        )


def read_contract(folder: str | Path) -> dict[str, Any]:
    """The contract of an export folder, its files checked against their checksums.

    Raises:
        CheckpointError: a missing file, a contract of another format, one without the
            checksum of each of :data:`EXPORT_FILES`, or a checksum mismatch.
    """
    folder = Path(folder)
    path = folder / CONTRACT_FILE
    if not path.is_file():
        raise CheckpointError(f"{str(folder)!r} has no {CONTRACT_FILE}; export with 'exo export'")
    contract = read_versioned_json(
        path, CONTRACT_FORMAT, CONTRACT_VERSION, repr(str(path)), "contract"
    )
    sums = contract.get("sha256")
    sums = sums if isinstance(sums, dict) else {}
    missing = [name for name in EXPORT_FILES if name not in sums]
    if missing:
        raise CheckpointError(
            f"{str(path)!r} lists no SHA-256 of {missing}; expected one for each of "
            f"{list(EXPORT_FILES)}"
        )
    for name, digest in sums.items():
        file = folder / name
        if not file.is_file():
            raise CheckpointError(f"{str(folder)!r}: {name} is missing")
        found = sha256_file(file)
        if found != digest:
            raise CheckpointError(
                f"{str(file)!r}: SHA-256 {found} differs from the contract's {digest}"
            )
    return contract


class ExportedPolicy:
    """Observation -> scale ``a`` (hip, knee) from an export folder.

    Args:
        folder: The folder ``exo export`` wrote.
        backend: ``"numpy"`` (``weights.npz``, float64) or ``"onnx"`` (``policy.onnx`` through
            onnxruntime, float32).

    Attributes:
        contract: The contract (``contract.json``).
        preview_points: The observation's preview size.
    """

    def __init__(self, folder: str | Path, backend: str = "numpy") -> None:
        if backend not in BACKENDS:
            raise CheckpointError(f"backend={backend!r}; expected one of {list(BACKENDS)}")
        self.folder = Path(folder)
        self.backend = backend
        self.contract = read_contract(self.folder)
        layout = self.contract["observation"]
        self.preview_points = int(layout["preview_points"])
        ObservationLayout.of(self.preview_points).check_matches(
            {k: layout[k] for k in ("version", "preview_points", "components")},
            str(self.folder / CONTRACT_FILE),
        )
        self.size = ObservationLayout.of(self.preview_points).size
        self._mlp: MlpScalePolicy | None = None
        self._session: Any = None
        if backend == "numpy":
            with np.load(self.folder / WEIGHTS_FILE, allow_pickle=False) as data:
                arrays = {name: np.array(data[name], dtype=np.float64) for name in WEIGHT_NAMES}
                n_layers = int(self.contract["network"]["layers"])
                layers = [
                    (
                        np.array(data[f"layer_{i}_weight"], dtype=np.float64),
                        np.array(data[f"layer_{i}_bias"], dtype=np.float64),
                    )
                    for i in range(n_layers)
                ]
            self._mlp = MlpScalePolicy(self.preview_points, arrays, layers)
        else:
            import onnxruntime

            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = 1
            options.inter_op_num_threads = 1
            self._session = onnxruntime.InferenceSession(
                str(self.folder / ONNX_FILE), options, providers=["CPUExecutionProvider"]
            )

    @property
    def bounds(self) -> tuple[float, float]:
        """``(low, high)`` of the scale."""
        lo, hi = self.contract["bounds"]
        return float(lo), float(hi)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The scale (2,) for one observation (n,)."""
        if self._mlp is not None:
            return self._mlp(obs)
        batch = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        return np.asarray(self._session.run(None, {"observation": batch})[0][0], dtype=np.float64)

    def batch(self, obs: np.ndarray) -> np.ndarray:
        """Scales (N, 2) for observations (N, n)."""
        arr = np.asarray(obs)
        if arr.ndim != 2 or arr.shape[1] != self.size:
            raise CheckpointError(f"observations of shape {arr.shape}; expected (N, {self.size})")
        if self._mlp is not None:
            return np.stack([self._mlp(row) for row in arr.astype(np.float64)])
        return np.asarray(
            self._session.run(None, {"observation": arr.astype(np.float32)})[0], dtype=np.float64
        )
