"""Open-loop playback: a given current sequence, one current per control period."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.validation import check_array

from .base import Controller, check_observations

__all__ = ["OpenLoopPolicy"]


class OpenLoopPolicy(Controller):
    """Plays a fixed sequence of currents [A], one per step, whatever the observation.

    ``currents``: (n_steps,), the same sequence for every batch row, or (n_envs, n_steps), one
    per row (a batch of n_envs observations); finite, in [0, damper.max_current]. Each row keeps
    its own step counter: ``episode_start`` (or ``reset()``) sends a row back to the start, and
    asking a row for more than n_steps currents raises RuntimeError.

    Unlike the laws, the actions are float64, so that the env applies the sequence unrounded
    (the env accepts float64 actions; float32 would round each current by up to 6e-8 relative).
    Used to replay an offline optimum (``mr_suspension_env.optimal``) through the env.
    """

    state_init = {"step": 0.0}

    def __init__(self, env: Any, currents: Any) -> None:
        super().__init__(env)
        sequence = check_array("currents", currents, ndim=(1, 2))
        if sequence.shape[-1] == 0 or sequence.size == 0:
            raise ValueError(f"currents must hold at least one step, got shape {sequence.shape}")
        if np.any(sequence < 0.0) or np.any(sequence > self.max_current):
            raise ValueError(f"currents must lie in [0, {self.max_current}] A, got values in "
                             f"[{sequence.min()!r}, {sequence.max()!r}]")
        self.currents: NDArray[np.float64] = sequence.copy()
        self.currents.setflags(write=False)
        self.n_steps = int(sequence.shape[-1])

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float64], Any]:
        """The next current of each row, (1,) for one observation or (n, 1) for a batch,
        float64 [A]; ``state`` is returned unchanged."""
        obs, single = check_observations(observation, self.observation_names)
        n = obs.shape[0]
        if self.currents.ndim == 2 and n != self.currents.shape[0]:
            raise ValueError(f"currents has {self.currents.shape[0]} rows (one per env) but the "
                             f"batch has {n} observations")
        if n != self._batch_size:
            self._allocate(n)
        if episode_start is not None:
            self._reset_rows(self._start_mask(episode_start, n))
        step = self._state["step"].astype(np.intp)
        if np.any(step >= self.n_steps):
            row = int(np.argmax(step >= self.n_steps))
            raise RuntimeError(f"OpenLoopPolicy: row {row} has played all {self.n_steps} currents "
                               "of its sequence; start a new episode (episode_start or reset())")
        if self.currents.ndim == 1:
            action = self.currents[step].reshape(n, 1)
        else:
            action = self.currents[np.arange(n), step].reshape(n, 1)
        self._state["step"] += 1.0
        assert self._fresh is not None
        self._fresh[:] = False
        return (action[0] if single else action), state

    def gains(self) -> dict[str, Any]:
        return {"n_steps": self.n_steps}
