"""One training session of ``mr-train-agent``: build or resume the model, learn, write the agent
and its report. :func:`run` is the whole session; the CLI (``benchmarks.train.sb3.cli``) only
turns arguments into a :class:`~benchmarks.train.sb3.config.TrainingConfig` and :class:`RunOptions`.
"""

from __future__ import annotations

import json
import shlex
import shutil
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from benchmarks.train.sb3.callbacks import (CheckpointEveryCallback, HeldOutEvalCallback, RunState, WallClockCallback,
                                        atomic_save, list_checkpoints, save_checkpoint)
from benchmarks.train.held_out import held_out_comparison, plot_learning_curve, reference_a_w
from benchmarks.train.sb3.config import TrainingConfig
from benchmarks.train.sb3.models import (ALGORITHM_CLASSES, freeze_exploration, make_deterministic, make_eval_env,
                                         make_train_env, new_model, sb3_throughput)
from benchmarks.train.sb3.warm_start import warm_start
from controllers.agents.action import UnitActionMapping
from controllers.agents.sb3 import AGENT_FILES

__all__ = ["RunOptions", "run", "write_agent"]



class _Interrupted(Exception):
    """Raised by the SIGTERM handler so that a checkpoint is written before exiting."""


@dataclass(frozen=True)
class RunOptions:
    """Session options that do not change the trained weights."""

    tensorboard: Path | None = None
    progress_bar: bool = False
    verbose: int = 0
    max_minutes: float = 0.0
    threads: int = 1
    held_out_seeds: int = 0
    throughput_steps: int = 0
    command: Sequence[str] = field(default_factory=lambda: ["mr-train-agent"])


def write_agent(model_path: Path, vecnormalize_path: Path, out: Path, config: TrainingConfig,
                observation_names: Sequence[str], action: UnitActionMapping, algo: str | None = None) -> None:
    """Copy a model and its statistics into ``out`` with the ``observation_names.json`` that
    ``SB3AgentPolicy`` reads (signals, algorithm, action box, env options, warm start)."""
    for source, name in ((model_path, AGENT_FILES["model"]), (vecnormalize_path, AGENT_FILES["vecnormalize"])):
        target = out / name
        if source.resolve() != target.resolve():
            atomic_save(lambda p, s=source: shutil.copyfile(s, p), target)
    meta = {"observation_names": list(observation_names), "algo": algo or config.algo, "action": action.to_json(),
            "env_kwargs": config.to_json()["env_kwargs"], "reward_scale": config.reward_scale,
            "wk_shaping": config.wk_shaping, "seed": config.seed,
            "training": "from scratch" if config.warm_start is None else
            f"warm-started by behaviour cloning of {config.warm_start.controller}"}
    atomic_save(lambda p: Path(p).write_text(json.dumps(meta, indent=2) + "\n"), out / AGENT_FILES["observation_names"])


def _versions() -> dict[str, Any]:
    import platform
    from importlib import metadata

    versions: dict[str, Any] = {"python": sys.version.split()[0], "platform": platform.platform()}
    for package in ("mr-suspension-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return versions


def _report(out: Path, record: dict[str, Any]) -> None:
    config = record["config"]
    lines = [f"# Training run: {config['algo'].upper()}"
             + (" (warm-started, not from scratch)" if config["warm_start"] else " from scratch"), "",
             f"Status: **{record['status']}** at {record['timesteps']:,} of {config['total_steps']:,} env steps; "
             f"wall time {record['wall_time_s'] / 60:.1f} min ({record['steps_per_s']:.0f} env steps/s in the last "
             "session).", "", "## Command lines (one per session)", ""]
    for s in record["sessions"]:
        lines.append(f"    {s['command']}    # {s['started']}, {s['wall_time_s'] / 60:.1f} min, "
                     f"steps {s['start_step']:,} -> {s['end_step']:,}")
    warm = record.get("warm_start")
    if warm:
        lines += ["", f"Warm start: {warm['env_steps']:,} env steps of {warm['controller']} demonstrations (not "
                      f"counted above), {warm['bc_steps']:,} behaviour-cloning steps (final MSE {warm['bc_mse']:.4f}), "
                      f"{warm['critic_warmup_steps']:,} critic warm-up steps, {warm['wall_time_s']:.0f} s."]
    throughput = record.get("throughput")
    if throughput:
        lines += ["", "## Throughput (env steps/s seen by SB3, same algorithm, hyperparameters and number of "
                      f"envs, learning from the first step, {int(throughput['steps']):,} steps each)", "",
                  "| env | env steps/s |", "|---|---|",
                  f"| quarter car (this run's training env) | {throughput['mr_quarter_car']:.0f} |",
                  f"| Pendulum-v1 (SB3 DummyVecEnv) | {throughput['pendulum_v1']:.0f} |"]
    lines += ["", f"Seed: {config['seed']}. Shipped model: {record['shipped']}. Update-to-data ratio: "
              f"{record['update_to_data']:.4g} gradient steps per env transition.", "",
              "## Configuration", "", "```json", json.dumps(config, indent=2), "```", "",
              "## Versions", "", "```json", json.dumps(record["versions"], indent=2), "```", ""]
    evaluations = record.get("evaluations")
    if evaluations:
        lines += ["## Held-out evaluations (training distribution, training-evaluation seeds)", "",
                  "| env steps | mean episode reward |", "|---|---|"]
        a_w = evaluations.get("a_w") or []
        a_w = [None] * (len(evaluations["timesteps"]) - len(a_w)) + list(a_w)
        if any(a_w):
            reference = record.get("reference_a_w") or {}
            lines[-2:] = ["| env steps | mean episode reward | mean a_w [m/s^2] |", "|---|---|---|"]
            lines += [f"| {t:,} | {np.mean(r):.1f} | {np.mean(a) if a else float('nan'):.4f} |"
                      for t, r, a in zip(evaluations["timesteps"], evaluations["results"], a_w)]
            lines += ["", "Same roads and seeds, one episode each: "
                      + ", ".join(f"{name} a_w {value:.4f}" for name, value in reference.items())
                      + ". Learning curve: `learning_curve.png`."]
        else:
            lines += [f"| {t:,} | {np.mean(r):.1f} |" for t, r in zip(evaluations["timesteps"], evaluations["results"])]
        lines.append("")
    if record.get("held_out_table"):
        lines += ["## Check on held-out ISO class C roads (benchmark evaluation seeds)", "", record["held_out_table"]]
    atomic_save(lambda p: Path(p).write_text("\n".join(lines) + "\n"), out / "TRAINING.md")
    atomic_save(lambda p: Path(p).write_text(json.dumps(record, indent=2, default=str) + "\n"), out / "training.json")


def _load(config: TrainingConfig, stem: Path, session: int, options: RunOptions) -> tuple[BaseAlgorithm, VecNormalize]:
    env = VecNormalize.load(f"{stem}_vecnormalize.pkl", make_train_env(config).venv)
    env.training = True
    with warnings.catch_warnings():  # spurious for n-step models: their buffer kwargs are saved
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored")
        model = ALGORITHM_CLASSES[config.algo].load(
            f"{stem}.zip", env=env, device="cpu", verbose=options.verbose,
            tensorboard_log=None if options.tensorboard is None else str(options.tensorboard))
    if config.off_policy:
        model.load_replay_buffer(f"{stem}_replay_buffer.pkl")  # type: ignore[attr-defined]
    freeze_exploration(model, config)
    model._last_obs = None  # type: ignore[assignment]  # the episodes in progress are lost: start new ones
    model.set_random_seed(config.training_seed(session))
    return model, env


def run(config: TrainingConfig | None, out: Path, options: RunOptions, *, resume: bool = False,
        total_steps: int | None = None, fallback: Callable[[], TrainingConfig] | None = None) -> int:
    """Train ``config`` into ``out`` (or, with ``resume``, continue the run saved there, with
    ``total_steps`` if given; without a checkpoint, start ``fallback()``). Returns the exit
    status: 0 done (finished or stopped at the time limit), 130 interrupted."""
    out.mkdir(parents=True, exist_ok=True)
    make_deterministic(options.threads)
    checkpoints = list_checkpoints(out / "checkpoints")
    previous = json.loads((out / "training.json").read_text()) if resume and (out / "training.json").exists() else {}
    marker = json.loads(checkpoints[-1].with_suffix(".json").read_text()) if resume and checkpoints else None
    if marker is not None:
        config = TrainingConfig.from_json(json.loads((out / "config.json").read_text()))
        if total_steps is not None:
            config = config.with_total_steps(total_steps)
    elif config is None:
        print(f"mr-train-agent: no checkpoint in {out / 'checkpoints'}; starting a new run", file=sys.stderr)
        if fallback is None:
            raise ValueError("nothing to resume and no config to start")
        config = fallback()
    (out / "config.json").write_text(config.dumps())
    state = RunState.from_marker(marker)
    warm_record = previous.get("warm_start")
    if marker is None:
        env = make_train_env(config)
        model = new_model(config, env, verbose=options.verbose,
                          tensorboard=None if options.tensorboard is None else str(options.tensorboard))
        start_step = 0
        if config.warm_start is not None:
            warm_record = warm_start(model, env, config)
            print(f"mr-train-agent: warm start {warm_record}", file=sys.stderr)
    else:
        model, env = _load(config, checkpoints[-1], state.session, options)
        start_step = int(model.num_timesteps)
        print(f"mr-train-agent: resumed from {checkpoints[-1].name} at {start_step:,} env steps", file=sys.stderr)
    eval_env = make_eval_env(config)
    evaluation = None
    callbacks: list[BaseCallback] = []
    if config.eval_freq > 0:
        evaluation = HeldOutEvalCallback(
            config.eval_freq, config.evaluation_seed(), state, eval_env=eval_env, n_eval_episodes=config.eval_envs,
            best_model_save_path=str(out / "eval"), log_path=str(out / "eval"), deterministic=True,
            verbose=1 if options.verbose else 0)
    callbacks.append(CheckpointEveryCallback(config.checkpoint_freq, out / "checkpoints", state, evaluation))
    if evaluation is not None:
        callbacks.append(evaluation)
    if options.max_minutes > 0:
        callbacks.append(WallClockCallback(options.max_minutes, state))

    def on_sigterm(signum: int, frame: Any) -> None:
        raise _Interrupted()

    main_thread = threading.current_thread() is threading.main_thread()
    old_handler = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    status = "finished"
    try:
        remaining = max(0, config.total_steps - start_step)
        if remaining:
            # off-policy logs count episodes, which end num_envs at a time: one table per round
            model.learn(remaining, callback=callbacks, reset_num_timesteps=marker is None,
                        progress_bar=options.progress_bar, tb_log_name=config.algo,
                        log_interval=config.num_envs if config.off_policy else 1)
    except (KeyboardInterrupt, _Interrupted):
        status = "interrupted"
        print("mr-train-agent: interrupted; writing a checkpoint (continue with --resume)", file=sys.stderr)
    finally:
        if old_handler is not None:
            signal.signal(signal.SIGTERM, old_handler)
    if status == "finished" and state.time_limited:
        status = "stopped at the time limit"
        print(f"mr-train-agent: stopped after --max-minutes {options.max_minutes:g} at {model.num_timesteps:,} "
              "env steps (continue with --resume)", file=sys.stderr)
    session_time = state.wall_time() - state.wall_before
    save_checkpoint(model, out / "checkpoints", state, evaluation)
    last_model, last_stats = out / "last_model.zip", out / "last_vecnormalize.pkl"
    atomic_save(model.save, last_model)
    atomic_save(env.save, last_stats)
    best_model, best_stats = out / "eval" / "best_model.zip", out / "eval" / "best_vecnormalize.pkl"
    adapter_names = env.get_attr("observation_names", [0])[0]
    action = UnitActionMapping.of_space(env.get_attr("single_action_space", [0])[0])
    if config.keep == "best" and best_model.exists() and best_stats.exists():
        shipped = f"best held-out evaluation ({state.best})"
        write_agent(best_model, best_stats, out, config, adapter_names, action)
    else:
        shipped = f"last ({model.num_timesteps:,} env steps)"
        write_agent(last_model, last_stats, out, config, adapter_names, action)
    held_out_table, held_out = "", None
    throughput = previous.get("throughput") if marker is not None else None
    if status != "interrupted":
        if options.held_out_seeds > 0:
            held_out_table, held_out = held_out_comparison(out, n_seeds=options.held_out_seeds, classical=False)
            print(held_out_table)
        if options.throughput_steps > 0 and throughput is None:  # once per run, not per resumed session
            throughput = sb3_throughput(config, options.throughput_steps)
            print(f"mr-train-agent: env steps/s seen by SB3: quarter car {throughput['mr_quarter_car']:.0f}, "
                  f"Pendulum-v1 {throughput['pendulum_v1']:.0f}", file=sys.stderr)
    sessions = list(previous.get("sessions", [])) if marker is not None else []
    sessions.append({"command": shlex.join(options.command), "started": datetime.fromtimestamp(
        state.started, timezone.utc).isoformat(timespec="seconds"), "wall_time_s": session_time,
        "start_step": start_step, "end_step": int(model.num_timesteps), "status": status})
    record = {
        "status": status, "timesteps": int(model.num_timesteps), "config": config.to_json(), "sessions": sessions,
        "wall_time_s": state.wall_time(),
        "steps_per_s": (int(model.num_timesteps) - start_step) / session_time if session_time > 0 else 0.0,
        "road_seeds": {"training": [config.training_seed(k) for k in range(state.session + 1)],
                       "evaluation": config.evaluation_seed()},
        "update_to_data": config.update_to_data,
        "versions": _versions(), "shipped": shipped, "best": state.best, "warm_start": warm_record,
        "evaluations": state.evaluations, "throughput": throughput,
        "held_out_table": held_out_table, "held_out": held_out,
    }
    if state.evaluations and state.evaluations.get("a_w"):
        record["reference_a_w"] = previous.get("reference_a_w") or reference_a_w(
            config.eval_envs, config.evaluation_seed(), config.env_kwargs)
        plot_learning_curve(out / "learning_curve.png", state.evaluations, record["reference_a_w"],
                            f"{config.algo.upper()} from scratch" if config.warm_start is None
                            else f"{config.algo.upper()} warm-started ({config.warm_start.controller})")
    _report(out, record)
    env.close()
    eval_env.close()
    print(f"mr-train-agent: {status}; {model.num_timesteps:,} env steps, {record['wall_time_s'] / 60:.1f} min; "
          f"agent in {out}", file=sys.stderr)
    return 130 if status == "interrupted" else 0
