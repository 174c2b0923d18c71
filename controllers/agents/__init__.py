"""Trained agents as policies with the controllers' ``predict`` API, and their folders.

``load_agent(env, folder)`` opens any agent folder (``folder.AgentFolder``: the files validated,
malformed ones refused naming the file and key) and returns its policy: a
``LinearAgentPolicy`` (``mr-train-ars``, plain JSON) or an ``SB3AgentPolicy``
(``mr-train-agent``; needs stable-baselines3, and unpickles code: load only folders you trust).
``benchmark_agents`` picks the agents a benchmark runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from controllers.agents.action import UnitActionMapping
from controllers.agents.folder import (AGENT_FILES, LINEAR_POLICY_FILE, META_FILE, SHIPPED_AGENTS,
                                       SHIPPED_AGENTS_FOLDER, AgentFileError, AgentFolder, policy_name,
                                       shipped_agent_folders)
from controllers.agents.linear import LinearAgentPolicy, linear_action
from controllers.agents.sb3 import SB3AgentPolicy

__all__ = ["load_agent", "benchmark_agents", "have_sb3", "AgentFolder", "AgentFileError", "LinearAgentPolicy",
           "SB3AgentPolicy", "UnitActionMapping", "linear_action", "policy_name", "shipped_agent_folders",
           "AGENT_FILES", "LINEAR_POLICY_FILE", "META_FILE", "SHIPPED_AGENTS", "SHIPPED_AGENTS_FOLDER"]


def load_agent(env: Any, path: str | Path | AgentFolder, **options: Any) -> Any:
    """The policy of the agent folder ``path`` on ``env``: a ``LinearAgentPolicy`` or an
    ``SB3AgentPolicy`` (``options``: its keywords, e.g. ``device``)."""
    folder = path if isinstance(path, AgentFolder) else AgentFolder.open(path)
    if folder.kind == "linear":
        return LinearAgentPolicy(env, path=folder.path)
    return SB3AgentPolicy(env, path=folder.path, **options)


def have_sb3() -> bool:
    """Whether stable-baselines3 (the "rl" extra) is installed, which SB3 agents need."""
    return find_spec("stable_baselines3") is not None


def benchmark_agents(folders: Sequence[str | Path] | None, *, shipped: bool = False) -> dict[str, AgentFolder]:
    """name -> folder of the agents a benchmark runs, in order. ``shipped``: ``folders`` are the
    shipped agents, and those whose files are absent, or SB3 ones without stable-baselines3,
    are left out (the SB3 agents join when the rl extra is installed). Otherwise every folder
    must be an agent the benchmark can run: a missing folder, one that is not an agent, a
    malformed one or an SB3 agent without stable-baselines3 raises (FileNotFoundError,
    AgentFileError or ValueError), as do two folders of the same name."""
    chosen: dict[str, AgentFolder] = {}
    for path in folders or ():
        try:
            folder = AgentFolder.open(path)
        except FileNotFoundError:
            if shipped:
                continue
            raise
        if folder.kind == "sb3" and not have_sb3():
            if shipped:
                continue
            raise ValueError(f"{folder.path} is an SB3 agent, which needs stable-baselines3: "
                             'pip install "mr-suspension-env[rl]"')
        if folder.name in chosen:
            raise ValueError(f"two agent folders share the name {folder.name!r}: {chosen[folder.name].path} and "
                             f"{folder.path}; rename one")
        chosen[folder.name] = folder
    return chosen
