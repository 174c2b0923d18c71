"""SB3VecEnvAdapter: the native batched MRQuarterCarVectorEnv as a Stable-Baselines3 ``VecEnv``.

Stable-Baselines3 cannot take a Gymnasium ``VectorEnv``; this thin adapter gives it one batched
simulation of ``num_envs`` cars with SB3's conventions:

* the vector env runs in ``SAME_STEP`` autoreset mode: an ending step resets the sub-env inside
  the step and returns the first observation of its next episode; the true last observation is
  ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` is
  ``truncated and not terminated``, and ``dones = terminated | truncated``;
* ``reset()`` returns the observations only (the reset infos are in ``reset_infos``);
* ``seed(seed)`` takes effect at the next ``reset()``: sub-env i then gets seed + i
  (SB3 semantics); see :meth:`SB3VecEnvAdapter.reset` for resets without a new seed;
* ``infos`` is a list of one dict per sub-env, made from the vector env's dict of arrays. With
  ``infos="full"``: every step, the per-env scalars (``body_acc``, ``deflection``, ``tire_force``,
  ``current``, ``road_height``, ``time``, the ``reward_<term>`` values, ``action_clipped``,
  ``clipped_actions``, ``non_finite_state``). With ``infos="episode"`` (the default, what SB3's
  algorithms, ``VecMonitor`` and ``EvalCallback`` read): empty dicts except on a sub-env's final
  step. On a final step, in both modes, the scalars of that last step (not of the reset that
  followed, exactly like the single env's final info) and ``episode_metrics`` (a dict of floats,
  as the single env's);
* the spaces are the single-env spaces.

**Action rescaling.** The agent acts in ``Box(-1, 1, (d,), float32)``; the adapter maps an
action linearly onto the vector env's per-car action box with
:class:`controllers.agents.action.UnitActionMapping` (clipping it to [-1, 1] first): for the
default current action, I = (a + 1) / 2 * I_max [A] (I_max = 3 A: -1 -> 0 A, 0 -> 1.5 A,
1 -> 3 A). ``SB3AgentPolicy`` replays a saved model through the same mapping;
:func:`action_to_current` and :func:`current_to_action` are it for the current action.

**Training roads.** The vector env takes one road per sub-env and draws a new realisation of
that road every episode (from the sub-env's own seeded generator). :func:`training_roads` spreads
``num_envs`` sub-envs over ISO 8608 classes B, C and D and speeds from 10 to 30 m/s, so every
batch of transitions mixes all of them (num_envs = 16: classes B, C, D in turn, speeds
10, 14, 18, 22, 26, 30 m/s).

The reward is the env's; reward shaping and scaling are SB3 ``VecEnvWrapper``s around the
adapter (``benchmarks.train.sb3.wrappers``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from controllers.agents.action import UnitActionMapping
from mr_suspension_env.roads import Road
from mr_suspension_env.suites import training_roads
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

__all__ = [
    "INFO_MODES",
    "SB3VecEnvAdapter",
    "action_to_current",
    "current_to_action",
]

#: The adapter's ``infos`` options: per-step infos on final steps only, or on every step.
INFO_MODES = ("episode", "full")
# vector-env info keys that are not per-env scalars
_SPECIAL_KEYS = frozenset({"final_obs", "final_info", "episode_metrics"})


def action_to_current(action: Any, max_current: float) -> NDArray[np.float32]:
    """The agent's action a in [-1, 1] (clipped to it) as a current (a + 1) / 2 * max_current [A]."""
    return UnitActionMapping((0.0,), (float(max_current),)).to_env(action)


def current_to_action(current: Any, max_current: float) -> NDArray[np.float32]:
    """The inverse of :func:`action_to_current`: 2 I / max_current - 1, clipped to [-1, 1]."""
    return UnitActionMapping((0.0,), (float(max_current),)).to_unit(current)


class SB3VecEnvAdapter(VecEnv):
    """``num_envs`` quarter cars in one :class:`MRQuarterCarVectorEnv` (SAME_STEP autoreset),
    as an SB3 ``VecEnv`` acting in [-1, 1]^d (see the module docstring for every convention).

    Parameters
    ----------
    num_envs : int or MRQuarterCarVectorEnv
        Number of sub-envs (a vector env is built), or an existing vector env in ``SAME_STEP``
        autoreset mode to adapt (then ``road`` and ``env_kwargs`` must not be given).
    road : Road, str, sequence of them, or None
        Road of every sub-env, or one per sub-env; ``None``: :func:`training_roads`.
    twin_current : float or None
        The common-road twin (an option for variance reduction): each car is paired with a twin
        car on the same road realisation, in the same vector env (one kernel call steps both),
        holding this constant current [A] (0: passive 0 A); the reward is the car's minus its
        twin's, a baseline that does not depend on the action. The twins' rows are not exposed.
        A car whose episode terminates early (a non-finite state) leaves its twin a realisation
        behind from then on (the baseline stays independent of the action).
    infos : "episode" or "full"
        Per-step infos only on final steps (default: building 64 dicts of scalars each step would
        cost more than the simulation) or on every step (what reward wrappers that read the
        ``reward_<term>`` or signal infos need).
    **env_kwargs
        The vector env's other keyword arguments (``reward_weights``, ``observation``, ``params``,
        ``damper``, ``duration``, ``control_dt``, ...).

    ``get_attr`` returns the vector env's attribute for each index (the sub-envs share one
    simulation, so ``observation_names``, ``control_dt``, ``damper``, ``params`` ... are common),
    except ``road``, which is each sub-env's own road. ``set_attr`` and ``env_method`` act on
    the vector env and so only for all indices at once. ``env_is_wrapped`` is all False: the
    sub-envs are not Gymnasium envs and carry no wrappers.
    """

    def __init__(self, num_envs: int | MRQuarterCarVectorEnv = 16, *,
                 road: Road | str | Sequence[Road | str] | None = None, infos: str = "episode",
                 twin_current: float | None = None, **env_kwargs: Any) -> None:
        if infos not in INFO_MODES:
            raise ValueError(f"infos must be one of {list(INFO_MODES)}, got {infos!r}")
        self.infos = infos
        if isinstance(num_envs, MRQuarterCarVectorEnv):
            if road is not None or env_kwargs:
                raise TypeError("pass road and env keyword arguments only when num_envs is an int")
            if num_envs.autoreset_mode is not AutoresetMode.SAME_STEP:
                raise ValueError("SB3VecEnvAdapter needs a vector env in SAME_STEP autoreset mode "
                                 f"(got {num_envs.autoreset_mode})")
            if infos == "full" and not num_envs.step_infos:
                raise ValueError("infos='full' needs a vector env built with step_infos=True")
            if twin_current is not None:
                raise TypeError("pass twin_current only when num_envs is an int (the adapter builds the twins)")
            venv = num_envs
            n = venv.num_envs
        else:
            if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
                raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
            if "autoreset_mode" in env_kwargs:
                raise TypeError("the adapter always uses SAME_STEP autoreset; do not pass autoreset_mode")
            n = int(num_envs)
            if road is None:
                road = training_roads(n)
            rows = n
            if twin_current is not None:
                roads = [road] * n if isinstance(road, (Road, str)) else list(road)
                road, rows = roads + roads, 2 * n
            venv = MRQuarterCarVectorEnv(rows, autoreset_mode=AutoresetMode.SAME_STEP,
                                         road=road, step_infos=infos == "full", **env_kwargs)
        self.venv = venv
        self.twin_current = None if twin_current is None else float(twin_current)
        if twin_current is not None and not 0.0 <= self.twin_current <= venv.task.max_current:
            raise ValueError(f"twin_current must be in [0, {venv.task.max_current}] A, got {twin_current!r}")
        self.roads: tuple[Road, ...] = tuple(venv.task.road_for(i) for i in range(n))
        self.action_mapping = UnitActionMapping.of_space(venv.single_action_space)
        self._actions: NDArray[np.float32] | None = None
        self._started = False
        super().__init__(n, venv.single_observation_space,
                         spaces.Box(-1.0, 1.0, (self.action_mapping.dim,), np.float32))

    # -- public description (read by controllers and SB3AgentPolicy; the adapted vector env is
    # ``self.venv``, while ``unwrapped`` keeps SB3's meaning: the innermost VecEnv, this one) ---
    @property
    def observation_names(self) -> tuple[str, ...]:
        return self.venv.observation_names

    @property
    def control_dt(self) -> float:
        return self.venv.control_dt

    @property
    def damper(self) -> Any:
        return self.venv.damper

    @property
    def params(self) -> Any:
        return self.venv.params

    # -- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> NDArray[np.float32]:
        """Reset every sub-env and return the (num_envs, obs_dim) observations.

        With a seed from :meth:`seed` pending, sub-env i is reset with it (seed + i); without one,
        every sub-env keeps drawing roads from its own generator (so a seeded run stays
        reproducible over later resets, as with SB3's ``DummyVecEnv``).
        """
        if any(self._options):
            raise ValueError(f"MRQuarterCarVectorEnv takes no reset options, got {self._options}")
        seeds: list[int] | None = None
        if any(s is not None for s in self._seeds):
            if any(s is None for s in self._seeds):
                raise ValueError(f"seed all sub-envs or none, got {self._seeds}")
            seeds = [int(s) for s in self._seeds]  # type: ignore[arg-type]
        if self.twin_current is not None:
            if seeds is None and not self._started:  # the twins need their cars' generators
                seeds = [int(s) for s in np.random.SeedSequence().generate_state(self.num_envs)]
            seeds = None if seeds is None else seeds + seeds
        obs, info = self.venv.reset(seed=seeds)
        obs = obs[:self.num_envs]
        self.reset_infos = self._split(info, np.zeros(self.venv.num_envs, dtype=np.bool_)) \
            if self.infos == "full" else [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = self.action_mapping.to_env(
            np.asarray(actions).reshape(self.num_envs, self.action_mapping.dim))

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        if not self._started:
            raise RuntimeError("call reset() before stepping")
        actions, self._actions = self._actions, None
        n = self.num_envs
        if self.twin_current is not None:
            if self.venv.task.action == "force":
                twin = self.venv.force_for_current(self.twin_current)[n:, None]
            else:
                twin = np.full((n, 1), self.twin_current)
            actions = np.concatenate([actions, twin.astype(np.float32)])
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        all_dones = terminated | truncated
        if self.twin_current is not None:
            twin_rewards = rewards[n:]
            obs, rewards, terminated, truncated = obs[:n], rewards[:n] - twin_rewards, terminated[:n], truncated[:n]
        dones = terminated | truncated
        rewards = np.asarray(rewards).astype(np.float32)
        if self.infos == "full":
            infos = self._split(info, all_dones)
            if self.twin_current is not None:
                for k, value in enumerate(twin_rewards.tolist()):
                    infos[k]["reward_twin"] = value
        elif dones.any():
            infos = [{} for _ in range(n)]
            for i, final in zip(np.flatnonzero(all_dones), self._final_infos(info, all_dones)):
                if i < n:
                    infos[i] = final
        else:
            infos = [{} for _ in range(n)]
        if dones.any():
            final_obs = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final_obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards, dones, infos

    def _split(self, info: Mapping[str, Any], dones: NDArray[np.bool_]) -> list[dict[str, Any]]:
        """The vector info dict of arrays as one dict of Python scalars per sub-env; the
        sub-envs that ended take their final-step values from ``final_info``."""
        n = self.venv.num_envs
        infos = self._columns(info, range(n), n)
        if dones.any():
            for i, final in zip(np.flatnonzero(dones), self._final_infos(info, dones)):
                infos[i] = final
        return infos[:self.num_envs]

    def _final_infos(self, info: Mapping[str, Any], dones: NDArray[np.bool_]) -> list[dict[str, Any]]:
        """The final-step infos of the sub-envs that ended (in index order), with their metrics."""
        final = info["final_info"]
        ended = np.flatnonzero(dones)
        finals = self._columns(final, ended, self.venv.num_envs)
        metrics = final.get("episode_metrics")
        if metrics is not None:
            for k, i in enumerate(ended):
                finals[k]["episode_metrics"] = {
                    key: (value[i].item() if isinstance(value[i], np.generic) else value[i])
                    for key, value in metrics.items()
                    if not key.startswith("_") and metrics[f"_{key}"][i]}
        return finals

    @staticmethod
    def _columns(info: Mapping[str, Any], rows: Iterable[int], n: int) -> list[dict[str, Any]]:
        rows = list(rows)
        out: list[dict[str, Any]] = [{} for _ in rows]
        for key, value in info.items():
            if key.startswith("_") or key in _SPECIAL_KEYS or not isinstance(value, np.ndarray) \
                    or value.shape != (n,):
                continue
            mask = info.get(f"_{key}")
            column = value.tolist()
            if mask is None or mask.all():
                for d, i in zip(out, rows):
                    d[key] = column[i]
            else:
                for d, i in zip(out, rows):
                    if mask[i]:
                        d[key] = column[i]
        return out

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        rows = self._indices(indices)
        if attr_name == "road":
            return [self.roads[i] for i in rows]
        value = getattr(self.venv, attr_name)
        return [value for _ in rows]

    def _all_or_raise(self, what: str, indices: VecEnvIndices) -> None:
        if sorted(set(self._indices(indices))) != list(range(self.num_envs)):
            raise ValueError(f"{what} acts on the one batched vector env: it cannot address a subset "
                             f"of sub-envs (indices={indices!r})")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._all_or_raise("set_attr", indices)
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        self._all_or_raise("env_method", indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
