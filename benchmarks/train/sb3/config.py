"""The typed configuration of a training run (frozen, JSON round-trip) and its defaults.

A :class:`TrainingConfig` is everything that determines the trained weights: algorithm and
hyperparameters, run seed, sub-envs, the env options the training env is built with
(``env_kwargs``, passed unchanged to ``MRQuarterCarVectorEnv``: observation, reward weights,
action, duration, ...; by default the env's own reward), the optional reward wrappers and warm start. A run saves it as
``config.json``; ``--resume`` reads it back (:meth:`TrainingConfig.from_json`; unknown keys raise).
Options that do not change the weights (progress bar, TensorBoard, wall-time limit) are not in it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, Literal

from mr_suspension_env.seeds import RUN_SEEDS, training_evaluation_seed, training_seed

__all__ = ["TrainingConfig", "WarmStartConfig", "Algorithm", "ALGORITHMS", "OFF_POLICY",
           "DEFAULT_HYPERPARAMETERS", "DEFAULT_TOTAL_STEPS", "RESERVED_ENV_KWARGS", "ConfigError"]

Algorithm = Literal["sac", "td3", "ppo"]
ALGORITHMS: tuple[str, ...] = ("ppo", "sac", "td3")
OFF_POLICY: tuple[str, ...] = ("sac", "td3")
#: Default number of env steps of a run (PPO, 64 envs: about 12 min on one core).
DEFAULT_TOTAL_STEPS = 10_240_000
#: Hyperparameters shared by every algorithm: the actor's and the critic's hidden layers (``()``:
#: linear), extra SB3 ``policy_kwargs`` (JSON values; ``activation_fn`` by torch.nn class name).
_NETWORKS: Mapping[str, Any] = {"actor_net": (64, 64), "critic_net": (64, 64), "policy_kwargs": MappingProxyType({})}
#: Hyperparameters per algorithm (each key overridable from the command line). SB3 names, except
#: ``freeze_log_std`` (the exploration std is not learned: it stays ``exp(log_std_init)``) and PPO's
#: ``actor_observation`` (signals the actor sees, ``()``: all; the critic always sees all of them:
#: a privileged critic, ``controllers.agents.policies.PrivilegedCriticPolicy``).
#: PPO's defaults hold the exploration fixed over an episode (gSDE noise drawn once per rollout
#: of ``n_steps`` = one 10 s episode at 5 ms, std frozen) and use Monte-Carlo returns
#: (``gae_lambda`` 1): the critic is only a baseline, never bootstrapped into the credit.
DEFAULT_HYPERPARAMETERS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "ppo": MappingProxyType({**_NETWORKS, "actor_net": (), "actor_observation": (), "learning_rate": 1e-3,
                             "batch_size": 2000, "n_steps": 2000, "n_epochs": 5, "gamma": 0.998, "gae_lambda": 1.0,
                             "clip_range": 0.2, "ent_coef": 0.0, "use_sde": True, "sde_sample_freq": -1,
                             "log_std_init": -3.0, "freeze_log_std": True}),
    "sac": MappingProxyType({**_NETWORKS, "learning_rate": 3e-4, "batch_size": 512, "buffer_size": 500_000,
                             "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
                             "gradient_steps": 1, "n_steps": 20, "ent_coef": "auto_0.01", "use_sde": False,
                             "target_entropy": "auto", "freeze_log_std": False}),
    "td3": MappingProxyType({**_NETWORKS, "learning_rate": 1e-3, "batch_size": 512, "buffer_size": 500_000,
                             "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
                             "gradient_steps": 1, "n_steps": 20, "action_noise": 0.1}),
})
#: ``net_arch`` (one list for actor and critic) is accepted as shorthand for both.
NET_ARCH_ALIAS = "net_arch"
#: Env options the trainer sets itself (the seed plan and the training roads).
RESERVED_ENV_KWARGS = ("road", "autoreset_mode", "num_envs", "seed", "render_mode")


class ConfigError(ValueError):
    """An invalid training configuration (the message names the option to fix)."""


def _frozen(value: Any) -> Any:
    """``value`` with dicts as read-only mappings and lists as tuples (a hashable-ish snapshot)."""
    if isinstance(value, Mapping):
        return MappingProxyType({k: _frozen(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _plain(value: Any) -> Any:
    """The JSON form of a frozen value (mappings as dicts, tuples as lists)."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _positive(text: str) -> bool:
    try:
        return 0.0 < float(text) < float("inf")
    except ValueError:
        return False


def _check_networks(hp: Mapping[str, Any]) -> None:
    for key in ("actor_net", "critic_net"):
        sizes = hp[key]
        if not isinstance(sizes, tuple) or not all(
                isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in sizes):
            raise ConfigError(f"{key} must be a list of positive layer sizes ([] for linear), got {_plain(sizes)!r}")
    extra = hp["policy_kwargs"]
    if not isinstance(extra, Mapping):
        raise ConfigError(f"policy_kwargs must be a JSON object, got {extra!r}")
    if "net_arch" in extra:
        raise ConfigError("policy_kwargs may not set net_arch: give actor_net and critic_net")
    if "log_std_init" in extra:
        raise ConfigError("policy_kwargs may not set log_std_init: it is a hyperparameter of its own")


def _from_keys(cls: type, data: Mapping[str, Any], what: str) -> dict[str, Any]:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown {what} key(s) {unknown}; known: {sorted(known)}")
    return dict(data)


@dataclass(frozen=True)
class WarmStartConfig:
    """Behaviour cloning of a registry controller before RL (opt-in: ``--warm-start NAME``)."""

    controller: str
    demo_steps: int = 200_000
    demo_noise: float = 0.2
    bc_steps: int = 3000
    critic_warmup_steps: int = 5000

    def __post_init__(self) -> None:
        for name in ("demo_steps", "bc_steps", "critic_warmup_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"warm start {name} must be >= 0, got {getattr(self, name)}")
        if not self.demo_noise >= 0.0:
            raise ConfigError(f"warm start demo_noise must be >= 0, got {self.demo_noise}")


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that determines the trained weights (module docstring). ``hyperparameters``
    default to :data:`DEFAULT_HYPERPARAMETERS` of ``algo``; ``env_kwargs`` go to the vector env."""

    algo: str = "ppo"
    seed: int = 0
    total_steps: int = DEFAULT_TOTAL_STEPS
    num_envs: int = 16
    eval_envs: int = 16
    eval_freq: int = 100_000
    checkpoint_freq: int = 200_000
    env_kwargs: Mapping[str, Any] = field(default_factory=lambda: {"duration": 10.0})
    reward_scale: str | None = None
    wk_shaping: bool = False
    twin_current: float | None = None
    term_normalisation: bool = False
    keep: str = "best"
    hyperparameters: Mapping[str, Any] | None = None
    warm_start: WarmStartConfig | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ConfigError(f"algo must be one of {list(ALGORITHMS)}, got {self.algo!r}")
        defaults = DEFAULT_HYPERPARAMETERS[self.algo]
        given = dict(self.hyperparameters or {})
        if NET_ARCH_ALIAS in given:
            if {"actor_net", "critic_net"} & set(given):
                raise ConfigError("give net_arch (both networks) or actor_net/critic_net, not both")
            net = given.pop(NET_ARCH_ALIAS)
            given["actor_net"] = given["critic_net"] = net
        unknown = sorted(set(given) - set(defaults))
        if unknown:
            raise ConfigError(f"hyperparameter(s) {unknown} do not apply to {self.algo}; "
                              f"its hyperparameters are {sorted(defaults)}")
        object.__setattr__(self, "hyperparameters", _frozen({**defaults, **given}))
        _check_networks(self.hyperparameters)  # type: ignore[arg-type]
        rate = self.hyperparameters["learning_rate"]  # type: ignore[index]
        if isinstance(rate, str) and not (rate.startswith("lin_") and _positive(rate[4:])) or \
                not isinstance(rate, str) and not (isinstance(rate, (int, float)) and 0 < rate < float("inf")):
            raise ConfigError(f"learning_rate must be a number > 0 or 'lin_<initial>', got {rate!r}")
        reserved = sorted(set(self.env_kwargs) & set(RESERVED_ENV_KWARGS))
        if reserved:
            raise ConfigError(f"env option(s) {reserved} are set by the trainer (training roads and the seed "
                              "plan); remove them from --env-kwargs")
        object.__setattr__(self, "env_kwargs", _frozen(self.env_kwargs))
        if isinstance(self.warm_start, Mapping):
            object.__setattr__(self, "warm_start", WarmStartConfig(**_from_keys(
                WarmStartConfig, self.warm_start, "warm_start")))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < RUN_SEEDS:
            raise ConfigError(f"--seed must be a run seed in [0, {RUN_SEEDS}) (the seed plan gives each run "
                              f"its own block of road seeds), got {self.seed!r}")
        for name in ("num_envs", "eval_envs", "total_steps", "checkpoint_freq"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.eval_freq < 0:
            raise ConfigError(f"--eval-freq must be >= 0, got {self.eval_freq}")
        if self.reward_scale not in (None, "road"):
            raise ConfigError(f"reward_scale must be None or 'road', got {self.reward_scale!r}")
        if self.twin_current is not None and (isinstance(self.twin_current, bool) or not isinstance(
                self.twin_current, (int, float)) or not self.twin_current >= 0.0):
            raise ConfigError(f"--twin-current must be a current >= 0 [A], got {self.twin_current!r}")
        if not isinstance(self.term_normalisation, bool):
            raise ConfigError(f"term_normalisation must be true or false, got {self.term_normalisation!r}")
        if self.term_normalisation and self.twin_current is not None:
            raise ConfigError("--term-normalisation and --twin-current do not combine (the twin's reward is one "
                              "difference, not the car's terms); choose one")
        if self.keep not in ("best", "last"):
            raise ConfigError(f"keep must be 'best' or 'last', got {self.keep!r}")
        training_seed(self.seed, 0, self.num_envs)            # the seed plan has room for them
        training_evaluation_seed(self.seed, self.eval_envs)

    @property
    def off_policy(self) -> bool:
        return self.algo in OFF_POLICY

    @property
    def update_to_data(self) -> float:
        """Gradient steps per env transition collected (the update-to-data ratio): PPO makes
        ``n_epochs * n_steps * num_envs / batch_size`` steps per ``n_steps * num_envs``
        transitions; SAC and TD3 ``gradient_steps`` per ``train_freq * num_envs`` (-1: one per
        transition)."""
        hp = self.hyperparameters or {}
        if self.algo == "ppo":
            return float(hp["n_epochs"]) / float(hp["batch_size"])
        if int(hp["gradient_steps"]) == -1:
            return 1.0
        return float(hp["gradient_steps"]) / (float(hp["train_freq"]) * self.num_envs)

    @property
    def gamma(self) -> float:
        return float(self.hyperparameters["gamma"])  # type: ignore[index]

    def training_seed(self, session: int) -> int:
        """First road seed of the training sub-envs in session ``session`` (seed plan)."""
        return training_seed(self.seed, session, self.num_envs)

    def evaluation_seed(self) -> int:
        """First road seed of the held-out evaluation sub-envs (seed plan)."""
        return training_evaluation_seed(self.seed, self.eval_envs)

    def with_total_steps(self, total_steps: int) -> TrainingConfig:
        return replace(self, total_steps=int(total_steps))

    def to_json(self) -> dict[str, Any]:
        data = {f.name: _plain(getattr(self, f.name)) for f in fields(self)}
        data["warm_start"] = None if self.warm_start is None else asdict(self.warm_start)
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrainingConfig:
        return cls(**_from_keys(cls, data, "training config"))

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=2) + "\n"
