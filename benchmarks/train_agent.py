"""Train a Stable-Baselines3 agent (SAC by default; TD3, PPO) on the batched quarter car.

    mr-train-agent [--algo sac|td3|ppo] [--total-steps N] [--seed S] [--out DIR] [--num-envs N]
                   [--resume] [--tensorboard DIR] [--reward-weights comfort=1,road_holding=1,...]
    python -m benchmarks.train_agent --evaluate agents/sac_default   # held-out comparison only

Training runs on :class:`benchmarks.sb3_vec_env.SB3VecEnvAdapter` (one native vector env,
ISO 8608 classes B-D at 10-30 m/s, one road per sub-env), wrapped in ``VecMonitor`` and
``VecNormalize`` (observations and rewards normalised; the observation statistics are saved
with the model). The agent acts in [-1, 1], mapped by the adapter to 0-3 A.

Training reward (defaults, all options): the env's cost terms with weights comfort 1,
road_holding 1, working_space 1, effort 0 (``--reward-weights``; the env's own defaults,
road_holding 10 and effort 0.1, rank a constant 1 A above 0 A, against comfort); the comfort term
Wk-weighted (``--comfort wk``; the benchmark scores a_w, and the unweighted term rewards a
skyhook gain that worsens a_w); every road weighted alike (``--reward-scale road``).

Warm start (default ``--demonstration SkyhookController``): before RL, the agent is started
from demonstrations of the classical skyhook controller (its default gains): 200,000 env steps
of its currents plus noise fill the replay buffer and fit the observation statistics, the actor
is behaviour-cloned on them, and (off-policy) the critic is trained on them with the actor held
(see :func:`warm_start`). ``--demonstration none`` learns from scratch. The held-out evaluation
runs at the first step too, so the shipped best model is never worse (on that evaluation) than
the warm start.

Seeds (all below ``TRAINING_SEED_LIMIT``; the evaluation suite's seeds are far above it):
training sub-env i starts from road seed ``seed + i`` and then draws every new episode's road
from its own generator (the k-th resumed session restarts from ``seed + k * num_envs + i``); the held-out evaluation env of the ``EvalCallback``
(same road distribution) uses ``TRAINING_SEED_LIMIT // 2 + seed + i``, re-seeded before every
evaluation so that every evaluation scores the same roads. ``seed`` must be in
[0, TRAINING_SEED_LIMIT // 4).

Output folder (``--out``, default ``runs/agent/``, untracked). ``--update-reference`` (default
options only) trains there too and, once the run has finished, copies the agent files and
``TRAINING.md`` into the shipped reference agent ``agents/sac_default/``. The folder holds:

* ``model.zip``, ``vecnormalize.pkl``, ``observation_names.json``: the agent, loadable by
  ``controllers.sb3_agent.SB3AgentPolicy(env, path=out)``; by default the best model of the
  held-out evaluations (``--keep last`` for the final one); ``last_model.zip`` and
  ``last_vecnormalize.pkl`` are the final one;
* ``TRAINING.md`` and ``training.json``: command lines, seed, configuration, versions, wall time,
  the held-out evaluation curve and a check against passive 0 A on ISO class C roads;
* ``checkpoints/``: the last two checkpoints (model, VecNormalize statistics and, off-policy,
  the replay buffer), written atomically every ``--checkpoint-freq`` env steps;
  ``--resume`` continues from the newest complete one with the run's saved configuration (only
  ``--total-steps`` may change; at most one interval is lost; Ctrl-C or SIGTERM writes a
  checkpoint first); ``eval/``: the ``EvalCallback`` log and best model.

Performance on 2 CPU cores: SAC's cost is its gradient steps (about 5 ms each for a 64 x 64
network here), so the default takes one gradient step of batch 512 per 16 env steps (one vector
step of 16 sub-envs), about 1,700 env steps/s: ``DEFAULT_TOTAL_STEPS`` take about 20 minutes,
and ``--max-minutes 28`` stops a slower run (a loaded machine) so that it still ends, agent
written, within 30 minutes. PPO runs about 10,000 (16 envs) to 45,000 (128 envs) env steps/s.
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the relative imports below need the package
    print("run it as `python -m benchmarks.train_agent` or `mr-train-agent`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import contextlib
import json
import math
import os
import shlex
import shutil
import signal
import time
import warnings
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from mr_suspension_env.evaluation import TRAINING_SEED_LIMIT

from .reporting import RUNS, display_path, output_folder

__all__ = ["main", "build_parser", "DEFAULT_CONFIG", "DEFAULT_TOTAL_STEPS", "evaluate_agent",
           "held_out_comparison", "make_train_env", "make_eval_env", "AGENT_FILES"]

#: Default number of env steps of a run (SAC, 16 envs: about 20 min on 2 cores).
DEFAULT_TOTAL_STEPS = 2_000_000
#: Reward weights used for training by default. Comfort dominates (the benchmark's target is a_w;
#: the env's default road_holding 10 and effort 0.1 make 1 A score better than 0 A, against a_w).
DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"comfort": 1.0, "road_holding": 1.0,
                                            "working_space": 1.0, "effort": 0.0}
#: Files of a trained agent in its folder.
AGENT_FILES = {"model": "model.zip", "vecnormalize": "vecnormalize.pkl",
               "observation_names": "observation_names.json"}
#: The shipped agent, rewritten only by ``--update-reference`` (relative to the repository).
REFERENCE_AGENT = "agents/sac_default"
#: Options that do not change the trained agent, allowed with ``--update-reference``.
_REFERENCE_IGNORES = ("resume", "tensorboard", "progress_bar", "verbose", "max_minutes")
#: Held-out comparison: ISO 8608 class C cases of the evaluation suite.
HELD_OUT_CASES = ("iso-C-36", "iso-C-72", "iso-C-108")

#: Hyperparameters per algorithm (overridable from the command line).
DEFAULT_CONFIG: dict[str, dict[str, Any]] = {
    "sac": {"net_arch": [64, 64], "learning_rate": 3e-4, "batch_size": 512, "buffer_size": 500_000,
            "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
            "gradient_steps": 1, "n_steps": 20, "ent_coef": "auto_0.01"},
    "td3": {"net_arch": [64, 64], "learning_rate": 1e-3, "batch_size": 512, "buffer_size": 500_000,
            "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
            "gradient_steps": 1, "n_steps": 20, "action_noise": 0.1},
    "ppo": {"net_arch": [64, 64], "learning_rate": 3e-4, "batch_size": 1024, "n_steps": 512,
            "n_epochs": 5, "gamma": 0.99, "gae_lambda": 0.95, "use_sde": True, "sde_sample_freq": 4,
            "log_std_init": -2.0},
}
OFF_POLICY = ("sac", "td3")
_SEED_MAX = TRAINING_SEED_LIMIT // 4
_EVAL_SEED_OFFSET = TRAINING_SEED_LIMIT // 2


class _Interrupted(Exception):
    """Raised by the SIGTERM handler so that a checkpoint is written before exiting."""


# ------------------------------------------------------------------------------------ arguments

def _parse_weights(text: str) -> dict[str, float]:
    weights: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"reward weights are name=value pairs, got {part!r}")
        try:
            weights[name.strip()] = float(value)
        except ValueError as error:
            raise argparse.ArgumentTypeError(f"weight {name!r} must be a number, got {value!r}") from error
    return weights


def _parse_net(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"--net is comma-separated layer sizes, got {text!r}") from error
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"--net needs positive layer sizes, got {text!r}")
    return sizes


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mr-train-agent", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=sorted(DEFAULT_CONFIG), default="sac", help="algorithm (default sac)")
    p.add_argument("--total-steps", type=int, default=None,
                   help=f"env steps in all (default {DEFAULT_TOTAL_STEPS:,}; with --resume, the saved run's)")
    p.add_argument("--seed", type=int, default=0, help=f"run seed in [0, {_SEED_MAX}) (default 0)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/agent/, untracked)")
    p.add_argument("--update-reference", action="store_true",
                   help=f"after a finished run, copy the agent into the committed {REFERENCE_AGENT}/ "
                        "(default options only)")
    p.add_argument("--num-envs", type=int, default=16, help="training sub-envs (default 16)")
    p.add_argument("--eval-envs", type=int, default=None, help="held-out evaluation sub-envs (default num-envs)")
    p.add_argument("--eval-freq", type=int, default=100_000, help="env steps between evaluations (0: none)")
    p.add_argument("--checkpoint-freq", type=int, default=200_000, help="env steps between checkpoints")
    p.add_argument("--max-minutes", type=float, default=28.0,
                   help="stop training (and write the agent) after this wall time of the session (default 28; "
                        "0: no limit), so a default run ends within 30 minutes even on a loaded machine")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--tensorboard", type=Path, default=None, metavar="DIR", help="TensorBoard log folder")
    p.add_argument("--reward-weights", type=_parse_weights, default=None, metavar="NAME=W,...",
                   help="training reward weights (default: " +
                        ",".join(f"{k}={v:g}" for k, v in DEFAULT_REWARD_WEIGHTS.items()) + ")")
    p.add_argument("--reward-scale", choices=["none", "road"], default="road",
                   help="per-road reward factor of the adapter (default road: every road weighs the same)")
    p.add_argument("--comfort", choices=["wk", "env"], default="wk",
                   help="comfort term of the training reward: Wk-weighted (default) or the env's unweighted")
    p.add_argument("--duration", type=float, default=10.0, help="episode length [s] (default 10)")
    p.add_argument("--net", type=_parse_net, default=None, help="hidden layers, e.g. 64,64")
    for name, kind in (("learning-rate", float), ("batch-size", int), ("buffer-size", int),
                       ("learning-starts", int), ("gamma", float), ("train-freq", int),
                       ("gradient-steps", int), ("n-steps", int), ("n-epochs", int)):
        p.add_argument(f"--{name}", type=kind, default=None,
                       help="override the algorithm's default" + (
                           " (PPO: rollout steps per env; SAC/TD3: n-step returns)" if name == "n-steps" else ""))
    p.add_argument("--ent-coef", default=None, help="SAC entropy coefficient: a number, 'auto' or 'auto_<init>'")
    p.add_argument("--use-sde", type=lambda t: t.lower() in ("1", "true", "yes"), default=None,
                   metavar="BOOL", help="generalised state-dependent exploration (PPO default true)")
    p.add_argument("--log-std-init", type=float, default=None, help="initial log std of the policy (PPO)")
    p.add_argument("--demonstration", default="SkyhookController", metavar="CONTROLLER",
                   help="warm start from demonstrations of this classical controller (default SkyhookController "
                        "with its default gains; 'none': learn from scratch)")
    p.add_argument("--demo-steps", type=int, default=200_000, help="env steps of demonstrations (default 200,000)")
    p.add_argument("--demo-noise", type=float, default=0.2, help="noise on demonstrated actions (default 0.2)")
    p.add_argument("--bc-steps", type=int, default=3000, help="behaviour-cloning steps (default 3000)")
    p.add_argument("--critic-warmup-steps", type=int, default=5000,
                   help="off-policy critic-only gradient steps on the demonstrations (default 5000)")
    p.add_argument("--keep", choices=["best", "last"], default="best",
                   help="ship the best held-out model (default) or the last")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: fastest for small nets)")
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity (default 1)")
    p.add_argument("--held-out-seeds", type=int, default=5,
                   help="seeds per ISO-C case in the final check against passive 0 A (0: skip)")
    p.add_argument("--evaluate", type=Path, default=None, metavar="AGENT_DIR",
                   help="only compare the agent in AGENT_DIR with passive 0 A and the classical controllers")
    return p


def _config(args: argparse.Namespace) -> dict[str, Any]:
    algo = dict(DEFAULT_CONFIG[args.algo])
    overrides = {"net_arch": args.net, "learning_rate": args.learning_rate, "batch_size": args.batch_size,
                 "buffer_size": args.buffer_size, "learning_starts": args.learning_starts,
                 "gamma": args.gamma, "train_freq": args.train_freq, "gradient_steps": args.gradient_steps,
                 "n_steps": args.n_steps, "n_epochs": args.n_epochs,
                 "use_sde": args.use_sde, "log_std_init": args.log_std_init,
                 "ent_coef": None if args.ent_coef is None else (
                     args.ent_coef if args.ent_coef.startswith("auto") else float(args.ent_coef))}
    for key, value in overrides.items():
        if value is not None:
            if key not in algo:
                raise SystemExit(f"mr-train-agent: --{key.replace('_', '-')} does not apply to {args.algo}")
            algo[key] = value
    weights = dict(DEFAULT_REWARD_WEIGHTS)
    weights.update(args.reward_weights or {})
    return {
        "algo": args.algo, "seed": args.seed, "num_envs": args.num_envs,
        "eval_envs": args.eval_envs or args.num_envs,
        "total_steps": DEFAULT_TOTAL_STEPS if args.total_steps is None else args.total_steps,
        "eval_freq": args.eval_freq, "checkpoint_freq": args.checkpoint_freq,
        "reward_weights": weights, "reward_scale": None if args.reward_scale == "none" else args.reward_scale,
        "comfort": args.comfort,
        "demonstration": None if args.demonstration.lower() == "none" else args.demonstration,
        "demo_steps": args.demo_steps, "demo_noise": args.demo_noise, "bc_steps": args.bc_steps,
        "critic_warmup_steps": args.critic_warmup_steps,
        "duration": args.duration, "keep": args.keep, "hyperparameters": algo,
    }


def _check_config(config: Mapping[str, Any]) -> None:
    if not 0 <= config["seed"] < _SEED_MAX:
        raise SystemExit(f"mr-train-agent: --seed must be in [0, {_SEED_MAX}) so that training seeds stay "
                         f"below TRAINING_SEED_LIMIT = {TRAINING_SEED_LIMIT}, got {config['seed']}")
    for key in ("num_envs", "eval_envs", "total_steps", "checkpoint_freq"):
        if config[key] < 1:
            raise SystemExit(f"mr-train-agent: {key} must be >= 1, got {config[key]}")
    if max(config["num_envs"], config["eval_envs"]) > 10_000:
        raise SystemExit("mr-train-agent: at most 10,000 sub-envs")
    if config["eval_freq"] < 0:
        raise SystemExit("mr-train-agent: --eval-freq must be >= 0")


# -------------------------------------------------------------------------------------- envs

def _env_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    return {"reward_weights": dict(config["reward_weights"]), "duration": float(config["duration"])}


def make_train_env(config: Mapping[str, Any]) -> Any:
    """VecMonitor(SB3VecEnvAdapter) of the training roads (VecNormalize is added by the caller)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from .sb3_vec_env import SB3VecEnvAdapter

    return VecMonitor(SB3VecEnvAdapter(config["num_envs"], reward_scale=config["reward_scale"],
                                       comfort=config.get("comfort", "env"), **_env_kwargs(config)))


def make_eval_env(config: Mapping[str, Any]) -> Any:
    """VecNormalize(VecMonitor(adapter), training=False, norm_reward=False) of held-out training-
    distribution roads; its statistics are synced from the training env before each evaluation."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from .sb3_vec_env import SB3VecEnvAdapter

    venv = VecMonitor(SB3VecEnvAdapter(config["eval_envs"], reward_scale=config["reward_scale"],
                                       comfort=config.get("comfort", "env"), **_env_kwargs(config)))
    return VecNormalize(venv, training=False, norm_obs=True, norm_reward=False,
                        gamma=config["hyperparameters"]["gamma"])


def _eval_seed(config: Mapping[str, Any]) -> int:
    return _EVAL_SEED_OFFSET + int(config["seed"])


def _session_seed(config: Mapping[str, Any], session: int) -> int:
    seed = int(config["seed"]) + session * int(config["num_envs"])
    if seed + config["num_envs"] > _EVAL_SEED_OFFSET:
        raise SystemExit("mr-train-agent: too many resumed sessions for the seed range")
    return seed


# -------------------------------------------------------------------------------- callbacks

def _callbacks(config: Mapping[str, Any], out: Path, eval_env: Any, state: dict[str, Any]) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    class HeldOutEval(EvalCallback):
        """EvalCallback every ``every`` env steps (counted in env steps, so a resumed run keeps
        the cadence) on the same held-out roads each time; saves the VecNormalize statistics
        that belong to a new best model."""

        def __init__(self, every: int, seed: int, **kwargs: Any) -> None:
            super().__init__(eval_freq=1, **kwargs)
            self.every, self.seed, self.done_index = every, seed, -1

        def _init_callback(self) -> None:
            super()._init_callback()
            # a new run is evaluated at its first step too (the warm start is a candidate)
            self.done_index = self.num_timesteps // self.every if self.num_timesteps else -1

        def _on_step(self) -> bool:
            index = self.num_timesteps // self.every
            if index <= self.done_index:
                return True
            self.done_index = index
            self.eval_env.seed(self.seed)
            best = self.best_mean_reward
            keep_going = super()._on_step()
            if self.best_mean_reward > best and self.best_model_save_path is not None:
                vecnormalize = self.model.get_vec_normalize_env()
                if vecnormalize is not None:
                    _atomic_save(lambda p: vecnormalize.save(p),
                                 Path(self.best_model_save_path) / "best_vecnormalize.pkl")
                state["best"] = {"timesteps": int(self.num_timesteps), "mean_reward": float(self.best_mean_reward)}
            return keep_going

    class AtomicCheckpoint(CheckpointCallback):
        """CheckpointCallback every ``every`` env steps, written atomically (a crash never leaves
        a half-written checkpoint: ``<name>.json`` is written last and marks it complete), keeping
        the last two."""

        def __init__(self, every: int, **kwargs: Any) -> None:
            super().__init__(save_freq=1, **kwargs)
            self.every, self.done_index = every, -1

        def _init_callback(self) -> None:
            super()._init_callback()
            self.done_index = self.num_timesteps // self.every

        def _on_step(self) -> bool:
            index = self.num_timesteps // self.every
            if index > self.done_index:
                self.done_index = index
                save_checkpoint(self.model, Path(self.save_path), state)
            return True

    class WallClock(BaseCallback):
        """Stops training when the session has run ``minutes``."""

        def __init__(self, minutes: float) -> None:
            super().__init__()
            self.deadline = state["t0"] + 60.0 * minutes

        def _on_step(self) -> bool:
            if time.time() < self.deadline:
                return True
            state["time_limited"] = True
            return False

    callbacks: list[Any] = [AtomicCheckpoint(config["checkpoint_freq"], save_path=str(out / "checkpoints"),
                                             name_prefix="ckpt", save_replay_buffer=True,
                                             save_vecnormalize=True)]
    if config["eval_freq"] > 0:
        evaluation = HeldOutEval(
            config["eval_freq"], _eval_seed(config), eval_env=eval_env,
            n_eval_episodes=config["eval_envs"], best_model_save_path=str(out / "eval"),
            log_path=str(out / "eval"), deterministic=True, verbose=1 if state["verbose"] else 0)
        if state.get("best"):
            evaluation.best_mean_reward = state["best"]["mean_reward"]
        history = state.get("evaluations")
        if history:
            evaluation.evaluations_timesteps = list(history["timesteps"])
            evaluation.evaluations_results = [list(r) for r in history["results"]]
            evaluation.evaluations_length = [list(r) for r in history["ep_lengths"]]
        callbacks.append(evaluation)
        state["eval_callback"] = evaluation
    if state["max_minutes"] > 0:
        callbacks.append(WallClock(state["max_minutes"]))
    return callbacks


def _atomic_save(save: Any, path: Path) -> None:
    """Call ``save(tmp)`` into a hidden temporary file beside ``path``, then rename it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        save(str(tmp))
        produced = tmp if tmp.exists() else Path(str(tmp) + ".zip")
        os.replace(produced, path)
    finally:
        for leftover in (tmp, Path(str(tmp) + ".zip")):
            leftover.unlink(missing_ok=True)


def save_checkpoint(model: Any, folder: Path, state: Mapping[str, Any]) -> Path:
    """Write checkpoint ``ckpt_<steps>`` (model zip, VecNormalize pickle, replay buffer for
    off-policy algorithms, then the marker JSON) and delete all but the last two."""
    steps = int(model.num_timesteps)
    stem = folder / f"ckpt_{steps}"
    _atomic_save(model.save, stem.with_suffix(".zip"))
    vecnormalize = model.get_vec_normalize_env()
    if vecnormalize is not None:
        _atomic_save(vecnormalize.save, folder / f"ckpt_{steps}_vecnormalize.pkl")
    if getattr(model, "replay_buffer", None) is not None:
        _atomic_save(model.save_replay_buffer, folder / f"ckpt_{steps}_replay_buffer.pkl")
    evaluation = state.get("eval_callback")
    marker = {"timesteps": steps, "session": state["session"], "best": state.get("best"),
              "wall_time_s": state["wall_before"] + (time.time() - state["t0"]),
              "evaluations": None if evaluation is None or not evaluation.evaluations_timesteps else {
                  "timesteps": [int(t) for t in evaluation.evaluations_timesteps],
                  "results": [[float(x) for x in r] for r in evaluation.evaluations_results],
                  "ep_lengths": [[int(x) for x in r] for r in evaluation.evaluations_length]}}
    _atomic_save(lambda p: Path(p).write_text(json.dumps(marker) + "\n"), stem.with_suffix(".json"))
    for old in _checkpoints(folder)[:-2]:
        for suffix in (".zip", "_vecnormalize.pkl", "_replay_buffer.pkl", ".json"):
            Path(f"{old}{suffix}").unlink(missing_ok=True)
    return stem


def _checkpoints(folder: Path) -> list[Path]:
    """Stems of the complete checkpoints (those with a marker), oldest first."""
    if not folder.is_dir():
        return []
    stems = []
    for marker in folder.glob("ckpt_*.json"):
        try:
            steps = int(marker.stem.split("_")[1])
        except (IndexError, ValueError):
            continue
        stems.append((steps, folder / marker.stem))
    return [stem for _, stem in sorted(stems)]


# ------------------------------------------------------------------------------------ model

def _algorithm(name: str) -> Any:
    from stable_baselines3 import PPO, SAC, TD3

    return {"sac": SAC, "td3": TD3, "ppo": PPO}[name]


def _new_model(config: Mapping[str, Any], env: Any, tensorboard: Path | None, verbose: int) -> Any:
    hp = dict(config["hyperparameters"])
    net = hp.pop("net_arch")
    common = {"policy": "MlpPolicy", "env": env, "seed": _session_seed(config, 0), "device": "cpu",
              "verbose": verbose, "tensorboard_log": None if tensorboard is None else str(tensorboard)}
    policy_kwargs: dict[str, Any] = {"net_arch": {"pi": net, "vf": net} if config["algo"] == "ppo" else net}
    if "log_std_init" in hp:
        policy_kwargs["log_std_init"] = hp.pop("log_std_init")
    if config["algo"] == "ppo":
        return _algorithm("ppo")(policy_kwargs=policy_kwargs, **common, **hp)
    if config["algo"] == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        sigma = hp.pop("action_noise")
        hp["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, sigma))
    return _algorithm(config["algo"])(policy_kwargs=policy_kwargs, **common, **hp)


def _versions() -> dict[str, Any]:
    import platform
    from importlib import metadata

    versions: dict[str, Any] = {"python": sys.version.split()[0], "platform": platform.platform()}
    for package in ("mr-suspension-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    import mr_suspension_env

    versions["mr_suspension_env (imported)"] = mr_suspension_env.__version__
    return versions


# ------------------------------------------------------------------------------- evaluation

class _Constant:
    """A constant current [A] with the policy API (the passive reference)."""

    def __init__(self, current: float) -> None:
        self.current = float(current)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        n = 1 if obs.ndim == 1 else obs.shape[0]
        action = np.full((n, 1), self.current, dtype=np.float32)
        return (action[0] if obs.ndim == 1 else action), state


CLASSICAL_CONTROLLERS = ("SkyhookController", "GroundhookController", "HybridController", "ADDController",
                         "SHADDController", "SensitivityController", "ClippedLQRController")
_CONTROLLER_MODULES = {"SkyhookController": "skyhook", "GroundhookController": "groundhook",
                       "HybridController": "hybrid", "ADDController": "add", "SHADDController": "sh_add",
                       "SensitivityController": "sensitivity", "ClippedLQRController": "lqr"}


def _classical() -> dict[str, Any]:
    """The classical controllers the ``controllers`` package provides (from its namespace, else
    from its modules), by name."""
    import importlib

    found: dict[str, Any] = {}
    try:
        package = importlib.import_module("controllers")
    except ImportError:
        return found
    for name in CLASSICAL_CONTROLLERS:
        cls = getattr(package, name, None)
        if cls is None:
            with contextlib.suppress(ImportError, AttributeError):
                cls = getattr(importlib.import_module(f"controllers.{_CONTROLLER_MODULES[name]}"), name)
        if cls is not None:
            found[name] = cls
    return found


def evaluate_agent(agent_dir: Path, policies: Mapping[str, Any], n_seeds: int = 5,
                   cases: Sequence[str] = HELD_OUT_CASES,
                   observation: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """a_w (``body_acc_wk_rms``) and DLC of the agent in ``agent_dir`` and of ``policies``
    (name -> factory ``make(env)``) on the suite's evaluation seeds of ``cases``: per case and
    over all, means over seeds. Every policy drives the same env, observing ``observation`` (by
    default the env's default signals plus ``tire_deflection``, which the clipped LQR needs; each
    policy reads its own signals by name). A policy whose factory raises ValueError is reported
    with its error."""
    from controllers.sb3_agent import SB3AgentPolicy
    from mr_suspension_env.evaluation import ROAD_CASES, evaluate_policy_on_suite
    from mr_suspension_env.simulation import DEFAULT_OBSERVATION

    if observation is None:
        observation = (*DEFAULT_OBSERVATION, "tire_deflection")

    chosen = [ROAD_CASES[name] for name in cases]
    factories = dict(policies)
    factories["SB3 agent"] = lambda env: SB3AgentPolicy(env, path=agent_dir)
    results: dict[str, dict[str, Any]] = {}
    for name, make in factories.items():
        try:
            result = evaluate_policy_on_suite(make, name=name, cases=chosen, n_seeds=n_seeds,
                                              env_kwargs={"observation": tuple(observation)})
        except ValueError as error:
            results[name] = {"error": str(error).split(".")[0]}
            continue
        aw, dlc = result.metrics["body_acc_wk_rms"], result.metrics["dlc"]
        results[name] = {"a_w": aw.mean(axis=1).tolist(), "dlc": dlc.mean(axis=1).tolist(),
                         "a_w_mean": float(aw.mean()), "dlc_mean": float(dlc.mean()),
                         "current_mean": float(result.metrics["current_mean"].mean()),
                         "acc_rms_mean": float(result.metrics["body_acc_rms"].mean())}
    return results


def held_out_comparison(agent_dir: Path, n_seeds: int = 10, classical: bool = True) -> tuple[str, dict[str, Any]]:
    """Markdown table (and the numbers) of the agent against passive 0 A and, if ``classical``,
    every classical controller found, with default gains, on ISO class C at 36/72/108 km/h."""
    policies: dict[str, Any] = {"passive 0 A": lambda env: _Constant(0.0)}
    if classical:
        for name, cls in _classical().items():
            policies[name] = cls
    results = evaluate_agent(agent_dir, policies, n_seeds=n_seeds)
    header = ["policy", *(f"a_w {c}" for c in HELD_OUT_CASES), "a_w mean", *(f"DLC {c}" for c in HELD_OUT_CASES),
              "DLC mean"]
    rows = []
    for name, r in results.items():
        if "error" in r:
            rows.append([name, f"not run: {r['error']}", *[""] * (len(header) - 2)])
            continue
        rows.append([name, *(f"{v:.4f}" for v in r["a_w"]), f"**{r['a_w_mean']:.4f}**",
                     *(f"{v:.4f}" for v in r["dlc"]), f"**{r['dlc_mean']:.4f}**"])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    note = (f"\nMeans over {n_seeds} evaluation seeds per case (seeds from EVALUATION_SEED_BASE, never "
            "used in training); a_w = ISO 2631-1 Wk-weighted RMS body acceleration [m/s^2], "
            "DLC = sigma(dynamic tire load) / static load. Controllers with their default gains; every "
            "policy reads its signals by name from the same observation (the default signals plus "
            "tire_deflection, for the clipped LQR).\n")
    return "\n".join(lines) + "\n" + note, results


# ------------------------------------------------------------------------------- warm start

def _adapter_of(env: Any) -> Any:
    from .sb3_vec_env import SB3VecEnvAdapter

    inner = env
    while not isinstance(inner, SB3VecEnvAdapter):
        inner = inner.venv
    return inner


def warm_start(model: Any, env: Any, config: Mapping[str, Any]) -> dict[str, Any]:
    """Start the agent from demonstrations of a classical controller (``config["demonstration"]``,
    e.g. ``"SkyhookController"`` with its default gains), then hand over to RL:

    1. drive ``demo_steps`` env steps with the controller's currents plus Gaussian noise
       (``demo_noise``, in action units) on the training env; this fits the VecNormalize
       statistics and, off-policy, fills the replay buffer with these transitions;
    2. behaviour cloning: ``bc_steps`` Adam steps (batch 1024) regressing the policy's
       deterministic action on the controller's action (PPO also fits its value function to the
       demonstrations' discounted normalised returns);
    3. off-policy: ``critic_warmup_steps`` gradient steps on the demonstrations during which the
       actor is held at its cloned weights (it is restored afterwards), so that the first actor
       updates of RL follow a trained critic.

    Everything RL learns afterwards is measured against this start (TRAINING.md reports it)."""
    import torch as th
    from stable_baselines3.common.logger import configure

    from .sb3_vec_env import current_to_action

    started = time.time()
    name = config["demonstration"]
    controllers = _classical()
    if name not in controllers:
        raise SystemExit(f"mr-train-agent: demonstration controller {name!r} not found in the controllers "
                         f"package (found {sorted(controllers)}); use --demonstration none")
    adapter = _adapter_of(env)
    demo = controllers[name](adapter.venv)
    max_current, n = adapter.max_current, env.num_envs
    rng = np.random.default_rng(int(config["seed"]))
    off_policy = config["algo"] in OFF_POLICY
    steps = max(1, math.ceil(config["demo_steps"] / n))
    obs = env.reset()
    raw = env.get_original_obs()
    if off_policy:
        model._last_obs, model._last_original_obs = obs, raw
    raws, targets, rewards, dones_seen = [], [], [], []
    starts = np.ones(n, dtype=np.bool_)
    for _ in range(steps):
        currents, _ = demo.predict(raw, episode_start=starts)
        target = current_to_action(currents, max_current).reshape(n, 1)
        action = np.clip(target + config["demo_noise"] * rng.standard_normal(target.shape), -1.0, 1.0)
        action = action.astype(np.float32)
        new_obs, reward, dones, infos = env.step(action)
        raws.append(raw)
        targets.append(target)
        rewards.append(env.get_original_reward())
        dones_seen.append(dones)
        if off_policy:
            model._store_transition(model.replay_buffer, action, new_obs, reward, dones, infos)
        raw = env.get_original_obs()
        starts = dones
    x = env.normalize_obs(np.concatenate(raws)).astype(np.float32)
    y = np.concatenate(targets).astype(np.float32)
    returns = None
    if not off_policy:  # discounted normalised returns (the last 5 / (1 - gamma) steps are cut)
        gamma = float(config["hyperparameters"]["gamma"])
        r = env.normalize_reward(np.array(rewards))
        d = np.array(dones_seen)
        g = np.zeros_like(r)
        running = np.zeros(n)
        for t in range(len(r) - 1, -1, -1):
            running = r[t] + gamma * running * (1.0 - d[t])
            g[t] = running
        keep = max(1, len(r) - int(5 / (1.0 - gamma)))
        returns = g[:keep].reshape(-1).astype(np.float32)
    policy = model.policy
    policy.set_training_mode(True)
    parameters = list(model.actor.parameters()) if off_policy else list(policy.parameters())
    optimizer = th.optim.Adam(parameters, lr=1e-3)
    bc_loss = float("nan")
    for _ in range(int(config["bc_steps"])):
        rows = rng.integers(0, len(x), 1024)
        obs_t = th.as_tensor(x[rows], device=policy.device)
        target_t = th.as_tensor(y[rows], device=policy.device)
        if config["algo"] == "sac":
            mean, log_std, _ = model.actor.get_action_dist_params(obs_t)
            loss = th.nn.functional.mse_loss(th.tanh(mean), target_t)
            bc = loss
            loss = loss + 0.1 * ((log_std + 1.0) ** 2).mean()   # exploration std about 0.37
        elif config["algo"] == "td3":
            loss = bc = th.nn.functional.mse_loss(model.actor(obs_t), target_t)
        else:
            distribution = policy.get_distribution(obs_t)
            bc = th.nn.functional.mse_loss(distribution.distribution.mean, target_t)
            loss = bc
            value_rows = rows[rows < len(returns)]
            if value_rows.size:
                values = policy.predict_values(th.as_tensor(x[value_rows], device=policy.device)).flatten()
                loss = loss + 0.5 * th.nn.functional.mse_loss(values, th.as_tensor(returns[value_rows]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        bc_loss = float(bc.detach())
    warmup = int(config.get("critic_warmup_steps", 0)) if off_policy else 0
    if warmup:
        import copy

        actor = copy.deepcopy(model.actor.state_dict())
        ent = None if getattr(model, "log_ent_coef", None) is None else model.log_ent_coef.detach().clone()
        model.set_logger(configure(None, []))
        model.train(gradient_steps=warmup, batch_size=model.batch_size)
        model._custom_logger = False
        model.actor.load_state_dict(actor)
        if getattr(model, "actor_target", None) is not None:
            model.actor_target.load_state_dict(actor)
        if ent is not None:
            with th.no_grad():
                model.log_ent_coef.copy_(ent)
    if off_policy:
        model.learning_starts = 0
    return {"controller": name, "env_steps": steps * n, "bc_steps": int(config["bc_steps"]),
            "bc_mse": bc_loss, "critic_warmup_steps": warmup, "wall_time_s": time.time() - started}


# ------------------------------------------------------------------------------------ main

def _write_agent(model_path: Path, vecnormalize_path: Path, out: Path, config: Mapping[str, Any],
                 observation_names: Sequence[str], max_current: float) -> None:
    for source, name in ((model_path, AGENT_FILES["model"]), (vecnormalize_path, AGENT_FILES["vecnormalize"])):
        target = out / name
        if source.resolve() != target.resolve():
            _atomic_save(lambda p, s=source: shutil.copyfile(s, p), target)
    meta = {"observation_names": list(observation_names), "algo": config["algo"],
            "action": {"space": [-1.0, 1.0], "current_A": [0.0, max_current],
                       "mapping": "I = (a + 1) / 2 * max_current"},
            "reward_weights": dict(config["reward_weights"]), "reward_scale": config["reward_scale"],
            "comfort": config.get("comfort", "env"), "seed": config["seed"]}
    _atomic_save(lambda p: Path(p).write_text(json.dumps(meta, indent=2) + "\n"),
                 out / AGENT_FILES["observation_names"])


def _training_report(out: Path, record: Mapping[str, Any]) -> None:
    lines = [f"# Training run: {record['config']['algo'].upper()}", "",
             f"Status: **{record['status']}** at {record['timesteps']:,} of "
             f"{record['config']['total_steps']:,} env steps; wall time {record['wall_time_s'] / 60:.1f} min "
             f"({record['steps_per_s']:.0f} env steps/s in the last session).", "",
             "## Command lines (one per session)", ""]
    for session in record["sessions"]:
        lines.append(f"    {session['command']}    # {session['started']}, {session['wall_time_s'] / 60:.1f} min, "
                     f"steps {session['start_step']:,} -> {session['end_step']:,}")
    warm = record.get("warm_start")
    if warm:
        lines += ["", f"Warm start: {warm['env_steps']:,} env steps of {warm['controller']} demonstrations "
                      f"(not counted in the env steps above), {warm['bc_steps']:,} behaviour-cloning steps "
                      f"(final MSE {warm['bc_mse']:.4f}), {warm['critic_warmup_steps']:,} critic warm-up steps, "
                      f"{warm['wall_time_s']:.0f} s; RL updates then start at the first step (learning_starts 0)."]
    lines += ["", f"Seed: {record['config']['seed']}. Shipped model: {record['shipped']}.", "",
              "## Configuration", "", "```json", json.dumps(record["config"], indent=2), "```", "",
              "## Versions", "", "```json", json.dumps(record["versions"], indent=2), "```", ""]
    evaluations = record.get("evaluations")
    if evaluations:
        lines += ["## Held-out evaluations (training distribution, seeds disjoint from training)", "",
                  "| env steps | mean episode reward |", "|---|---|"]
        lines += [f"| {t:,} | {np.mean(r):.1f} |" for t, r in zip(evaluations["timesteps"], evaluations["results"])]
        lines.append("")
    if record.get("held_out_table"):
        lines += ["## Check on held-out ISO class C roads (evaluation seeds)", "", record["held_out_table"]]
    _atomic_save(lambda p: Path(p).write_text("\n".join(lines) + "\n"), out / "TRAINING.md")
    _atomic_save(lambda p: Path(p).write_text(json.dumps(record, indent=2, default=str) + "\n"),
                 out / "training.json")


def _run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, args.threads))
    record_path = out / "training.json"
    checkpoints = _checkpoints(out / "checkpoints")
    previous: dict[str, Any] = {}
    if args.resume and record_path.exists():
        previous = json.loads(record_path.read_text())
    if args.resume and checkpoints:
        marker = json.loads(checkpoints[-1].with_suffix(".json").read_text())
        config_path = out / "config.json"
        config = json.loads(config_path.read_text())
        if args.total_steps is not None:
            config["total_steps"] = args.total_steps
    else:
        if args.resume:
            print(f"mr-train-agent: no checkpoint in {out / 'checkpoints'}; starting a new run", file=sys.stderr)
        marker = None
        config = _config(args)
    _check_config(config)
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    session = 0 if marker is None else int(marker["session"]) + 1
    state: dict[str, Any] = {"session": session, "verbose": args.verbose, "t0": time.time(),
                             "max_minutes": args.max_minutes,
                             "wall_before": 0.0 if marker is None else float(marker["wall_time_s"]),
                             "best": None if marker is None else marker.get("best"),
                             "evaluations": None if marker is None else marker.get("evaluations")}
    algorithm = _algorithm(config["algo"])
    if marker is None:
        env = VecNormalize(make_train_env(config), norm_obs=True, norm_reward=True,
                           gamma=config["hyperparameters"]["gamma"])
        model = _new_model(config, env, args.tensorboard, args.verbose)
        start_step = 0
        if config.get("demonstration"):
            state["warm_start"] = warm_start(model, env, config)
            print(f"mr-train-agent: warm start {state['warm_start']}", file=sys.stderr)
    else:
        stem = checkpoints[-1]
        env = VecNormalize.load(f"{stem}_vecnormalize.pkl", make_train_env(config))
        env.training = True
        with warnings.catch_warnings():  # spurious for n-step models: their buffer kwargs are saved
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored")
            model = algorithm.load(f"{stem}.zip", env=env, device="cpu", verbose=args.verbose,
                                   tensorboard_log=None if args.tensorboard is None else str(args.tensorboard))
        if config["algo"] in OFF_POLICY:
            model.load_replay_buffer(f"{stem}_replay_buffer.pkl")
        model._last_obs = None            # the episodes in progress are lost: start new ones
        model.set_random_seed(_session_seed(config, session))
        start_step = int(model.num_timesteps)
        print(f"mr-train-agent: resumed from {stem.name} at {start_step:,} env steps", file=sys.stderr)
    eval_env = make_eval_env(config)
    observation_names = env.get_attr("observation_names", [0])[0]
    max_current = float(env.get_attr("damper", [0])[0].max_current)
    callbacks = _callbacks(config, out, eval_env, state)

    def on_sigterm(signum: int, frame: Any) -> None:
        raise _Interrupted()

    old_handler = signal.signal(signal.SIGTERM, on_sigterm) if _main_thread() else None
    status = "finished"
    remaining = max(0, config["total_steps"] - start_step)
    try:
        if remaining:
            # off-policy logs count episodes, which end num_envs at a time: one table per round
            log_interval = config["num_envs"] if config["algo"] in OFF_POLICY else 1
            model.learn(remaining, callback=callbacks, reset_num_timesteps=marker is None,
                        progress_bar=args.progress_bar, tb_log_name=config["algo"], log_interval=log_interval)
    except (KeyboardInterrupt, _Interrupted):
        status = "interrupted"
        print("mr-train-agent: interrupted; writing a checkpoint (continue with --resume)", file=sys.stderr)
        save_checkpoint(model, out / "checkpoints", state)
    finally:
        if old_handler is not None:
            signal.signal(signal.SIGTERM, old_handler)
    if status == "finished" and state.get("time_limited"):
        status = "stopped at the time limit"
        print(f"mr-train-agent: stopped after --max-minutes {args.max_minutes:g} at {model.num_timesteps:,} "
              "env steps (continue with --resume)", file=sys.stderr)
    session_time = time.time() - state["t0"]
    steps_done = int(model.num_timesteps) - start_step
    if status != "interrupted":
        save_checkpoint(model, out / "checkpoints", state)
    last_model, last_stats = out / "last_model.zip", out / "last_vecnormalize.pkl"
    _atomic_save(model.save, last_model)
    _atomic_save(env.save, last_stats)
    best_model, best_stats = out / "eval" / "best_model.zip", out / "eval" / "best_vecnormalize.pkl"
    if config["keep"] == "best" and best_model.exists() and best_stats.exists():
        shipped = f"best held-out evaluation ({state['best']})"
        _write_agent(best_model, best_stats, out, config, observation_names, max_current)
    else:
        shipped = f"last ({model.num_timesteps:,} env steps)"
        _write_agent(last_model, last_stats, out, config, observation_names, max_current)
    held_out_table, held_out = "", None
    if status != "interrupted" and args.held_out_seeds > 0:
        held_out_table, held_out = held_out_comparison(out, n_seeds=args.held_out_seeds, classical=False)
        print(held_out_table)
    evaluation = state.get("eval_callback")
    command = shlex.join(["mr-train-agent", *argv])
    sessions = list(previous.get("sessions", [])) if marker is not None else []
    sessions.append({"command": command, "started": datetime.fromtimestamp(state["t0"], timezone.utc).isoformat(
        timespec="seconds"), "wall_time_s": session_time, "start_step": start_step,
        "end_step": int(model.num_timesteps), "status": status})
    record = {
        "status": status, "timesteps": int(model.num_timesteps), "config": config, "sessions": sessions,
        "wall_time_s": state["wall_before"] + session_time,
        "steps_per_s": steps_done / session_time if session_time > 0 else 0.0,
        "versions": _versions(), "shipped": shipped, "best": state.get("best"),
        "warm_start": state.get("warm_start", previous.get("warm_start")),
        "evaluations": None if evaluation is None else {
            "timesteps": [int(t) for t in evaluation.evaluations_timesteps],
            "results": [[float(x) for x in r] for r in evaluation.evaluations_results]},
        "held_out_table": held_out_table, "held_out": held_out,
    }
    _training_report(out, record)
    env.close()
    eval_env.close()
    print(f"mr-train-agent: {status}; {model.num_timesteps:,} env steps, "
          f"{record['wall_time_s'] / 60:.1f} min; agent in {out}", file=sys.stderr)
    return 130 if status == "interrupted" else 0


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def update_reference(out: Path, reference: Path) -> int:
    """Copy the agent files and ``TRAINING.md`` of the finished run in ``out`` into ``reference``
    (the shipped agent); an unfinished run leaves it unchanged. Returns the exit status."""
    status = json.loads((out / "training.json").read_text()).get("status")
    if status != "finished":
        print(f"mr-train-agent: the run is {status}; {display_path(reference)}/ is unchanged "
              "(continue with --resume --update-reference)", file=sys.stderr)
        return 1
    for name in (*AGENT_FILES.values(), "TRAINING.md"):
        _atomic_save(lambda p, s=out / name: shutil.copyfile(s, p), reference / name)
    print(f"mr-train-agent: agent copied to {display_path(reference)}/", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``mr-train-agent``); returns the exit status (0 done, 130 interrupted)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    target = output_folder(parser, args, "agent", reference=REFERENCE_AGENT, ignore=_REFERENCE_IGNORES)
    args.out = RUNS / "agent" if args.update_reference else target
    if args.evaluate is not None:
        table, _ = held_out_comparison(args.evaluate, n_seeds=max(1, args.held_out_seeds))
        print(table)
        return 0
    status = _run(args, argv)
    if status == 0 and args.update_reference:
        return update_reference(args.out, target)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
