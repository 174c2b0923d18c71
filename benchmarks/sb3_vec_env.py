"""SB3VecEnvAdapter: the native batched MRQuarterCarVectorEnv as a Stable-Baselines3 ``VecEnv``.

Stable-Baselines3 cannot take a Gymnasium ``VectorEnv``; this thin adapter gives it one batched
simulation of ``num_envs`` cars with SB3's conventions:

* the vector env runs in ``SAME_STEP`` autoreset mode: an ending step resets the sub-env inside
  the step and returns the first observation of its next episode; the true last observation is
  ``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` is
  ``truncated and not terminated``, and ``dones = terminated | truncated``;
* ``reset()`` returns the observations only (the reset infos are in ``reset_infos``);
* ``seed(seed)`` takes effect at the next ``reset()``: sub-env i then gets seed + i
  (SB3 semantics); see :meth:`SB3VecEnvAdapter.reset` for resets without a new seed;
* ``infos`` is a list of one dict per sub-env, made from the vector env's dict of arrays: the
  per-env scalars (``body_acc``, ``deflection``, ``tire_force``, ``current``, ``road_height``,
  ``time``, the ``reward_<term>`` values, ``action_clipped``, ``clipped_actions``,
  ``non_finite_state``) and, on the final step of an episode, ``episode_metrics`` (a dict of
  floats, as the single env's). On a final step these are the values of that last step, not of
  the reset that followed, exactly like the single env's final info;
* the spaces are the single-env spaces.

**Action rescaling.** The agent acts in ``Box(-1, 1, (1,), float32)``; the adapter maps an
action a linearly to the current I = (a + 1) / 2 * I_max [A] (I_max = 3 A: -1 -> 0 A,
0 -> 1.5 A, 1 -> 3 A) after clipping a to [-1, 1]. The adapter owns this mapping, so a model
trained on it (and saved) acts in [-1, 1]; :func:`action_to_current` and
:func:`current_to_action` are the mapping for policies that replay such a model on the plain env.

**Training roads.** The vector env takes one road per sub-env and draws a new realisation of
that road every episode (from the sub-env's own seeded generator). :func:`training_roads` spreads
``num_envs`` sub-envs over ISO 8608 classes B, C and D and speeds from 10 to 30 m/s, so every
batch of transitions mixes all of them (num_envs = 16: classes B, C, D in turn, speeds
10, 14, 18, 22, 26, 30 m/s).

**Wk comfort (training reward shaping).** The env's comfort cost is the unweighted (z_s'')^2,
but the benchmark scores the ISO 2631-1 Wk-weighted a_w, which weighs the body resonance
(about 1.2 Hz, |Wk| about 0.48) four times less in power than 4-12 Hz (|Wk| about 1). With
``comfort="wk"`` the adapter replaces the env's comfort term of each reward by
``-w_comfort * a_wk^2``, a_wk being the body acceleration at the end of the control period passed
through a causal digital Wk filter at the control rate (:func:`wk_control_rate_sos`; its state
restarts at zero with each episode). The ``reward_<term>`` infos stay the env's; the weighted
term is ``infos[i]["reward_comfort_wk"]``. ``comfort="env"`` (the default) keeps the env's reward.

**Reward scale.** ``reward_scale`` multiplies each sub-env's reward (and the ``reward_<term>``
infos are left as the env's): ``None`` (1), a sequence of num_envs factors, or ``"road"``, which
divides by the road-velocity PSD G0 = (2 pi n0)^2 Gd(n0) V of the sub-env's ISO road relative to
class C at 20 m/s, so that smooth slow roads weigh as much as rough fast ones (the comfort cost
of a linear car grows in proportion to G0).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from mr_suspension_env.roads import ISO8608, Road, make_road
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

__all__ = [
    "SB3VecEnvAdapter",
    "wk_control_rate_sos",
    "training_roads",
    "action_to_current",
    "current_to_action",
    "TRAINING_CLASSES",
    "TRAINING_SPEED_RANGE",
]

#: ISO 8608 classes of the training roads.
TRAINING_CLASSES: tuple[str, ...] = ("B", "C", "D")
#: Range of training speeds [m/s] (36 to 108 km/h).
TRAINING_SPEED_RANGE: tuple[float, float] = (10.0, 30.0)

# vector-env info keys that are not per-env scalars
_SPECIAL_KEYS = frozenset({"final_obs", "final_info", "episode_metrics"})


def training_roads(num_envs: int, classes: Sequence[str] = TRAINING_CLASSES,
                   speeds: tuple[float, float] = TRAINING_SPEED_RANGE) -> list[ISO8608]:
    """One ISO 8608 road per sub-env, covering ``classes`` x ``speeds``.

    Sub-env i drives class ``classes[i % len(classes)]`` at speed
    ``lo + (hi - lo) * (i // len(classes)) / (ceil(num_envs / len(classes)) - 1)`` [m/s]
    (``lo`` for a single speed slot): each group of ``len(classes)`` consecutive sub-envs shares
    a speed, and the speeds are evenly spread from lo to hi.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    if not classes:
        raise ValueError("classes must name at least one ISO 8608 class")
    lo, hi = (float(s) for s in speeds)
    if not (0.0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"speeds must be (lo, hi) with 0 < lo <= hi, got {speeds!r}")
    slots = math.ceil(num_envs / len(classes))
    roads = []
    for i in range(int(num_envs)):
        slot = i // len(classes)
        speed = lo if slots == 1 else lo + (hi - lo) * slot / (slots - 1)
        roads.append(ISO8608(classes[i % len(classes)], speed=speed))
    return roads


def action_to_current(action: Any, max_current: float) -> NDArray[np.float32]:
    """The agent's action a in [-1, 1] (clipped to it) as a current (a + 1) / 2 * max_current [A]."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.clip((a + 1.0) * (0.5 * max_current), 0.0, max_current).astype(np.float32)


def current_to_action(current: Any, max_current: float) -> NDArray[np.float32]:
    """The inverse of :func:`action_to_current`: 2 I / max_current - 1, clipped to [-1, 1]."""
    i = np.asarray(current, dtype=np.float64)
    return np.clip(2.0 * i / max_current - 1.0, -1.0, 1.0).astype(np.float32)


def wk_control_rate_sos(dt: float) -> NDArray[np.float64]:
    """Second-order sections of a causal Wk filter at sample interval ``dt`` (e.g. 5 ms).

    ISO 2631-1 Wk without its 100 Hz band-limiting low-pass (which cannot be placed below the
    Nyquist frequency at 200 Hz, and is above 0.99 up to 20 Hz): high-pass H_h (0.4 Hz),
    acceleration-velocity transition H_t (12.5 Hz) and upward step H_s (2.37/3.35 Hz), each
    pre-warped at its corners and discretised with the bilinear transform. At 5 ms it follows the
    analog |Wk| within 2 % from 0.5 to 20 Hz (7 % at 31.5 Hz) (the band that carries the body acceleration).
    """
    from scipy import signal

    fs = 1.0 / float(dt)
    f1, q1, f3, f4, q4, f5, q5, f6, q6 = 0.4, 1.0 / math.sqrt(2.0), 12.5, 12.5, 0.63, 2.37, 0.91, 3.35, 0.91
    w1, w3, w4, w5, w6 = (2.0 * fs * math.tan(math.pi * f / fs) for f in (f1, f3, f4, f5, f6))
    sections = [
        ([1.0, 0.0, 0.0], [1.0, w1 / q1, w1 ** 2]),                                        # H_h
        ([0.0, 1.0 / w3, 1.0], [1.0 / w4 ** 2, 1.0 / (q4 * w4), 1.0]),                      # H_t
        ([(w5 / w6) ** 2 / w5 ** 2, (w5 / w6) ** 2 / (q5 * w5), (w5 / w6) ** 2],
         [1.0 / w6 ** 2, 1.0 / (q6 * w6), 1.0]),                                            # H_s
    ]
    sos = []
    for b, a in sections:
        bz, az = signal.bilinear(b, a, fs)
        bz, az = np.pad(bz, (3 - len(bz), 0)), np.pad(az, (3 - len(az), 0))
        sos.append(np.concatenate([bz / az[0], az / az[0]]))
    return np.array(sos)


class _StreamingSOS:
    """Direct-form-II-transposed second-order sections over a batch of independent signals."""

    def __init__(self, sos: NDArray[np.float64], n: int) -> None:
        self.sos = np.asarray(sos, dtype=np.float64)
        self.z = np.zeros((len(self.sos), 2, n))

    def reset(self, rows: NDArray[np.bool_] | slice = slice(None)) -> None:
        self.z[:, :, rows] = 0.0

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        y = np.asarray(x, dtype=np.float64)
        for k, (b0, b1, b2, _, a1, a2) in enumerate(self.sos):
            z0, z1 = self.z[k]
            out = b0 * y + z0
            self.z[k, 0] = b1 * y - a1 * out + z1
            self.z[k, 1] = b2 * y - a2 * out
            y = out
        return y


def _road_scale(road: Road) -> float:
    """1 / (G0 / G0 of class C at 20 m/s) for an ISO 8608 road of waviness 2, else 1."""
    if isinstance(road, ISO8608):
        reference = ISO8608("C", speed=20.0)
        return (reference.gd_n0 * reference.speed) / (road.gd_n0 * road.speed)
    return 1.0


class SB3VecEnvAdapter(VecEnv):
    """``num_envs`` quarter cars in one :class:`MRQuarterCarVectorEnv` (SAME_STEP autoreset),
    as an SB3 ``VecEnv`` acting in [-1, 1] (see the module docstring for every convention).

    Parameters
    ----------
    num_envs : int or MRQuarterCarVectorEnv
        Number of sub-envs (a vector env is built), or an existing vector env in ``SAME_STEP``
        autoreset mode to adapt (then ``road`` and ``env_kwargs`` must not be given).
    road : Road, str, sequence of them, or None
        Road of every sub-env, or one per sub-env; ``None``: :func:`training_roads`.
    reward_scale : None, "road" or sequence of float
        Per-sub-env reward factor (module docstring).
    comfort : "env" or "wk"
        Comfort term of the reward: the env's unweighted one, or Wk-weighted (module docstring).
    **env_kwargs
        The vector env's other keyword arguments (``reward_weights``, ``observation``, ``params``,
        ``damper``, ``duration``, ``control_dt``, ...).

    ``get_attr`` returns the vector env's attribute for each index (the sub-envs share one
    simulation, so ``observation_names``, ``control_dt``, ``damper``, ``params`` ... are common),
    except ``road``, which is each sub-env's own road. ``set_attr`` and ``env_method`` act on
    the vector env and so only for all indices at once. ``env_is_wrapped`` is all False: the
    sub-envs are not Gymnasium envs and carry no wrappers.
    """

    def __init__(self, num_envs: int | MRQuarterCarVectorEnv = 16, *,
                 road: Road | str | Sequence[Road | str] | None = None,
                 reward_scale: str | Sequence[float] | None = None, comfort: str = "env",
                 **env_kwargs: Any) -> None:
        if isinstance(num_envs, MRQuarterCarVectorEnv):
            if road is not None or env_kwargs:
                raise TypeError("pass road and env keyword arguments only when num_envs is an int")
            if num_envs.autoreset_mode is not AutoresetMode.SAME_STEP:
                raise ValueError("SB3VecEnvAdapter needs a vector env in SAME_STEP autoreset mode "
                                 f"(got {num_envs.autoreset_mode})")
            venv = num_envs
        else:
            if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
                raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
            if "autoreset_mode" in env_kwargs:
                raise TypeError("the adapter always uses SAME_STEP autoreset; do not pass autoreset_mode")
            if road is None:
                road = training_roads(int(num_envs))
            venv = MRQuarterCarVectorEnv(int(num_envs), autoreset_mode=AutoresetMode.SAME_STEP,
                                         road=road, **env_kwargs)
        self.venv = venv
        n = venv.num_envs
        self.max_current = float(venv.task.max_current)
        self.roads: tuple[Road, ...] = tuple(venv.task.road_for(i) for i in range(n))
        self.reward_scale = self._check_scale(reward_scale, n)
        if comfort not in ("env", "wk"):
            raise ValueError(f"comfort must be 'env' or 'wk', got {comfort!r}")
        self.comfort = comfort
        self._comfort_weight = float(venv.task.reward_weights["comfort"])
        self._wk = _StreamingSOS(wk_control_rate_sos(venv.control_dt), n) if comfort == "wk" else None
        self._actions: NDArray[np.float32] | None = None
        self._started = False
        super().__init__(n, venv.single_observation_space,
                         spaces.Box(-1.0, 1.0, (1,), np.float32))

    def _check_scale(self, reward_scale: str | Sequence[float] | None, n: int) -> NDArray[np.float64] | None:
        if reward_scale is None:
            return None
        if isinstance(reward_scale, str):
            if reward_scale != "road":
                raise ValueError(f"reward_scale must be None, 'road' or {n} factors, got {reward_scale!r}")
            scale = np.array([_road_scale(r) for r in self.roads])
        else:
            scale = np.asarray(reward_scale, dtype=np.float64)
            if scale.shape != (n,):
                raise ValueError(f"reward_scale must have {n} entries, got shape {scale.shape}")
        if not np.all(np.isfinite(scale) & (scale > 0.0)):
            raise ValueError(f"reward_scale factors must be finite and > 0, got {scale.tolist()}")
        return scale

    # -- public description (read by controllers and SB3AgentPolicy; the adapted vector env is
    # ``self.venv``, while ``unwrapped`` keeps SB3's meaning: the innermost VecEnv, this one) ---
    @property
    def observation_names(self) -> tuple[str, ...]:
        return self.venv.observation_names

    @property
    def control_dt(self) -> float:
        return self.venv.control_dt

    @property
    def damper(self) -> Any:
        return self.venv.damper

    @property
    def params(self) -> Any:
        return self.venv.params

    # -- VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> NDArray[np.float32]:
        """Reset every sub-env and return the (num_envs, obs_dim) observations.

        With a seed from :meth:`seed` pending, sub-env i is reset with it (seed + i); without one,
        every sub-env keeps drawing roads from its own generator (so a seeded run stays
        reproducible over later resets, as with SB3's ``DummyVecEnv``).
        """
        if any(self._options):
            raise ValueError(f"MRQuarterCarVectorEnv takes no reset options, got {self._options}")
        seeds: list[int] | None = None
        if any(s is not None for s in self._seeds):
            if any(s is None for s in self._seeds):
                raise ValueError(f"seed all sub-envs or none, got {self._seeds}")
            seeds = [int(s) for s in self._seeds]  # type: ignore[arg-type]
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = self._split(info, np.zeros(self.num_envs, dtype=np.bool_))
        if self._wk is not None:
            self._wk.reset()
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = action_to_current(np.asarray(actions).reshape(self.num_envs, 1), self.max_current)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        if not self._started:
            raise RuntimeError("call reset() before stepping")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        if self._wk is not None:  # swap the env's comfort term for the Wk-weighted one
            body_acc = info["body_acc"]
            if dones.any():  # the reset sub-envs report their new episode: take the last step's
                body_acc = np.where(dones, info["final_info"]["body_acc"], body_acc)
            comfort_wk = -self._comfort_weight * self._wk(body_acc) ** 2
            rewards = np.where(terminated, rewards, rewards - info["reward_comfort"] + comfort_wk)
            self._wk.reset(dones)
        if self.reward_scale is not None:
            rewards = rewards * self.reward_scale
        rewards = rewards.astype(np.float32)
        infos = self._split(info, dones)
        if self._wk is not None:
            for i, value in enumerate(comfort_wk.tolist()):
                infos[i]["reward_comfort_wk"] = value
        if dones.any():
            final_obs = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final_obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards, dones, infos

    def _split(self, info: Mapping[str, Any], dones: NDArray[np.bool_]) -> list[dict[str, Any]]:
        """The vector info dict of arrays as one dict of Python scalars per sub-env; the
        sub-envs that ended take their final-step values from ``final_info``."""
        n = self.num_envs
        infos = self._columns(info, range(n), n)
        if dones.any():
            final = info["final_info"]
            ended = np.flatnonzero(dones)
            finals = self._columns(final, ended, n)
            metrics = final.get("episode_metrics")
            for k, i in enumerate(ended):
                infos[i] = finals[k]
                if metrics is not None:
                    infos[i]["episode_metrics"] = {
                        key: (value[i].item() if isinstance(value[i], np.generic) else value[i])
                        for key, value in metrics.items()
                        if not key.startswith("_") and metrics[f"_{key}"][i]}
        return infos

    @staticmethod
    def _columns(info: Mapping[str, Any], rows: Iterable[int], n: int) -> list[dict[str, Any]]:
        rows = list(rows)
        out: list[dict[str, Any]] = [{} for _ in rows]
        for key, value in info.items():
            if key.startswith("_") or key in _SPECIAL_KEYS or not isinstance(value, np.ndarray) \
                    or value.shape != (n,):
                continue
            mask = info.get(f"_{key}")
            column = value.tolist()
            if mask is None or mask.all():
                for d, i in zip(out, rows):
                    d[key] = column[i]
            else:
                for d, i in zip(out, rows):
                    if mask[i]:
                        d[key] = column[i]
        return out

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        rows = self._indices(indices)
        if attr_name == "road":
            return [self.roads[i] for i in rows]
        value = getattr(self.venv, attr_name)
        return [value for _ in rows]

    def _all_or_raise(self, what: str, indices: VecEnvIndices) -> None:
        if sorted(set(self._indices(indices))) != list(range(self.num_envs)):
            raise ValueError(f"{what} acts on the one batched vector env: it cannot address a subset "
                             f"of sub-envs (indices={indices!r})")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._all_or_raise("set_attr", indices)
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        self._all_or_raise("env_method", indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
