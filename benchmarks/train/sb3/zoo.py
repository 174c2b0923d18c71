"""rl_zoo3 hyperparameter files of the shipped SB3 agents, written from their presets.

Each shipped SB3 agent's folder holds ``rl_zoo3.yml``: the preset's algorithm settings in the
format rl_zoo3 reads (the env's entry keyed by its id), so that

    python -m rl_zoo3.train --algo ppo --env MRQuarterCar-v0 --gym-packages mr_suspension_env \
        --conf-file agents/sb3_default/rl_zoo3.yml --seed 0 -f runs/zoo

trains the same algorithm with the same hyperparameters, env options and normalisation through
rl_zoo3's own env construction (Gymnasium single envs in SB3's ``DummyVecEnv``). What rl_zoo3
cannot express is left out and named in the file's header: the seed plan's training roads (its
envs drive the env's default road unless ``env_kwargs`` name one) and the common-road twin.

    python -m benchmarks.train.sb3.zoo            # check the committed files against the presets
    python -m benchmarks.train.sb3.zoo --update-reference   # rewrite them
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from typing import Any

from benchmarks.cli import Parser
from benchmarks.reporting import REPOSITORY, display_path, write_atomic
from benchmarks.train.sb3.cli import PRESETS, build_parser, config_from_args
from benchmarks.train.sb3.config import TrainingConfig

__all__ = ["ZOO_FILE", "ZOO_PRESETS", "zoo_hyperparameters", "zoo_yaml", "main"]

#: The file name in a shipped agent's folder.
ZOO_FILE = "rl_zoo3.yml"
#: The presets that ship an rl_zoo3 file (the PPO agents).
ZOO_PRESETS = ("sb3_default", "sb3_preview")
#: The env id rl_zoo3 keys the entry by.
ENV_ID = "MRQuarterCar-v0"
#: SB3 constructor hyperparameters passed through as they are.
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
    if hp.get("freeze_log_std"):
        entry["callback"] = "benchmarks.train.sb3.callbacks.FreezeLogStd"
    return entry


def zoo_yaml(name: str) -> str:
    """The text of preset ``name``'s rl_zoo3 file."""
    import yaml

    config = preset_config(name)
    left_out = ["the seed plan's training roads (ISO 8608 B-D at 36-108 km/h, one per sub-env): rl_zoo3's "
                "envs drive the env's default road"]
    if config.twin_current is not None:
        left_out.append(f"the common-road twin at {config.twin_current:g} A (the reward is the env's)")
    header = [f"# rl_zoo3 hyperparameters of agents/{name} (written by python -m benchmarks.train.sb3.zoo "
              "--update-reference from the preset; do not edit by hand).",
              f"#   python -m rl_zoo3.train --algo ppo --env {ENV_ID} --gym-packages mr_suspension_env \\",
              f"#       --conf-file agents/{name}/{ZOO_FILE} --seed 0 -f runs/zoo",
              "# Not expressible in rl_zoo3, so not here: " + "; ".join(left_out) + "."]
    body = yaml.safe_dump({ENV_ID: zoo_hyperparameters(config)}, sort_keys=False, default_flow_style=False)
    return "\n".join(header) + "\n" + body


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.train.sb3.zoo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--update-reference", action="store_true", help="rewrite the committed files")
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
