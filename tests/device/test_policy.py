"""The exported adapter: ONNX and NumPy against torch, the contract, a runtime without torch."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from controllers.adapter import scale_policy_from_checkpoint
from controllers.learning.export import export_policy
from controllers.registry import SHIPPED_TD3, make_controller
from exo_pin.conventions import ObservationLayout
from exo_pin.device.policy import ExportedPolicy, read_contract
from exo_pin.exceptions import CheckpointError, ParameterError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("export") / "td3"
    export_policy("td3", folder)
    return folder


def observations(n: int, preview_points: int, seed: int = 0) -> np.ndarray:
    """Observations spanning what the env produces: angles in the range, fast motion, errors."""
    rng = np.random.default_rng(seed)
    layout = ObservationLayout.of(preview_points)
    sl = layout.slices
    obs = np.empty((n, layout.size), dtype=np.float32)
    q = rng.uniform([-0.17, 0.0], [1.9, 2.3], (n, 2))
    obs[:, sl["q"]] = q
    obs[:, sl["v"]] = rng.uniform(-8, 8, (n, 2))
    obs[:, sl["a"]] = rng.normal(0, 500, (n, 2))
    obs[:, sl["q_des"]] = np.tile(q, preview_points) + rng.normal(0, 0.1, (n, 2 * preview_points))
    obs[:, sl["v_des"]] = rng.normal(0, 3, (n, 2 * preview_points))
    return obs


def test_onnx_and_numpy_match_torch_over_10000_observations(exported: Path) -> None:
    policy, _ = scale_policy_from_checkpoint(SHIPPED_TD3)
    obs = observations(10_000, policy.features.preview_points)
    with torch.inference_mode():
        want = policy(torch.from_numpy(obs)).numpy().astype(np.float64)
    for backend in ("onnx", "numpy"):
        got = ExportedPolicy(exported, backend).batch(obs)
        err = np.abs(got - want).max()
        assert err <= 1e-5, f"{backend}: max |exported - torch| = {err:.3g}"
    assert np.ptp(want, axis=0).min() > 0.5  # the observations exercise the whole scale range


def test_the_folded_first_layer_is_the_features_then_the_network(exported: Path) -> None:
    """The NumPy policy's single first-layer matrix (accelerations through arcsinh in floats,
    the output's tanh in floats) equals the features followed by the unfolded layers, to
    rounding, on observations spanning the env's."""
    mlp = ExportedPolicy(exported, "numpy")._mlp
    assert mlp is not None
    worst = 0.0
    for obs in observations(500, mlp.preview_points, seed=3).astype(np.float64):
        h = mlp.features(obs)
        for i, (weight, bias) in enumerate(mlp._layers):
            h = weight @ (np.maximum(h, 0.0) if i else h) + bias
        want = mlp._low + (mlp._high - mlp._low) * (np.tanh(h) + 1.0) * 0.5
        worst = max(worst, float(np.abs(mlp(obs) - want).max()))
    assert worst < 1e-12


def test_the_contract_describes_the_observation_gains_bounds_and_rates(exported: Path) -> None:
    contract = read_contract(exported)
    policy, meta = scale_policy_from_checkpoint(SHIPPED_TD3)
    layout = policy.features.layout
    obs = contract["observation"]
    assert obs["components"] == layout.as_dict()["components"]
    assert [e["name"] for e in obs["elements"]] == [name for name, _ in layout.components]
    assert obs["elements"][0]["elements"] == ["q.hip", "q.knee"]
    assert obs["elements"][3]["unit"] == "rad" and obs["elements"][4]["unit"] == "rad/s"
    assert obs["scaling"]["velocity"]["s_rad_per_s"] == 5.0
    assert contract["pd_gains"]["kp_nm_per_rad"] == list(meta["config"]["kp"])
    assert contract["bounds"] == list(policy.bounds)
    assert contract["rates"]["decision_hz"] == 500.0 / meta["hold_steps"]
    assert len(contract["source"]["checkpoint_sha256"]) == 64
    assert set(contract["sha256"]) == {"policy.onnx", "weights.npz"}


def test_a_changed_file_is_refused(exported: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in exported.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    data = bytearray((copy / "weights.npz").read_bytes())
    data[-30] ^= 0xFF
    (copy / "weights.npz").write_bytes(bytes(data))
    with pytest.raises(
        CheckpointError, match=r"weights.npz'?: SHA-256 .* differs from the contract"
    ):
        ExportedPolicy(copy)
    with pytest.raises(CheckpointError, match="has no contract.json"):
        ExportedPolicy(tmp_path)


def test_a_contract_without_a_files_checksum_is_refused(exported: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in exported.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    contract = json.loads((copy / "contract.json").read_text())
    del contract["sha256"]["weights.npz"]  # the weights would be loaded unchecked
    (copy / "contract.json").write_text(json.dumps(contract))
    with pytest.raises(CheckpointError, match=r"lists no SHA-256 of \['weights.npz'\]"):
        ExportedPolicy(copy)


def test_the_policy_loads_and_runs_with_torch_blocked(exported: Path, tmp_path: Path) -> None:
    policy, _ = scale_policy_from_checkpoint(SHIPPED_TD3)
    obs = observations(50, policy.features.preview_points, seed=3)
    with torch.inference_mode():
        want = policy(torch.from_numpy(obs)).numpy()
    np.save(tmp_path / "obs.npy", obs)
    script = f"""
import importlib.abc
import sys


class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] == "torch":
            raise ImportError(f"{{name}} is blocked in this test")


sys.meta_path.insert(0, NoTorch())
import numpy as np
from exo_pin.device.policy import ExportedPolicy
obs = np.load({str(tmp_path / "obs.npy")!r})
out = [ExportedPolicy({str(exported)!r}, b).batch(obs) for b in ("numpy", "onnx")]
np.save({str(tmp_path / "out.npy")!r}, np.stack(out))
assert not [m for m in sys.modules if m.split(".")[0] == "torch"]
assert not [m for m in sys.modules if m.startswith("controllers")]  # nor the training code
"""
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    got = np.load(tmp_path / "out.npy")
    assert np.abs(got - want).max() <= 1e-5


def test_exported_runs_as_a_controller_like_td3(exported: Path) -> None:
    td3, ours = make_controller("td3"), make_controller(f"exported:{exported}")
    assert ours.hold_steps == td3.hold_steps and ours.bounds == td3.bounds  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match="'exported' needs a folder"):
        make_controller("exported")
    with pytest.raises(ParameterError, match=r"only td3\[:CKPT\], td3_safe\[:REWARD\] and td3_"):
        export_policy("ppo", exported.parent / "x")
    assert json.loads((exported / "contract.json").read_text())["controller"] == "td3"


def test_exo_export_writes_the_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tools.cli import main

    out = tmp_path / "td3"
    assert main(["export", "--controller", "td3", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"contract.json", "policy.onnx", "weights.npz"}
    assert "exported td3" in capsys.readouterr().out
    assert main(["export", "--controller", "pd", "--out", str(out)]) == 2
    assert (
        "only td3[:CKPT], td3_safe[:REWARD] and td3_residual adapters can be exported"
        in capsys.readouterr().err
    )


def test_an_exported_safe_adapter_runs_with_its_bound_and_filter(tmp_path: Path) -> None:
    from controllers.adapter import AdapterConfig
    from controllers.evaluation import run_episode
    from exo_pin.model.parameters import subject_from_anthropometry
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    contract = export_policy("td3_safe", tmp_path / "safe")
    assert contract["safety"]["mode"] == "bound" and contract["safety"]["scale_cutoff_hz"] == 3.0
    exported = make_controller(f"exported:{tmp_path / 'safe'}")
    assert exported.config == AdapterConfig.safe()  # type: ignore[attr-defined]
    env = ExoLeaderFollowerEnv(EnvConfig(subject=subject_from_anthropometry(48.0, 1.52),
                                         episode_duration=0.6))  # fmt: skip
    ours = run_episode(env, exported, 3)
    theirs = run_episode(env, make_controller("td3_safe"), 3)
    np.testing.assert_allclose(ours.scale, theirs.scale, atol=1e-5)
    with pytest.raises(ParameterError, match="expected td3_safe, td3_safe:sparse"):
        export_policy("td3_safe:fast", tmp_path / "x")


def test_an_exported_residual_adapter_applies_the_same_torque(tmp_path: Path) -> None:
    from controllers.adapter import AdapterConfig
    from controllers.evaluation import run_episode
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.env import ExoLeaderFollowerEnv

    contract = export_policy("td3_residual", tmp_path / "residual")
    safety = contract["safety"]
    assert safety["mode"] == "residual" and safety["residual_cutoff_hz"] == 8.0
    assert safety["scale"].startswith("tau = min(1, b) tau_PD [+ G] + r")
    exported = make_controller(f"exported:{tmp_path / 'residual'}")
    assert exported.config == AdapterConfig.safe(residual=True)  # type: ignore[attr-defined]
    env = ExoLeaderFollowerEnv(EnvConfig(episode_duration=0.6))
    ours = run_episode(env, exported, 3)
    theirs = run_episode(env, make_controller("td3_residual"), 3)
    # float32 weights in both: the torques agree to the policy's 1e-5 parity times the limit
    np.testing.assert_allclose(ours.tau_applied, theirs.tau_applied, atol=1e-3)
    assert (
        np.abs(theirs.tau_applied - run_episode(env, make_controller("pd"), 3).tau_applied).max()
        > 1.0
    )


def test_an_adapter_over_computed_torques_feedforward_is_refused_before_writing(
    tmp_path: Path,
) -> None:
    import json
    import shutil

    from controllers.registry import SHIPPED_RESIDUAL
    from exo_pin.exceptions import ParameterError

    ckpt = tmp_path / "ct_base.pt"
    shutil.copy(SHIPPED_RESIDUAL, ckpt)
    sidecar = json.loads(SHIPPED_RESIDUAL.with_suffix(".json").read_text())
    sidecar["config"]["base"] = "ct"  # trained with task.base=ct
    ckpt.with_suffix(".json").write_text(json.dumps(sidecar))
    with pytest.raises(ParameterError, match=r"task.base='ct'.*export an adapter on the 'pd'"):
        export_policy(f"td3:{ckpt}", tmp_path / "out")
    assert not (tmp_path / "out").exists()
