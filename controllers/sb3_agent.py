"""SB3AgentPolicy: a trained Stable-Baselines3 agent with the controllers' ``predict`` API.

An agent folder (written by ``mr-train-agent``; the shipped ones are in ``agents/``)
holds three files:

* ``model.zip``: the SB3 model (SAC, TD3 or PPO), trained to act in [-1, 1];
* ``vecnormalize.pkl``: the ``VecNormalize`` wrapper of the training env, whose observation
  statistics (``obs_rms``, ``clip_obs``, ``epsilon``) belong to the model;
* ``observation_names.json``: ``{"observation_names": [...], "algo": "sac", ...}``, the signals
  the model was trained on, in order.

The policy picks those signals by name from the env's observation
(``env.unwrapped.observation_names``; the env may observe more, or in another order),
normalises them as ``VecNormalize`` does at evaluation time (``training=False``,
``norm_reward=False``): ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``,
asks the model for an action a in [-1, 1] and returns the env's action through
:class:`controllers.agent_action.UnitActionMapping` (the training adapter's mapping): the current
``I = (a + 1) / 2 * max_current`` [A] for the default action, or the box of another action option
the agent was trained on (recorded in ``observation_names.json``; the env must act in the same box).

**Security: SB3 model zips and VecNormalize pickles unpickle Python objects when loaded, which
can run arbitrary code. Load only agent folders you trust** (such as the shipped one).

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``
follows the controllers' contract: (obs_dim,) -> (1,), (n, obs_dim) -> (n, 1), float32 currents
in the env's action box ([0, max_current] A by default); ``state`` is returned unchanged (the MLP agents are stateless);
``deterministic=False`` samples from a stochastic policy; non-finite observations or a wrong
shape raise ``ValueError``. So ``evaluate_policy(SB3AgentPolicy(env), env)`` of SB3 and
``evaluate_policy_on_suite(lambda env: SB3AgentPolicy(env), ...)`` both work, on envs whose
actions are currents in A (``MRQuarterCar-v0`` and its vector env, not the [-1, 1] adapter).
"""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .agent_action import UnitActionMapping, check_agent_box, trained_columns
from .base import check_observations

__all__ = ["SB3AgentPolicy", "DEFAULT_AGENT_DIR", "AGENT_FILES", "observation_names_of"]

#: The shipped agent (a folder beside this package in the source tree).
DEFAULT_AGENT_DIR = Path(__file__).resolve().parent.parent / "agents" / "td3_default"
#: File names inside an agent folder.
AGENT_FILES = {"model": "model.zip", "vecnormalize": "vecnormalize.pkl",
               "observation_names": "observation_names.json"}


def observation_names_of(env: Any) -> tuple[str, ...]:
    """``observation_names`` of a Gymnasium env or vector env (through ``unwrapped``), an SB3
    ``VecEnv`` (``get_attr``), or any object that has the attribute."""
    base = getattr(env, "unwrapped", env)
    for candidate in (base, env):
        names = getattr(candidate, "observation_names", None)
        if names is not None:
            return tuple(names)
    get_attr = getattr(env, "get_attr", None)
    if callable(get_attr):
        try:
            return tuple(get_attr("observation_names", indices=[0])[0])
        except AttributeError:
            pass
    raise TypeError(f"cannot read observation_names from {type(env).__name__}: pass an MRQuarterCar env "
                    "(wrapped or not, single or vector) or an SB3 VecEnv of them")


class SB3AgentPolicy:
    """A trained SB3 agent as a policy over the env's named observations (module docstring).

    Parameters
    ----------
    env
        The env it will act in (read once: ``observation_names`` and its action space).
    path : str or Path
        The agent folder, or its ``model.zip`` (the two other files beside it). Default: the
        shipped agent ``agents/td3_default``. Load only files you trust (they are unpickled).
    device : str
        Torch device for the model (default ``"cpu"``).

    Raises
    ------
    FileNotFoundError
        If a file of the agent is missing.
    ValueError
        If the env does not observe a signal the agent was trained on, or acts in another box.
    """

    def __init__(self, env: Any, *, path: str | Path = DEFAULT_AGENT_DIR, device: str = "cpu") -> None:
        path = Path(path)
        folder = path.parent if path.suffix == ".zip" else path
        model_path = path if path.suffix == ".zip" else folder / AGENT_FILES["model"]
        stats_path = folder / AGENT_FILES["vecnormalize"]
        names_path = folder / AGENT_FILES["observation_names"]
        for needed in (model_path, stats_path, names_path):
            if not needed.is_file():
                raise FileNotFoundError(f"agent file {needed} not found (an agent folder holds "
                                        f"{', '.join(AGENT_FILES.values())})")
        meta = json.loads(names_path.read_text(encoding="utf-8"))
        self.path = folder
        self.algo: str = str(meta.get("algo", "sac")).lower()
        self.trained_observation_names: tuple[str, ...] = tuple(meta["observation_names"])
        self.observation_names = observation_names_of(env)
        self.obs_dim = len(self.observation_names)
        self._columns = trained_columns(self.observation_names, self.trained_observation_names, folder)
        self.action_mapping = UnitActionMapping.from_json(meta["action"]) if "action" in meta \
            else UnitActionMapping.of_env(env)
        check_agent_box(self.action_mapping, env, folder, meta.get("env_kwargs", {}))
        self._load_statistics(stats_path)
        self.model = self._load_model(model_path, device)

    def _load_statistics(self, stats_path: Path) -> None:
        with stats_path.open("rb") as handle:
            vecnormalize = pickle.load(handle)  # noqa: S301  (trusted files only: see the docstring)
        self.norm_obs = bool(getattr(vecnormalize, "norm_obs", True))
        rms = vecnormalize.obs_rms
        mean = np.asarray(rms.mean, dtype=np.float64)
        var = np.asarray(rms.var, dtype=np.float64)
        if mean.shape != (len(self.trained_observation_names),):
            raise ValueError(f"{stats_path}: statistics of {mean.shape} observations, but the agent "
                             f"observes {len(self.trained_observation_names)} signals")
        self.obs_mean = mean
        self.obs_std = np.sqrt(var + float(vecnormalize.epsilon))
        self.clip_obs = float(vecnormalize.clip_obs)

    def _load_model(self, model_path: Path, device: str) -> Any:
        from stable_baselines3 import PPO, SAC, TD3

        algorithms = {"sac": SAC, "td3": TD3, "ppo": PPO}
        if self.algo not in algorithms:
            raise ValueError(f"unknown algorithm {self.algo!r} in {self.path}; known: {sorted(algorithms)}")
        # schedules are not needed for inference (replacing them avoids unpickling old closures),
        # nor is a replay buffer (buffer_size 1: nothing large is allocated)
        custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0,
                  "buffer_size": 1}
        with warnings.catch_warnings():  # SB3 warns spuriously about n_steps when loading n-step models
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored")
            model = algorithms[self.algo].load(str(model_path), device=device, custom_objects=custom)
        space = model.observation_space
        if space.shape != (len(self.trained_observation_names),):
            raise ValueError(f"{model_path}: the model observes {space.shape}, but observation_names.json "
                             f"lists {len(self.trained_observation_names)} signals")
        return model

    def normalise(self, observation: NDArray[Any]) -> NDArray[np.float32]:
        """The model's input for env observations (n, obs_dim): the trained columns, normalised."""
        obs = np.asarray(observation, dtype=np.float64)[..., self._columns]
        if self.norm_obs:
            obs = np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
        return obs.astype(np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """Env actions (currents [A] by default): (obs_dim,) -> (d,), (n, obs_dim) -> (n, d);
        ``state`` unchanged."""
        obs, single = check_observations(observation, self.observation_names)
        action, _ = self.model.predict(self.normalise(obs), deterministic=deterministic)
        env_action = self.action_mapping.to_env(np.asarray(action).reshape(obs.shape[0], self.action_mapping.dim))
        return (env_action[0] if single else env_action), state

    def reset(self) -> None:
        """Nothing to reset (the agent is stateless); for symmetry with the controllers."""

    def __repr__(self) -> str:
        return f"SB3AgentPolicy(path={str(self.path)!r}, algo={self.algo!r})"

