"""The typed configuration of a training run (frozen, JSON round-trip) and its defaults.

A :class:`TrainingConfig` is everything that determines the trained weights: algorithm and
hyperparameters, run seed, sub-envs, the env options the training env is built with
(``env_kwargs``, passed unchanged to ``MRQuarterCarVectorEnv``: observation, reward weights,
action, duration, ...), the reward wrappers and the optional warm start. A run saves it as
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
           "DEFAULT_HYPERPARAMETERS", "DEFAULT_REWARD_WEIGHTS", "DEFAULT_TOTAL_STEPS", "RESERVED_ENV_KWARGS",
           "ConfigError"]

Algorithm = Literal["sac", "td3", "ppo"]
ALGORITHMS: tuple[str, ...] = ("sac", "ppo", "td3")
OFF_POLICY: tuple[str, ...] = ("sac", "td3")
#: Default number of env steps of a run (SAC, 16 envs: about 20 min on 2 cores).
DEFAULT_TOTAL_STEPS = 2_000_000
#: Training reward weights by default. Comfort dominates (the benchmark's target is a_w; the env's
#: default road_holding 10 and effort 0.1 make 1 A score better than 0 A, against a_w).
DEFAULT_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"comfort": 1.0, "road_holding": 1.0, "working_space": 1.0, "effort": 0.0})
#: Hyperparameters per algorithm (each key overridable from the command line).
DEFAULT_HYPERPARAMETERS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "sac": MappingProxyType({"net_arch": (64, 64), "learning_rate": 3e-4, "batch_size": 512, "buffer_size": 500_000,
                             "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
                             "gradient_steps": 1, "n_steps": 20, "ent_coef": "auto_0.01", "use_sde": False,
                             "target_entropy": "auto"}),
    "td3": MappingProxyType({"net_arch": (64, 64), "learning_rate": 1e-3, "batch_size": 512, "buffer_size": 500_000,
                             "learning_starts": 20_000, "gamma": 0.99, "tau": 0.005, "train_freq": 1,
                             "gradient_steps": 1, "n_steps": 20, "action_noise": 0.1}),
    "ppo": MappingProxyType({"net_arch": (64, 64), "learning_rate": 3e-4, "batch_size": 1024, "n_steps": 512,
                             "n_epochs": 5, "gamma": 0.99, "gae_lambda": 0.95, "use_sde": True,
                             "sde_sample_freq": 4, "log_std_init": -2.0}),
})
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

    algo: str = "sac"
    seed: int = 0
    total_steps: int = DEFAULT_TOTAL_STEPS
    num_envs: int = 16
    eval_envs: int = 16
    eval_freq: int = 100_000
    checkpoint_freq: int = 200_000
    env_kwargs: Mapping[str, Any] = field(default_factory=lambda: {
        "reward_weights": dict(DEFAULT_REWARD_WEIGHTS), "duration": 10.0})
    reward_scale: str | None = "road"
    wk_shaping: bool = True
    keep: str = "best"
    hyperparameters: Mapping[str, Any] | None = None
    warm_start: WarmStartConfig | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ConfigError(f"algo must be one of {list(ALGORITHMS)}, got {self.algo!r}")
        defaults = DEFAULT_HYPERPARAMETERS[self.algo]
        given = dict(self.hyperparameters or {})
        unknown = sorted(set(given) - set(defaults))
        if unknown:
            raise ConfigError(f"hyperparameter(s) {unknown} do not apply to {self.algo}; "
                              f"its hyperparameters are {sorted(defaults)}")
        object.__setattr__(self, "hyperparameters", _frozen({**defaults, **given}))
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
        if self.keep not in ("best", "last"):
            raise ConfigError(f"keep must be 'best' or 'last', got {self.keep!r}")
        training_seed(self.seed, 0, self.num_envs)            # the seed plan has room for them
        training_evaluation_seed(self.seed, self.eval_envs)

    @property
    def off_policy(self) -> bool:
        return self.algo in OFF_POLICY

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
