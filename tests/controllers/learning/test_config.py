"""Grouped training configurations: path and bare names, the flat JSON record, errors."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from controllers.learning.config import OMITTED_AT_DEFAULT, EvaluationConfig, TaskConfig
from controllers.learning.overrides import parse_set
from controllers.learning.ppo_config import PPOConfig
from controllers.learning.td3_config import TD3Config, TD3OptimConfig
from exo_pin.conventions import PPO_BOUNDS, TD3_BOUNDS
from exo_pin.exceptions import ExoPinError, ParameterError


def test_groups_hold_the_fields_under_path_and_bare_names() -> None:
    config = TD3Config(**{"optim.gamma": 0.9, "collector.total_frames": 440, "seed": 3})
    assert config.optim.gamma == 0.9 and config.collector.total_frames == 440
    assert config == TD3Config(gamma=0.9, total_frames=440, seed=3)
    assert config == TD3Config(optim=TD3OptimConfig(gamma=0.9), total_frames=440, seed=3)
    assert config == TD3Config(optim={"gamma": 0.9}, collector={"total_frames": 440}, seed=3)
    # a bare name reads through to its group (the flat names of before the grouping)
    assert config.gamma == 0.9 and config.total_frames == 440  # type: ignore[attr-defined]
    assert TD3Config().task.bounds == TD3_BOUNDS and PPOConfig().task.bounds == PPO_BOUNDS
    assert TD3Config().checkpoint_every == 10 and PPOConfig().checkpoint_every == 1
    assert TD3Config().evaluation == EvaluationConfig(10, 4)
    assert PPOConfig().evaluation == EvaluationConfig(8, 4)
    # a bare name overrides its group's value (dataclasses.replace passes both)
    assert replace(config, lr_actor=1e-4).optim == TD3OptimConfig(gamma=0.9, lr_actor=1e-4)
    with pytest.raises(AttributeError, match="no attribute 'lr'"):
        _ = config.lr  # type: ignore[attr-defined]


def test_every_name_is_documented_and_unique() -> None:
    for cls in (TD3Config, PPOConfig):
        names = cls.documented_names()
        leaves = [n.split(".")[-1] for n in names]
        assert len(set(leaves)) == len(leaves)
        # the record leaves out a field added later while it holds its old meaning (delay)
        assert set(leaves) == set(cls().as_dict()) | set(cls.omitted_at_default())
        assert set(OMITTED_AT_DEFAULT) <= set(cls.omitted_at_default())
        assert "optim.gamma" in names and "task.reward" in names and "seed" in names


def test_the_record_is_flat_and_reads_back_flat_or_nested() -> None:
    config = PPOConfig(seed=5, lr=3e-3, channels=(8, 8), bounds=(0.0, 1.5))
    record = config.as_dict()
    assert record["lr"] == 3e-3 and record["channels"] == [8, 8] and record["bounds"] == [0.0, 1.5]
    assert json.loads(json.dumps(record)) == record
    assert PPOConfig.from_dict(record) == config
    nested = {"seed": 5, "optim": {"lr": 3e-3}, "network": {"channels": [8, 8]}}
    assert PPOConfig.from_dict({**nested, "task": {"bounds": [0.0, 1.5]}}) == config
    assert config.differing_fields(record) == []
    assert config.differing_fields({**record, "lr": 1e-3, "seed": 6}) == ["lr", "seed"]
    # a partial record lacks the other fields: they differ
    assert set(config.differing_fields(nested)) == set(record) - {"seed", "lr", "channels"}


def test_unknown_repeated_and_invalid_names_are_errors() -> None:
    with pytest.raises(ParameterError, match=r"unknown TD3Config fields \['optim.lr'\]"):
        TD3Config(**{"optim.lr": 1e-3})
    with pytest.raises(ParameterError, match=r"unknown PPOConfig fields \['optim.lr_actor'\]"):
        PPOConfig(optim={"lr_actor": 1e-3})
    with pytest.raises(ParameterError, match="optim.gamma is given twice"):
        TD3Config(**{"optim.gamma": 0.9, "gamma": 0.8})
    with pytest.raises(ParameterError, match="eval_every=0 must be an integer >= 1"):
        TD3Config(eval_every=0)
    with pytest.raises(ParameterError, match="threads=0"):
        PPOConfig(threads=0)
    with pytest.raises(ParameterError, match=r"bounds=\(2.0, 0.0\) must satisfy low < high"):
        TaskConfig(bounds=(2.0, 0.0))


def test_set_options_take_paths_and_bare_names() -> None:
    sets = ["optim.gamma=0.99", "actor_hidden=[32, 32]", "task.reference=eq8"]
    assert parse_set(sets, TD3Config) == {
        "gamma": 0.99,
        "actor_hidden": (32, 32),
        "reference": "eq8",
    }
    config = TD3Config(**parse_set(sets, TD3Config))
    assert config.network.actor_hidden == (32, 32) and config.task.reference == "eq8"
    with pytest.raises(ExoPinError, match=r"--set 'optim.lr=1'.*'optim.lr_actor'"):
        parse_set(["optim.lr=1"], TD3Config)


def test_delay_defaults_to_fixed_and_old_records_read_as_fixed() -> None:
    """The shipped adapters' records (no ``delay`` key) read and compare as ``delay="fixed"``."""
    from controllers.registry import SHIPPED_TD3

    assert TD3Config().env_config().reference.delay == "fixed"
    assert PPOConfig().env_config().reference.delay == "fixed"
    assert "delay" not in TD3Config().as_dict()  # the record of a fixed-delay run is unchanged
    shipped = json.loads(SHIPPED_TD3.with_suffix(".json").read_text())["config"]
    assert "delay" not in shipped
    keep = {k: v for k, v in shipped.items() if k not in ("algorithm", "policy", "command")}
    config = TD3Config.from_dict(keep)
    assert config.delay == "fixed" and config.differing_fields(shipped) == []  # type: ignore[attr-defined]
    walking = TD3Config(reference="walk:steady", delay="phase")
    record = walking.as_dict()
    assert record["delay"] == "phase" and TD3Config.from_dict(record) == walking
    assert walking.env_config().reference.delay == "phase"
    # a phase run never compares equal to a record without the key, nor the other way round
    assert walking.differing_fields({**record, "delay": "fixed"}) == ["delay"]
    assert "delay" in walking.differing_fields({k: v for k, v in record.items() if k != "delay"})
    assert TD3Config(reference="walk:steady").differing_fields(record) == ["delay"]
    with pytest.raises(ParameterError, match=r"delay='late' must be one of \('fixed', 'phase'\)"):
        TD3Config(delay="late")
