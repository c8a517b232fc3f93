"""Benchmark of TD3 training: the project's update step beside the plain-PyTorch reference.

Prints JSON. The project's TD3 gradient step (:class:`~controllers.learning.td3_update.
PlainTD3Update`, what ``exo train td3`` runs) and torchrl's ``TD3Loss`` path
(:class:`~controllers.learning.td3_update.LossModuleTD3Update`, the step before it, bit-identical)
are timed at the shipped adapter's sizes (actor 64x64, twin critics 128x128, batch 256, one
thread) on a replay buffer of transitions, in rounds alternating with the reference
``../shared/bench/plain_td3_update.py`` (run as a subprocess with the same sizes and one
thread; it is not part of the package), so a loaded machine slows all of them alike. Targets
(issue 14): ``project_updates_per_s`` >= 0.8 x ``plain_torch_updates_per_s``; with ``--full``,
the shipped adapter's whole training (``exo train td3 --reward sparse --seed 0``) in <= 180 s on
the 2-core machine, its weights compared with the shipped checkpoint's, tensor by tensor.

    python -m tools.bench_training [--updates 1000] [--rounds 3] [--full [--full-baseline]
        [--pipelined] [--batches N]] [--reference PATH]

``--pipelined`` also times the same budget with the collector in a process beside the learner
(``collector.pipelined``: both cores; another mode, so other weights: its validation RMSE is
printed beside the in-process run's).
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from controllers.learning.networks import feature_size
from controllers.learning.td3 import (
    UPDATE_STEPS,
    TD3Config,
    make_actor,
    make_buffer,
    make_critic,
    make_env,
    make_loss,
    make_optimizers,
    train_td3,
)
from controllers.learning.td3_update import TD3Update

ROOT = Path(__file__).resolve().parents[1]
#: The reference script (outside the package: the shared benchmarks beside the repository).
REFERENCE = ROOT.parent / "shared" / "bench" / "plain_td3_update.py"
SHIPPED_WEIGHTS = ROOT / "controllers" / "checkpoints" / "td3_sparse.pt"
#: The shipped adapter's configuration (``exo train td3 --reward sparse --seed 0``).
SHIPPED = TD3Config(reward="sparse", seed=0)
TARGET_RATIO = 0.8
TARGET_FULL_S = 180.0


def _filled_update(kind: type[TD3Update], transitions: int) -> TD3Update:
    """An update step at the shipped sizes over a buffer of ``transitions`` random transitions."""
    torch.manual_seed(0)
    env, _ = make_env(SHIPPED)
    actor = make_actor(SHIPPED)
    loss = make_loss(SHIPPED, actor, make_critic(SHIPPED), env.action_spec)
    optimizers = make_optimizers(SHIPPED, loss)
    buffer = make_buffer(SHIPPED)
    g = torch.Generator().manual_seed(0)
    obs = env.observation_spec["observation"].shape[-1]
    terminated = torch.rand(transitions, 1, generator=g) < 0.005
    nxt = {
        "observation": 0.3 * torch.randn(transitions, obs, generator=g),
        "reward": -torch.rand(transitions, 1, generator=g),
        "terminated": terminated,
        "done": terminated.clone(),
        "truncated": torch.zeros(transitions, 1, dtype=torch.bool),
    }
    data = {
        "observation": 0.3 * torch.randn(transitions, obs, generator=g),
        "action": -0.1 + 2.1 * torch.rand(transitions, 2, generator=g),
        "next": nxt,
    }
    buffer.extend(TensorDict(data, [transitions]))
    target = SoftUpdate(loss, tau=SHIPPED.optim.tau)
    return kind(SHIPPED, loss, target, optimizers, buffer)


def time_update(update: TD3Update, updates: int, warmup: int = 200) -> float:
    """Gradient steps per second of ``update`` (actor step every ``policy_delay``) [1/s]."""
    delay = SHIPPED.optim.policy_delay
    for i in range(warmup):
        update.step(actor_step=i % delay == 0)
    t0 = time.perf_counter()
    for i in range(updates):
        update.step(actor_step=i % delay == 0)
    return updates / (time.perf_counter() - t0)


def time_reference(reference: Path, updates: int) -> float:
    """The reference's ``plain_torch_updates_per_s`` at the shipped sizes, one thread [1/s]."""
    optim, network = SHIPPED.optim, SHIPPED.network
    args = [sys.executable, str(reference), "--obs", str(feature_size(6)), "--act", "2"]
    args += ["--actor", *map(str, network.actor_hidden)]
    args += ["--critic", *map(str, network.critic_hidden)]
    args += ["--batch", str(optim.batch_size), "--policy-delay", str(optim.policy_delay)]
    args += ["--threads", "1", "--updates", str(updates)]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    return float(json.loads(out.strip().splitlines()[-1])["plain_torch_updates_per_s"])


def bench_updates(reference: Path, updates: int, rounds: int) -> dict[str, Any]:
    """The project's steps and the reference, alternating ``rounds`` times (module docstring)."""
    torch.set_num_threads(1)
    steps = {name: _filled_update(kind, 33_000) for name, kind in UPDATE_STEPS.items()}
    per_round: list[dict[str, float]] = []
    for _ in range(rounds):
        entry = {name: time_update(step, updates) for name, step in steps.items()}
        entry["reference"] = time_reference(reference, updates)
        per_round.append(entry)
    median = {k: statistics.median(r[k] for r in per_round) for k in per_round[0]}
    ratio = median["plain"] / median["reference"]
    return {
        "project_updates_per_s": median["plain"],
        "loss_module_updates_per_s": median["loss_module"],
        "plain_torch_updates_per_s": median["reference"],
        "ratio_to_plain_torch": ratio,
        "speedup_over_loss_module": median["plain"] / median["loss_module"],
        "rounds": per_round,
        "updates_per_round": updates,
        "threads": 1,
        "sizes": {
            "features": feature_size(6),
            "actor_hidden": list(SHIPPED.network.actor_hidden),
            "critic_hidden": list(SHIPPED.network.critic_hidden),
            "batch_size": SHIPPED.optim.batch_size,
        },
    }


def _same_weights(a: Path, b: Path) -> bool:
    """Whether two weight files hold the same tensors, bit for bit (their files' checksums may
    differ: checkpoints written before the weights went through a file object carry their
    temporary file's name in the archive)."""
    wa, wb = (torch.load(p, map_location="cpu", weights_only=True) for p in (a, b))
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def bench_full(
    update_step: str, batches: int | None = None, pipelined: bool = False
) -> dict[str, Any]:
    """Wall time of the shipped adapter's training (its first ``batches`` episodes, or all of
    it: then its weights are compared with the shipped checkpoint's), in-process or with the
    collector in a process beside the learner (``pipelined``: another mode, other weights)."""
    config = TD3Config(**{**SHIPPED.as_dict(), "pipelined": pipelined})
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        metrics = train_td3(
            config, out, progress=False, update_step=update_step, stop_after_batches=batches
        )
        wall = time.perf_counter() - t0
        result = {
            "update_step": update_step,
            "pipelined": pipelined,
            "batches": metrics["batches"],
            "wall_time_s": wall,
            "cpu_time_s": metrics["cpu_time_s"],
            "updates": metrics["updates"],
        }
        if metrics["finished"]:
            sha = json.loads((Path(out) / "td3_sparse.json").read_text())["sha256"]
            result["validation_rmse_sum_deg"] = metrics["final"]["rmse_sum_deg"]
            result["weights_sha256"] = sha
            result["matches_shipped"] = _same_weights(Path(out) / "td3_sparse.pt", SHIPPED_WEIGHTS)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=1000, help="updates timed per round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (median)")
    parser.add_argument("--reference", type=Path, default=REFERENCE, help="plain_td3_update.py")
    parser.add_argument("--full", action="store_true", help="time the shipped adapter's training")
    parser.add_argument(
        "--full-baseline",
        action="store_true",
        help="with --full, also time it with TD3Loss's own update step (the loop before)",
    )
    parser.add_argument(
        "--pipelined",
        action="store_true",
        help="with --full, also time it with the collector in a process beside the learner",
    )
    parser.add_argument(
        "--batches",
        type=int,
        default=None,
        help="with --full, time only the first BATCHES episodes (no checksum; default all 150)",
    )
    args = parser.parse_args(argv)
    if not args.reference.is_file():
        print(f"error: reference {str(args.reference)!r} is not a file", file=sys.stderr)
        return 2
    if args.updates < 1 or args.rounds < 1 or (args.batches is not None and args.batches < 1):
        print(
            f"error: {args.updates=}, {args.rounds=} and {args.batches=} must be >= 1",
            file=sys.stderr,
        )
        return 2
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines go to stdout
    result = _bench(args)
    print(json.dumps(result, indent=2))
    return 0


def _bench(args: argparse.Namespace) -> dict[str, Any]:
    result = bench_updates(args.reference, args.updates, args.rounds)
    met = result["ratio_to_plain_torch"] >= TARGET_RATIO
    if args.full:
        result["full_training"] = full = bench_full("plain", args.batches)
        if args.batches is None:
            met = met and full["wall_time_s"] <= TARGET_FULL_S and full["matches_shipped"]
        if args.full_baseline:
            base = bench_full("loss_module", args.batches)
            result["full_training_loss_module"] = base
            result["full_training_speedup"] = base["wall_time_s"] / full["wall_time_s"]
        if args.pipelined:
            both = bench_full("plain", args.batches, pipelined=True)
            result["full_training_pipelined"] = both
            result["pipelined_speedup"] = full["wall_time_s"] / both["wall_time_s"]
    result["targets"] = {
        "ratio_to_plain_torch_min": TARGET_RATIO,
        "full_training_wall_s_max": TARGET_FULL_S if args.full and not args.batches else None,
        "met": bool(met),
    }
    return result


if __name__ == "__main__":
    raise SystemExit(main())
