"""Checkpoints: weights-only round trip, shape and bound mismatches, truncated files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from controllers.adapter import scale_policy_from_checkpoint
from controllers.learning.checkpoint import load_checkpoint, save_checkpoint, sidecar_path
from controllers.learning.networks import ScalePolicy
from exo_pin.exceptions import CheckpointError

ARCH = {
    "kind": "mlp_scale",
    "preview_points": 6,
    "hidden": [16, 16],
    "kp": [100.0, 100.0],
    "kd": [50.0, 50.0],
    "torque_limit": [33.8, 30.6],
    "hold_steps": 10,
}


def _policy(bounds: tuple[float, float] = (-0.1, 2.0), hidden: tuple[int, ...] = (16, 16)):
    torch.manual_seed(0)
    return ScalePolicy(6, bounds, hidden, torque_limit=(33.8, 30.6))


def _save(tmp_path: Path, policy: ScalePolicy, name: str = "p.pt") -> Path:
    config = {"policy": ARCH, "bounds": list(policy.bounds), "seed": 7}
    return save_checkpoint(tmp_path / name, policy.state_dict(), config, {"wall_time_s": 1.5})


def test_round_trip_restores_weights_config_and_metrics(tmp_path: Path) -> None:
    policy = _policy()
    path = _save(tmp_path, policy)
    meta = json.loads(sidecar_path(path).read_text())
    assert meta["config"]["seed"] == 7 and meta["metrics"]["wall_time_s"] == 1.5
    assert meta["tensors"]["net.0.weight"]["shape"] == [16, 32]
    ckpt = load_checkpoint(path, expected=policy.state_dict(), bounds=(-0.1, 2.0))
    for name, tensor in policy.state_dict().items():
        assert torch.equal(ckpt.state_dict[name], tensor), name
    rebuilt, info = scale_policy_from_checkpoint(path)
    obs = torch.randn(5, 30)
    assert torch.equal(rebuilt(obs), policy(obs))
    assert info["hold_steps"] == 10


def test_the_same_weights_have_the_same_checksum(tmp_path: Path) -> None:
    """The sidecar's SHA-256 identifies the weights, not the temporary file they were written to
    (torch.save names an archive's records after a path; the weights go through a file object)."""
    tensors = {"w": torch.arange(6.0).reshape(2, 3), "b": torch.ones(2)}
    sums = []
    for name in ("a.pt", "b.pt"):
        save_checkpoint(tmp_path / name, tensors, {"seed": 0}, {})
        sums.append(json.loads(sidecar_path(tmp_path / name).read_text())["sha256"])
    assert sums[0] == sums[1]
    save_checkpoint(tmp_path / "c.pt", {**tensors, "b": torch.zeros(2)}, {"seed": 0}, {})
    assert json.loads(sidecar_path(tmp_path / "c.pt").read_text())["sha256"] != sums[0]


def test_shape_mismatch_names_the_tensor(tmp_path: Path) -> None:
    path = _save(tmp_path, _policy(hidden=(16, 16)))
    other = _policy(hidden=(32, 16))
    with pytest.raises(
        CheckpointError,
        match=r"tensor 'net.0.weight' has shape \[16, 32\]; "
        r"expected \[32, 32\]",
    ):
        load_checkpoint(path, expected=other.state_dict())
    with pytest.raises(CheckpointError, match=r"missing tensors \['extra'\]"):
        load_checkpoint(path, expected={**_policy().state_dict(), "extra": (1,)})


def test_bound_mismatch_is_rejected(tmp_path: Path) -> None:
    path = _save(tmp_path, _policy())
    with pytest.raises(CheckpointError, match=r"scale bounds \[-0.1, 2.0\]; expected \[0.0, 2.0\]"):
        load_checkpoint(path, bounds=(0.0, 2.0))
    # a sidecar whose bounds disagree with the weights' bound buffers
    lying = save_checkpoint(
        tmp_path / "lying.pt", _policy().state_dict(), {"bounds": [0.0, 2.0]}, {}
    )
    with pytest.raises(CheckpointError, match=r"tensor 'low' = \[-0.1.*bound low=0.0"):
        load_checkpoint(lying, bounds=(0.0, 2.0))


def test_truncated_missing_and_unsafe_files(tmp_path: Path) -> None:
    path = _save(tmp_path, _policy())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or altered"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    bare = tmp_path / "bare.pt"
    torch.save({"w": torch.zeros(2)}, bare)
    with pytest.raises(CheckpointError, match="no JSON sidecar"):
        load_checkpoint(bare)
    # a pickle of an arbitrary object is refused by the safe loader, even with a matching hash
    evil = save_checkpoint(tmp_path / "evil.pt", {"w": torch.zeros(2)}, {}, {})
    torch.save({"w": np.float64(1.0).__class__}, evil)  # a class object: not weights-only
    meta = json.loads(sidecar_path(evil).read_text())
    import hashlib

    meta["sha256"] = hashlib.sha256(evil.read_bytes()).hexdigest()
    sidecar_path(evil).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="cannot be read safely"):
        load_checkpoint(evil)
    sidecar_path(path).write_text("{")
    with pytest.raises(CheckpointError, match="not JSON"):
        load_checkpoint(path)


def test_save_refuses_non_tensors_and_missing_folders(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"state_dict\['n'\] is a int"):
        save_checkpoint(tmp_path / "x.pt", {"n": 3}, {}, {})  # type: ignore[dict-item]
    with pytest.raises(CheckpointError, match="does not exist"):
        save_checkpoint(tmp_path / "no" / "x.pt", {}, {}, {})
    with pytest.raises(CheckpointError, match="not JSON"):
        save_checkpoint(tmp_path / "x.pt", {}, {"f": object()}, {})


# --- the observation layout -----------------------------------------------------------------------
def test_layout_is_recorded_and_another_layout_is_refused_naming_both(tmp_path: Path) -> None:
    from controllers.registry import make_controller
    from exo_pin.conventions import ObservationLayout

    policy = _policy()
    config = {"policy": ARCH, "bounds": list(policy.bounds)}
    path = save_checkpoint(
        tmp_path / "p.pt", policy.state_dict(), config, {}, layout=ObservationLayout.of(6)
    )
    recorded = json.loads(sidecar_path(path).read_text())["observation_layout"]
    assert recorded == ObservationLayout.of(6).as_dict()
    assert recorded["version"] == 1 and recorded["preview_points"] == 6
    assert [c["name"] for c in recorded["components"]] == ["q", "v", "a", "q_des", "v_des"]
    assert load_checkpoint(path).layout == recorded
    # a policy trained on another observation (a later version with one more component)
    meta = json.loads(sidecar_path(path).read_text())
    other = {**recorded, "version": 2}
    other["components"] = [*recorded["components"], {"name": "phase", "size": 2}]
    meta["observation_layout"] = other
    sidecar_path(path).write_text(json.dumps(meta))  # the SHA-256 is of the .pt: still valid
    expected = ObservationLayout.of(6).as_dict()
    message = rf"observation layout {re.escape(str(other))} differs from the environment's " + (
        re.escape(str(expected))
    )
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="observation layout"):
        scale_policy_from_checkpoint(path)
    with pytest.raises(CheckpointError, match="retrain the policy"):
        make_controller(f"td3:{path}")


def test_sidecar_without_a_layout_is_the_version_one_layout_of_its_preview(tmp_path: Path) -> None:
    from controllers.learning.checkpoint import version_one_layout
    from exo_pin.conventions import ObservationLayout

    path = _save(tmp_path, _policy())  # no layout: as written before layouts were recorded
    assert "observation_layout" not in json.loads(sidecar_path(path).read_text())
    assert version_one_layout(6) == ObservationLayout.of(6).as_dict()
    assert load_checkpoint(path, layout=ObservationLayout.of(6)).layout is None
    with pytest.raises(CheckpointError, match="'preview_points': 6.*'preview_points': 4"):
        load_checkpoint(path, layout=ObservationLayout.of(4))
    # weights that are not a policy read no observation: nothing to check
    plain = save_checkpoint(tmp_path / "w.pt", {"w": torch.zeros(2)}, {}, {})
    assert load_checkpoint(plain).layout is None


@pytest.mark.parametrize("name", ["td3_sparse", "ppo"])
def test_shipped_checkpoints_load_as_the_default_layout(name: str) -> None:
    from controllers.registry import SHIPPED_TD3
    from exo_pin.conventions import ObservationLayout
    from exo_pin.sim.config import EnvConfig
    from exo_pin.sim.spaces import observation_layout

    path = SHIPPED_TD3.with_name(f"{name}.pt")
    meta = json.loads(sidecar_path(path).read_text())
    assert "observation_layout" not in meta  # shipped before layouts were recorded
    env_layout = observation_layout(EnvConfig())
    ckpt = load_checkpoint(path, layout=env_layout)
    assert ckpt.config["policy"]["preview_points"] == env_layout.preview_points
    with pytest.raises(CheckpointError, match="differs from the environment's"):
        load_checkpoint(path, layout=ObservationLayout.of(env_layout.preview_points + 1))
