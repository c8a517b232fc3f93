"""Benchmark of the simulation: single env vs the bare ABA calls it makes, and the vector env.

Prints JSON. Targets (issue 3): the single env's ``step`` costs at most 5x the bare cost of its
Pinocchio ABA calls (16 per step: RK4, 4 substeps), and the vector env at 1,024 sub-environments
reaches at least 10x the single env's steps per second.

    python -m tools.bench_env [--steps 20000] [--num-envs 1024] [--vector-steps 200]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from exo_pin.model.integrate import ABA_CALLS
from exo_pin.sim.config import EnvConfig, SubjectDistribution
from exo_pin.sim.env import ExoLeaderFollowerEnv
from exo_pin.sim.vector_env import ExoLeaderFollowerVectorEnv


def _best(fn: Callable[[], None], repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_single(steps: int) -> dict[str, float]:
    config = EnvConfig()
    env = ExoLeaderFollowerEnv(config)
    env.reset(seed=0)
    n_steps = config.max_episode_steps
    actions = np.zeros((steps, 2))
    rng = np.random.default_rng(0)
    actions[:] = rng.uniform(-5, 5, (steps, 2))

    def run_env() -> None:
        env.reset(seed=0)
        for i in range(steps):
            *_, terminated, _, _ = env.step(actions[i])
            if terminated or (i + 1) % n_steps == 0:
                env.reset(seed=0)

    t_env = _best(run_env) / steps
    model, data = env.episode.model.model, env.episode.model.data
    calls = ABA_CALLS["rk4"] * config.physics_substeps
    q, v, tau = np.array([0.3, 0.4]), np.array([0.5, -0.5]), np.array([1.0, 2.0])

    def run_aba() -> None:
        aba = pin.aba
        for _ in range(steps * calls):
            aba(model, data, q, v, tau)

    t_aba = _best(run_aba) / steps
    return {
        "single_env_step_us": t_env * 1e6,
        "bare_aba_calls_per_step": calls,
        "bare_aba_cost_per_step_us": t_aba * 1e6,
        "step_over_aba_ratio": t_env / t_aba,
        "single_env_steps_per_s": 1.0 / t_env,
    }


def bench_vector(num_envs: int, steps: int, backend: str, randomise: bool) -> dict[str, float]:
    config = EnvConfig(subjects=SubjectDistribution() if randomise else None)
    env = ExoLeaderFollowerVectorEnv(num_envs, config, backend=backend)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-5, 5, (steps, num_envs, 2))

    def run() -> None:
        for i in range(steps):
            env.step(actions[i])

    t = _best(run, repeats=2) / steps
    return {"step_ms": t * 1e3, "env_steps_per_s": num_envs / t}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="single-env steps timed")
    parser.add_argument("--num-envs", type=int, default=1024, help="vector env size")
    parser.add_argument("--vector-steps", type=int, default=200, help="vector steps timed")
    args = parser.parse_args(argv)
    single = bench_single(args.steps)
    result: dict[str, object] = {"single": single}
    for backend, randomise in (("analytic", True), ("analytic", False), ("pinocchio", False)):
        key = f"vector_{backend}_{'random_subjects' if randomise else 'one_subject'}"
        vec = bench_vector(args.num_envs, args.vector_steps, backend, randomise)
        vec["speedup_over_single"] = vec["env_steps_per_s"] / single["single_env_steps_per_s"]
        result[key] = vec
    result["num_envs"] = args.num_envs
    result["targets"] = {
        "step_over_aba_ratio_max": 5.0,
        "vector_speedup_min": 10.0,
        "met": bool(
            single["step_over_aba_ratio"] <= 5.0
            and result["vector_analytic_random_subjects"]["speedup_over_single"] >= 10.0  # type: ignore[index]
        ),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
