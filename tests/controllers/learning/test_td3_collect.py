"""TD3's collection: the collecting policy written by ``TensorWriter`` collects the batches the
plain ``TensorDictModule`` does, to the bit (same transitions, same RNG state after)."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from controllers.learning.run import TrainingRun
from controllers.learning.td3 import (
    TD3_RUN,
    TD3Config,
    TensorWriter,
    make_actor,
    make_collector,
    make_env,
    make_exploration,
)
from controllers.learning.td3_collect import CollectionStart

TINY = TD3Config(total_frames=40, init_random_frames=10, episode_duration=0.2, actor_hidden=(8,))


def _collect(tmp_path: Path, plain_module: bool) -> tuple[list[TensorDict], torch.Tensor]:
    run = TrainingRun(TINY, tmp_path, TD3_RUN, progress=False)
    env, seeder = make_env(TINY)
    actor = make_actor(TINY)
    policy = make_exploration(TINY, actor, env.action_spec)
    if plain_module:
        policy = TensorDictSequential(actor, policy[1])
    collector = make_collector(TINY, env, seeder, policy, CollectionStart.of(run))
    batches = [batch.exclude("collector").clone() for batch in collector]
    collector.shutdown()
    return batches, torch.get_rng_state()


def test_tensor_writer_collects_what_the_tensordict_module_collects(tmp_path: Path) -> None:
    fast, rng_fast = _collect(tmp_path / "writer", plain_module=False)
    plain, rng_plain = _collect(tmp_path / "module", plain_module=True)
    assert len(fast) == len(plain) == 4
    for a, b in zip(fast, plain, strict=True):
        assert (a == b).all(), "the collected transitions differ"
    assert torch.equal(rng_fast, rng_plain)
    # past the 10 random warm-up frames the policy acted: its scales are not all alike
    assert fast[-1]["action"].std(0).min() > 0


def test_tensor_writer_writes_the_module_output_into_the_input() -> None:
    module = torch.nn.Linear(3, 2)
    writer = TensorWriter(module, in_keys=["x"], out_keys=["y"])
    reference = TensorDictModule(module, in_keys=["x"], out_keys=["y"])
    td = TensorDict({"x": torch.randn(5, 3)}, [5])
    out = writer(td.clone())
    assert torch.equal(out["y"], reference(td.clone())["y"])
    assert torch.equal(out["y"], module(td["x"]))
