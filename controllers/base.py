"""The policy API shared by every controller: SB3's ``predict`` over named observations.

A controller is built from an environment (``Controller(env, *, gains...)``). It reads the
env's public description once, from ``env.unwrapped`` (a Gymnasium env, wrapped or not, single
or vector), from ``get_attr`` (an SB3 ``VecEnv``), or from any object with the four attributes
(e.g. an :class:`EnvDescription`):

* ``observation_names`` -- the names of the observation entries, in order;
* ``control_dt``        -- the control period [s];
* ``damper``            -- the damper model (``force``, ``dforce_dv``, ``current_for_force`` ...);
* ``params``            -- the nominal ``QuarterCarParams``.

It never reads the plant's hidden state: everything it knows at run time comes through the
observation passed to ``predict``.

``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``
has Stable-Baselines3's signature, so ``evaluate_policy(controller, env)`` works unchanged:

* one observation of shape (obs_dim,) gives an action of shape (1,); a batch (n, obs_dim) gives
  (n, 1); float32 currents [A] in [0, damper.max_current];
* controllers with internal states (integrators, the previous deflection) keep one per batch row.
  They are allocated on first use for that batch size; **a call with another batch size
  re-initialises every row** (a new episode everywhere). A single observation is a batch of 1.
  Rows where ``episode_start`` is true (a bool, or an array of n bools) are reset before the
  step; ``reset()`` resets every row;
* ``state`` (SB3's recurrent state) is returned unchanged; ``deterministic`` is ignored (every
  law here is deterministic);
* non-finite observations (NaN or inf) or a wrong shape raise ``ValueError``.

Episode starts: SB3's VecEnvs reset a finished sub-env inside the step, so ``episode_start`` is
the ``dones`` of the last step (what ``evaluate_policy`` passes). Gymnasium's vector envs with
the default NEXT_STEP autoreset return the reset observation one step later: pass
``episode_start = terminated | truncated`` of the step *before* the last one (the step after an
episode's end ignores the action and returns the new episode's first observation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.damper import Damper
from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.validation import check_nonnegative, check_positive, check_real

__all__ = ["Controller", "EnvDescription", "describe_env", "check_gain", "check_choice",
           "check_observations", "observation_names_of"]

_DESCRIPTION_FIELDS = ("observation_names", "control_dt", "damper", "params")


@dataclass(frozen=True)
class EnvDescription:
    """What a controller may know about an env (all public, read once at construction).

    Attributes
    ----------
    observation_names : tuple of str
        Names of the observation entries, in order.
    control_dt : float
        Control period [s].
    damper : Damper
        The damper model.
    params : QuarterCarParams
        The nominal plant parameters.
    preview_offsets : tuple of float
        Times [s] ahead of the observation's preview entries (empty without preview).
    """

    observation_names: tuple[str, ...]
    control_dt: float
    damper: Damper
    params: QuarterCarParams
    preview_offsets: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        names = self.observation_names
        if isinstance(names, str) or not isinstance(names, Sequence) \
                or not all(isinstance(name, str) for name in names):
            raise TypeError(f"observation_names must be a sequence of str, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"observation_names has duplicates: {names!r}")
        object.__setattr__(self, "observation_names", tuple(names))
        object.__setattr__(self, "control_dt", check_gain("control_dt", self.control_dt, positive=True))
        if not isinstance(self.damper, Damper):
            raise TypeError(f"damper must be a mr_suspension_env Damper, got {type(self.damper).__name__}")
        if not isinstance(self.params, QuarterCarParams):
            raise TypeError(f"params must be a QuarterCarParams, got {type(self.params).__name__}")


def describe_env(env: Any) -> EnvDescription:
    """The public description of ``env``: a Gymnasium env or the native vector env (through
    ``unwrapped``), a Gymnasium Sync/AsyncVectorEnv or an SB3 ``VecEnv`` (through ``get_attr``,
    first sub-env), or any object with the attributes ``observation_names``, ``control_dt``,
    ``damper`` and ``params``."""
    if isinstance(env, EnvDescription):
        return env
    base = getattr(env, "unwrapped", env)
    for source in (base, env):
        if all(hasattr(source, name) for name in _DESCRIPTION_FIELDS):
            return EnvDescription(*(getattr(source, name) for name in _DESCRIPTION_FIELDS),
                                  preview_offsets=tuple(getattr(source, "preview_offsets", ())))
    get_attr = getattr(env, "get_attr", None)
    if callable(get_attr):
        try:  # SB3 VecEnv (DummyVecEnv, SubprocVecEnv, ...): get_attr(name, indices)
            values = [get_attr(name, indices=[0])[0] for name in _DESCRIPTION_FIELDS]
        except TypeError:  # Gymnasium's Sync/AsyncVectorEnv: get_attr(name), one per sub-env
            try:
                values = [get_attr(name)[0] for name in _DESCRIPTION_FIELDS]
            except AttributeError:
                values = None
        except AttributeError:
            values = None
        if values is not None:
            try:
                offsets = get_attr("preview_offsets", indices=[0])[0]
            except TypeError:
                offsets = get_attr("preview_offsets")[0]
            except AttributeError:
                offsets = ()
            return EnvDescription(*values, preview_offsets=tuple(offsets))
    raise TypeError(
        f"cannot read the public description ({', '.join(_DESCRIPTION_FIELDS)}) from "
        f"{type(env).__name__}: pass an MRQuarterCar env (wrapped or not, single or vector), an SB3 "
        f"VecEnv of them, or an EnvDescription")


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


def check_gain(name: str, value: object, *, positive: bool = False, nonnegative: bool = True,
               maximum: float | None = None) -> float:
    """``value`` as a float if it is a finite real number (>= 0 unless ``nonnegative=False``,
    > 0 with ``positive=True``, <= ``maximum`` if given); else raise naming ``name``:
    ``TypeError`` for a non-number (bool included), ``ValueError`` for a bad value (the
    convention of ``mr_suspension_env.validation``, which does the checking)."""
    if positive:
        return check_positive(name, value, high=maximum)
    if nonnegative:
        return check_nonnegative(name, value, high=maximum)
    return check_real(name, value, high=maximum)


def check_observations(observation: Any, names: Sequence[str]) -> tuple[NDArray[np.float64], bool]:
    """One observation (k,) or a batch (n, k) with entries ``names`` as a float64 (n, k) array,
    and whether it was a single one; a wrong shape or a non-finite entry raises ValueError."""
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    if single:
        obs = obs[None, :]
    if obs.ndim != 2 or obs.shape[1] != len(names):
        raise ValueError(f"observation must have shape ({len(names)},) or (n, {len(names)}) "
                         f"(entries {list(names)}), got {np.shape(observation)}")
    if not np.all(np.isfinite(obs)):
        rows, cols = np.nonzero(~np.isfinite(obs))
        raise ValueError(f"observation must be finite; got {obs[rows[0], cols[0]]!r} in row {rows[0]}, "
                         f"entry {names[cols[0]]!r}")
    return obs, single


def check_choice(name: str, value: object, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``, else ``ValueError`` naming ``name``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


class Controller:
    """Base of the semi-active laws (see the module docstring for the ``predict`` contract).

    Subclasses set ``required_signals`` (the observation entries they read), optionally
    ``state_init`` (name -> initial value of each per-row internal state, held in
    ``self._state[name]`` as float64 arrays of the batch size), and implement
    ``_currents(columns) -> (n,)`` from a dict of the required observation columns (float64).

    Attributes
    ----------
    observation_names, control_dt, damper, params (the nominal model), max_current :
        Read once from the env at construction.
    """

    #: Observation signals the law reads.
    required_signals: ClassVar[tuple[str, ...]] = ()
    #: Per-row internal states and their initial values (reset values).
    state_init: ClassVar[dict[str, float]] = {}

    def __init__(self, env: Any) -> None:
        task = getattr(getattr(env, "unwrapped", env), "task", None)
        if getattr(task, "action", "current") != "current":
            raise ValueError(f"{type(self).__name__} commands the damper current, but the env's action is "
                             f"{task.action!r}: make the env with action='current' (the default)")
        description = describe_env(env)
        self.observation_names: tuple[str, ...] = description.observation_names
        self.control_dt: float = description.control_dt
        self.damper: Damper = description.damper
        self.params: QuarterCarParams = description.params
        self.preview_offsets: tuple[float, ...] = description.preview_offsets
        self.max_current: float = float(self.damper.max_current)
        self.obs_dim = len(self.observation_names)
        self._columns = self._find_columns(self.required_signals)
        # the largest float32 not above max_current (so a clipped action is never "clipped" again)
        high = np.float32(self.max_current)
        self._action_high = high if float(high) <= self.max_current else np.nextafter(high, np.float32(0))
        self._state_init: dict[str, float] = dict(self.state_init)
        self._state: dict[str, NDArray[np.float64]] = {}
        self._fresh: NDArray[np.bool_] | None = None  # rows at the first step of their episode
        self._batch_size: int | None = None

    # -- construction helpers ----------------------------------------------------------------
    def _find_columns(self, signals: Sequence[str]) -> dict[str, int]:
        missing = [name for name in signals if name not in self.observation_names]
        if missing:
            needed = tuple(self.observation_names) + tuple(missing)
            raise ValueError(
                f"{type(self).__name__} needs the observation signal(s) {missing} but the env observes "
                f"only {list(self.observation_names)}. Add them with the env's observation= argument, "
                f"e.g. gym.make('MRQuarterCar-v0', observation={needed!r})")
        return {name: self.observation_names.index(name) for name in signals}

    # -- the SB3 policy API --------------------------------------------------------------------
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """Currents [A] for one observation (obs_dim,) -> (1,) or a batch (n, obs_dim) -> (n, 1),
        float32 in [0, max_current]; ``state`` is returned unchanged. See the module docstring."""
        obs, single = check_observations(observation, self.observation_names)
        n = obs.shape[0]
        if n != self._batch_size:
            self._allocate(n)
        if episode_start is not None:
            self._reset_rows(self._start_mask(episode_start, n))
        currents = self._currents({name: obs[:, k] for name, k in self._columns.items()})
        assert self._fresh is not None
        self._fresh[:] = False
        if not np.all(np.isfinite(currents)):  # cannot happen for finite observations; guard anyway
            raise FloatingPointError(f"{type(self).__name__} computed a non-finite current: {currents!r}")
        action = np.clip(currents, 0.0, self.max_current)
        action = np.minimum(action.astype(np.float32), self._action_high).reshape(n, 1)
        return (action[0] if single else action), state

    def reset(self) -> None:
        """Start a new episode in every row (internal states back to their initial values)."""
        if self._batch_size is not None:
            self._reset_rows(np.ones(self._batch_size, dtype=np.bool_))

    @property
    def batch_size(self) -> int | None:
        """Number of rows of the internal state (None before the first ``predict``)."""
        return self._batch_size

    # -- internal state ------------------------------------------------------------------------
    def _allocate(self, n: int) -> None:
        self._batch_size = n
        self._state = {name: np.full(n, value, dtype=np.float64) for name, value in self._state_init.items()}
        self._fresh = np.ones(n, dtype=np.bool_)

    def _reset_rows(self, rows: NDArray[np.bool_]) -> None:
        if not rows.any():
            return
        for name, value in self._state_init.items():
            self._state[name][rows] = value
        assert self._fresh is not None
        self._fresh[rows] = True

    @staticmethod
    def _start_mask(episode_start: Any, n: int) -> NDArray[np.bool_]:
        mask = np.asarray(episode_start)
        if mask.dtype.kind not in "biu":
            raise ValueError(f"episode_start must be a bool or an array of {n} bools, got {episode_start!r}")
        mask = mask.astype(np.bool_)
        if mask.ndim == 0:
            return np.full(n, bool(mask))
        if mask.shape != (n,):
            raise ValueError(f"episode_start must be a bool or have shape ({n},), got shape {mask.shape}")
        return mask

    def _state_view(self, name: str) -> NDArray[np.float64] | None:
        """A copy of a per-row internal state (None before the first ``predict``)."""
        value = self._state.get(name)
        return None if value is None else value.copy()

    # -- the law -------------------------------------------------------------------------------
    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _on_off(self, high: NDArray[np.bool_]) -> NDArray[np.float64]:
        """max_current where ``high`` else 0 A (the damper's hardest and softest settings)."""
        return np.where(high, self.max_current, 0.0)

    def _realise(self, desired_force: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """The current whose force at deflection rate v is nearest the desired force: the
        damper's exact inverse, clipped to [0, max_current]."""
        return np.asarray(self.damper.current_for_force(desired_force, v), dtype=np.float64).reshape(v.shape)

    def __repr__(self) -> str:
        gains = ", ".join(f"{k}={v!r}" for k, v in self.gains().items())
        return f"{type(self).__name__}({gains})"

    def gains(self) -> dict[str, Any]:
        """The law's settings (the keyword arguments it was built with)."""
        return {}
