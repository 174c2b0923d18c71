"""Augmented random search (ARS) of a linear policy on the native vector env, with common roads.

ARS (Mania, Guy and Recht, "Simple random search of static linear policies is competitive for
reinforcement learning", NeurIPS 2018) is model-free RL: it perturbs the policy's weights along
random directions, runs an episode with each ``theta + sigma delta`` and ``theta - sigma delta``,
and steps along the return differences of whole episodes: no critic, so nothing has to resolve
the action's slow effect on the body mode against per-step rewards the road dominates. Here
every candidate of an iteration drives the same road realisations (one car per candidate and
road in one vector env), so the road's own cost cancels out of each difference (without it,
``common_roads=False``, the search still works, a little worse). The policy is :func:`controllers.agents.linear.linear_action`
on observations normalised by fixed statistics (an episode of the zero policy on the first
training roads).

Against the paper's V1-t/V2-t: the inputs are normalised by statistics frozen before the search
(V2 updates them as it goes), and each road slot's returns are standardised by their spread over
the candidates before the slots are averaged, so the objective is the mean over slots of
standardised returns (every class and speed weighs alike) rather than the plain mean return.

Pure functions: :func:`direction_scores` (returns -> per-direction scores) and
:func:`ars_step` (the update); :func:`train` runs them and is reproducible bit for bit: its only
randomness is ``numpy.random.default_rng(seed)`` and the seed plan's road seeds.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.agents.action import UnitActionMapping
from controllers.agents.linear import linear_action
from mr_suspension_env.seeds import TRAINING_BLOCK, training_evaluation_seed, training_seed
from mr_suspension_env.simulation import DEFAULT_OBSERVATION
from mr_suspension_env.suites import training_roads
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv
from mr_suspension_env.validation import check_bool, check_count, check_positive

__all__ = ["ARSConfig", "ARSResult", "ARSState", "direction_scores", "ars_step", "train", "training_env",
           "observation_statistics", "evaluate_linear", "loop_throughput", "RESERVED_ARS_ENV_KWARGS"]

#: What the policy observes by default: the default signals and the Wk filter states (which
#: make the env's default a_w^2 reward Markov).
DEFAULT_ARS_OBSERVATION: tuple[str, ...] = (*DEFAULT_OBSERVATION, "wk_state")
#: Env options the trainer sets itself (roads, seeds, episode, autoreset).
RESERVED_ARS_ENV_KWARGS = ("road", "autoreset_mode", "num_envs", "seed", "render_mode", "duration",
                           "observation", "max_episode_steps")


@dataclass(frozen=True)
class ARSConfig:
    """Everything that determines the trained weights of an ARS run.

    ``directions`` random directions per iteration, each run as +/- on the same
    ``roads_per_iteration`` training roads (ISO 8608 B-D at 10-30 m/s, ``training_roads``) for
    ``episode_duration`` s; the ``top_directions`` best (by max(r+, r-)) enter the step
    ``learning_rate / (top sigma_R) sum (r+ - r-) delta``. ``delta_std`` is the perturbation of the
    weights (the policy acts in [-1, 1] on normalised observations). ``env_kwargs`` go to the
    vector env (action, preview, reward weights, ...); the env's default reward is the objective.
    Every ``eval_every`` iterations the policy is scored on the run's held-out training-evaluation
    roads (``eval_envs`` cars, 10 s). ``common_roads=False`` (an ablation) gives every candidate
    its own road realisations, as independent episodes would.
    """

    seed: int = 0
    iterations: int = 800
    directions: int = 16
    top_directions: int = 16
    roads_per_iteration: int = 12
    delta_std: float = 0.05
    learning_rate: float = 0.05
    episode_duration: float = 5.0
    observation: tuple[str, ...] = DEFAULT_ARS_OBSERVATION
    env_kwargs: Mapping[str, Any] = field(default_factory=lambda: {"action": "force"})
    eval_every: int = 50
    eval_envs: int = 16
    common_roads: bool = True

    def __post_init__(self) -> None:
        for name in ("iterations", "directions", "top_directions", "roads_per_iteration", "eval_envs"):
            check_count(f"ARS {name}", getattr(self, name), minimum=1)
        if self.top_directions > self.directions:
            raise ValueError(f"top_directions ({self.top_directions}) must be <= directions ({self.directions})")
        check_count("eval_every (0: no evaluation)", self.eval_every)
        for name in ("delta_std", "learning_rate", "episode_duration"):
            check_positive(f"ARS {name}", getattr(self, name))
        reserved = sorted(set(self.env_kwargs) & set(RESERVED_ARS_ENV_KWARGS))
        if reserved:
            raise ValueError(f"env option(s) {reserved} are set by the ARS trainer (observation, episode, roads "
                             "and seeds have their own options); remove them from env_kwargs")
        object.__setattr__(self, "observation", tuple(self.observation))
        object.__setattr__(self, "env_kwargs", MappingProxyType(dict(self.env_kwargs)))
        check_bool("common_roads", self.common_roads)
        if self.seeds_per_iteration > TRAINING_BLOCK:
            raise ValueError(f"an iteration needs {self.seeds_per_iteration:,} road seeds, more than a run's "
                             f"block of {TRAINING_BLOCK:,} training seeds: lower directions or roads_per_iteration")
        training_seed(self.seed, 0, self.seeds_per_iteration)      # the seed plan has room
        training_evaluation_seed(self.seed, self.eval_envs)

    @property
    def cars(self) -> int:
        """Cars of the training env: one per candidate and road."""
        return 2 * self.directions * self.roads_per_iteration

    @property
    def seeds_per_iteration(self) -> int:
        """Road seeds one iteration draws: one per road, or one per car without common roads."""
        return self.roads_per_iteration if self.common_roads else self.cars

    @property
    def batches(self) -> int:
        """Distinct seed batches of the run's training-seed block: iteration i drives batch i mod
        this, so a run longer than this many iterations meets each realisation again."""
        return TRAINING_BLOCK // self.seeds_per_iteration

    def road_seeds(self, iteration: int) -> NDArray[np.int64]:
        """The road seed of every car (candidate c // K, road slot c % K) in ``iteration``, from the
        seed plan: the same K seeds for every candidate, unless ``common_roads`` is off."""
        first = training_seed(self.seed, iteration % self.batches, self.seeds_per_iteration)
        seeds = first + np.arange(self.seeds_per_iteration, dtype=np.int64)
        return np.tile(seeds, 2 * self.directions) if self.common_roads else seeds

    def env_steps(self, steps_per_episode: int) -> int:
        """Env steps (car-steps) of the whole run."""
        return self.iterations * self.cars * steps_per_episode

    def to_json(self) -> dict[str, Any]:
        """The config as a JSON object (``from_json`` reads it back)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data["observation"] = list(self.observation)
        data["env_kwargs"] = dict(self.env_kwargs)
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ARSConfig:
        """The config of a ``to_json`` object; unknown keys raise."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown ARS config key(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: tuple(v) if k == "observation" else v for k, v in data.items()})


@dataclass(frozen=True)
class ARSResult:
    """A finished run: the policy (weights, statistics, action box, expanded signal names) and its record."""

    weights: NDArray[np.float64]
    obs_mean: NDArray[np.float64]
    obs_std: NDArray[np.float64]
    observation_names: tuple[str, ...]
    action: UnitActionMapping
    curve: Mapping[str, list[Any]]
    env_steps: int
    seconds: float


def direction_scores(returns: NDArray[np.float64], directions: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-direction scores (r+, r-) from episode returns (2 D, K): candidates ``theta + sigma
    delta_k`` in rows k < D, ``theta - sigma delta_k`` in rows D + k; column j is road slot j (its
    class and speed; the same realisation for every candidate with common roads). Each slot's
    returns are divided by their spread over the candidates (so every slot weighs alike,
    whatever its class and speed) and averaged over the slots."""
    if returns.ndim != 2 or returns.shape[0] != 2 * directions:
        raise ValueError(f"returns must be (2 directions, roads) = ({2 * directions}, K), got {returns.shape}")
    spread = returns.std(axis=0, keepdims=True)
    scaled = returns / np.where(spread > 0.0, spread, 1.0)
    return scaled[:directions].mean(axis=1), scaled[directions:].mean(axis=1)


def ars_step(weights: NDArray[np.float64], deltas: NDArray[np.float64], r_plus: NDArray[np.float64],
             r_minus: NDArray[np.float64], learning_rate: float, top: int) -> NDArray[np.float64]:
    """One ARS (V1-t) update: ``weights + lr / (top sigma_R) sum_k (r+_k - r-_k) delta_k`` over the
    ``top`` directions with the largest max(r+, r-); sigma_R is the std of their 2 top scores."""
    if not 1 <= top <= len(r_plus):
        raise ValueError(f"top must be in [1, {len(r_plus)}] (the number of directions), got {top}")
    order = np.argsort(-np.maximum(r_plus, r_minus), kind="stable")[:top]
    sigma = float(np.concatenate([r_plus[order], r_minus[order]]).std())
    if sigma == 0.0:
        return weights.copy()
    step = np.tensordot(r_plus[order] - r_minus[order], deltas[order], axes=1)
    return weights + learning_rate / (top * sigma) * step


def training_env(config: ARSConfig, num_cars: int, roads: Sequence[Any], duration: float) -> Any:
    """The vector env of ``num_cars`` cars on ``roads`` (car c drives roads[c % len(roads)])."""
    return MRQuarterCarVectorEnv(num_cars, road=[roads[c % len(roads)] for c in range(num_cars)],
                                 observation=config.observation, duration=duration, autoreset_mode="SameStep",
                                 **dict(config.env_kwargs))


def _episode(env: Any, weights_per_car: NDArray[np.float64], obs_mean: NDArray[np.float64],
             obs_std: NDArray[np.float64], action: UnitActionMapping,
             seeds: Sequence[int]) -> tuple[NDArray[np.float64], Mapping[str, Any]]:
    """One episode of every car (car c with its own weights (c, d, k)): returns and final info.
    A car whose episode ends early (a non-finite state terminates it) adds nothing after its end."""
    obs, _ = env.reset(seed=[int(s) for s in seeds])
    returns = np.zeros(env.num_envs)
    running = np.ones(env.num_envs, dtype=bool)
    info: Mapping[str, Any] = {}
    for _ in range(env.max_steps):
        unit = linear_action(weights_per_car, obs_mean, obs_std, np.asarray(obs, np.float64))
        obs, reward, terminated, truncated, info = env.step(action.to_env(unit))
        returns += np.where(running, reward, 0.0)
        running &= ~(terminated | truncated)
    return returns, info


def observation_statistics(config: ARSConfig, roads: Sequence[Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean and std of each observed entry over one episode of the zero policy (unit action 0) on
    the first training road batch: the fixed normalisation of the policy's input."""
    env = training_env(config, config.roads_per_iteration, roads, config.episode_duration)
    action = UnitActionMapping.of_env(env)
    obs, _ = env.reset(seed=[int(s) for s in config.road_seeds(0)[:env.num_envs]])
    zero = action.to_env(np.zeros((env.num_envs, action.dim)))
    seen = []
    for _ in range(env.max_steps):
        obs, *_ = env.step(zero)
        seen.append(np.asarray(obs, np.float64))
    stacked = np.concatenate(seen)
    std = stacked.std(axis=0)
    return stacked.mean(axis=0), np.where(std > 1e-9, std, 1.0)


def evaluate_linear(env: Any, weights: NDArray[np.float64], obs_mean: NDArray[np.float64],
                    obs_std: NDArray[np.float64], seed: int) -> dict[str, float]:
    """Mean a_w, DLC and return of the policy over one episode of every car of ``env`` (reset with ``seed``)."""
    n = env.num_envs
    returns, info = _episode(env, np.broadcast_to(weights, (n, *weights.shape)), obs_mean, obs_std,
                             UnitActionMapping.of_env(env), [seed + i for i in range(n)])
    metrics = info["final_info"]["episode_metrics"]
    return {"a_w": float(np.mean(metrics["body_acc_wk_rms"])), "dlc": float(np.mean(metrics["dlc"])),
            "return": float(returns.mean())}


@dataclass(frozen=True)
class ARSState:
    """A run between two iterations: ``iteration`` iterations done, their weights, the policy's
    input statistics, the generator's state before the next iteration's directions, the curve
    so far and the seconds spent. ``train`` continues from it exactly (bit for bit)."""

    iteration: int
    weights: NDArray[np.float64]
    obs_mean: NDArray[np.float64]
    obs_std: NDArray[np.float64]
    rng_state: Mapping[str, Any]
    curve: Mapping[str, list[Any]]
    seconds: float

    def to_json(self) -> dict[str, Any]:
        return {"iteration": self.iteration, "weights": self.weights.tolist(), "obs_mean": self.obs_mean.tolist(),
                "obs_std": self.obs_std.tolist(), "rng_state": dict(self.rng_state),
                "curve": {k: list(v) for k, v in self.curve.items()}, "seconds": self.seconds}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ARSState:
        return cls(int(data["iteration"]), np.array(data["weights"], dtype=np.float64),
                   np.array(data["obs_mean"], dtype=np.float64), np.array(data["obs_std"], dtype=np.float64),
                   data["rng_state"], {k: list(v) for k, v in data["curve"].items()}, float(data["seconds"]))


def train(config: ARSConfig, progress: Callable[[int, dict[str, Any]], None] | None = None, *,
          start: ARSState | None = None, checkpoint: Callable[[ARSState], None] | None = None) -> ARSResult:
    """Run ARS (module docstring), from scratch or from ``start`` (a checkpoint of this config);
    ``progress(iteration, record)`` after each evaluation; ``checkpoint(state)`` after each
    evaluation and, on Ctrl-C (KeyboardInterrupt, re-raised), at the last finished iteration."""
    started = time.perf_counter()
    roads = training_roads(config.roads_per_iteration)
    cars = config.cars
    env = training_env(config, cars, roads, config.episode_duration)
    eval_env = training_env(config, config.eval_envs, training_roads(config.eval_envs), 10.0)
    eval_seed = training_evaluation_seed(config.seed, config.eval_envs)
    action = UnitActionMapping.of_env(env)
    names = tuple(env.observation_names)
    rng = np.random.default_rng(config.seed)
    if start is None:
        obs_mean, obs_std = observation_statistics(config, roads)
        weights = np.zeros((action.dim, len(names)))
        curve: dict[str, list[Any]] = {"iteration": [], "env_steps": [], "a_w": [], "dlc": [], "return": []}
        first, spent = 0, 0.0
    else:
        obs_mean, obs_std, weights = start.obs_mean.copy(), start.obs_std.copy(), start.weights.copy()
        if weights.shape != (action.dim, len(names)) or obs_mean.shape != (len(names),):
            raise ValueError(f"the checkpoint's weights {weights.shape} do not fit this config's "
                             f"{len(names)} observed signals and {action.dim}-dimensional action")
        rng.bit_generator.state = dict(start.rng_state)
        curve = {k: list(v) for k, v in start.curve.items()}
        first, spent = start.iteration, start.seconds

    def record(iteration: int) -> None:
        if curve["iteration"] and curve["iteration"][-1] == iteration:
            return  # evaluated before the run was interrupted
        scores = evaluate_linear(eval_env, weights, obs_mean, obs_std, eval_seed)
        curve["iteration"].append(iteration)
        curve["env_steps"].append(iteration * cars * env.max_steps)
        for key, value in scores.items():
            curve[key].append(value)
        if progress is not None:
            progress(iteration, {k: v[-1] for k, v in curve.items()})

    def state(iteration: int, rng_state: Mapping[str, Any]) -> ARSState:
        return ARSState(iteration, weights.copy(), obs_mean, obs_std, rng_state,
                        {k: list(v) for k, v in curve.items()}, spent + time.perf_counter() - started)

    iteration = first
    boundary = rng.bit_generator.state
    try:
        for iteration in range(first, config.iterations):
            boundary = rng.bit_generator.state
            if config.eval_every and iteration % config.eval_every == 0:
                record(iteration)
                if checkpoint is not None:
                    checkpoint(state(iteration, boundary))
            deltas = rng.standard_normal((config.directions, *weights.shape))
            candidates = np.concatenate([weights + config.delta_std * deltas, weights - config.delta_std * deltas])
            per_car = np.repeat(candidates, config.roads_per_iteration, axis=0)  # car c: candidate c // K, road c % K
            returns, _ = _episode(env, per_car, obs_mean, obs_std, action, config.road_seeds(iteration))
            r_plus, r_minus = direction_scores(returns.reshape(2 * config.directions, config.roads_per_iteration),
                                               config.directions)
            stepped = ars_step(weights, deltas, r_plus, r_minus, config.learning_rate, config.top_directions)
            # one assignment (no signal check between its stores): a Ctrl-C sees the old or the new state
            weights, iteration, boundary = stepped, iteration + 1, rng.bit_generator.state
    except KeyboardInterrupt:
        if checkpoint is not None:
            checkpoint(state(iteration, boundary))
        raise
    if config.eval_every:
        record(config.iterations)
    return ARSResult(weights, obs_mean, obs_std, names, action, curve,
                     config.env_steps(env.max_steps), spent + time.perf_counter() - started)


def loop_throughput(env: Any, steps: int) -> float:
    """Env steps per second of the ARS inner loop (a linear policy per car, then ``env.step``) on
    any vector env with a Box action space, e.g. this env or Gymnasium's Pendulum-v1 as a
    reference measured in the same process. The best of three runs of ``steps`` steps."""
    action = UnitActionMapping.of_env(env)
    obs, _ = env.reset(seed=0)
    k = np.asarray(obs).shape[1]
    weights = np.zeros((env.num_envs, action.dim, k))
    mean, std = np.zeros(k), np.ones(k)
    best = 0.0
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(steps):
            obs, *_ = env.step(action.to_env(linear_action(weights, mean, std, np.asarray(obs, np.float64))))
        best = max(best, env.num_envs * steps / (time.perf_counter() - start))
    return best
