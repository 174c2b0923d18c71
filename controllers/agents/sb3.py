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
:class:`controllers.agents.action.UnitActionMapping` (the training adapter's mapping): the current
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
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.agents.action import UnitActionMapping, check_agent_box, trained_columns
from controllers.agents.folder import (AGENT_FILES, ALGORITHM_CLASSES, ALGORITHM_SIGNATURES, SHIPPED_AGENTS_FOLDER,
                                       AgentFileError, AgentFolder)
from controllers.base import check_observations, observation_names_of

__all__ = ["SB3AgentPolicy", "DEFAULT_AGENT_DIR", "zip_algorithm"]

#: The shipped agent loaded when no path is given.
DEFAULT_AGENT_DIR = SHIPPED_AGENTS_FOLDER / "sb3_default"


def zip_algorithm(model_path: Path) -> str:
    """The algorithm of an SB3 model zip, recognised by the entries of its ``data`` (nothing is
    unpickled); AgentFileError naming the file if it is not a model of a known algorithm."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise AgentFileError(f"{model_path} is not a Stable-Baselines3 model zip ({error})") from None
    if not isinstance(data, dict):
        raise AgentFileError(f"{model_path}: its 'data' entry is not a saved model's parameters")
    found = [name for name, keys in ALGORITHM_SIGNATURES.items() if keys <= set(data)]
    if len(found) != 1:
        raise AgentFileError(f"{model_path} is not a model of one of {list(ALGORITHM_SIGNATURES)} "
                             f"(recognised: {found or 'none'})")
    return found[0]


class SB3AgentPolicy:
    """A trained SB3 agent as a policy over the env's named observations (module docstring).

    Parameters
    ----------
    env
        The env it will act in (read once: ``observation_names`` and its action space).
    path : str or Path
        The agent folder, or its ``model.zip`` (the two other files beside it). Default: the
        shipped agent ``agents/sb3_default``. Load only files you trust (they are unpickled).
    device : str
        Torch device for the model (default ``"cpu"``).

    Raises
    ------
    FileNotFoundError
        If a file of the agent is missing.
    AgentFileError (a ValueError)
        If a file is malformed (the message names the file and the key), or the zip holds
        another algorithm than the folder names.
    ValueError
        If the env does not observe a signal the agent was trained on, or acts in another box.
    """

    def __init__(self, env: Any, *, path: str | Path = DEFAULT_AGENT_DIR, device: str = "cpu") -> None:
        folder = AgentFolder.open(path)
        if folder.kind != "sb3":
            raise AgentFileError(f"{folder.path} holds a linear agent, not an SB3 one: load it with "
                                 "LinearAgentPolicy (or controllers.load_agent)")
        path = Path(path)
        model_path = path if path.suffix == ".zip" else folder.path / AGENT_FILES["model"]
        self.path = folder.path
        self.algo: str = folder.algo
        in_zip = zip_algorithm(model_path)
        if in_zip != self.algo:
            raise AgentFileError(f"{folder.path / AGENT_FILES['observation_names']}: 'algo' is {self.algo!r} "
                                 f"but {model_path} holds a {in_zip!r} model")
        self.trained_observation_names: tuple[str, ...] = folder.observation_names
        self.observation_names = observation_names_of(env)
        self.obs_dim = len(self.observation_names)
        self._columns = trained_columns(self.observation_names, self.trained_observation_names, folder.path)
        self.action_mapping = folder.action if folder.action is not None else UnitActionMapping.of_env(env)
        check_agent_box(self.action_mapping, env, folder.path, folder.env_kwargs)
        self._load_statistics(folder.path / AGENT_FILES["vecnormalize"])
        self.model = self._load_model(model_path, device)

    def _load_statistics(self, stats_path: Path) -> None:
        try:
            with stats_path.open("rb") as handle:
                vecnormalize = pickle.load(handle)  # noqa: S301  (trusted files only: see the docstring)
            self.norm_obs = bool(getattr(vecnormalize, "norm_obs", True))
            rms = vecnormalize.obs_rms
            mean = np.asarray(rms.mean, dtype=np.float64)
            var = np.asarray(rms.var, dtype=np.float64)
            epsilon, clip_obs = float(vecnormalize.epsilon), float(vecnormalize.clip_obs)
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError,
                IndexError, KeyError) as error:
            raise AgentFileError(f"{stats_path} is not a VecNormalize pickle with obs_rms, epsilon and "
                                 f"clip_obs ({type(error).__name__}: {error})") from None
        if mean.shape != (len(self.trained_observation_names),) or var.shape != mean.shape:
            raise AgentFileError(f"{stats_path}: statistics of {mean.shape} observations, but the agent "
                                 f"observes {len(self.trained_observation_names)} signals")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0.0)):
            raise AgentFileError(f"{stats_path}: obs_rms mean and var must be finite and var >= 0")
        self.obs_mean = mean
        self.obs_std = np.sqrt(var + epsilon)
        self.clip_obs = clip_obs

    def _load_model(self, model_path: Path, device: str) -> Any:
        import importlib

        module, name = ALGORITHM_CLASSES[self.algo]
        algorithm = getattr(importlib.import_module(module), name)
        # schedules are not needed for inference (replacing them avoids unpickling old closures),
        # nor is a replay buffer (buffer_size 1: nothing large is allocated)
        custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0,
                  "buffer_size": 1}
        try:
            with warnings.catch_warnings():  # SB3 warns spuriously about n_steps when loading n-step models
                warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored")
                model = algorithm.load(str(model_path), device=device, custom_objects=custom)
        except (zipfile.BadZipFile, pickle.UnpicklingError, KeyError, EOFError, OSError, RuntimeError, ValueError,
                TypeError) as error:
            raise AgentFileError(f"{model_path} does not load as a {name} model ({type(error).__name__}: "
                                 f"{str(error)[:200]})") from None
        space = model.observation_space
        if space.shape != (len(self.trained_observation_names),):
            raise AgentFileError(f"{model_path}: the model observes {space.shape}, but "
                                 f"{AGENT_FILES['observation_names']} lists {len(self.trained_observation_names)} "
                                 "signals")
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

