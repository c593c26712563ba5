"""Benchmark of data generation: environments solved into the reachability grid store.

For each grid preset it measures, in a fresh process:

- s/env of ``data.generate.generate`` (sample, solve, record the residual, write), steady state;
- s/env of a bare ``hj.solve`` of the same environments (one dynamics object per environment,
  compiled before timing), and the generator's time relative to it, paired per environment
  (negative where the generator is faster: at ``medium`` it solves with ``data.axis_solve``), with
  the cost of the solve's extra stop at T - window where the residual is recorded;
- s/env of a naive loop that builds a dynamics object per environment, so that ``hj.solve``
  (which hashes the dynamics by identity) compiles for every environment;
- the process's peak resident memory.

Usage: ``python bench/bench_generate.py [--presets default paper] [--envs 8 2] [--rounds 3 1]``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import resource
import tempfile
import time
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
EXPERIMENT = {"default": [], "smoke": ["experiment=smoke"], "paper": ["experiment=paper"]}


def measure(preset: str, num_environments: int, rounds: int) -> dict:
    import hj_reachability as hj
    import jax
    import jax.numpy as jnp
    import numpy as np
    from hydra import compose, initialize_config_dir

    from data.dynamics import DisturbedDubins
    from data.environments import sample_environment
    from data.generate import generate
    from data.settings import GenerationSpec
    from data.solve import BRTSolver, make_hj_grid

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        overrides = [f"num_train={num_environments + 1}", "num_val=0", "num_calib=0", "num_test=0"]
        cfg = compose("generate", EXPERIMENT[preset] + overrides)
    spec = GenerationSpec.from_config(cfg)
    grid = make_hj_grid(spec.grid)
    settings = hj.SolverSettings.with_accuracy(
        spec.solver.accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
    )
    horizon, window = spec.solver.horizon, spec.solver.convergence_window
    # a plain solve, and one that also stops where the generator records the residual
    plain_times = jnp.array([0.0, -horizon])
    residual_times = jnp.array([0.0, -(horizon - window), -horizon])
    failure_solver = BRTSolver(spec.grid, spec.controls, spec.solver, spec.environments.robot_radius)
    bare_problems = []  # environment 0 carries the generator's compile; the others are timed
    for index in range(1, num_environments + 1):
        environment = sample_environment(spec.environments, spec.seed, "train", index)
        dbar = environment.disturbance_bound
        dynamics = DisturbedDubins(spec.controls, jnp.float32(dbar[0]), jnp.float32(dbar[1]))
        bare_problems.append((dynamics, jnp.asarray(failure_solver.failure_values(environment))))

    generator = np.zeros((rounds, num_environments))
    bare = np.zeros((2, rounds, num_environments))
    naive = np.zeros((2, num_environments))  # a new dynamics object per environment: compile + solve
    compile_seconds = []
    for r in range(rounds):
        with tempfile.TemporaryDirectory() as artifacts:
            cfg.paths.artifacts = artifacts
            summary = generate(cfg)
        generator[r] = summary.environment_seconds[1:]
        compile_seconds.append(summary.environment_seconds[0] - generator[r].mean())
        for i, (dynamics, failure) in enumerate(bare_problems):
            for j, times in enumerate((plain_times, residual_times)):
                if r == 0:  # hj.solve compiles once per dynamics object and time array shape
                    start = time.perf_counter()
                    jax.block_until_ready(
                        hj.solve(settings, dynamics, grid, times, failure, progress_bar=False)
                    )
                    naive[j, i] = time.perf_counter() - start
                start = time.perf_counter()
                jax.block_until_ready(hj.solve(settings, dynamics, grid, times, failure, progress_bar=False))
                bare[j, r, i] = time.perf_counter() - start
    return {
        "preset": preset,
        "grid": "x".join(map(str, spec.grid.shape)),
        "accuracy": spec.solver.accuracy,
        "envs": num_environments * rounds,
        "generator_s_per_env": float(np.median(generator)),
        "bare_s_per_env": float(np.median(bare[0])),
        "naive_s_per_env": float(np.median(naive[0])),
        # paired per environment and round: solve times differ between environments
        "vs_bare": float(np.median(generator / bare[0]) - 1),
        "residual_stop": float(np.median(bare[1] / bare[0]) - 1),
        "compile_s": float(np.median(compile_seconds)),
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _per_preset(values: list[int], count: int) -> list[int]:
    """One value per preset: the list cut to ``count``, its last entry repeated if short."""
    return (values + values[-1:] * count)[:count]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["default", "paper"], choices=sorted(EXPERIMENT))
    parser.add_argument("--envs", nargs="+", type=int, default=[8, 2], help="timed environments per preset")
    parser.add_argument("--rounds", nargs="+", type=int, default=[3, 1], help="repetitions per preset")
    args = parser.parse_args()
    envs, rounds = (_per_preset(values, len(args.presets)) for values in (args.envs, args.rounds))
    print(
        f"machine: {platform.machine()}, {multiprocessing.cpu_count()} CPU cores, {platform.python_version()}"
    )
    header = f"{'preset':8} {'grid':>10} {'accuracy':>9} {'envs':>4} {'gen s/env':>9} {'bare s/env':>10} "
    header += f"{'vs bare':>8} {'residual stop':>20} {'compile s':>9} {'naive s/env':>11} {'peak MiB':>8}"
    print(header)
    context = multiprocessing.get_context("spawn")
    for preset, n, k in zip(args.presets, envs, rounds, strict=True):
        with context.Pool(1) as pool:
            r = pool.apply(measure, (preset, n, k))
        print(
            f"{r['preset']:8} {r['grid']:>10} {r['accuracy']:>9} {r['envs']:>4} "
            f"{r['generator_s_per_env']:>9.3f} {r['bare_s_per_env']:>10.3f} {r['vs_bare']:>8.1%} "
            f"{r['residual_stop']:>20.1%} "
            f"{r['compile_s']:>9.2f} {r['naive_s_per_env']:>11.3f} {r['peak_rss_mib']:>8.0f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
