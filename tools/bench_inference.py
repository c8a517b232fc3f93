"""Benchmark: the adapter policy's inference time for one observation on the CPU. Prints JSON.

Target (issue 4): median at most 100 microseconds (the 500 Hz control loop has 2 ms). Times
``PDAdapter.scale`` (NumPy observation in, NumPy scale out: the whole per-step cost of the
policy, checks included; it runs the policy's NumPy snapshot, ``NumpyScalePolicy``) and, for
comparison, the bare torch forward of the same module, on the shipped checkpoint (or
``--checkpoint``), one torch thread.

    python -m tools.bench_inference [--checkpoint PATH] [--calls 20000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from controllers.adapter import PDAdapter, scale_policy_from_checkpoint
from controllers.registry import SHIPPED_TD3
from exo_pin.sim.config import EnvConfig
from exo_pin.sim.env import ExoLeaderFollowerEnv

TARGET_US = 100.0


def _percentiles(samples: np.ndarray) -> dict[str, float]:
    us = samples * 1e6
    return {
        "median_us": round(float(np.median(us)), 2),
        "p90_us": round(float(np.percentile(us, 90)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
    }


def bench(checkpoint: Path, calls: int) -> dict[str, object]:
    torch.set_num_threads(1)
    policy, meta = scale_policy_from_checkpoint(checkpoint)
    adapter = PDAdapter(policy, policy.bounds, name="td3")
    env = ExoLeaderFollowerEnv(EnvConfig())
    obs, _ = env.reset(seed=0)
    adapter.reset(env)
    observations = [obs]
    for _ in range(199):
        obs, *_ = env.step(np.zeros(2))
        observations.append(obs)
    for o in observations:  # warm-up
        adapter.scale(o)
    samples = np.empty(calls)
    for i in range(calls):
        o = observations[i % len(observations)]
        t0 = time.perf_counter()
        adapter.scale(o)
        samples[i] = time.perf_counter() - t0
    bare = np.empty(calls)
    x = torch.from_numpy(observations[0])
    with torch.inference_mode():
        for i in range(calls):
            t0 = time.perf_counter()
            policy(x)
            bare[i] = time.perf_counter() - t0
    n_params = sum(p.numel() for p in policy.parameters())
    adapter_stats = _percentiles(samples)
    return {
        "checkpoint": str(checkpoint),
        "parameters": n_params,
        "calls": calls,
        "torch_threads": torch.get_num_threads(),
        "adapter_scale": adapter_stats,
        "torch_forward": _percentiles(bare),
        "hold_steps": meta["hold_steps"],
        "target_median_us": TARGET_US,
        "target_met": adapter_stats["median_us"] <= TARGET_US,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_inference", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=SHIPPED_TD3)
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args(argv)
    print(json.dumps(bench(args.checkpoint, args.calls), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
