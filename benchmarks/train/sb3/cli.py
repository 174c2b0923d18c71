"""Train a Stable-Baselines3 agent (PPO, SAC or TD3) from scratch on the batched quarter car.

    mr-train-agent [--algo ppo|sac|td3] [--total-steps N] [--seed S | --seeds S,...] [--out DIR]
                   [--num-envs N] [--env-kwargs JSON] [--observation a,b,...] [--action NAME]
                   [--twin-current A] [--actor-net ...] [--critic-net ...] [--resume]
    mr-train-agent --preset sb3_default [--update-reference]   # a shipped agent's runs
    mr-train-agent --evaluate agents/sb3_default      # held-out comparison only

The run is a :class:`benchmarks.train.sb3.config.TrainingConfig` (saved as ``config.json``): the
training env is the native vector env through ``SB3VecEnvAdapter`` (ISO 8608 classes B-D at
10-30 m/s, one road per sub-env), built with the config's env options (``--env-kwargs`` JSON,
merged with ``--observation``, ``--reward-weights``, ``--action`` and ``--duration``; any option
``MRQuarterCarVectorEnv`` takes), with the reward options (none by default: the reward is the
env's; ``--twin-current``, ``--term-normalisation``, ``--wk-shaping``, ``--reward-scale road``),
``VecMonitor`` and ``VecNormalize``. The agent acts
in [-1, 1], mapped onto the env's action box (``controllers.agents.action``). No demonstrations:
``--warm-start CONTROLLER`` (behaviour cloning, ``benchmarks.train.sb3.warm_start``) is an explicit opt-in,
refused with ``--update-reference``.

Seeds come from the seed plan (``mr_suspension_env.seeds``): run seed S owns its blocks of
training and training-evaluation road seeds. Reruns reproduce the weights (deterministic torch
kernels on ``--threads`` threads; no wall-time stop: ``--max-minutes 0``).

Output folder (``--out``, default ``runs/agent/``, untracked; ``--seeds`` puts one run per seed
in ``OUT/seed-S/`` and the seed table beside them; ``--update-reference`` with a ``--preset`` and
no other option trains the reference seeds and copies run seed 0's agent, ``TRAINING.md``, the
learning curve and the seed table into ``agents/<preset>/``):
``model.zip``, ``vecnormalize.pkl``, ``observation_names.json`` (the agent, loadable by
``controllers.SB3AgentPolicy``; by default the best held-out model, ``--keep last`` for the
final one); ``TRAINING.md`` and ``training.json`` (commands, config, versions, wall time, the
held-out curve, env steps/s beside SB3 on Pendulum-v1 with the same settings
(``--throughput-steps``), a check against passive 0 A on ISO class C); ``checkpoints/`` (the last
two, atomic, every ``--checkpoint-freq`` env steps; ``--resume`` continues from the newest with the
saved config, only ``--total-steps`` may change; Ctrl-C or SIGTERM writes one first); ``eval/``.
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the package is not importable
    print("run it as `mr-train-agent` or `python -m benchmarks.train.sb3`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from controllers import registry
from controllers.agents import AGENT_FILES
from mr_suspension_env.simulation import make_task

from benchmarks.cli import (Parser, UsageError, boolean, check_output_folder, count, explicit_dests, finite_float,
                            fraction, guarded, json_object, names, nonnegative_float, positive_float, seed_list)
from benchmarks.execution.store import RunLock
from benchmarks.reporting import REPOSITORY, RUNS, display_path, output_folder
from benchmarks.train.held_out import held_out_comparison
from benchmarks.train.run_folder import RUN_CONFIG, RUN_RECORD, check_resume, prepare, run_state
from benchmarks.train.seed_table import seed_table
from benchmarks.train.sb3.callbacks import atomic_save
from benchmarks.train.sb3.config import (ALGORITHMS, DEFAULT_HYPERPARAMETERS, DEFAULT_TOTAL_STEPS, ConfigError,
                                         TrainingConfig, WarmStartConfig)
from benchmarks.train.sb3.models import check_model
from benchmarks.train.sb3.run import RunOptions, run


def _parse_weights(text: str) -> dict[str, float] | str:
    if text.strip().lower() == "env":
        return "env"
    weights: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"reward weights are name=value pairs (or 'env'), got {part!r}")
        try:
            weights[name.strip()] = float(value)
        except ValueError as error:
            raise argparse.ArgumentTypeError(f"weight {name!r} must be a number, got {value!r}") from error
    return weights


def _layers(allow_linear: bool) -> Callable[[str], list[int]]:
    """Comma-separated positive layer sizes; with ``allow_linear``, "" or "linear" for none."""
    def parse(text: str) -> list[int]:
        if allow_linear and text.strip().lower() in ("", "linear"):
            return []
        try:
            sizes = [int(s) for s in text.split(",") if s.strip()]
        except ValueError as error:
            raise argparse.ArgumentTypeError(f"layer sizes are comma-separated integers, got {text!r}") from error
        if not sizes or min(sizes) < 1:
            raise argparse.ArgumentTypeError(f"layer sizes must be positive integers"
                                             f"{' (or linear)' if allow_linear else ''}, got {text!r}")
        return sizes
    return parse


def _renamed(text: str) -> None:
    raise argparse.ArgumentTypeError("--n-steps is two things in SB3: say --rollout-steps (PPO's rollout length "
                                     "per env) or --n-step-return (SAC/TD3's n-step returns)")


def _sde_sample_freq(text: str) -> int:
    """gSDE noise redraw interval in env steps: >= 1, or -1 (only at the start of each rollout)."""
    return -1 if text.strip() == "-1" else count(1)(text)


def _entropy(text: str) -> float | str:
    """SAC's entropy coefficient: a number >= 0, 'auto', or 'auto_<initial value > 0>'."""
    if text == "auto":
        return text
    if text.startswith("auto_"):
        positive_float(text[5:])
        return text
    return nonnegative_float(text)


def _schedule(text: str) -> float | str:
    """A learning rate: a number > 0, or 'lin_<initial>' (decays linearly to 0 over the run, as
    rl_zoo3 writes it)."""
    if text.startswith("lin_"):
        positive_float(text[4:])
        return text
    return positive_float(text)


def _gradient_steps(text: str) -> int:
    """Gradient steps per rollout: >= 1, or -1 (as many as env steps collected)."""
    return -1 if text.strip() == "-1" else count(1)(text)


__all__ = ["main", "build_parser", "config_from_args", "AGENT_FILES", "PRESETS", "REFERENCE_AGENTS"]

_SHIPPED_OBSERVATION = "deflection,deflection_rate,body_vel,body_acc,wheel_vel,current,wk_state"
_PREVIEW = ["--env-kwargs", '{"preview_time": 0.5, "preview_points": 10}']
_TD3 = ["--algo", "td3", "--total-steps", "1200000", "--reward-weights", "env", "--wk-shaping", "false",
        "--reward-scale", "road", "--action", "force", "--hyperparameters", '{"action_noise": 0.05, "gamma": 0.995}',
        "--max-minutes", "0"]
#: PPO with the trainer's defaults (exploration fixed per episode, Monte-Carlo returns), the force
#: action, the common-road twin at 0 A, 64 cars: 80 rollouts of one 10 s episode per car.
_PPO = ["--algo", "ppo", "--action", "force", "--twin-current", "0", "--num-envs", "64", "--eval-envs", "16",
        "--eval-freq", "1024000", "--checkpoint-freq", "2048000", "--max-minutes", "0"]
#: The shipped agents, each a named set of options (``--preset NAME``: the options become the
#: command's defaults; ``--update-reference`` with the preset alone rewrites ``agents/NAME/``).
PRESETS: dict[str, list[str]] = {
    "sb3_default": [*_PPO, "--total-steps", "8192000", "--observation", _SHIPPED_OBSERVATION],
    "sb3_preview": [*_PPO, "--total-steps", "12800000",
                    "--observation", _SHIPPED_OBSERVATION + ",road_preview,road_velocity_preview", *_PREVIEW],
    "td3_default": [*_TD3, "--observation", _SHIPPED_OBSERVATION],
    "td3_preview": [*_TD3, "--observation", _SHIPPED_OBSERVATION + ",road_preview", *_PREVIEW],
}
#: Where the shipped agents live (relative to the repository), rewritten only by ``--update-reference``.
REFERENCE_AGENTS = "agents"
#: The shipped agent each preset's seed table is compared with (the linear ARS agents).
RIVALS = {"sb3_default": "ars_default", "sb3_preview": "ars_preview"}
#: The seed study's run seeds for ``--update-reference`` (the shipped agent is the first one's).
REFERENCE_SEEDS = (0, 1, 2, 3, 4)
#: The files a seed study writes beside its runs' folders.
STUDY_FILES = ("seeds.md", "seeds.json")
#: Options that do not change the trained agent, allowed with ``--update-reference``.
_REFERENCE_IGNORES = ("resume", "tensorboard", "progress_bar", "verbose", "max_minutes", "throughput_steps")
#: Command-line hyperparameter flags (dest -> type); each applies to the algorithms that have it.
_HYPERPARAMETER_FLAGS: dict[str, Callable[[str], Any]] = {
    "learning_rate": _schedule, "batch_size": count(1), "buffer_size": count(1), "learning_starts": count(0),
    "gamma": fraction, "train_freq": count(1), "gradient_steps": _gradient_steps, "rollout_steps": count(1),
    "n_step_return": count(1), "n_epochs": count(1), "log_std_init": finite_float, "gae_lambda": fraction,
    "tau": fraction, "clip_range": positive_float, "action_noise": nonnegative_float,
    "sde_sample_freq": _sde_sample_freq, "freeze_log_std": boolean}
#: Flags whose SB3 hyperparameter has another name (one SB3 name, two meanings: say which).
_SB3_NAMES = {"rollout_steps": ("n_steps", ("ppo",)), "n_step_return": ("n_steps", ("sac", "td3"))}
_HELP = {
    "rollout_steps": "PPO: env steps per env in a rollout (default 2000 = one 10 s episode)",
    "n_step_return": "SAC/TD3: n-step returns (default 20)",
    "gradient_steps": "SAC/TD3: gradient steps per rollout of train_freq steps per env (-1: one per transition); "
                      "update-to-data ratio = gradient_steps / (train_freq x num_envs)",
    "batch_size": "minibatch size; PPO's update-to-data ratio is n_epochs / batch_size",
    "sde_sample_freq": "gSDE: env steps between noise draws (-1: once per rollout, i.e. per episode)",
    "freeze_log_std": "PPO, SAC with gSDE: do not learn the exploration std (it stays exp(log_std_init))",
    "log_std_init": "initial (or, frozen, fixed) log of the exploration std",
    "gae_lambda": "PPO: GAE lambda (1: Monte-Carlo returns, the critic only a baseline)"}
_WARM_FLAGS = ("demo_steps", "demo_noise", "bc_steps", "critic_warmup_steps")
#: The files a run writes into its folder (``--overwrite`` removes these only).
RUN_FILES = (*AGENT_FILES.values(), RUN_RECORD, RUN_CONFIG, "TRAINING.md", "learning_curve.png", "checkpoints", "eval",
             "last_model.zip", "last_vecnormalize.pkl")
#: Options that do not describe the trained agent (a resumed run may give them freely).
_SESSION_DESTS = (*_REFERENCE_IGNORES, "out", "preset", "update_reference", "overwrite", "total_steps", "evaluate",
                  "held_out_seeds", "keep", "seeds")


# ------------------------------------------------------------------------------------ arguments

def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="mr-train-agent", description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=ALGORITHMS, default="ppo", help="algorithm (default ppo)")
    p.add_argument("--total-steps", type=count(1), default=None,
                   help=f"env steps in all (default {DEFAULT_TOTAL_STEPS:,}; with --resume, the saved run's)")
    p.add_argument("--seed", type=count(0), default=None, help="run seed (default 0; see mr_suspension_env.seeds)")
    p.add_argument("--seeds", type=seed_list, default=None, metavar="S,...",
                   help="a seed study: one run per seed into OUT/seed-S/, then the held-out seed table "
                        "(seeds.md, seeds.json) against passive 0 A, tuned skyhook and the offline limit")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/agent/, untracked)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="the options of a shipped agent as the defaults (other flags override them)")
    p.add_argument("--update-reference", action="store_true",
                   help=f"train the preset's reference seeds {','.join(map(str, REFERENCE_SEEDS))} and copy run seed "
                        f"{REFERENCE_SEEDS[0]}'s agent and the seed table into the committed {REFERENCE_AGENTS}/PRESET/ "
                        "(with --preset and no other option)")
    p.add_argument("--num-envs", type=count(1), default=16, help="training sub-envs (default 16)")
    p.add_argument("--eval-envs", type=count(1), default=None, help="held-out evaluation sub-envs (default num-envs)")
    p.add_argument("--eval-freq", type=count(0), default=100_000, help="env steps between evaluations (0: none)")
    p.add_argument("--checkpoint-freq", type=count(1), default=200_000, help="env steps between checkpoints")
    p.add_argument("--max-minutes", type=nonnegative_float, default=28.0,
                   help="stop the session (agent written) after this wall time (default 28; 0: no limit, "
                        "needed for bit-reproducible reruns)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (with its options, or the same ones)")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--tensorboard", type=Path, default=None, metavar="DIR", help="TensorBoard log folder")
    env = p.add_argument_group("env options (passed to MRQuarterCarVectorEnv)")
    env.add_argument("--env-kwargs", type=json_object, default=None, metavar="JSON",
                     help='env options as a JSON object, e.g. \'{"action": "force", "observation": [...]}\'')
    env.add_argument("--observation", type=names, default=None, metavar="NAME,...",
                     help="observed signals (default: the env's)")
    env.add_argument("--reward-weights", type=_parse_weights, default=None, metavar="NAME=W,...|env",
                     help="reward weights (default and 'env': the env's own, the Wk comfort reward)")
    env.add_argument("--action", default=None, help="the env's action option (default: the env's, the current)")
    env.add_argument("--duration", type=positive_float, default=None, help="episode length [s] (default 10)")
    wrappers = p.add_argument_group("reward wrappers (off by default: the reward is the env's)")
    wrappers.add_argument("--reward-scale", choices=["none", "road"], default="none",
                          help="per-road reward factor (road: every road weighs the same; default none)")
    wrappers.add_argument("--twin-current", type=nonnegative_float, default=None, metavar="A",
                          help="common-road twin: pair each training car with one on the same road realisation "
                               "at this constant current (0: passive); the reward is the difference (default off)")
    wrappers.add_argument("--term-normalisation", type=boolean, default=False, metavar="BOOL",
                          help="divide each weighted cost term by its running std before summing (VecTermNormalize; "
                               "default false)")
    wrappers.add_argument("--wk-shaping", type=boolean, default=False, metavar="BOOL",
                          help="swap the env's unweighted comfort term for a streamed Wk one (VecWkComfort, "
                               "not Markov; default false)")
    hp = p.add_argument_group("hyperparameters (override the algorithm's defaults)")
    hp.add_argument("--net", type=_layers(False), default=None, help="hidden layers of actor and critic, e.g. 64,64")
    hp.add_argument("--actor-net", type=_layers(True), default=None,
                    help="the actor's hidden layers ('linear' or '': none; PPO default linear, else 64,64)")
    hp.add_argument("--critic-net", type=_layers(False), default=None, help="the critic's hidden layers (default 64,64)")
    hp.add_argument("--actor-observation", type=names, default=None, metavar="NAME,...",
                    help="PPO: the signals the actor sees (default all); the critic sees the whole observation "
                         "(a privileged critic)")
    hp.add_argument("--policy-kwargs", type=json_object, default=None, metavar="JSON",
                    help="extra SB3 policy_kwargs (e.g. '{\"activation_fn\": \"ReLU\"}'), checked by building the model")
    hp.add_argument("--n-steps", type=_renamed, default=None, help=argparse.SUPPRESS)
    for dest, kind in _HYPERPARAMETER_FLAGS.items():
        hp.add_argument(f"--{dest.replace('_', '-')}", dest=dest, type=kind, default=None, help=_HELP.get(dest),
                        **({"metavar": "BOOL"} if kind is boolean else {}))
    hp.add_argument("--ent-coef", type=_entropy, default=None,
                    help="entropy coefficient: PPO a number >= 0; SAC also 'auto' or 'auto_<init>'")
    hp.add_argument("--use-sde", type=boolean, default=None, metavar="BOOL",
                    help="generalised state-dependent exploration (SAC, PPO)")
    hp.add_argument("--hyperparameters", type=json_object, default=None, metavar="JSON",
                    help="any hyperparameters as a JSON object (the flags above take precedence)")
    warm = p.add_argument_group("warm start (opt-in behaviour cloning; never the default)")
    warm.add_argument("--warm-start", default=None, metavar="CONTROLLER",
                      help="behaviour-clone this registry controller (e.g. skyhook) before RL")
    warm.add_argument("--demo-steps", type=count(0), default=None, help="env steps of demonstrations (200,000)")
    warm.add_argument("--demo-noise", type=nonnegative_float, default=None, help="noise on demonstrated actions (0.2)")
    warm.add_argument("--bc-steps", type=count(0), default=None, help="behaviour-cloning steps (3000)")
    warm.add_argument("--critic-warmup-steps", type=count(0), default=None, help="off-policy critic-only steps (5000)")
    p.add_argument("--keep", choices=["best", "last"], default="best", help="ship the best held-out model or the last")
    p.add_argument("--threads", type=count(1), default=1, help="torch CPU threads (default 1: fastest for small nets)")
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--verbose", type=count(0), default=1, help="SB3 verbosity (default 1)")
    p.add_argument("--held-out-seeds", type=count(0), default=5,
                   help="seeds per ISO-C case in the final check against passive 0 A (0: skip)")
    p.add_argument("--throughput-steps", type=count(0), default=20_000,
                   help="env steps of the throughput check beside SB3 on Pendulum-v1, once per run (0: skip)")
    p.add_argument("--evaluate", type=Path, default=None, metavar="AGENT_DIR",
                   help="only compare the agent in AGENT_DIR with passive 0 A and the classical controllers")
    return p


def config_from_args(args: argparse.Namespace) -> TrainingConfig:
    """The TrainingConfig of parsed arguments; bad combinations raise ``ConfigError``."""
    env_kwargs = dict(args.env_kwargs or {})
    explicit = {"observation": args.observation, "action": args.action, "duration": args.duration}
    for key, value in explicit.items():
        if value is not None:
            if key in env_kwargs:
                raise ConfigError(f"--{key} and --env-kwargs both set {key!r}: give it once")
            env_kwargs[key] = value
    env_kwargs.setdefault("duration", 10.0)
    if args.reward_weights is not None and "reward_weights" in env_kwargs:
        raise ConfigError("--reward-weights and --env-kwargs both set 'reward_weights': give them once")
    if args.reward_weights not in (None, "env"):
        env_kwargs["reward_weights"] = args.reward_weights
    hyper = dict(args.hyperparameters or {})
    defaults = DEFAULT_HYPERPARAMETERS[args.algo]
    flags = {dest: getattr(args, dest) for dest in _HYPERPARAMETER_FLAGS}
    flags.update({"net_arch": args.net, "actor_net": args.actor_net, "critic_net": args.critic_net,
                  "policy_kwargs": args.policy_kwargs, "actor_observation": args.actor_observation, "use_sde": args.use_sde, "ent_coef": args.ent_coef})
    for flag, value in flags.items():
        if value is None:
            continue
        key, algos = _SB3_NAMES.get(flag, (flag, None))
        if (algos is not None and args.algo not in algos) or (key not in defaults and key != "net_arch"):
            raise ConfigError(f"--{flag.replace('_', '-')} does not apply to {args.algo}")
        if isinstance(value, str) and key == "ent_coef" and args.algo == "ppo":
            raise ConfigError(f"--ent-coef for ppo is a number >= 0, got {value!r}")
        hyper[key] = value
    warm_given = {k: getattr(args, k) for k in _WARM_FLAGS if getattr(args, k) is not None}
    if args.warm_start is None and warm_given:
        raise ConfigError(f"{', '.join('--' + k.replace('_', '-') for k in warm_given)} need --warm-start CONTROLLER")
    warm = None if args.warm_start is None else WarmStartConfig(args.warm_start, **warm_given)
    if warm is not None:
        registry.get(warm.controller)  # an unknown name raises with the known ones
    return TrainingConfig(
        algo=args.algo, seed=0 if args.seed is None else args.seed,
        total_steps=DEFAULT_TOTAL_STEPS if args.total_steps is None else args.total_steps,
        num_envs=args.num_envs, eval_envs=args.eval_envs or args.num_envs, eval_freq=args.eval_freq,
        checkpoint_freq=args.checkpoint_freq, env_kwargs=env_kwargs,
        reward_scale=None if args.reward_scale == "none" else args.reward_scale, wk_shaping=args.wk_shaping,
        twin_current=args.twin_current, term_normalisation=args.term_normalisation,
        keep=args.keep, hyperparameters=hyper, warm_start=warm)


# ------------------------------------------------------------------------------------ main

def update_reference(study: Path, reference: Path) -> int:
    """Copy run seed ``REFERENCE_SEEDS[0]``'s agent files, ``TRAINING.md`` and curve, and the
    seed table of the finished study in ``study`` into ``reference`` (the shipped agent); an
    unfinished run leaves it unchanged. Returns the exit status."""
    out = study / f"seed-{REFERENCE_SEEDS[0]}"
    status = json.loads((out / "training.json").read_text()).get("status")
    if status != "finished":
        print(f"mr-train-agent: the run is {status}; {display_path(reference)}/ is unchanged "
              "(continue with --resume --update-reference)", file=sys.stderr)
        return 1
    copies = [(out / name, name) for name in (*AGENT_FILES.values(), "TRAINING.md", "learning_curve.png")]
    copies += [(study / "seeds.md", "SEEDS.md"), (study / "seeds.json", "SEEDS.json")]
    for source, name in copies:
        atomic_save(lambda p, s=source: shutil.copyfile(s, p), reference / name)
    print(f"mr-train-agent: agent and seed table copied to {display_path(reference)}/", file=sys.stderr)
    return 0


def seed_study(folders: Mapping[int, Path], study: Path, n_seeds: int, rival: Path | None = None) -> None:
    """The held-out seed table of the finished runs in ``folders`` into ``study`` (compared with
    the ``rival`` agent's seed table, if given)."""
    table, numbers = seed_table(folders, max(1, n_seeds), rival=rival)
    atomic_save(lambda p: Path(p).write_text(table), study / "seeds.md")
    atomic_save(lambda p: Path(p).write_text(json.dumps(numbers, indent=2) + "\n"), study / "seeds.json")
    print(table)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``mr-train-agent``); returns the exit status (0 done, 130 interrupted)."""
    return guarded("mr-train-agent", lambda: _main(argv))


def check_env_options(env_kwargs: Mapping[str, Any]) -> None:
    """ValueError or TypeError naming the option unless the vector env takes ``env_kwargs``."""
    vector_only = ("parallel", "max_episode_steps")
    make_task(**{k: v for k, v in env_kwargs.items() if k not in vector_only})


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.preset is not None:  # the preset's options become the defaults; then parse again
        preset = vars(parser.parse_args(PRESETS[args.preset]))
        parser.set_defaults(**{k: v for k, v in preset.items() if v != parser.get_default(k)},
                            preset=args.preset)
        args = parser.parse_args(argv)
    elif args.update_reference:
        parser.error(f"--update-reference rewrites a shipped agent: name it with --preset {{{','.join(PRESETS)}}}")
    target = output_folder(parser, args, "agent", reference=f"{REFERENCE_AGENTS}/{args.preset}",
                           ignore=_REFERENCE_IGNORES)
    if args.evaluate is not None:
        try:
            table, _ = held_out_comparison(args.evaluate, n_seeds=max(1, args.held_out_seeds))
        except (FileNotFoundError, ValueError) as error:
            raise UsageError(f"--evaluate {args.evaluate}: {error}") from None
        print(table)
        return 0
    if args.seed is not None and args.seeds is not None:
        parser.error("give --seed or --seeds, not both")
    multi = args.seeds is not None or args.update_reference
    seeds = REFERENCE_SEEDS if args.update_reference else args.seeds or (args.seed or 0,)
    out = RUNS / "agent" / args.preset if args.update_reference else target
    try:
        check_output_folder(out)
        base = config_from_args(args)
        check_env_options(base.env_kwargs)
        check_model(base)
        configs = {seed: replace(base, seed=seed) for seed in seeds}
    except (UsageError, ConfigError, KeyError, TypeError, ValueError) as error:
        parser.error(str(error).strip("'\""))
    options = RunOptions(tensorboard=args.tensorboard, progress_bar=args.progress_bar, verbose=args.verbose,
                         max_minutes=args.max_minutes, threads=args.threads,
                         held_out_seeds=0 if multi else args.held_out_seeds,
                         throughput_steps=args.throughput_steps, command=["mr-train-agent", *argv])
    given = explicit_dests(parser, argv) - set(_SESSION_DESTS)
    folders = {seed: out / f"seed-{seed}" if multi else out for seed in seeds}
    status = 0
    with RunLock(out, "mr-train-agent run"):
        if multi:
            prepare(out, STUDY_FILES, prog="mr-train-agent seed study", resume=False,
                    overwrite=args.overwrite or args.resume)
        for seed, config in configs.items():
            folder = folders[seed]
            if multi and args.resume and run_state(folder, RUN_FILES) == "finished":
                print(f"run seed {seed}: finished already in {display_path(folder)}/, kept as it is", file=sys.stderr)
                continue
            state = prepare(folder, RUN_FILES, prog="mr-train-agent", resume=args.resume, overwrite=args.overwrite)
            if args.resume and state != "empty":
                if given:  # the command line names the run's options: they must be the run's
                    check_resume(folder, config.to_json(), ignore=("total_steps",))
                status = run(None, folder, options, resume=True, total_steps=args.total_steps,
                             fallback=lambda c=config: c)
            else:
                status = run(config, folder, options)
            if status != 0:
                return status
        if multi:
            rival = RIVALS.get(args.preset or "")
            seed_study(folders, out, args.held_out_seeds,
                       None if rival is None else REPOSITORY / REFERENCE_AGENTS / rival / "SEEDS.json")
    if args.update_reference:
        return update_reference(out, target)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
