"""LinearAgentPolicy: a trained linear agent (``mr-train-ars``) with the controllers' ``predict`` API.

A linear agent folder holds two JSON files (no pickles: safe to load from anywhere):

* ``observation_names.json``: the signals the agent observes, in order, its algorithm
  (``"ars"``), its action box and the env options it was trained with (the schema of
  :class:`controllers.agents.sb3.SB3AgentPolicy`'s file);
* ``linear_policy.json``: ``{"weights": [[...]], "obs_mean": [...], "obs_std": [...]}``.

The policy is ``a = clip(W (o - mean) / std, -1, 1)``, ``o`` the trained signals picked by name
from the env's observation, and the env action is ``a`` through
:class:`controllers.agents.action.UnitActionMapping` (for the force action, ``F = 4000 a`` N).
It is stateless and deterministic; ``deterministic=False`` gives the same action.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.agents.action import check_agent_box, trained_columns
from controllers.agents.folder import LINEAR_POLICY_FILE, AgentFileError, AgentFolder, numbers, read_json_object
from controllers.base import check_observations, observation_names_of

__all__ = ["LinearAgentPolicy", "LINEAR_POLICY_FILE", "linear_action"]


def linear_action(weights: NDArray[np.float64], obs_mean: NDArray[np.float64], obs_std: NDArray[np.float64],
                  observation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit actions ``clip(W (o - mean) / std, -1, 1)`` (n, d) of observations (n, k), with one
    policy's weights (d, k) or one per observation (n, d, k): the one evaluation of a linear
    policy, shared by the trainer (its candidates) and the deployed agent."""
    z = (observation - obs_mean) / obs_std
    raw = np.einsum("ndk,nk->nd", weights, z) if weights.ndim == 3 else z @ weights.T
    return np.clip(raw, -1.0, 1.0)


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
        folder = AgentFolder.open(path)
        if folder.kind != "linear":
            raise AgentFileError(f"{folder.path} holds an SB3 agent, not a linear one: load it with SB3AgentPolicy")
        policy_path = folder.path / LINEAR_POLICY_FILE
        policy = read_json_object(policy_path, ("weights", "obs_mean", "obs_std"))
        self.path = folder.path
        self.algo: str = folder.algo
        self.trained_observation_names: tuple[str, ...] = folder.observation_names
        self.action_mapping = folder.action
        k, d = len(self.trained_observation_names), self.action_mapping.dim
        self.weights = np.array(numbers(policy_path, "weights", policy["weights"], (d, k)))
        self.obs_mean = np.array(numbers(policy_path, "obs_mean", policy["obs_mean"], (k,)))
        self.obs_std = np.array(numbers(policy_path, "obs_std", policy["obs_std"], (k,)))
        if not np.all(self.obs_std > 0.0):
            raise AgentFileError(f"{policy_path}: 'obs_std' must be > 0, got {self.obs_std.tolist()}")
        self.observation_names = observation_names_of(env)
        self._columns = trained_columns(self.observation_names, self.trained_observation_names, folder.path)
        check_agent_box(self.action_mapping, env, folder.path, folder.env_kwargs)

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
