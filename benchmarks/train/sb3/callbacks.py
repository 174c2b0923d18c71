"""The run state of a training session and the SB3 callbacks that read and update it.

:class:`RunState` is what a session knows beyond its :class:`~benchmarks.train.sb3.config.TrainingConfig`:
the session index, its start time, the wall time of earlier sessions, the best held-out
evaluation and the evaluation history (both restored from a checkpoint on ``--resume``).
The callbacks count in env steps (``num_timesteps``), so a resumed run keeps its cadence:

* :class:`HeldOutEvalCallback`: SB3's ``EvalCallback`` on the same held-out roads every time,
  saving the VecNormalize statistics that belong to a new best model;
* :class:`CheckpointEveryCallback`: atomic checkpoints (:func:`save_checkpoint`), the last two kept;
* :class:`WallClockCallback`: stops the session after a wall time.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from benchmarks.train.sb3.models import freeze_log_std

__all__ = ["RunState", "FreezeLogStd", "HeldOutEvalCallback", "CheckpointEveryCallback", "WallClockCallback",
           "save_checkpoint", "list_checkpoints", "atomic_save"]


@dataclass
class RunState:
    """Mutable state of one training session (module docstring)."""

    session: int = 0
    started: float = field(default_factory=time.time)
    wall_before: float = 0.0
    best: dict[str, Any] | None = None
    evaluations: dict[str, list[Any]] | None = None
    time_limited: bool = False

    @classmethod
    def from_marker(cls, marker: dict[str, Any] | None) -> RunState:
        """A new session's state: the first one's, or the one after checkpoint ``marker``."""
        if marker is None:
            return cls()
        return cls(session=int(marker["session"]) + 1, wall_before=float(marker["wall_time_s"]),
                   best=marker.get("best"), evaluations=marker.get("evaluations"))

    def wall_time(self) -> float:
        """Wall time of the run so far [s] (earlier sessions included)."""
        return self.wall_before + (time.time() - self.started)


def atomic_save(save: Callable[[str], Any], path: Path) -> None:
    """Call ``save(tmp)`` into a hidden temporary file beside ``path``, then rename it (SB3 may
    append ``.zip`` to the name it is given)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        save(str(tmp))
        produced = tmp if tmp.exists() else Path(str(tmp) + ".zip")
        os.replace(produced, path)
    finally:
        for leftover in (tmp, Path(str(tmp) + ".zip")):
            leftover.unlink(missing_ok=True)


def _history(evaluation: EvalCallback | None) -> dict[str, list[Any]] | None:
    if evaluation is None or not evaluation.evaluations_timesteps:
        return None
    history = {"timesteps": [int(t) for t in evaluation.evaluations_timesteps],
               "results": [[float(x) for x in r] for r in evaluation.evaluations_results],
               "ep_lengths": [[int(x) for x in r] for r in evaluation.evaluations_length]}
    a_w = getattr(evaluation, "evaluations_a_w", None)
    if a_w:
        history["a_w"] = [[float(x) for x in r] for r in a_w]
    return history


def save_checkpoint(model: BaseAlgorithm, folder: Path, state: RunState,
                    evaluation: EvalCallback | None = None) -> Path:
    """Write checkpoint ``ckpt_<steps>`` (model zip, VecNormalize pickle, off-policy the replay
    buffer, then the marker JSON that makes it complete) and delete all but the last two."""
    steps = int(model.num_timesteps)
    stem = folder / f"ckpt_{steps}"
    atomic_save(model.save, stem.with_suffix(".zip"))
    vecnormalize = model.get_vec_normalize_env()
    if vecnormalize is not None:
        atomic_save(vecnormalize.save, folder / f"ckpt_{steps}_vecnormalize.pkl")
    if getattr(model, "replay_buffer", None) is not None:
        atomic_save(model.save_replay_buffer, folder / f"ckpt_{steps}_replay_buffer.pkl")  # type: ignore[attr-defined]
    marker = {"timesteps": steps, "session": state.session, "best": state.best,
              "wall_time_s": state.wall_time(), "evaluations": _history(evaluation) or state.evaluations}
    atomic_save(lambda p: Path(p).write_text(json.dumps(marker) + "\n"), stem.with_suffix(".json"))
    for old in list_checkpoints(folder)[:-2]:
        for suffix in (".zip", "_vecnormalize.pkl", "_replay_buffer.pkl", ".json"):
            Path(f"{old}{suffix}").unlink(missing_ok=True)
    return stem


def list_checkpoints(folder: Path) -> list[Path]:
    """Stems of the complete checkpoints (those with a marker), oldest first."""
    if not folder.is_dir():
        return []
    stems = []
    for marker in folder.glob("ckpt_*.json"):
        try:
            steps = int(marker.stem.split("_")[1])
        except (IndexError, ValueError):
            continue
        stems.append((steps, folder / marker.stem))
    return [stem for _, stem in sorted(stems)]


class HeldOutEvalCallback(EvalCallback):
    """``EvalCallback`` every ``every`` env steps on the roads of ``seed`` (re-seeded each time);
    a new run is also evaluated at its first step (a warm start is a candidate too). Besides the
    returns it records each held-out episode's a_w (``evaluations_a_w``), the benchmark's metric."""

    def __init__(self, every: int, seed: int, state: RunState, **kwargs: Any) -> None:
        super().__init__(eval_freq=1, **kwargs)
        self.every, self.seed, self.state, self.done_index = every, seed, state, -1
        self.evaluations_a_w: list[list[float]] = []
        self._episode_a_w: list[float] = []
        if state.best:
            self.best_mean_reward = float(state.best["mean_reward"])
        if state.evaluations:
            self.evaluations_timesteps = list(state.evaluations["timesteps"])
            self.evaluations_results = [list(r) for r in state.evaluations["results"]]
            self.evaluations_length = [list(r) for r in state.evaluations["ep_lengths"]]
            self.evaluations_a_w = [list(r) for r in state.evaluations.get("a_w", [])]

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            metrics = locals_["info"].get("episode_metrics") or {}
            if "body_acc_wk_rms" in metrics:
                self._episode_a_w.append(float(metrics["body_acc_wk_rms"]))

    def _init_callback(self) -> None:
        super()._init_callback()
        self.done_index = self.num_timesteps // self.every if self.num_timesteps else -1

    def _on_step(self) -> bool:
        index = self.num_timesteps // self.every
        if index <= self.done_index:
            return True
        self.done_index = index
        self.eval_env.seed(self.seed)
        best = self.best_mean_reward
        self._episode_a_w = []
        keep_going = super()._on_step()
        self.evaluations_a_w.append(self._episode_a_w[: self.n_eval_episodes])
        if self._episode_a_w:
            mean_a_w = float(np.mean(self.evaluations_a_w[-1]))
            self.logger.record("eval/mean_a_w", mean_a_w)
            if self.verbose:
                print(f"Eval num_timesteps={self.num_timesteps}, mean a_w={mean_a_w:.4f} m/s^2")
        if self.best_mean_reward > best and self.best_model_save_path is not None:
            vecnormalize = self.model.get_vec_normalize_env()
            if vecnormalize is not None:
                atomic_save(vecnormalize.save, Path(self.best_model_save_path) / "best_vecnormalize.pkl")
            self.state.best = {"timesteps": int(self.num_timesteps), "mean_reward": float(self.best_mean_reward)}
        self.state.evaluations = _history(self)
        return keep_going


class CheckpointEveryCallback(BaseCallback):
    """:func:`save_checkpoint` into ``folder`` every ``every`` env steps."""

    def __init__(self, every: int, folder: Path, state: RunState,
                 evaluation: EvalCallback | None = None) -> None:
        super().__init__()
        self.every, self.folder, self.state, self.evaluation = every, folder, state, evaluation
        self.done_index = -1

    def _init_callback(self) -> None:
        self.done_index = self.num_timesteps // self.every

    def _on_step(self) -> bool:
        index = self.num_timesteps // self.every
        if index > self.done_index:
            self.done_index = index
            save_checkpoint(self.model, self.folder, self.state, self.evaluation)
        return True


class WallClockCallback(BaseCallback):
    """Stops training once the session has run ``minutes`` (``state.time_limited`` is then set)."""

    def __init__(self, minutes: float, state: RunState) -> None:
        super().__init__()
        self.deadline, self.state = state.started + 60.0 * minutes, state

    def _on_step(self) -> bool:
        if time.time() < self.deadline:
            return True
        self.state.time_limited = True
        return False


class FreezeLogStd(BaseCallback):
    """Hold the policy's exploration std fixed at ``exp(log_std_init)`` (no gradient reaches
    ``log_std``): the trainer's ``freeze_log_std`` as a callback, for rl_zoo3's ``callback`` entry
    (``benchmarks.train.sb3.callbacks.FreezeLogStd``)."""

    def _on_training_start(self) -> None:
        freeze_log_std(self.model)

    def _on_step(self) -> bool:
        return True
