"""sb3-contrib's ARS beside the project's numpy ARS, on the same roads and the same wall time.

Both search a linear force law with the ``ars_default`` preset's settings (its observation,
the force action, the env's reward, 16 directions, all 16 kept, delta_std 0.05, step 0.05, 5 s
episodes on 12 training roads per candidate): the project's for the preset's 800 iterations,
sb3-contrib's for the same wall time, on one core each, one after the other. sb3-contrib's
``ARS`` evaluates its 32 candidates one after the other through SB3's ``evaluate_policy`` on an
SB3 ``VecEnv`` of the 12 roads (``SB3VecEnvAdapter``, observations normalised by ``VecNormalize``,
as its docs recommend), each candidate on the next realisations of the roads; the project's ARS
runs all 384 cars of an iteration in one vector-env call, every candidate on the same
realisations. Reported: iterations and env steps done (iterations x 32 candidates x 12 roads x
1000 steps for both: sb3-contrib's own ``num_timesteps`` overcounts a VecEnv's steps by its
number of envs), env steps/s, and the held-out a_w of each result on the benchmark's held-out
ISO B-D roads (3 seeds per case) beside tuned skyhook.

    python -m benchmarks.train.ars.contrib [--seeds 0,1,2,3,4] [--out runs/ars-contrib]
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.cli import Parser, check_output_folder, seed_list
from benchmarks.reporting import RUNS, display_path, markdown_table, write_atomic
from benchmarks.train.ars.cli import build_parser, config_from_args, write_agent
from benchmarks.train.ars.search import ARSConfig, train
from benchmarks.train.held_out import AGENT, evaluate_agent
from benchmarks.train.seed_table import ci95_half_width
from mr_suspension_env.simulation import SuspensionTask
from mr_suspension_env.suites import HELD_OUT_SUITE, training_roads

__all__ = ["train_contrib", "main"]


def _project_config(seed: int = 0) -> ARSConfig:
    """The ``ars_default`` preset's configuration (its 800 iterations)."""
    return config_from_args(build_parser().parse_args(["--preset", "ars_default"]), seed)


def train_contrib(minutes: float, out: Path, seed: int = 0) -> dict[str, float]:
    """sb3-contrib ARS for ``minutes`` of wall time; the agent (an SB3 folder) into ``out``."""
    from sb3_contrib import ARS
    from stable_baselines3.common.vec_env import VecNormalize

    from benchmarks.train.sb3.run import write_agent as write_sb3_agent
    from benchmarks.train.sb3.config import TrainingConfig
    from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
    from controllers.agents.action import UnitActionMapping

    config = _project_config(seed)
    env_kwargs = {**dict(config.env_kwargs), "observation": config.observation, "duration": config.episode_duration}
    env = VecNormalize(SB3VecEnvAdapter(config.roads_per_iteration, road=training_roads(config.roads_per_iteration),
                                        **env_kwargs), norm_reward=False)
    env.seed(seed)
    model = ARS("LinearPolicy", env, n_delta=config.directions, n_top=config.top_directions,
                learning_rate=config.learning_rate, delta_std=config.delta_std,
                n_eval_episodes=config.roads_per_iteration, seed=seed, device="cpu")
    # sb3-contrib's ARS ignores a callback's stop: learn one iteration (every candidate once on
    # the roads) at a time until the wall time is spent
    iteration = _steps_per_iteration(config)
    start = time.perf_counter()
    while time.perf_counter() - start < 60.0 * minutes:
        model.learn(total_timesteps=iteration, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    env.save(str(out / "vecnormalize.pkl"))
    names = env.get_attr("observation_names", [0])[0]
    action = UnitActionMapping.of_space(env.get_attr("single_action_space", [0])[0])
    record = TrainingConfig(env_kwargs=env_kwargs)  # the agent's env options; its algorithm is ARS
    write_sb3_agent(out / "model.zip", out / "vecnormalize.pkl", out, record, names, action, algo="ars")
    return {"iterations": float(model._n_updates), "wall_s": wall}


def train_project(out: Path, seed: int = 0) -> dict[str, float]:
    """The project's ARS, the ``ars_default`` preset (800 iterations), into ``out``."""
    config = _project_config(seed)
    start = time.perf_counter()
    result = train(config)
    wall = time.perf_counter() - start
    write_agent(result, config, out)
    return {"iterations": float(config.iterations), "wall_s": wall}


def _steps_per_iteration(config: ARSConfig) -> int:
    """Env steps of one ARS iteration: every candidate (+/- each direction) one episode per road.
    Counted so for both trainers: sb3-contrib's ``num_timesteps`` adds the number of envs at
    every env's step of ``evaluate_policy`` and overcounts by that number (12 here)."""
    control_dt = config.env_kwargs.get("control_dt", SuspensionTask.control_dt)  # [s]
    return 2 * config.directions * config.roads_per_iteration * int(round(config.episode_duration / control_dt))


def _with_steps(stats: dict[str, float]) -> dict[str, float]:
    """``stats`` (iterations, wall time) with the env steps and env steps/s they make."""
    steps = stats["iterations"] * _steps_per_iteration(_project_config())
    return {"iterations": stats["iterations"], "wall_s": stats["wall_s"], "env_steps": steps,
            "steps_per_s": steps / stats["wall_s"]}


TRAINERS = {"project ARS (numpy, common roads)": "project", "sb3-contrib ARS": "sb3_contrib"}


def compare_seed(out: Path, seed: int) -> dict[str, dict[str, Any]]:
    """Both trainers on run seed ``seed`` (the project's first, sb3-contrib's for its wall time)
    into ``out``, scored on the held-out roads; a trainer already finished there is kept."""
    numbers: dict[str, dict[str, Any]] = {}
    wall = 0.0
    for name, sub in TRAINERS.items():
        folder = out / sub
        done = folder / "stats.json"
        if done.is_file():  # a finished trainer of an interrupted comparison is kept
            stats = json.loads(done.read_text())
        else:
            stats = train_project(folder, seed) if not wall else train_contrib(wall / 60.0, folder, seed)
            write_atomic(done, json.dumps(stats, indent=2) + "\n")
        wall = wall or stats["wall_s"]
        scores = evaluate_agent(folder, ("skyhook",), n_seeds=3, cases=HELD_OUT_SUITE)
        a_w, skyhook = np.array(scores[AGENT]["a_w_all"]), np.array(scores["skyhook"]["a_w_all"])
        numbers[name] = {**_with_steps(stats), "a_w": float(a_w.mean()), "skyhook_a_w": float(skyhook.mean()),
                         "a_w_all": a_w.tolist()}
        print(f"seed {seed}, {name}: a_w {a_w.mean():.4f}", file=sys.stderr)
    return numbers


def _summary(per_seed: dict[int, dict[str, dict[str, Any]]]) -> str:
    """The mean over the seeds of each trainer and the paired difference (project minus contrib)."""
    project, contrib = (np.array([per_seed[s][name]["a_w"] for s in per_seed]) for name in TRAINERS)
    difference = project - contrib
    if difference.size < 2:
        return ""
    half = ci95_half_width(difference)
    return (f"\nOver the {difference.size} run seeds: project {project.mean():.4f}, sb3-contrib {contrib.mean():.4f} "
            f"m/s^2; project minus sb3-contrib {difference.mean():+.4f} (95 % half-width across the seeds "
            f"{half:.4f}).\n")


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.train.ars.contrib", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=RUNS / "ars-contrib", help="output folder (untracked)")
    parser.add_argument("--seeds", type=seed_list, default=(0,),
                        help="run seeds (default 0; seed S beyond a single one goes to OUT/seed-S/)")
    args = parser.parse_args(argv)
    check_output_folder(args.out)
    single = len(args.seeds) == 1
    per_seed = {seed: compare_seed(args.out if single else args.out / f"seed-{seed}", seed) for seed in args.seeds}
    rows = [[f"{name}" + ("" if single else f", seed {seed}"), f"{r['iterations']:.0f}", f"{r['env_steps']:,.0f}",
             f"{r['steps_per_s']:,.0f}", f"{r['a_w']:.4f}", f"{r['a_w'] / r['skyhook_a_w']:.3f}"]
            for seed, numbers in per_seed.items() for name, r in numbers.items()]
    table = markdown_table(["trainer", "iterations", "env steps", "env steps/s", "held-out a_w", "x skyhook"], rows)
    table += _summary(per_seed)
    write_atomic(args.out / "comparison.md", table + "\n")
    write_atomic(args.out / "comparison.json", json.dumps({str(s): n for s, n in per_seed.items()}, indent=2) + "\n")
    print(table)
    print(f"written to {display_path(args.out)}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
