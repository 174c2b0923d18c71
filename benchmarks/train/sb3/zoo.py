"""rl_zoo3 hyperparameter files of the shipped SB3 agents, written from their presets.

Each shipped SB3 agent's folder holds ``rl_zoo3.yml``: the preset's algorithm settings in the
format rl_zoo3 reads (the env's entry keyed by its id), so that

    python -m rl_zoo3.train --algo ppo --env MRQuarterCar-v0 --gym-packages mr_suspension_env \
        --conf-file agents/sb3_default/rl_zoo3.yml --seed 0 --eval-freq 1024000 -f runs/zoo

trains the same algorithm with the same hyperparameters, env options and normalisation through
rl_zoo3's own env construction (Gymnasium single envs in SB3's ``DummyVecEnv``). The trainer's
reward and road options come as the Gymnasium wrappers of :mod:`mr_suspension_env.wrappers`
(``env_wrapper``): the common-road twin, the training roads (drawn per episode instead of spread
over the sub-envs by the seed plan) and Gymnasium's ``RescaleAction`` to the [-1, 1] box the
trainer's agents act in.

    python -m benchmarks.train.sb3.zoo            # check the committed files against the presets
    python -m benchmarks.train.sb3.zoo --update-reference   # rewrite them
    python -m benchmarks.train.sb3.zoo --import-run runs/zoo/ppo/MRQuarterCar-v0_1 [--out DIR]
        # an agent folder from rl_zoo3's run and its held-out seed table beside the shipped agent
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from benchmarks.cli import Parser, UsageError, count, guarded
from benchmarks.reporting import REPOSITORY, RUNS, display_path, write_atomic, write_json
from benchmarks.train.sb3.cli import PRESETS, build_parser, config_from_args
from benchmarks.train.sb3.config import TrainingConfig

__all__ = ["ZOO_FILE", "ZOO_PRESETS", "zoo_hyperparameters", "zoo_yaml", "read_zoo_config", "import_run", "main"]

#: The file name in a shipped agent's folder.
ZOO_FILE = "rl_zoo3.yml"
#: The presets that ship an rl_zoo3 file (the PPO agents).
ZOO_PRESETS = ("sb3_default", "sb3_preview")
#: The env id rl_zoo3 keys the entry by.
ENV_ID = "MRQuarterCar-v0"
#: SB3 constructor hyperparameters passed through as they are.
#: The held-out table of an imported run, written beside its agent files.
HELD_OUT_FILES = ("held_out.md", "held_out.json")
_PASSED = ("learning_rate", "batch_size", "n_steps", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef",
           "use_sde", "sde_sample_freq")


def preset_config(name: str) -> TrainingConfig:
    """The TrainingConfig of a shipped preset (its command line, nothing else)."""
    return config_from_args(build_parser().parse_args(PRESETS[name]))


def zoo_hyperparameters(config: TrainingConfig) -> dict[str, Any]:
    """rl_zoo3's hyperparameter entry for ``config`` (a PPO config; ``policy_kwargs`` as the
    python expression rl_zoo3 evaluates, ``env_kwargs`` as a mapping it passes to ``gym.make``)."""
    if config.algo != "ppo":
        raise ValueError(f"rl_zoo3 files are written for the PPO presets, got {config.algo}")
    unexpressed = {"reward_scale": config.reward_scale, "wk_shaping": config.wk_shaping or None,
                   "term_normalisation": config.term_normalisation or None, "warm_start": config.warm_start,
                   "actor_observation": (config.hyperparameters or {}).get("actor_observation") or None}
    unexpressed = {k: v for k, v in unexpressed.items() if v is not None}
    if unexpressed:
        raise ValueError(f"rl_zoo3 files express the env, the twin and the algorithm only, not {sorted(unexpressed)}")
    hp = dict(config.hyperparameters or {})
    net = {"pi": list(hp["actor_net"]), "vf": list(hp["critic_net"])}
    policy_kwargs = f"dict(net_arch={net!r}, log_std_init={float(hp['log_std_init'])!r}"
    for key, value in (hp["policy_kwargs"] or {}).items():
        policy_kwargs += f", {key}={value!r}"
    policy_kwargs += ")"
    env_kwargs = {k: (list(v) if isinstance(v, tuple) else dict(v) if isinstance(v, Mapping) else v)
                  for k, v in config.env_kwargs.items()}
    entry: dict[str, Any] = {"n_envs": config.num_envs, "n_timesteps": float(config.total_steps),
                             "policy": "MlpPolicy", "normalize": True,
                             **{key: hp[key] for key in _PASSED}, "policy_kwargs": policy_kwargs,
                             "env_kwargs": env_kwargs}
    wrappers: list[Any] = []
    if config.twin_current is not None:
        wrappers.append({"mr_suspension_env.wrappers.CommonRoadTwin": {"current": float(config.twin_current)}})
    wrappers += ["mr_suspension_env.wrappers.TrainingRoads",
                 {"gymnasium.wrappers.RescaleAction": {"min_action": -1.0, "max_action": 1.0}}]
    entry["env_wrapper"] = wrappers
    if hp.get("freeze_log_std"):
        entry["callback"] = "benchmarks.train.sb3.callbacks.FreezeLogStd"
    return entry


def zoo_yaml(name: str) -> str:
    """The text of preset ``name``'s rl_zoo3 file."""
    import yaml

    config = preset_config(name)
    header = [f"# rl_zoo3 hyperparameters of agents/{name} (written by python -m benchmarks.train.sb3.zoo "
              "--update-reference from the preset; do not edit by hand).",
              f"#   python -m rl_zoo3.train --algo ppo --env {ENV_ID} --gym-packages mr_suspension_env \\",
              f"#       --conf-file agents/{name}/{ZOO_FILE} --seed 0 --eval-freq -1 -f runs/zoo",
              f"#   python -m benchmarks.train.sb3.zoo --import-run runs/zoo/ppo/{ENV_ID}_1 --preset {name}",
              "# The training roads are drawn per episode (TrainingRoads) where the preset spreads them over its "
              "cars; --eval-freq -1: rl_zoo3 2.9's eval env does not get this file's env_kwargs (the import's "
              "held-out table is the evaluation)."]
    body = yaml.safe_dump({ENV_ID: zoo_hyperparameters(config)}, sort_keys=False, default_flow_style=False)
    return "\n".join(header) + "\n" + body


def read_zoo_config(run: Path, name: str = "config.yml") -> dict[str, Any]:
    """What rl_zoo3 saved in run folder ``run``: ``<env id>/config.yml`` (the hyperparameters) or
    ``args.yml`` (the command's arguments); an OrderedDict tag, read without constructing any
    other Python object."""
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def ordered(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
        (pairs,) = loader.construct_sequence(node, deep=True)
        return {key: value for key, value in pairs}

    _Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
    path = run / ENV_ID / name
    if not path.is_file():
        raise UsageError(f"{path} not found: --import-run takes rl_zoo3's run folder (e.g. runs/zoo/ppo/{ENV_ID}_1)")
    try:
        loaded = yaml.load(path.read_text(encoding="utf-8"), Loader=_Loader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as error:
        raise UsageError(f"{path} is not rl_zoo3's config file: {error}") from None
    if not isinstance(loaded, dict):
        raise UsageError(f"{path} is not rl_zoo3's config file (no hyperparameter mapping)")
    return loaded


def import_run(run: Path, out: Path, preset: str, *, overwrite: bool = False) -> int:
    """Write rl_zoo3 run ``run`` (of preset ``preset``'s file) as an agent folder ``out`` that
    the benchmark and the seed table read: its final model, its VecNormalize statistics and the
    meta file of the preset's env options; returns the run's seed. UsageError if the run was not
    trained with the preset's env options and wrappers."""
    import gymnasium as gym

    from benchmarks.train.sb3.run import write_agent
    from controllers.agents.action import UnitActionMapping
    from controllers.agents.folder import AGENT_FILES

    saved = read_zoo_config(run)
    config = preset_config(preset)
    expected = zoo_hyperparameters(config)
    for key in ("env_kwargs", "env_wrapper"):
        if saved.get(key) != expected[key]:
            raise UsageError(f"{run} was not trained with agents/{preset}/{ZOO_FILE}: its {key} is {saved.get(key)!r}, "
                             f"the file's {expected[key]!r}")
    model, statistics = run / f"{ENV_ID}.zip", run / ENV_ID / "vecnormalize.pkl"
    for path in (model, statistics):
        if not path.is_file():
            raise UsageError(f"{path} not found: the rl_zoo3 run has not finished (it writes its model and "
                             "statistics at the end)")
    seed = read_zoo_config(run, "args.yml").get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise UsageError(f"{run / ENV_ID / 'args.yml'} names no integer seed (got {seed!r})")
    written = [out / name for name in (*AGENT_FILES.values(), *HELD_OUT_FILES)]
    if any(path.exists() for path in written):
        if not overwrite:
            raise UsageError(f"{out} holds an agent already: pass --overwrite to replace it, or choose another --out")
        for path in written:
            path.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make(ENV_ID, **expected["env_kwargs"])
    write_agent(model, statistics, out, dataclasses.replace(config, seed=seed), env.unwrapped.task.observation_names,
                UnitActionMapping.of_env(env), algo="ppo")
    return seed


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.train.sb3.zoo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--update-reference", action="store_true", help="rewrite the committed files")
    parser.add_argument("--import-run", type=Path, default=None, metavar="RUN_DIR",
                        help="rl_zoo3's run folder (runs/zoo/ppo/MRQuarterCar-v0_N) to write as an agent folder and "
                             "score on the held-out roads")
    parser.add_argument("--preset", choices=ZOO_PRESETS, default="sb3_default", help="the file the run was trained with")
    parser.add_argument("--out", type=Path, default=None, help="agent folder (default runs/zoo-agents/<run>/)")
    parser.add_argument("--overwrite", action="store_true", help="replace an imported agent already in --out")
    parser.add_argument("--held-out-seeds", type=count(1), default=5, help="benchmark seeds per held-out case")
    args = parser.parse_args(argv)
    if args.import_run is not None:
        if args.update_reference:
            parser.error("--import-run and --update-reference are separate jobs: give one")
        return guarded(parser.prog, lambda: _import(args))
    stale = []
    for name in ZOO_PRESETS:
        path = REPOSITORY / "agents" / name / ZOO_FILE
        text = zoo_yaml(name)
        if args.update_reference:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, text)
            print(f"wrote {display_path(path)}")
        elif not path.is_file() or path.read_text(encoding="utf-8") != text:
            stale.append(display_path(path))
    if stale:
        print(f"out of date with the presets: {', '.join(stale)} (python -m benchmarks.train.sb3.zoo "
              "--update-reference)", file=sys.stderr)
        return 1
    return 0


def _import(args: Any) -> int:
    from benchmarks.train.seed_table import seed_table

    run = args.import_run
    out = args.out or RUNS / "zoo-agents" / run.name
    seed = import_run(run, out, args.preset, overwrite=args.overwrite)
    shipped = REPOSITORY / "agents" / args.preset / "SEEDS.json"
    table, numbers = seed_table({seed: out}, n_seeds=args.held_out_seeds, rival=shipped if shipped.is_file() else None)
    text = (f"# rl_zoo3 run {display_path(run)} of agents/{args.preset}/{ZOO_FILE}\n\n"
            f"Held-out table (the row 'run seed {seed}' is the rl_zoo3 agent, compared with the shipped {args.preset}'s runs):\n\n"
            + table)
    write_atomic(out / HELD_OUT_FILES[0], text)
    write_json(out / HELD_OUT_FILES[1], numbers)
    print(text)
    print(f"wrote {display_path(out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
