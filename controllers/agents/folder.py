"""Agent folders: what a trained agent is on disk, validated in one place.

An agent folder holds ``observation_names.json`` (the meta file: the signals the agent observes,
its algorithm, its action box and the env options it was trained with) and either

* ``linear_policy.json`` (a linear agent of ``mr-train-ars``: plain JSON, safe to load), or
* ``model.zip`` and ``vecnormalize.pkl`` (a Stable-Baselines3 agent of ``mr-train-agent``; both
  unpickle Python objects when loaded: load only folders you trust).

:meth:`AgentFolder.open` checks the files and every entry of the meta file before anything is
loaded; a malformed file is refused with an :class:`AgentFileError` naming the file and the key.
The env options an agent is evaluated with (its training options without the reward and
episode ones), whether it sees the road ahead, and its benchmark name come from here too.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controllers.agents.action import UnitActionMapping

__all__ = ["AGENT_FILES", "LINEAR_POLICY_FILE", "META_FILE", "SHIPPED_AGENTS_FOLDER", "SHIPPED_AGENTS",
           "AgentFileError", "AgentFolder", "ALGORITHM_CLASSES", "ALGORITHM_SIGNATURES", "numbers", "read_json_object", "shipped_agent_folders", "policy_name"]

#: The meta file, shared by both kinds of agent.
META_FILE = "observation_names.json"
#: File names inside an SB3 agent folder.
AGENT_FILES = {"model": "model.zip", "vecnormalize": "vecnormalize.pkl", "observation_names": META_FILE}
#: The weights file of a linear agent folder.
LINEAR_POLICY_FILE = "linear_policy.json"
#: The shipped agents (a folder beside the packages in the source tree), in benchmark order.
SHIPPED_AGENTS_FOLDER = Path(__file__).resolve().parents[2] / "agents"
SHIPPED_AGENTS: tuple[str, ...] = ("ars_default", "ars_preview", "sb3_default", "sb3_preview", "td3_default",
                                   "td3_preview", "sac_warm_skyhook")
#: Training env options that do not describe the car the agent drives (an evaluation sets its own episode).
_EPISODE_OPTIONS = ("reward_weights", "duration", "max_episode_steps")
_PREVIEW_PREFIXES = ("road_preview", "road_velocity_preview")
#: Algorithm name -> (module, class) of the Stable-Baselines3 algorithms an agent folder may hold.
ALGORITHM_CLASSES: dict[str, tuple[str, str]] = {
    "sac": ("stable_baselines3", "SAC"), "td3": ("stable_baselines3", "TD3"), "ppo": ("stable_baselines3", "PPO"),
    "ars": ("sb3_contrib", "ARS")}
#: Algorithm name -> entries of a saved model's ``data`` that only that algorithm writes (how a
#: model zip is recognised without unpickling it).
ALGORITHM_SIGNATURES: dict[str, frozenset[str]] = {
    "td3": frozenset({"policy_delay", "target_policy_noise"}), "sac": frozenset({"ent_coef", "target_entropy"}),
    "ppo": frozenset({"clip_range", "n_epochs", "gae_lambda"}), "ars": frozenset({"n_delta", "delta_std_schedule"})}


class AgentFileError(ValueError):
    """A malformed agent file; the message names the file, the key and what is expected."""


def policy_name(folder: str | Path) -> str:
    """The benchmark name of the agent in ``folder``: the folder's name, ``_`` as ``-``."""
    return Path(folder).name.replace("_", "-")


def shipped_agent_folders() -> tuple[Path, ...]:
    """The folders of the shipped agents (whether or not their files are present)."""
    return tuple(SHIPPED_AGENTS_FOLDER / name for name in SHIPPED_AGENTS)


def read_json_object(path: Path, keys: Sequence[str] = ()) -> dict[str, Any]:
    """The JSON object in ``path``, which must hold ``keys``; an empty, binary, truncated or
    non-object file, or a missing key, raises AgentFileError naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise AgentFileError(f"{path} is not a JSON text file ({error.reason} at byte {error.start})") from None
    if not text.strip():
        raise AgentFileError(f"{path} is empty: rewrite the agent (mr-train-ars or mr-train-agent)")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise AgentFileError(f"{path} is not valid JSON (line {error.lineno}, column {error.colno}: "
                             f"{error.msg}); is it truncated?") from None
    if not isinstance(data, dict):
        raise AgentFileError(f"{path} must hold a JSON object, got a {type(data).__name__}")
    missing = [key for key in keys if key not in data]
    if missing:
        raise AgentFileError(f"{path} lacks the key(s) {missing}")
    return data


def _strings(path: Path, key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise AgentFileError(f"{path}: {key!r} must be a non-empty list of signal names, got {value!r}")
    repeated = sorted({v for v in value if value.count(v) > 1})
    if repeated:
        raise AgentFileError(f"{path}: {key!r} lists the signals {repeated} more than once")
    return tuple(value)


def _number(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise AgentFileError(f"{path}: {key!r} must hold finite numbers, got {value!r}")
    return float(value)


def numbers(path: Path, key: str, value: Any, shape: tuple[int, ...]) -> list[Any]:
    """``value`` as nested lists of finite floats of exactly ``shape``; AgentFileError naming
    the file and the key otherwise (ragged rows, booleans, strings, NaN)."""
    if len(shape) == 1:
        if not isinstance(value, list) or len(value) != shape[0]:
            raise AgentFileError(f"{path}: {key!r} must be a list of {shape[0]} numbers, got "
                                 f"{_kind(value)}")
        return [_number(path, key, v) for v in value]
    if not isinstance(value, list) or len(value) != shape[0]:
        raise AgentFileError(f"{path}: {key!r} must be a list of {shape[0]} rows, got {_kind(value)}")
    return [numbers(path, f"{key}[{r}]", row, shape[1:]) for r, row in enumerate(value)]


def _kind(value: Any) -> str:
    return f"a list of {len(value)}" if isinstance(value, list) else repr(value)[:80]


def _action(path: Path, value: Any) -> UnitActionMapping:
    if not isinstance(value, Mapping):
        raise AgentFileError(f"{path}: 'action' must be an object with env_low and env_high, got {value!r}")
    try:
        return UnitActionMapping.from_json(value)
    except (TypeError, ValueError) as error:
        raise AgentFileError(f"{path}: 'action' is not an action box: {error}") from None


@dataclass(frozen=True)
class AgentFolder:
    """A validated agent folder (see the module docstring); ``kind`` is "linear" or "sb3";
    ``action`` None for an SB3 agent trained before the box was recorded (it acts in the env's)."""

    path: Path
    kind: str
    meta: Mapping[str, Any]
    observation_names: tuple[str, ...]
    action: UnitActionMapping | None
    algo: str

    @classmethod
    def open(cls, path: str | Path) -> AgentFolder:
        """Check the folder ``path`` (or an SB3 ``model.zip`` in it): its files and the meta file.
        FileNotFoundError if it is not an agent folder, AgentFileError if a file is malformed."""
        path = Path(path)
        folder = path.parent if path.suffix == ".zip" else path
        if not folder.is_dir():
            raise FileNotFoundError(f"agent folder {folder} not found")
        linear = (folder / LINEAR_POLICY_FILE).is_file()
        sb3 = (folder / AGENT_FILES["model"]).is_file()
        if linear and sb3:
            raise AgentFileError(f"{folder} holds both a linear agent ({LINEAR_POLICY_FILE}) and an SB3 model "
                                 f"({AGENT_FILES['model']}): keep one agent per folder")
        if not (linear or sb3):
            raise FileNotFoundError(f"{folder} is not an agent folder: it has neither {LINEAR_POLICY_FILE} "
                                    f"(a linear agent) nor {AGENT_FILES['model']} (an SB3 agent)")
        needed = [folder / META_FILE] + ([] if linear else [folder / AGENT_FILES["vecnormalize"]])
        for file in needed:
            if not file.is_file():
                raise FileNotFoundError(f"agent file {file} not found (an agent folder holds {META_FILE} and "
                                        f"{LINEAR_POLICY_FILE if linear else ' and '.join(AGENT_FILES.values())})")
        meta_path = folder / META_FILE
        meta = read_json_object(meta_path, ("observation_names",) + (("action",) if linear else ()))
        names = _strings(meta_path, "observation_names", meta["observation_names"])
        algo = meta.get("algo", "ars" if linear else "sac")
        if not isinstance(algo, str):
            raise AgentFileError(f"{meta_path}: 'algo' must be a string, got {algo!r}")
        algo = algo.lower()
        if not linear and algo not in ALGORITHM_CLASSES:
            raise AgentFileError(f"{meta_path}: 'algo' must be one of {list(ALGORITHM_CLASSES)} for an SB3 agent, "
                                 f"got {algo!r}")
        env_kwargs = meta.get("env_kwargs", {})
        if not isinstance(env_kwargs, Mapping):
            raise AgentFileError(f"{meta_path}: 'env_kwargs' must be an object of env options, got {env_kwargs!r}")
        action = _action(meta_path, meta["action"]) if "action" in meta else None  # None: the env's box
        return cls(folder, "linear" if linear else "sb3", meta, names, action, algo)

    @property
    def name(self) -> str:
        """The agent's benchmark name (``policy_name``)."""
        return policy_name(self.path)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The env options the agent was trained with."""
        return dict(self.meta.get("env_kwargs", {}))

    def evaluation_env_kwargs(self) -> dict[str, Any]:
        """The env options to evaluate the agent with: its training options but the reward and
        episode ones, so that it observes the signals it was trained on and acts in its box."""
        kwargs = {k: v for k, v in self.env_kwargs.items() if k not in _EPISODE_OPTIONS}
        # the training option (it may name signal groups such as "wk_state"), else the expanded names
        kwargs["observation"] = tuple(kwargs.get("observation", self.observation_names))
        return kwargs

    @property
    def sees_road_ahead(self) -> bool:
        """Whether the agent observes a road preview."""
        return any(name.startswith(_PREVIEW_PREFIXES) for name in self.observation_names)

    def files(self) -> tuple[Path, ...]:
        """The agent's files."""
        kept = [META_FILE, LINEAR_POLICY_FILE] if self.kind == "linear" else list(AGENT_FILES.values())
        return tuple(self.path / name for name in kept)

    def digest(self) -> dict[str, str]:
        """file name -> SHA-256 of the agent's files (what a result computed with it depends on)."""
        return {path.name: hashlib.sha256(path.read_bytes()).hexdigest() for path in self.files()}
