"""Train a linear agent by augmented random search (``benchmarks.ars``), from scratch.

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

if not __package__:  # run by path: the relative imports below need the package
    print("run it as `python -m benchmarks.train_ars` or `mr-train-ars`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.linear_agent import LINEAR_POLICY_FILE
from controllers.sb3_agent import AGENT_FILES

from .ars import DEFAULT_ARS_OBSERVATION, ARSConfig, ARSResult, loop_throughput, train, training_env
from .reporting import REPOSITORY, RUNS, display_path, markdown_table

__all__ = ["main", "build_parser", "PRESETS", "write_agent", "seed_table", "benchmark_limit", "HELD_OUT_SUITE"]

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
REFERENCE_AGENTS = Path(__file__).resolve().parent.parent / "agents"
#: The benchmark's held-out cases of the RL target: ISO 8608 classes B-D at 36, 72 and 108 km/h.
HELD_OUT_SUITE = tuple(f"iso-{c}-{v}" for c in "BCD" for v in (36, 72, 108))
#: The benchmark's committed results (``mr-compare-policies --update-reference``): their
#: ``limit-wk`` row, the offline a_w optimum of each realisation, is the seed table's limit.
BENCHMARK_RESULTS = REPOSITORY / "results" / "compare" / "results.json"
LIMIT_ROW = "limit-wk"
_HYPERPARAMETERS = {"iterations": int, "directions": int, "top_directions": int, "roads": int,
                    "delta_std": float, "learning_rate": float, "episode_duration": float, "eval_every": int}


def _names(text: str) -> tuple[str, ...]:
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def _seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"--seeds takes comma-separated run seeds, got {text!r}") from error
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"--seeds takes distinct comma-separated run seeds, e.g. 0,1,2; got {text!r}")
    return seeds


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"expected a JSON object, e.g. '{{\"action\": \"force\"}}': {error}") from error
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mr-train-ars", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), help="a shipped agent's options")
    parser.add_argument("--seed", type=int, default=None, help="run seed of the seed plan (default 0)")
    parser.add_argument("--seeds", type=_seeds, default=None, help="one run per seed, then the held-out table")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/ars/<preset>/)")
    parser.add_argument("--observation", type=_names, default=None, help="observed signals or groups")
    parser.add_argument("--env-kwargs", type=_json_object, default=None, help="env options as a JSON object")
    for name, kind in _HYPERPARAMETERS.items():
        field_name = "roads_per_iteration" if name == "roads" else name
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, default=None, dest=name,
                            help=f"ARSConfig.{field_name} (default: the preset's, else {getattr(ARSConfig(), field_name)})")
    parser.add_argument("--independent-roads", action="store_true",
                        help="ablation: every candidate drives its own roads (no common realisations)")
    parser.add_argument("--throughput-steps", type=int, default=200,
                        help="steps of the throughput check beside Pendulum-v1 (0: skip)")
    parser.add_argument("--held-out-seeds", type=int, default=5, help="benchmark seeds per held-out case")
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
    (out / AGENT_FILES["observation_names"]).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    policy = {"weights": result.weights.tolist(), "obs_mean": result.obs_mean.tolist(),
              "obs_std": result.obs_std.tolist(),
              "policy": "a = clip(weights @ ((o - obs_mean) / obs_std), -1, 1); env action by the action box"}
    (out / LINEAR_POLICY_FILE).write_text(json.dumps(policy, indent=2) + "\n", encoding="utf-8")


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

    from .sb3_vec_env import training_roads

    quarter_car = training_env(config, config.cars, training_roads(config.roads_per_iteration), config.episode_duration)
    pendulum = gym.make_vec("Pendulum-v1", num_envs=config.cars, vectorization_mode="sync")
    try:
        return {"quarter_car": loop_throughput(quarter_car, steps), "pendulum_v1": loop_throughput(pendulum, steps)}
    finally:
        pendulum.close()


def run_one(config: ARSConfig, out: Path, command: Sequence[str], quiet: bool = False,
            throughput_steps: int = 200) -> dict[str, Any]:
    """Train one run into ``out``: agent, training.json, TRAINING.md, learning_curve.png."""
    from .held_out import plot_learning_curve, reference_a_w

    def progress(iteration: int, record: Mapping[str, Any]) -> None:
        if not quiet:
            print(f"iteration {iteration:5d}  env steps {record['env_steps']:>12,}  held-out a_w "
                  f"{record['a_w']:.4f}  DLC {record['dlc']:.4f}", flush=True)

    result = train(config, progress)
    write_agent(result, config, out)
    reference = reference_a_w(config.eval_envs, _eval_seed(config), {**dict(config.env_kwargs), "duration": 10.0})
    record = {"config": config.to_json(), "command": list(command), "versions": _versions(),
              "wall_time_s": result.seconds, "env_steps": result.env_steps,
              "env_steps_per_s": result.env_steps / result.seconds, "curve": dict(result.curve),
              "reference_a_w": reference}
    if throughput_steps:
        record["loop_env_steps_per_s"] = throughput(config, throughput_steps)
    (out / "training.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    curve = {"timesteps": result.curve["env_steps"], "a_w": [[v] for v in result.curve["a_w"]]}
    plot_learning_curve(out / "learning_curve.png", curve, {f"{k} (same roads)": v for k, v in reference.items()},
                        f"ARS, linear policy, run seed {config.seed}")
    _training_md(out, record)
    return record


def _eval_seed(config: ARSConfig) -> int:
    from mr_suspension_env.seeds import training_evaluation_seed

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
    (out / "TRAINING.md").write_text("\n".join(text) + "\n", encoding="utf-8")


def benchmark_limit(cases: Sequence[str], n_seeds: int, skyhook_a_w: Sequence[float],
                    path: Path = BENCHMARK_RESULTS) -> tuple[dict[str, Any] | None, str]:
    """The benchmark's offline a_w optimum (``LIMIT_ROW`` of ``path``) on the first ``n_seeds``
    realisations of each of ``cases``, with a_w of every realisation (case-major) and the mean
    DLC, and why not (None and the reason) if the file lacks them or solved other realisations:
    its tuned skyhook must give ``skyhook_a_w`` (the seed table's, case-major) exactly."""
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
    if not np.array_equal(rows["skyhook"]["body_acc_wk_rms"].ravel(), np.asarray(skyhook_a_w)):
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
    from scipy import stats

    from .held_out import AGENT, evaluate_agent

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
               if key not in ("preset", "update_reference", "quiet") and value != defaults[key]
               and not (key == "seeds" and value == REFERENCE_SEEDS)]
    return (["--preset (missing)"] if args.preset is None else []) + ["--" + k.replace("_", "-") for k in changed]


def main(argv: Sequence[str] | None = None) -> int:
    """``mr-train-ars`` (module docstring); 0 on success."""
    args = build_parser().parse_args(argv)
    command = ["mr-train-ars", *(sys.argv[1:] if argv is None else argv)]
    if args.update_reference and _reference_changes(args):
        raise SystemExit(f"mr-train-ars: --update-reference takes a --preset and no other option (the shipped "
                         f"agents are the presets' runs); drop or fix {', '.join(_reference_changes(args))}")
    if args.update_reference and not (REFERENCE_AGENTS.parent / "pyproject.toml").is_file():
        raise SystemExit(f"mr-train-ars: --update-reference needs a checkout of the repository ({REFERENCE_AGENTS} "
                         "is not in one)")
    if args.seed is not None and args.seeds is not None:
        raise SystemExit("mr-train-ars: give --seed or --seeds, not both")
    if args.held_out_seeds < 1 or args.throughput_steps < 0:
        raise SystemExit(f"mr-train-ars: --held-out-seeds must be >= 1 and --throughput-steps >= 0, got "
                         f"{args.held_out_seeds} and {args.throughput_steps}")
    seeds = REFERENCE_SEEDS if args.update_reference else args.seeds or (args.seed or 0,)
    out = args.out or RUNS / "ars" / (args.preset or "agent")
    try:
        configs = {seed: config_from_args(args, seed) for seed in seeds}
    except (TypeError, ValueError) as error:
        raise SystemExit(f"mr-train-ars: {error}") from error
    multi = args.seeds is not None or args.update_reference
    folders = {seed: out / f"seed-{seed}" if multi else out for seed in seeds}
    for seed, config in configs.items():
        record = run_one(config, folders[seed], command, args.quiet, args.throughput_steps)
        last = (f", held-out a_w {record['curve']['a_w'][-1]:.4f}" if record["curve"]["a_w"] else "")
        print(f"run seed {seed}: {record['wall_time_s'] / 60:.1f} min{last} (passive "
              f"{record['reference_a_w']['passive-0A']:.4f}, skyhook {record['reference_a_w']['skyhook']:.4f} on the "
              f"training-evaluation roads) -> {display_path(folders[seed])}/")
    if multi:
        table, numbers = seed_table(folders, args.held_out_seeds)
        (out / "seeds.md").write_text(table, encoding="utf-8")
        (out / "seeds.json").write_text(json.dumps(numbers, indent=2) + "\n", encoding="utf-8")
        print(table)
    if args.update_reference:
        target = REFERENCE_AGENTS / args.preset
        target.mkdir(parents=True, exist_ok=True)
        source = folders[REFERENCE_SEEDS[0]]
        for name in (AGENT_FILES["observation_names"], LINEAR_POLICY_FILE, "TRAINING.md", "training.json",
                     "learning_curve.png"):
            shutil.copyfile(source / name, target / name)
        shutil.copyfile(out / "seeds.md", target / "SEEDS.md")
        shutil.copyfile(out / "seeds.json", target / "SEEDS.json")
        print(f"updated {display_path(target)}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
