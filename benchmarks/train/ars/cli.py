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

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from controllers.agents import LINEAR_POLICY_FILE, META_FILE
from mr_suspension_env.seeds import training_evaluation_seed
from mr_suspension_env.suites import HELD_OUT_SUITE, training_roads

from benchmarks.cli import (Parser, UsageError, check_output_folder, count, explicit_dests, guarded, json_object,
                            names, positive_float, seed_list)
from benchmarks.execution.store import RunLock
from benchmarks.reporting import REPOSITORY, RUNS, display_path, markdown_table, write_atomic
from benchmarks.train.ars.search import (DEFAULT_ARS_OBSERVATION, ARSConfig, ARSResult, ARSState, loop_throughput,
                                         train, training_env)
from benchmarks.train.held_out import AGENT, evaluate_agent, plot_learning_curve, reference_a_w
from benchmarks.train.run_folder import RUN_CONFIG, RUN_RECORD, check_resume, prepare, read_config, run_state

__all__ = ["main", "build_parser", "PRESETS", "write_agent", "seed_table", "benchmark_limit"]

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
#: The benchmark's committed results (``mr-compare-policies --update-reference``): their
#: ``limit-wk`` row, the offline a_w optimum of each realisation, is the seed table's limit.
BENCHMARK_RESULTS = REPOSITORY / "results" / "compare" / "results.json"
LIMIT_ROW = "limit-wk"
#: Relative agreement of skyhook's a_w that identifies the benchmark's realisations as the seed table's.
SAME_REALISATION = 1e-10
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


def benchmark_limit(cases: Sequence[str], n_seeds: int, skyhook_a_w: Sequence[float],
                    path: Path = BENCHMARK_RESULTS) -> tuple[dict[str, Any] | None, str]:
    """The benchmark's offline a_w optimum (``LIMIT_ROW`` of ``path``) on the first ``n_seeds``
    realisations of each of ``cases``, with a_w of every realisation (case-major) and the mean
    DLC, and why not (None and the reason) if the file lacks them or solved other realisations:
    its tuned skyhook must give ``skyhook_a_w`` (the seed table's, case-major) to ``SAME_REALISATION``."""
    if not path.is_file():
        return None, f"no {display_path(path)}"
    policies = json.loads(path.read_text(encoding="utf-8"))["policies"]
    if LIMIT_ROW not in policies or "skyhook" not in policies:
        return None, f"{display_path(path)} has no {LIMIT_ROW} or skyhook row"
    rows = {}
    for name in (LIMIT_ROW, "skyhook"):
        row = policies[name]
        if not set(cases) <= set(row["cases"]) or len(row["seeds"][0]) < n_seeds:
            return None, f"{display_path(path)}'s {name} row lacks some of the {len(cases)} cases x {n_seeds} seeds"
        index = [row["cases"].index(case) for case in cases]
        rows[name] = {key: np.asarray(row["metrics"][key])[index, :n_seeds] for key in ("body_acc_wk_rms", "dlc")}
    # the same realisations give the same skyhook a_w to the last bits of the machine's arithmetic
    # (another CPU's vector code may differ there, ~1e-13); other realisations differ by far more
    if not np.allclose(rows["skyhook"]["body_acc_wk_rms"].ravel(), np.asarray(skyhook_a_w), rtol=SAME_REALISATION,
                       atol=0.0):
        return None, f"{display_path(path)} was run on other realisations or another env (its skyhook differs)"
    limit = rows[LIMIT_ROW]
    return {"a_w_mean": float(limit["body_acc_wk_rms"].mean()), "dlc_mean": float(limit["dlc"].mean()),
            "a_w_all": limit["body_acc_wk_rms"].ravel().tolist()}, ""


def seed_table(folders: Mapping[int, Path], n_seeds: int = 5,
               results: Path = BENCHMARK_RESULTS) -> tuple[str, dict[str, Any]]:
    """Held-out a_w and DLC of each run (folder per seed) on ``HELD_OUT_SUITE`` (benchmark seeds,
    ``n_seeds`` per case) beside passive 0 A, tuned skyhook and, from the benchmark's ``results``
    on the same realisations, the limit; with two 95 % confidence half-widths (Student t) of the
    runs' mean a_w: across the runs, and of the paired difference to skyhook across the road
    realisations (every row drives the same ones); and the share of the skyhook-to-limit and the
    passive-to-limit gaps the runs close (of the means)."""
    def half_width(values: NDArray[np.float64]) -> float:
        if len(values) < 2:
            return float("nan")
        return float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))

    references: dict[str, dict[str, Any]] = {}
    runs: dict[int, dict[str, Any]] = {}
    for seed, folder in folders.items():
        results_of = evaluate_agent(folder, () if references else ("passive-0A", "skyhook"), n_seeds=n_seeds,
                                    cases=HELD_OUT_SUITE)
        runs[seed] = results_of.pop(AGENT)
        references = references or results_of
    keep = ("a_w_mean", "dlc_mean", "a_w_all")
    runs = {seed: {k: r[k] for k in keep} for seed, r in runs.items()}
    references = {name: {k: r[k] for k in keep} for name, r in references.items()}
    limit, no_limit = benchmark_limit(HELD_OUT_SUITE, n_seeds, references["skyhook"]["a_w_all"], results)
    if limit is not None:
        references[LIMIT_ROW] = limit
    a_w = np.array([r["a_w_mean"] for r in runs.values()])
    paired = np.mean([r["a_w_all"] for r in runs.values()], axis=0) - np.asarray(references["skyhook"]["a_w_all"])
    summary = {"a_w_mean": float(a_w.mean()), "a_w_ci95_half_width_across_runs": half_width(a_w),
               "margin_to_skyhook": -float(paired.mean()),
               "paired_ci95_half_width_across_roads": half_width(paired),
               "dlc_max": max(r["dlc_mean"] for r in runs.values()), "dlc_passive": references["passive-0A"]["dlc_mean"],
               "n_seeds_per_case": n_seeds, "cases": list(HELD_OUT_SUITE)}
    if limit is not None:
        for start, row in (("skyhook", "skyhook"), ("passive", "passive-0A")):
            top, bottom = references[row]["a_w_mean"], limit["a_w_mean"]
            summary[f"share_of_{start}_to_limit_gap"] = float((top - a_w.mean()) / (top - bottom))
            summary[f"share_of_{start}_to_limit_gap_per_run"] = ((top - a_w) / (top - bottom)).tolist()
    rows = [[f"run seed {s}", f"{r['a_w_mean']:.4f}", f"{r['dlc_mean']:.4f}"] for s, r in runs.items()]
    rows += [[f"**mean of {len(a_w)} runs**", f"**{a_w.mean():.4f} ± {summary['a_w_ci95_half_width_across_runs']:.4f}**",
              f"max {summary['dlc_max']:.4f}"]]
    rows += [[name, f"{r['a_w_mean']:.4f}", f"{r['dlc_mean']:.4f}"] for name, r in references.items()]
    note = (f"\nMean a_w [m/s^2] and DLC over the benchmark's held-out ISO 8608 B-D roads at 36-108 km/h "
            f"({len(HELD_OUT_SUITE)} cases x {n_seeds} evaluation seeds, the same realisations for every row); "
            "± is the 95 % confidence half-width across the runs (Student t). Tuned skyhook minus the "
            f"runs' mean: {summary['margin_to_skyhook']:+.4f} m/s^2, paired over the {paired.size} road "
            f"realisations: ± {summary['paired_ci95_half_width_across_roads']:.4f}.\n")
    if limit is not None:
        shares = [f"{100 * x:.0f}" for x in summary["share_of_skyhook_to_limit_gap_per_run"]]
        note += (f"\n{LIMIT_ROW} is the offline a_w optimum of each realisation, from the benchmark's "
                 f"{display_path(results)}. The runs' mean closes "
                 f"{100 * summary['share_of_skyhook_to_limit_gap']:.0f} % of the skyhook-to-limit gap (the runs "
                 f"{', '.join(shares)} %) and {100 * summary['share_of_passive_to_limit_gap']:.0f} % of the "
                 "passive-to-limit gap.\n")
    else:
        note += f"\nNo limit row: {no_limit}.\n"
    return markdown_table(["policy", "a_w", "DLC"], rows) + note, {"runs": {str(s): r for s, r in runs.items()},
                                                                   "references": references, "summary": summary}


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
