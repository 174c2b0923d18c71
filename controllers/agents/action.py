"""The action mapping of a learning agent: its unit action in [-1, 1] to the env's action and back.

An SB3 agent acts in ``Box(-1, 1)`` (what squashed Gaussian policies produce and what SB3
recommends); the env acts in its own box, ``[low, high]`` per action dimension: the current
[0, I_max] A by default, or whatever an env option makes the action (e.g. a desired damper force).
The mapping is linear, ``env = low + (a + 1) / 2 * (high - low)``, with ``a`` clipped to [-1, 1];
for the default current action that is ``I = (a + 1) / 2 * I_max``. One implementation serves the
training adapter (``benchmarks.train.sb3.vec_env``) and the deployed agent
(``controllers.agents.sb3.SB3AgentPolicy``), so both act identically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

__all__ = ["UnitActionMapping", "env_action_space", "trained_columns", "check_agent_box"]


def env_action_space(env: Any) -> spaces.Box:
    """The per-car action space of an env: ``single_action_space`` of a vector env (through
    ``unwrapped``), else ``action_space`` (a single env, or an SB3 ``DummyVecEnv`` of them)."""
    base = getattr(env, "unwrapped", env)
    for candidate in (base, env):
        space = getattr(candidate, "single_action_space", None)
        if space is None:
            space = getattr(candidate, "action_space", None)
        if isinstance(space, spaces.Box):
            return space
    raise TypeError(f"cannot read a Box action space from {type(env).__name__}")


@dataclass(frozen=True)
class UnitActionMapping:
    """Linear map between the unit box [-1, 1]^d and the env's action box [low, high] (float32)."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        low, high = np.asarray(self.low, np.float64), np.asarray(self.high, np.float64)
        if low.ndim != 1 or low.shape != high.shape or low.size == 0:
            raise ValueError(f"low and high must be equal-length sequences, got {self.low!r}, {self.high!r}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
            raise ValueError(f"the env's action box must be finite with high > low, got [{self.low}, {self.high}]")

    @classmethod
    def of_space(cls, space: spaces.Box) -> UnitActionMapping:
        """The mapping onto a Box action space (1-D)."""
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise TypeError(f"the env's action space must be a 1-D Box, got {space!r}")
        return cls(tuple(float(x) for x in space.low), tuple(float(x) for x in space.high))

    @classmethod
    def of_env(cls, env: Any) -> UnitActionMapping:
        """The mapping onto ``env``'s per-car action space (see :func:`env_action_space`)."""
        return cls.of_space(env_action_space(env))

    @classmethod
    def from_json(cls, meta: Mapping[str, Any]) -> UnitActionMapping:
        """From an agent's ``action`` entry: ``{"env_low": [...], "env_high": [...]}``, or the older
        ``{"current_A": [0, I_max]}`` of the current-only agents."""
        if "env_low" in meta and "env_high" in meta:
            return cls(tuple(meta["env_low"]), tuple(meta["env_high"]))
        if "current_A" in meta:
            low, high = meta["current_A"]
            return cls((float(low),), (float(high),))
        raise ValueError(f"an agent's action entry needs env_low and env_high, got {dict(meta)}")

    def to_json(self) -> dict[str, Any]:
        return {"space": [-1.0, 1.0], "env_low": list(self.low), "env_high": list(self.high),
                "mapping": "env = low + (a + 1) / 2 * (high - low)"}

    @property
    def dim(self) -> int:
        return len(self.low)

    def to_env(self, action: Any) -> NDArray[np.float32]:
        """Unit actions (..., d), clipped to [-1, 1], as env actions in [low, high] (float32, never
        rounded above ``high`` or below ``low``)."""
        low, half, low32, high32 = self._arrays
        a = np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)
        # clipping to the float32 bounds before the cast: rounding is monotonic, so the result
        # stays within them (and they within [low, high]); minimum/maximum: np.clip's overhead
        env = np.minimum(np.maximum(low + (a + 1.0) * half, low32), high32)
        return env.astype(np.float32)

    @cached_property
    def _arrays(self) -> tuple[NDArray[np.float64], ...]:
        """(low, (high - low) / 2, the float32 bounds as float64), computed once."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        return low, 0.5 * (high - low), self._low32.astype(np.float64), self._high32.astype(np.float64)

    def to_unit(self, env_action: Any) -> NDArray[np.float32]:
        """The inverse of :meth:`to_env`: env actions as unit actions, clipped to [-1, 1]."""
        x = np.asarray(env_action, dtype=np.float64)
        low, high = np.asarray(self.low), np.asarray(self.high)
        return np.clip(2.0 * (x - low) / (high - low) - 1.0, -1.0, 1.0).astype(np.float32)

    @property
    def _high32(self) -> NDArray[np.float32]:
        """``high`` in float32, rounded down so that it never exceeds ``high``."""
        h = np.asarray(self.high, np.float32)
        return np.where(h.astype(np.float64) > np.asarray(self.high), np.nextafter(h, np.float32(-np.inf)), h)

    @property
    def _low32(self) -> NDArray[np.float32]:
        """``low`` in float32, rounded up so that it never falls below ``low``."""
        lo = np.asarray(self.low, np.float32)
        return np.where(lo.astype(np.float64) < np.asarray(self.low), np.nextafter(lo, np.float32(np.inf)), lo)


def trained_columns(observation_names: Sequence[str], trained: Sequence[str], folder: Any) -> NDArray[np.intp]:
    """The env's observation columns of the signals an agent (in ``folder``) was trained on, in
    the agent's order; ValueError naming the env option to fix if the env lacks one, or if the
    agent lists a signal twice."""
    duplicated = sorted({name for name in trained if list(trained).count(name) > 1})
    if duplicated:
        raise ValueError(f"the agent in {folder} lists the observation signals {duplicated} more than once")
    missing = [name for name in trained if name not in observation_names]
    if missing:
        raise ValueError(
            f"the agent in {folder} was trained on the observation signals {list(trained)}, but the env does not "
            f"observe {missing} (it observes {list(observation_names)}). Build the env with "
            f"observation={tuple(trained)!r}")
    return np.array([list(observation_names).index(name) for name in trained], dtype=np.intp)


def check_agent_box(agent: UnitActionMapping, env: Any, folder: Any, env_kwargs: Mapping[str, Any]) -> None:
    """ValueError unless ``env`` acts in the box the agent in ``folder`` was trained in (its
    training env options ``env_kwargs``)."""
    env_mapping = UnitActionMapping.of_env(env)
    if env_mapping != agent:
        raise ValueError(
            f"the agent in {folder} was trained to act in [{agent.low}, {agent.high}] (env options "
            f"{dict(env_kwargs)}), but the env acts in [{env_mapping.low}, {env_mapping.high}]: build the env "
            "with the action option the agent was trained with")
