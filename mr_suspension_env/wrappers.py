"""Gymnasium wrappers of the single env that carry the trainers' options to any RL library.

The native trainers (``mr-train-agent``, ``mr-train-ars``) get these from the vector env; a
library that builds its own envs from ``gym.make`` (rl_zoo3's ``env_wrapper``, SB3's
``make_vec_env(wrapper_class=...)``) gets them here:

* :class:`CommonRoadTwin`: the reward relative to a twin car holding a constant current on the
  same road realisation (a baseline that does not depend on the action);
* :class:`TrainingRoads`: each episode on an ISO 8608 road of a class and speed drawn from the
  trainers' training distribution (classes B-D at 10-30 m/s).

Both leave the observation and the action untouched; ``gymnasium.wrappers.RescaleAction`` gives
an agent the [-1, 1] box the native trainers act in.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from .roads import ISO8608, Road, make_road
from .suites import TRAINING_CLASSES, TRAINING_SPEED_RANGE, check_speed_range
from .validation import check_nonnegative

__all__ = ["CommonRoadTwin", "TrainingRoads"]


def _task_kwargs(env: gym.Env) -> dict[str, Any]:
    """The options ``env`` was made with (``gym.make``'s kwargs), to build its twin."""
    spec = env.spec if env.spec is not None else env.unwrapped.spec
    if spec is None:
        raise ValueError("CommonRoadTwin needs an env made by gym.make('MRQuarterCar-v0', ...) (it builds the twin "
                         "from the env's spec); wrap gym.make's env, not an MRQuarterCarEnv made directly")
    return dict(spec.kwargs)


class CommonRoadTwin(gym.Wrapper):
    """The reward minus that of a twin car holding ``current`` [A] on the same road realisation.

    The twin is a second env made with the same options (its action the current), reset with
    the same seed, options and generator state as the wrapped env, so it drives the very road
    the agent's car drives; its reward does not depend on the agent's actions, so the
    difference is the return's road-driven part removed (the same expected policy gradient,
    less variance). ``info["reward_twin"]`` is the twin's reward. A twin whose episode ends
    first (a non-finite state) adds 0 for the rest of the episode.
    """

    def __init__(self, env: gym.Env, current: float = 0.0) -> None:
        super().__init__(env)
        kwargs = _task_kwargs(env)
        kwargs.update(action="current", render_mode=None)
        self._twin = gym.make(env.unwrapped.spec.id, **kwargs).unwrapped
        max_current = float(self._twin.action_space.high[0])
        self.current = check_nonnegative("current", current, high=max_current)  # [A]
        self._twin_action = np.array([self.current], dtype=np.float32)
        self._twin_running = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        if seed is None:  # the twin draws its road from the wrapped env's generator state
            self._twin.np_random = copy.deepcopy(self.env.unwrapped.np_random)
        observation, info = self.env.reset(seed=seed, options=options)
        self._twin.reset(seed=seed, options=options)
        self._twin_running = True
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        twin_reward = 0.0
        if self._twin_running:
            _, twin_reward, twin_terminated, twin_truncated, _ = self._twin.step(self._twin_action)
            self._twin_running = not (twin_terminated or twin_truncated)
        info["reward_twin"] = float(twin_reward)
        return observation, float(reward) - float(twin_reward), terminated, truncated, info

    def close(self) -> None:
        self._twin.close()
        super().close()


class TrainingRoads(gym.Wrapper):
    """Each episode on an ISO 8608 road drawn from the training distribution.

    At every reset without a ``"road"`` option the class is drawn uniformly from ``classes`` and
    the speed [m/s] uniformly from ``speeds`` = (lo, hi), from the wrapper's own generator
    (seeded by ``reset(seed=...)``, independent of the env's road draws); the env then draws
    the road's realisation as usual. A ``"road"`` option passed to ``reset`` is driven as given.
    The defaults are the native trainers' classes B-D at 10-30 m/s (``suites.training_roads``
    spreads them over a trainer's cars instead of drawing them).
    """

    def __init__(self, env: gym.Env, classes: Sequence[str] = TRAINING_CLASSES,
                 speeds: Sequence[float] = TRAINING_SPEED_RANGE) -> None:
        super().__init__(env)
        if isinstance(classes, str) or not classes:
            raise ValueError(f"classes must be a list of ISO 8608 classes (e.g. ['B', 'C', 'D']), got {classes!r}")
        try:
            self.classes = tuple(ISO8608(c).road_class for c in classes)
        except (TypeError, ValueError) as error:
            raise ValueError(f"classes: {error}") from None
        self.speeds = check_speed_range(speeds)
        #: The road of the current episode (None before the first reset).
        self.road: Road | None = None
        self._rng = np.random.default_rng()

    def draw_road(self) -> ISO8608:
        """The next episode's road (advances the wrapper's generator)."""
        road_class = self.classes[int(self._rng.integers(len(self.classes)))]
        return ISO8608(road_class, speed=float(self._rng.uniform(*self.speeds)))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        if seed is not None:  # a stream of its own: not the env's (seeded with the same seed)
            self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
        options = dict(options or {})
        if options.get("road") is None:
            options["road"] = self.draw_road()
        self.road = options["road"] = make_road(options["road"])
        return self.env.reset(seed=seed, options=options)
