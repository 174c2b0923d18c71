"""Train a linear agent by augmented random search (``benchmarks.train.ars.search``), from scratch.

    mr-train-ars [--preset ars_default|ars_preview] [--seed S] [--iterations N] [--out DIR]
                 [--observation a,b,...] [--env-kwargs JSON] [--directions D] [--roads K] ...
    mr-train-ars --preset ars_default --seeds 0,1,2,3,4     # one run per seed, held-out table
    mr-train-ars --preset ars_default --update-reference    # rewrite agents/ars_default/

A run writes ``--out`` (default ``runs/ars/<preset or "agent">/``, untracked): the agent
(``observation_names.json`` and ``linear_policy.json``, loadable by
``controllers.LinearAgentPolicy``, no pickles), ``training.json`` (config, command, versions,
wall time, the held-out curve), ``TRAINING.md`` and ``learning_curve.png`` (held-out a_w on the
run's training-evaluation roads against env steps, with passive 0 A and tuned skyhook on the
same roads). ``--seeds`` trains one run per seed into ``<out>/seed-<S>/`` and scores each on the
benchmark's held-out ISO 8608 B-D roads at 36-108 km/h against passive 0 A, tuned skyhook and
the offline a_w optimum on the same realisations from the benchmark's committed results
(``seeds.md``, ``seeds.json``). ``--update-reference`` (a preset and no other option) trains the
reference seeds 0-4 and copies run seed 0's agent and reports, and the seed table as
``SEEDS.md`` and ``SEEDS.json``, into ``agents/<preset>/``.
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the package is not importable
    print("run it as `mr-train-ars` or `python -m benchmarks.train.ars`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import json
import shutil
import signal
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


from controllers.agents import LINEAR_POLICY_FILE, META_FILE
from mr_suspension_env.seeds import training_evaluation_seed
from mr_suspension_env.suites import training_roads

from benchmarks.cli import (Parser, UsageError, check_output_folder, count, explicit_dests, guarded, json_object,
                            names, positive_float, seed_list)
from benchmarks.execution.store import RunLock
from benchmarks.reporting import REPOSITORY, RUNS, display_path, markdown_table, write_atomic
from benchmarks.train.ars.search import (DEFAULT_ARS_OBSERVATION, ARSConfig, ARSResult, ARSState, loop_throughput,
                                         train, training_env)
from benchmarks.train.held_out import plot_learning_curve, reference_a_w
from benchmarks.train.seed_table import seed_table
from benchmarks.train.run_folder import RUN_CONFIG, RUN_RECORD, check_resume, prepare, read_config, run_state

__all__ = ["main", "build_parser", "PRESETS", "write_agent"]

#: The shipped linear agents: the default observation (with the Wk states the reward needs) and
#: the same with 0.5 s of road preview (heights and velocities at 10 points); both act with the
#: desired damper force.
PRESETS: dict[str, dict[str, Any]] = {
    "ars_default": {"observation": DEFAULT_ARS_OBSERVATION, "env_kwargs": {"action": "force"}, "iterations": 800,
                    "learning_rate": 0.05},
    "ars_preview": {"observation": (*DEFAULT_ARS_OBSERVATION, "road_preview", "road_velocity_preview"),
                    "env_kwargs": {"action": "force", "preview_time": 0.5, "preview_points": 10},
                    "iterations": 800, "learning_rate": 0.05},
}
#: The seed study's run seeds for --update-reference (the shipped agent is the first one's).
REFERENCE_SEEDS = (0, 1, 2, 3, 4)
REFERENCE_AGENTS = REPOSITORY / "agents"
#: The checkpoint a run writes at each evaluation and on Ctrl-C (``--resume`` continues from it).
CHECKPOINT = "checkpoint.json"
_HYPERPARAMETERS = {"iterations": count(1), "directions": count(1), "top_directions": count(1), "roads": count(1),
                    "delta_std": positive_float, "learning_rate": positive_float,
                    "episode_duration": positive_float, "eval_every": count(0)}


#: The files a run writes into its folder (``--overwrite`` removes these only).
RUN_FILES = (META_FILE, LINEAR_POLICY_FILE, RUN_RECORD, RUN_CONFIG, "TRAINING.md", "learning_curve.png", CHECKPOINT)
#: The files a seed study writes beside its runs' folders.
STUDY_FILES = ("seeds.md", "seeds.json")
#: Options that choose what is run, how it is reported or where, but not the trained weights.
_SESSION_DESTS = ("resume", "overwrite", "out", "quiet", "throughput_steps", "held_out_seeds", "update_reference",
                  "seed", "seeds", "iterations")


def build_parser() -> Parser:
    parser = Parser(prog="mr-train-ars", description=__doc__.split("\n\n")[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), help="a shipped agent's options")
    parser.add_argument("--seed", type=count(0), default=None, help="run seed of the seed plan (default 0)")
    parser.add_argument("--seeds", type=seed_list, default=None, help="one run per seed, then the held-out table")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/ars/<preset>/)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the interrupted run(s) in --out from the last checkpoint (same options)")
    parser.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    parser.add_argument("--observation", type=names, default=None, help="observed signals or groups")
    parser.add_argument("--env-kwargs", type=json_object, default=None, help="env options as a JSON object")
    for name, kind in _HYPERPARAMETERS.items():
        field_name = "roads_per_iteration" if name == "roads" else name
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, default=None, dest=name,
                            help=f"ARSConfig.{field_name} (default: the preset's, else {getattr(ARSConfig(), field_name)})")
    parser.add_argument("--independent-roads", action="store_true",
                        help="ablation: every candidate drives its own roads (no common realisations)")
    parser.add_argument("--throughput-steps", type=count(0), default=200,
                        help="steps of the throughput check beside Pendulum-v1 (0: skip)")
    parser.add_argument("--held-out-seeds", type=count(1), default=5, help="benchmark seeds per held-out case")
    parser.add_argument("--update-reference", action="store_true",
                        help="rewrite agents/<preset>/ (a preset and nothing else)")
    parser.add_argument("--quiet", action="store_true")
    return parser


def config_from_args(args: argparse.Namespace, seed: int) -> ARSConfig:
    """The run's config: the preset's options, overridden by the flags given."""
    options: dict[str, Any] = {k: v for k, v in PRESETS.get(args.preset or "", {}).items()}
    if args.observation is not None:
        options["observation"] = args.observation
    if args.env_kwargs is not None:
        options["env_kwargs"] = {**options.get("env_kwargs", {"action": "force"}), **args.env_kwargs}
    for name in _HYPERPARAMETERS:
        value = getattr(args, name)
        if value is not None:
            options["roads_per_iteration" if name == "roads" else name] = value
    if args.independent_roads:
        options["common_roads"] = False
    return ARSConfig(seed=seed, **options)


def write_agent(result: ARSResult, config: ARSConfig, out: Path) -> None:
    """The agent files: ``observation_names.json`` (the SB3 agents' schema) and ``linear_policy.json``."""
    out.mkdir(parents=True, exist_ok=True)
    meta = {"observation_names": list(result.observation_names), "algo": "ars", "action": result.action.to_json(),
            "env_kwargs": {"observation": list(config.observation), **dict(config.env_kwargs)},
            "seed": config.seed, "training": "from scratch (augmented random search, no demonstrations)"}
    write_atomic(out / META_FILE, json.dumps(meta, indent=2) + "\n")
    policy = {"weights": result.weights.tolist(), "obs_mean": result.obs_mean.tolist(),
              "obs_std": result.obs_std.tolist(),
              "policy": "a = clip(weights @ ((o - obs_mean) / obs_std), -1, 1); env action by the action box"}
    write_atomic(out / LINEAR_POLICY_FILE, json.dumps(policy, indent=2) + "\n")


def _versions() -> dict[str, str]:
    import platform
    from importlib import metadata

    versions = {"python": sys.version.split()[0], "platform": platform.platform()}
    for package in ("numpy", "numba", "gymnasium", "mr-suspension-env"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            pass
    return versions


def throughput(config: ARSConfig, steps: int) -> dict[str, float]:
    """Env steps/s of the ARS loop with the run's cars on this env and, as the reference, on
    Gymnasium's Pendulum-v1 (``SyncVectorEnv`` of as many), measured now in this process."""
    import gymnasium as gym

    quarter_car = training_env(config, config.cars, training_roads(config.roads_per_iteration),
                               config.episode_duration)
    pendulum = gym.make_vec("Pendulum-v1", num_envs=config.cars, vectorization_mode="sync")
    try:
        return {"quarter_car": loop_throughput(quarter_car, steps), "pendulum_v1": loop_throughput(pendulum, steps)}
    finally:
        pendulum.close()


def run_one(config: ARSConfig, out: Path, command: Sequence[str], quiet: bool = False,
            throughput_steps: int = 200) -> dict[str, Any]:
    """Train one run into ``out`` (continuing from its checkpoint if there is one): agent,
    training.json, TRAINING.md, learning_curve.png; a checkpoint at each evaluation and on Ctrl-C."""
    def progress(iteration: int, record: Mapping[str, Any]) -> None:
        if not quiet:
            print(f"iteration {iteration:5d}  env steps {record['env_steps']:>12,}  held-out a_w "
                  f"{record['a_w']:.4f}  DLC {record['dlc']:.4f}", flush=True)

    def checkpoint(state: ARSState) -> None:
        write_atomic(out / CHECKPOINT, json.dumps(state.to_json()) + "\n")

    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / RUN_CONFIG, json.dumps(config.to_json(), indent=2) + "\n")
    start = ARSState.from_json(json.loads((out / CHECKPOINT).read_text())) if (out / CHECKPOINT).is_file() else None
    if start is not None and not quiet:
        print(f"resuming run seed {config.seed} at iteration {start.iteration} from {display_path(out / CHECKPOINT)}")
    try:
        result = train(config, progress, start=start, checkpoint=checkpoint)
    except KeyboardInterrupt:
        print(f"mr-train-ars: interrupted; the run is kept in {display_path(out)}/ (continue with --resume)",
              file=sys.stderr)
        raise
    write_agent(result, config, out)
    reference = reference_a_w(config.eval_envs, _eval_seed(config), {**dict(config.env_kwargs), "duration": 10.0})
    record = {"status": "finished", "config": config.to_json(), "command": list(command), "versions": _versions(),
              "wall_time_s": result.seconds, "env_steps": result.env_steps,
              "env_steps_per_s": result.env_steps / result.seconds, "curve": dict(result.curve),
              "reference_a_w": reference}
    if throughput_steps:
        record["loop_env_steps_per_s"] = throughput(config, throughput_steps)
    write_atomic(out / RUN_RECORD, json.dumps(record, indent=2) + "\n")
    (out / CHECKPOINT).unlink(missing_ok=True)
    curve = {"timesteps": result.curve["env_steps"], "a_w": [[v] for v in result.curve["a_w"]]}
    plot_learning_curve(out / "learning_curve.png", curve, {f"{k} (same roads)": v for k, v in reference.items()},
                        f"ARS, linear policy, run seed {config.seed}")
    _training_md(out, record)
    return record


def _eval_seed(config: ARSConfig) -> int:
    return training_evaluation_seed(config.seed, config.eval_envs)


def _training_md(out: Path, record: Mapping[str, Any]) -> None:
    curve, ref = record["curve"], record["reference_a_w"]
    rows = [[f"{s:,}", str(i), f"{a:.4f}", f"{d:.4f}", f"{r:.1f}"]
            for s, i, a, d, r in zip(curve["env_steps"], curve["iteration"], curve["a_w"], curve["dlc"], curve["return"])]
    text = ["# Training record (augmented random search, linear policy, from scratch)", "",
            "Command:", "", "    " + " ".join(record["command"]), "",
            f"Wall time {record['wall_time_s'] / 60:.1f} min, {record['env_steps']:,} env steps "
            f"({record['env_steps_per_s']:,.0f} env steps/s over the run, evaluations included).", "",
            *([f"The ARS loop alone, {record['config']['directions'] * 2 * record['config']['roads_per_iteration']} cars: "
               f"{record['loop_env_steps_per_s']['quarter_car']:,.0f} env steps/s on this env, "
               f"{record['loop_env_steps_per_s']['pendulum_v1']:,.0f} on Gymnasium's Pendulum-v1 "
               "(SyncVectorEnv), measured in the same run.", ""] if "loop_env_steps_per_s" in record else []),
            "Config:", "", "```json", json.dumps(record["config"], indent=2), "```", "",
            "Versions: " + ", ".join(f"{k} {v}" for k, v in record["versions"].items()), "",
            "Held-out a_w [m/s^2] on the run's training-evaluation roads (10 s, deterministic policy); "
            + ", ".join(f"{k} {v:.4f}" for k, v in ref.items()) + " on the same roads:", "",
            markdown_table(["env steps", "iteration", "a_w", "DLC", "return"], rows)]
    write_atomic(out / "TRAINING.md", "\n".join(text) + "\n")


def _reference_changes(args: argparse.Namespace) -> list[str]:
    """The options of a ``--update-reference`` command that differ from the reference run's
    (a preset with its defaults; ``--seeds`` only as the reference seeds)."""
    defaults = vars(build_parser().parse_args([]))
    changed = [key for key, value in vars(args).items()
               if key not in ("preset", "update_reference", "quiet", "overwrite") and value != defaults[key]
               and not (key == "seeds" and value == REFERENCE_SEEDS)]
    return (["--preset (missing)"] if args.preset is None else []) + ["--" + k.replace("_", "-") for k in changed]


def main(argv: Sequence[str] | None = None) -> int:
    """``mr-train-ars`` (module docstring); 0 on success, 130 interrupted (Ctrl-C or SIGTERM: the
    run's checkpoint is written, ``--resume`` continues it)."""
    previous = signal.signal(signal.SIGTERM, _terminate) \
        if threading.current_thread() is threading.main_thread() else None
    try:
        return guarded("mr-train-ars", lambda: _main(argv))
    except KeyboardInterrupt:
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    command = ["mr-train-ars", *argv]
    if args.update_reference and _reference_changes(args):
        parser.error(f"--update-reference takes a --preset and no other option (the shipped agents are the presets' "
                     f"runs); drop or fix {', '.join(_reference_changes(args))}")
    if args.update_reference and not (REFERENCE_AGENTS.parent / "pyproject.toml").is_file():
        parser.error(f"--update-reference needs a checkout of the repository ({REFERENCE_AGENTS} is not in one)")
    if args.seed is not None and args.seeds is not None:
        parser.error("give --seed or --seeds, not both")
    seeds = REFERENCE_SEEDS if args.update_reference else args.seeds or (args.seed or 0,)
    out = args.out or RUNS / "ars" / (args.preset or "agent")
    try:
        check_output_folder(out)
        configs = {seed: config_from_args(args, seed) for seed in seeds}
    except (TypeError, ValueError, UsageError) as error:
        parser.error(str(error))
    multi = args.seeds is not None or args.update_reference
    folders = {seed: out / f"seed-{seed}" if multi else out for seed in seeds}
    given = explicit_dests(parser, argv) - set(_SESSION_DESTS)
    with RunLock(out, "mr-train-ars run"):
        if multi:
            prepare(out, STUDY_FILES, prog="mr-train-ars seed study", resume=False,
                    overwrite=args.overwrite or args.resume)
        todo = {}
        for seed, config in configs.items():
            folder = folders[seed]
            if args.resume and run_state(folder, RUN_FILES) == "finished":
                print(f"run seed {seed}: finished already in {display_path(folder)}/, kept as it is")
                continue
            state = prepare(folder, RUN_FILES, prog="mr-train-ars", resume=args.resume, overwrite=args.overwrite)
            if args.resume and state != "empty":
                if given:  # the command line names the run's options: they must be the run's
                    check_resume(folder, config.to_json(), ignore=("iterations",))
                stored = read_config(folder)
                iterations = config.iterations if args.iterations is not None else stored["iterations"]
                config = ARSConfig.from_json({**stored, "iterations": iterations})
            todo[seed] = config
        for seed, config in todo.items():
            record = run_one(config, folders[seed], command, args.quiet, args.throughput_steps)
            last = (f", held-out a_w {record['curve']['a_w'][-1]:.4f}" if record["curve"]["a_w"] else "")
            print(f"run seed {seed}: {record['wall_time_s'] / 60:.1f} min{last} (passive "
                  f"{record['reference_a_w']['passive-0A']:.4f}, skyhook {record['reference_a_w']['skyhook']:.4f} on "
                  f"the training-evaluation roads) -> {display_path(folders[seed])}/")
        if multi:
            table, numbers = seed_table(folders, args.held_out_seeds)
            write_atomic(out / "seeds.md", table)
            write_atomic(out / "seeds.json", json.dumps(numbers, indent=2) + "\n")
            print(table)
    if args.update_reference:
        target = REFERENCE_AGENTS / args.preset
        target.mkdir(parents=True, exist_ok=True)
        source = folders[REFERENCE_SEEDS[0]]
        for name in (META_FILE, LINEAR_POLICY_FILE, "TRAINING.md", RUN_RECORD, "learning_curve.png"):
            shutil.copyfile(source / name, target / name)
        shutil.copyfile(out / "seeds.md", target / "SEEDS.md")
        shutil.copyfile(out / "seeds.json", target / "SEEDS.json")
        print(f"updated {display_path(target)}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
