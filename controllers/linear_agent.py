"""LinearAgentPolicy: a trained linear agent (``mr-train-ars``) with the controllers' ``predict`` API.

A linear agent folder holds two JSON files (no pickles: safe to load from anywhere):

* ``observation_names.json``: the signals the agent observes, in order, its algorithm
  (``"ars"``), its action box and the env options it was trained with (the schema of
  :class:`controllers.sb3_agent.SB3AgentPolicy`'s file);
* ``linear_policy.json``: ``{"weights": [[...]], "obs_mean": [...], "obs_std": [...]}``.

The policy is ``a = clip(W (o - mean) / std, -1, 1)``, ``o`` the trained signals picked by name
from the env's observation, and the env action is ``a`` through
:class:`controllers.agent_action.UnitActionMapping` (for the force action, ``F = 4000 a`` N).
It is stateless and deterministic; ``deterministic=False`` gives the same action.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .agent_action import UnitActionMapping, check_agent_box, trained_columns
from .base import check_observations

__all__ = ["LinearAgentPolicy", "LINEAR_POLICY_FILE", "linear_action", "is_linear_agent", "load_agent"]

#: The weights file of a linear agent folder (beside ``observation_names.json``).
LINEAR_POLICY_FILE = "linear_policy.json"


def linear_action(weights: NDArray[np.float64], obs_mean: NDArray[np.float64], obs_std: NDArray[np.float64],
                  observation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit actions ``clip(W (o - mean) / std, -1, 1)`` (n, d) of observations (n, k), with one
    policy's weights (d, k) or one per observation (n, d, k): the one evaluation of a linear
    policy, shared by the trainer (its candidates) and the deployed agent."""
    z = (observation - obs_mean) / obs_std
    raw = np.einsum("ndk,nk->nd", weights, z) if weights.ndim == 3 else z @ weights.T
    return np.clip(raw, -1.0, 1.0)


def _entries(path: Path, keys: tuple[str, ...]) -> dict[str, Any]:
    """The JSON object in ``path``; ValueError naming any of ``keys`` it lacks."""
    data = json.loads(path.read_text(encoding="utf-8"))
    missing = [key for key in keys if not isinstance(data, dict) or key not in data]
    if missing:
        raise ValueError(f"{path} lacks {missing}: it is not a linear agent's file (rewrite it with mr-train-ars)")
    return data


def is_linear_agent(folder: str | Path) -> bool:
    """Whether ``folder`` holds a linear agent (its ``linear_policy.json``)."""
    return (Path(folder) / LINEAR_POLICY_FILE).is_file()


def load_agent(env: Any, path: str | Path) -> Any:
    """The policy of the agent folder ``path`` on ``env``: a :class:`LinearAgentPolicy` for a linear
    agent, else an :class:`~controllers.sb3_agent.SB3AgentPolicy` (stable-baselines3 needed)."""
    if is_linear_agent(path):
        from .sb3_agent import AGENT_FILES

        if (Path(path) / AGENT_FILES["model"]).exists():
            raise ValueError(f"{path} holds both a linear agent ({LINEAR_POLICY_FILE}) and an SB3 model "
                             f"({AGENT_FILES['model']}): keep one agent per folder")
        return LinearAgentPolicy(env, path=path)
    from .sb3_agent import SB3AgentPolicy

    return SB3AgentPolicy(env, path=path)


class LinearAgentPolicy:
    """A linear agent as a policy over the env's named observations (module docstring).

    Parameters
    ----------
    env
        The env it will act in (read once: ``observation_names`` and its action space).
    path : str or Path
        The agent folder.

    Raises
    ------
    FileNotFoundError
        If a file of the agent is missing.
    ValueError
        If a file lacks an entry, the files disagree in size or hold non-finite numbers, the env
        does not observe a trained signal, or the env acts in another box than the agent's.
    """

    def __init__(self, env: Any, *, path: str | Path) -> None:
        from .sb3_agent import AGENT_FILES, observation_names_of

        folder = Path(path)
        meta_path, policy_path = folder / AGENT_FILES["observation_names"], folder / LINEAR_POLICY_FILE
        for needed in (meta_path, policy_path):
            if not needed.is_file():
                raise FileNotFoundError(f"agent file {needed} not found (a linear agent folder holds "
                                        f"{AGENT_FILES['observation_names']} and {LINEAR_POLICY_FILE})")
        meta = _entries(meta_path, ("observation_names", "action"))
        policy = _entries(policy_path, ("weights", "obs_mean", "obs_std"))
        self.path = folder
        self.algo: str = str(meta.get("algo", "ars"))
        self.trained_observation_names: tuple[str, ...] = tuple(meta["observation_names"])
        self.weights = np.asarray(policy["weights"], dtype=np.float64)
        self.obs_mean = np.asarray(policy["obs_mean"], dtype=np.float64)
        self.obs_std = np.asarray(policy["obs_std"], dtype=np.float64)
        self.action_mapping = UnitActionMapping.from_json(meta["action"])
        k, d = len(self.trained_observation_names), self.action_mapping.dim
        if self.weights.shape != (d, k) or self.obs_mean.shape != (k,) or self.obs_std.shape != (k,):
            raise ValueError(f"{policy_path}: weights {self.weights.shape}, obs_mean {self.obs_mean.shape} and "
                             f"obs_std {self.obs_std.shape} do not fit {k} observed signals and a {d}-dimensional "
                             f"action (weights ({d}, {k}), obs_mean and obs_std ({k},))")
        if not (np.all(np.isfinite(self.weights)) and np.all(np.isfinite(self.obs_mean))
                and np.all(np.isfinite(self.obs_std)) and np.all(self.obs_std > 0.0)):
            raise ValueError(f"{policy_path}: weights and obs_mean must be finite and obs_std finite and > 0")
        self.observation_names = observation_names_of(env)
        self._columns = trained_columns(self.observation_names, self.trained_observation_names, folder)
        check_agent_box(self.action_mapping, env, folder, meta.get("env_kwargs", {}))

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """Env actions: (obs_dim,) -> (d,), (n, obs_dim) -> (n, d); ``state`` unchanged."""
        obs, single = check_observations(observation, self.observation_names)
        unit = linear_action(self.weights, self.obs_mean, self.obs_std, obs[:, self._columns])
        env_action = self.action_mapping.to_env(unit)
        return (env_action[0] if single else env_action), state

    def reset(self) -> None:
        """Nothing to reset (the agent is stateless)."""

    def __repr__(self) -> str:
        return f"LinearAgentPolicy(path={str(self.path)!r}, algo={self.algo!r})"
