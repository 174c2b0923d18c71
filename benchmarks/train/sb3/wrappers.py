"""Reward wrappers of the training env: SB3 ``VecEnvWrapper``s around ``SB3VecEnvAdapter``.

* :class:`VecRewardScale` multiplies each sub-env's reward by a fixed factor: ``"road"`` divides
  by the road-velocity PSD G0 = (2 pi n0)^2 Gd(n0) V of the sub-env's ISO road relative to class C
  at 20 m/s, so that smooth slow roads weigh as much as rough fast ones (the comfort cost of a
  linear car grows in proportion to G0).
* :class:`VecTermNormalize` divides each weighted cost term of the reward by a running estimate
  of its standard deviation before summing (per-term normalisation: terms of very different
  scales, such as a_w^2 and the tire-force term, then pull on the gradient alike).
* :class:`VecWkComfort` replaces the env's unweighted comfort term -w (z_s'')^2 by the
  Wk-weighted one -w a_wk^2, a_wk being the body acceleration at the end of each control period
  through a causal digital ISO 2631-1 Wk filter at the control rate (:func:`wk_control_rate_sos`),
  whose state restarts with each episode. The reward then depends on a filter state the agent does
  not observe (not Markov): it is a stop-gap until the env's own Wk comfort term and its
  ``wk_state`` observation are used, and can be dropped then (nothing else depends on it).

The ``reward_<term>`` infos stay the env's; VecWkComfort adds ``reward_wk_shaping``. Steps that
end an episode by termination keep the env's reward (its termination penalty).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from mr_suspension_env.roads import ISO8608, Road
from mr_suspension_env.step import REWARD_TERM_KEYS

__all__ = ["VecRewardScale", "VecWkComfort", "VecTermNormalize", "road_reward_scale", "wk_control_rate_sos"]


def road_reward_scale(road: Road) -> float:
    """1 / (G0 / G0 of class C at 20 m/s) for an ISO 8608 road, else 1."""
    if isinstance(road, ISO8608):
        reference = ISO8608("C", speed=20.0)
        return (reference.gd_n0 * reference.speed) / (road.gd_n0 * road.speed)
    return 1.0


class VecRewardScale(VecEnvWrapper):
    """Rewards times a per-sub-env factor: ``"road"`` (:func:`road_reward_scale` of each sub-env's
    road, read with ``get_attr("road")``) or a sequence of ``num_envs`` positive factors."""

    def __init__(self, venv: VecEnv, scale: str | Sequence[float] = "road") -> None:
        super().__init__(venv)
        n = venv.num_envs
        if isinstance(scale, str):
            if scale != "road":
                raise ValueError(f"scale must be 'road' or {n} factors, got {scale!r}")
            factors = np.array([road_reward_scale(r) for r in venv.get_attr("road")])
        else:
            factors = np.asarray(scale, dtype=np.float64)
            if factors.shape != (n,):
                raise ValueError(f"scale must have {n} entries (one per sub-env), got shape {factors.shape}")
        if not np.all(np.isfinite(factors) & (factors > 0.0)):
            raise ValueError(f"reward scale factors must be finite and > 0, got {factors.tolist()}")
        self.scale: NDArray[np.float64] = factors

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, (rewards * self.scale).astype(np.float32), dones, infos


class VecWkComfort(VecEnvWrapper):
    """The env's comfort term swapped for the Wk-weighted one (module docstring). Reads the
    sub-envs' ``body_acc`` and ``reward_comfort`` infos, ``control_dt`` and ``task.reward_weights``."""

    def __init__(self, venv: VecEnv) -> None:
        if getattr(venv.unwrapped, "infos", "full") != "full":
            raise ValueError("VecWkComfort reads the per-step body_acc and reward_comfort infos: build the adapter "
                             "with SB3VecEnvAdapter(..., infos='full')")
        super().__init__(venv)
        self.comfort_weight = float(venv.get_attr("task", [0])[0].reward_weights["comfort"])
        dt = float(venv.get_attr("control_dt", [0])[0])
        self._wk = _StreamingSOS(wk_control_rate_sos(dt), venv.num_envs)

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self._wk.reset()
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        # on an episode's last step the infos are that step's (the adapter's convention)
        body_acc = np.array([info["body_acc"] for info in infos])
        env_comfort = np.array([info["reward_comfort"] for info in infos])
        terminated = np.array([bool(d) and not info.get("TimeLimit.truncated", False)
                               for d, info in zip(dones, infos)])
        comfort_wk = -self.comfort_weight * self._wk(body_acc) ** 2
        rewards = np.where(terminated, rewards, rewards - env_comfort + comfort_wk).astype(np.float32)
        self._wk.reset(np.asarray(dones, dtype=np.bool_))
        for info, value in zip(infos, comfort_wk.tolist()):
            info["reward_wk_shaping"] = value
        return obs, rewards, dones, infos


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


class VecTermNormalize(VecEnvWrapper):
    """The reward as the sum of the env's weighted cost terms (the ``reward_<term>`` infos), each
    divided by the running standard deviation of its per-step values (statistics updated while
    ``training``); what the terms do not account for (a termination penalty) is kept as is.
    Needs the adapter's per-step infos (``SB3VecEnvAdapter(..., infos="full")``)."""

    def __init__(self, venv: VecEnv, epsilon: float = 1e-8) -> None:
        if getattr(venv.unwrapped, "infos", "full") != "full":
            raise ValueError("VecTermNormalize reads the per-step reward_<term> infos: build the adapter with "
                             "SB3VecEnvAdapter(..., infos='full')")
        if getattr(venv.unwrapped, "twin_current", None) is not None:
            raise ValueError("VecTermNormalize normalises the car's own terms; it does not combine with the twin")
        super().__init__(venv)
        size = len(REWARD_TERM_KEYS)
        # Chan et al.'s batch update from zero samples (SB3's RunningMeanStd starts from a prior
        # of variance 1, which would swamp terms of variance far below 1e-6, such as the effort)
        self.count, self.mean, self.m2 = 0, np.zeros(size), np.zeros(size)
        self.epsilon = float(epsilon)
        self.training = True

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        terms = np.array([[info[key] for key in REWARD_TERM_KEYS] for info in infos], dtype=np.float64)
        if self.training:
            self._update(terms)
        scaled = (terms / np.sqrt(self.var + self.epsilon)).sum(axis=1)
        return obs, (scaled + (rewards - terms.sum(axis=1))).astype(np.float32), dones, infos

    @property
    def var(self) -> NDArray[np.float64]:
        """Population variance of each term's values seen so far (1 before any)."""
        return self.m2 / self.count if self.count else np.ones_like(self.m2)

    def _update(self, batch: NDArray[np.float64]) -> None:
        n, mean = len(batch), batch.mean(axis=0)
        total = self.count + n
        delta = mean - self.mean
        self.m2 = self.m2 + ((batch - mean) ** 2).sum(axis=0) + delta ** 2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.count = total
