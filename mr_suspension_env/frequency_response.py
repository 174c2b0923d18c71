"""Steady-state sinusoidal frequency responses of any policy, batched through the vector env.

The road is a sine z_r = A sin(2 pi f t) under each sub-env (one per frequency and amplitude).
After ``settle`` seconds the first harmonic of a signal is fitted by least squares over the
largest whole number of periods in the remaining ``measure`` seconds; the gain is its amplitude
over A. For a linear plant this is |H(2 pi i f)|; for the MR damper and the controllers
(nonlinear) it is the describing-function gain, which depends on A.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .roads import Sine
from .vector_env import MRQuarterCarVectorEnv

__all__ = ["frequency_response", "first_harmonic"]


def first_harmonic(signal: NDArray[np.float64], times: NDArray[np.float64], frequency: float) -> float:
    """Amplitude of the least-squares fit a cos(2 pi f t) + b sin(2 pi f t) + c to ``signal``."""
    omega = 2.0 * np.pi * frequency
    basis = np.column_stack([np.cos(omega * times), np.sin(omega * times), np.ones_like(times)])
    (a, b, _), *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return float(np.hypot(a, b))


def frequency_response(make_policy: Callable[[Any], Any], frequencies: Sequence[float],
                       amplitudes: Sequence[float], *, env_kwargs: Mapping[str, Any] | None = None,
                       settle: float = 10.0, measure: float = 10.0,
                       signals: Sequence[str] = ("body_acc", "deflection")) -> dict[str, NDArray[np.float64]]:
    """Gains of ``signals`` (info keys) per amplitude and frequency: arrays (n_amp, n_freq).

    ``env_kwargs`` go to the vector env (e.g. ``control_dt``, ``params``, ``damper``); its
    duration is settle + measure. The policy sees one batch of len(amplitudes) x len(frequencies).
    """
    frequencies = np.asarray(frequencies, dtype=np.float64)
    amplitudes = np.asarray(amplitudes, dtype=np.float64)
    if frequencies.ndim != 1 or amplitudes.ndim != 1 or not len(frequencies) or not len(amplitudes):
        raise ValueError("frequencies and amplitudes must be non-empty 1-D sequences")
    if settle < 0 or measure <= 0:
        raise ValueError(f"settle must be >= 0 and measure > 0, got {settle}, {measure}")
    kwargs = dict(env_kwargs or {})
    roads = [Sine(float(a), float(f)) for a in amplitudes for f in frequencies]
    env = MRQuarterCarVectorEnv(len(roads), road=roads, duration=settle + measure, **kwargs)
    policy = make_policy(env)
    obs, _ = env.reset(seed=0)
    episode_start = np.ones(env.num_envs, dtype=np.bool_)
    steps = env.max_steps
    dt = env.control_dt
    kept = {name: np.empty((steps, env.num_envs)) for name in signals}
    for k in range(steps):
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        obs, _, terminated, _, info = env.step(np.asarray(action, dtype=np.float32).reshape(-1, 1))
        if terminated.any():
            raise RuntimeError("the state became non-finite during a frequency sweep")
        episode_start[:] = False
        for name in signals:
            kept[name][k] = info[name]
    env.close()
    times = dt * np.arange(1, steps + 1)
    start = int(round(settle / dt))
    gains = {name: np.empty((len(amplitudes), len(frequencies))) for name in signals}
    for j, (amplitude, frequency) in enumerate((a, f) for a in amplitudes for f in frequencies):
        periods = np.floor((steps - start) * dt * frequency)
        if periods < 1:
            raise ValueError(f"measure ({measure} s) is shorter than one period at {frequency} Hz")
        length = int(round(periods / frequency / dt))
        window = slice(steps - length, steps)
        for name in signals:
            gains[name][j // len(frequencies), j % len(frequencies)] = (
                first_harmonic(kept[name][window, j], times[window], frequency) / amplitude)
    return gains
