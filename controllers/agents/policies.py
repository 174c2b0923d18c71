"""SB3 policy classes of this project's agents, importable wherever a saved model is loaded.

:class:`PrivilegedCriticPolicy` is PPO's actor-critic with an asymmetric view: the critic (a
baseline only, used in training) sees the whole observation, the actor only some of its columns
(e.g. not the road preview, or not the Wk filter states). The other columns reach the actor as
zeros, so its action does not depend on them; a deployed agent still takes the whole
observation (the env must observe those signals, whose values it ignores).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["ColumnMask", "PrivilegedCriticPolicy", "actor_columns"]


def actor_columns(observation_names: Sequence[str], actor_observation: Sequence[str]) -> tuple[int, ...]:
    """Columns of ``observation_names`` (entries such as ``wk_state_3``) that belong to the
    signals or groups ``actor_observation``; ValueError naming any that are not observed."""
    def group(entry: str) -> str:
        head, _, tail = entry.rpartition("_")
        return head if head and tail.isdigit() else entry

    chosen = tuple(k for k, entry in enumerate(observation_names)
                   if entry in actor_observation or group(entry) in actor_observation)
    observed = {entry for entry in observation_names} | {group(e) for e in observation_names}
    missing = [name for name in actor_observation if name not in observed]
    if missing or not chosen:
        raise ValueError(f"the actor's observation {list(actor_observation)} must be observed signals; "
                         f"{missing or 'none'} are not among {list(observation_names)}")
    return chosen


class ColumnMask(BaseFeaturesExtractor):
    """The flattened observation with the columns outside ``columns`` set to zero."""

    def __init__(self, observation_space: spaces.Box, columns: Sequence[int]) -> None:
        size = int(np.prod(observation_space.shape))
        super().__init__(observation_space, features_dim=size)
        mask = th.zeros(size)
        mask[list(columns)] = 1.0
        self.register_buffer("mask", mask)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return th.flatten(observations, start_dim=1) * self.mask


class PrivilegedCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` whose actor sees ``actor_columns`` only and whose critic sees all
    (separate feature extractors; see the module docstring)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, lr_schedule: Any, *,
                 actor_columns: Sequence[int], **kwargs: Any) -> None:
        self.actor_columns = tuple(int(c) for c in actor_columns)
        if kwargs.pop("share_features_extractor", False):
            raise ValueError("PrivilegedCriticPolicy gives the actor and the critic their own features")
        super().__init__(observation_space, action_space, lr_schedule, share_features_extractor=False, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        self.pi_features_extractor = ColumnMask(self.observation_space, self.actor_columns)  # type: ignore[arg-type]
        self.features_extractor = self.pi_features_extractor
        super()._build(lr_schedule)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("share_features_extractor", None)
        return {**data, "actor_columns": self.actor_columns}
