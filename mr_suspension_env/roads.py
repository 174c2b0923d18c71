"""Road profiles for the quarter car: deterministic test inputs and ISO 8608 random roads.

A :class:`Road` is an immutable description; :meth:`Road.realise` draws one concrete
:class:`RoadRealisation`, a function of time giving the road height z_r(t) [m] under the tire and
its exact time derivative z_r'(t) [m/s]. Deterministic roads (:class:`Sine`, :class:`Chirp`,
:class:`Bump`, :class:`Step`, :class:`FromSamples`) are their own realisation. Random roads
(:class:`ISO8608`, ISO 8608 "Mechanical vibration - Road surface profiles") are realised from a
``numpy.random.Generator`` passed in (this module never touches a global random state) by one
of two methods:

* ``"filter"`` (default): white noise through a second-order shaping filter, discretised exactly
  on a time grid (see :mod:`mr_suspension_env.road_filter`); a :class:`FilteredNoiseRoad`. The
  same stream can be generated sample by sample inside a compiled kernel from
  :meth:`ISO8608.filter_start` and :meth:`ISO8608.filter_coefficients`. Waviness 2 only.
* ``"harmonic"``: a sum of cosines with random phases, periodic with the episode length; a
  :class:`HarmonicRoad`. Any waviness.

SI units throughout; time t in [s].
"""

from __future__ import annotations

import abc
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache
from numbers import Integral
from os import PathLike
from typing import Callable, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from .params import check_nonnegative, check_positive, check_real
from .road_filter import (
    discretise, filter_psd, generate_filtered, shaping_filter, stationary_covariance,
)

__all__ = [
    "ISO8608_CLASS_GD", "ISO8608_N0", "RoadRealisation", "Road", "Sine", "Chirp", "Bump", "Step",
    "ISO8608", "HarmonicRoad", "FilteredNoiseRoad", "FromSamples", "make_road",
    "DEFAULT_SAMPLE_INTERVAL",
]

TWO_PI = 2.0 * math.pi

#: Reference spatial frequency n0 of ISO 8608 [cycles/m].
ISO8608_N0 = 0.1

#: ISO 8608 Gd(n0) [m^3] per road class: the GEOMETRIC MEAN of each class (n0 = 0.1 cycles/m).
#:
#: ======  ==============  ============
#: class   geometric mean  upper limit
#: ======  ==============  ============
#: A       16e-6           32e-6
#: B       64e-6           128e-6
#: C       256e-6          512e-6
#: D       1024e-6         2048e-6
#: E       4096e-6         8192e-6
#: F       16384e-6        32768e-6
#: G       65536e-6        131072e-6
#: H       262144e-6       -
#: ======  ==============  ============
#:
#: Some public generators use the class upper limit instead, which doubles the PSD (and makes
#: the RMS height sqrt(2) times larger) compared with the values here.
ISO8608_CLASS_GD: dict[str, float] = {
    "A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6,
    "E": 4096e-6, "F": 16384e-6, "G": 65536e-6, "H": 262144e-6,
}

#: Default grid [s] of filtered-noise realisations: the env's default half physics step.
DEFAULT_SAMPLE_INTERVAL = 0.0005

_CHUNK_ELEMENTS = 2_000_000  # (times x harmonics) per temporary: 16 MB of float64 each


# ----------------------------------------------------------------------------- validation helpers

def _nonzero(name: str, value: object) -> float:
    result = check_real(name, value)
    if result == 0.0:
        raise ValueError(f"{name} must be non-zero, got {value!r}")
    return result


def _set_floats(obj: object, checks: dict[str, Callable[[str, object], float]]) -> None:
    """Validate fields of a frozen dataclass with the given checkers and store them as floats."""
    for name, check in checks.items():
        object.__setattr__(obj, name, check(name, getattr(obj, name)))


def _times(t: ArrayLike) -> np.ndarray:
    """Times as a float64 array (any shape)."""
    try:
        return np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"t must be real numbers, got {t!r}") from exc


def _readonly_vector(name: str, value: ArrayLike, min_len: int) -> np.ndarray:
    """A finite 1-D float64 read-only copy of ``value`` with at least ``min_len`` entries."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of real numbers, got {value!r}") from exc
    if arr.ndim != 1 or arr.size < min_len:
        raise ValueError(f"{name} must be 1-D with at least {min_len} entries, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got non-finite entries")
    arr.setflags(write=False)
    return arr


def _check_duration(duration: object) -> float:
    return check_positive("duration", duration)


# ----------------------------------------------------------------------------- interfaces

class RoadRealisation(abc.ABC):
    """One concrete road as a function of time: heights z_r(t) [m] and velocities z_r'(t) [m/s]."""

    @abc.abstractmethod
    def height(self, t: ArrayLike) -> np.ndarray:
        """Road height z_r(t) [m] at times ``t`` [s]; float64 array of the same shape as ``t``."""

    @abc.abstractmethod
    def velocity(self, t: ArrayLike) -> np.ndarray:
        """Exact time derivative z_r'(t) [m/s] at times ``t`` [s]; same shape as ``t``."""

    def sample(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Heights [m] and velocities [m/s] at the ``n`` times ``t0 + dt * arange(n)`` [s].

        The default calls :meth:`height` and :meth:`velocity`; subclasses may be faster.
        """
        t = _sample_times(t0, dt, n)
        return self.height(t), self.velocity(t)


def _sample_times(t0: object, dt: object, n: object) -> np.ndarray:
    """Validate ``sample`` arguments and return the time grid [s]."""
    start, step = check_real("t0", t0), check_positive("dt", dt)
    if isinstance(n, bool) or not isinstance(n, Integral):
        raise TypeError(f"n must be an int, got {n!r} ({type(n).__name__})")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n!r}")
    return start + step * np.arange(int(n), dtype=np.float64)


class Road(abc.ABC):
    """A road description (immutable). :meth:`realise` draws one concrete road."""

    is_random: ClassVar[bool]

    @property
    def bandwidth(self) -> float | None:
        """The highest temporal frequency [Hz] with significant content (None: unbounded by
        design, e.g. a true step); a sampler must resolve it (the env warns when its half-step
        grid cannot)."""
        return None

    @abc.abstractmethod
    def realise(self, rng: np.random.Generator | None, duration: float,
                sample_interval: float | None = None) -> RoadRealisation:
        """One concrete road for simulating t in [0, ``duration``] [s].

        Parameters
        ----------
        rng : numpy.random.Generator or None
            Source of randomness; unused (may be None) for deterministic roads.
        duration : float
            Time span the caller will simulate [s]; finite and > 0, else ValueError.
        sample_interval : float or None
            Grid step [s] of realisations generated on a time grid (filtered noise); ignored by
            roads that are functions of continuous time. None: the road's default.
        """


class _DeterministicRoad(Road, RoadRealisation):
    """A road that is its own (single) realisation."""

    is_random: ClassVar[bool] = False

    def realise(self, rng: np.random.Generator | None = None, duration: float = 1.0,
                sample_interval: float | None = None) -> RoadRealisation:
        """Return ``self`` (``rng`` and ``sample_interval`` unused); ``duration`` [s] is only
        validated."""
        _check_duration(duration)
        return self


# ----------------------------------------------------------------------------- deterministic roads

@dataclass(frozen=True)
class Sine(_DeterministicRoad):
    """Sinusoidal road z_r(t) = amplitude * sin(2 pi frequency t + phase).

    Attributes
    ----------
    amplitude : float
        Height amplitude [m], >= 0 (0 gives a flat road).
    frequency : float
        Temporal frequency [Hz], > 0.
    phase : float
        Phase at t = 0 [rad].
    """

    amplitude: float
    frequency: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        _set_floats(self, {"amplitude": check_nonnegative, "frequency": check_positive, "phase": check_real})

    @property
    def bandwidth(self) -> float:
        """The sine's frequency [Hz]."""
        return self.frequency

    def height(self, t: ArrayLike) -> np.ndarray:
        return self.amplitude * np.sin(TWO_PI * self.frequency * _times(t) + self.phase)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        omega = TWO_PI * self.frequency
        return self.amplitude * omega * np.cos(omega * _times(t) + self.phase)


@dataclass(frozen=True)
class Chirp(_DeterministicRoad):
    """Swept sine z_r(t) = amplitude * sin(theta(t)), theta(0) = 0, sweeping over [0, sweep_time].

    The instantaneous frequency theta'(t) / 2 pi goes from ``f_start`` to ``f_end``, either
    linearly, f(t) = f_start + (f_end - f_start) t / T, or logarithmically (exponentially in
    time), f(t) = f_start (f_end / f_start)^(t / T), with T = ``sweep_time``. Outside the sweep
    the frequency is held: for t > T the road keeps oscillating at ``f_end``, and for t < 0 at
    ``f_start``, with continuous phase, so height and velocity are continuous everywhere (no
    jump at the end of the sweep).

    Attributes
    ----------
    amplitude : float
        Height amplitude [m], >= 0.
    f_start, f_end : float
        Start and end frequencies [Hz], > 0 (a downward sweep f_end < f_start is allowed).
    sweep_time : float
        Duration T of the sweep [s], > 0.
    method : str
        "logarithmic" (default) or "linear".
    """

    amplitude: float
    f_start: float = 0.5
    f_end: float = 20.0
    sweep_time: float = 20.0
    method: str = "logarithmic"

    _METHODS: ClassVar[tuple[str, ...]] = ("logarithmic", "linear")

    def __post_init__(self) -> None:
        _set_floats(self, {"amplitude": check_nonnegative, "f_start": check_positive, "f_end": check_positive,
                           "sweep_time": check_positive})
        if not isinstance(self.method, str):
            raise TypeError(f"method must be a str, got {self.method!r}")
        if self.method not in self._METHODS:
            raise ValueError(f"method must be one of {self._METHODS}, got {self.method!r}")

    def _phase_and_rate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """theta(t) [rad] and theta'(t) = 2 pi f(t) [rad/s]."""
        t = _times(t)
        f0, f1, big_t = self.f_start, self.f_end, self.sweep_time
        ts = np.clip(t, 0.0, big_t)  # time inside the sweep
        if self.method == "linear" or f0 == f1:
            slope = (f1 - f0) / big_t
            freq = f0 + slope * ts
            cycles = f0 * ts + 0.5 * slope * ts**2
        else:
            log_ratio = math.log(f1 / f0)
            freq = f0 * np.exp(log_ratio * ts / big_t)
            cycles = f0 * big_t / log_ratio * np.expm1(log_ratio * ts / big_t)
        cycles = cycles + freq * (t - ts)  # constant frequency outside [0, T]
        return TWO_PI * cycles, TWO_PI * freq

    @property
    def bandwidth(self) -> float:
        """The sweep's highest frequency [Hz]."""
        return max(self.f_start, self.f_end)

    def height(self, t: ArrayLike) -> np.ndarray:
        theta, _ = self._phase_and_rate(t)
        return self.amplitude * np.sin(theta)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        theta, rate = self._phase_and_rate(t)
        return self.amplitude * rate * np.cos(theta)


# ``height(t)`` is the RoadRealisation method, so Bump and Step take the constructor keyword
# ``height`` (as specified) but store it as ``peak_height`` / ``step_height``.

@dataclass(frozen=True, init=False, repr=False)
class Bump(_DeterministicRoad):
    """A single (1 - cos) bump, or a dip for negative ``height``, driven over at constant speed.

    With x = speed * t [m] and x0 = ``start_distance``:
    z_r = height / 2 * (1 - cos(2 pi (x - x0) / length)) for x0 <= x <= x0 + length, else 0.
    Height and velocity are continuous; the acceleration jumps at both ends of the bump.

    Parameters
    ----------
    height : float
        Peak height [m] at the bump centre; finite and non-zero (negative: pothole / dip).
        Stored as the attribute ``peak_height`` (``height(t)`` is the road-height method).
    length : float
        Bump length along the road [m], > 0.
    speed : float
        Vehicle speed [m/s], > 0.
    start_distance : float
        Distance [m] travelled before the bump starts, >= 0.
    """

    peak_height: float
    length: float
    speed: float
    start_distance: float

    def __init__(self, height: float = 0.05, length: float = 0.5, speed: float = 10.0,
                 start_distance: float = 5.0) -> None:
        object.__setattr__(self, "peak_height", _nonzero("height", height))
        object.__setattr__(self, "length", check_positive("length", length))
        object.__setattr__(self, "speed", check_positive("speed", speed))
        object.__setattr__(self, "start_distance", check_nonnegative("start_distance", start_distance))

    def __repr__(self) -> str:
        return (f"Bump(height={self.peak_height!r}, length={self.length!r}, "
                f"speed={self.speed!r}, start_distance={self.start_distance!r})")

    @property
    def start_time(self) -> float:
        """Time at which the tire reaches the bump [s]."""
        return self.start_distance / self.speed

    @property
    def end_time(self) -> float:
        """Time at which the tire leaves the bump [s]."""
        return (self.start_distance + self.length) / self.speed

    def _angle_inside(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Angle 2 pi (x - x0) / length [rad] and the mask of times on the bump."""
        angle = TWO_PI * (self.speed * _times(t) - self.start_distance) / self.length
        return angle, (angle >= 0.0) & (angle <= TWO_PI)

    @property
    def bandwidth(self) -> float:
        """2 / T [Hz], T = length / speed the bump's duration: the main lobe of a (1 - cos) pulse."""
        return 2.0 * self.speed / self.length

    def height(self, t: ArrayLike) -> np.ndarray:
        angle, inside = self._angle_inside(t)
        return np.where(inside, 0.5 * self.peak_height * (1.0 - np.cos(angle)), 0.0)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        angle, inside = self._angle_inside(t)
        rate = TWO_PI * self.speed / self.length  # d(angle)/dt [rad/s]
        return np.where(inside, 0.5 * self.peak_height * rate * np.sin(angle), 0.0)


@dataclass(frozen=True, init=False, repr=False)
class Step(_DeterministicRoad):
    """A step of ``height`` at ``time``, optionally smoothed by a half-cosine ramp.

    With rise_time R > 0 the road rises over [time, time + R]:
    z_r = height / 2 * (1 - cos(pi (t - time) / R)), 0 before and ``height`` after.
    With R = 0 it is a true step (z_r = height for t >= time, 0 before); the returned velocity is
    then 0 everywhere, i.e. only the regular part of the distributional derivative (the Dirac
    impulse height * delta(t - time) is not represented).

    Parameters
    ----------
    height : float
        Step height [m]; finite and non-zero (negative: step down). Stored as the attribute
        ``step_height`` (``height(t)`` is the road-height method).
    time : float
        Time at which the step (or ramp) starts [s].
    rise_time : float
        Ramp duration R [s], >= 0.
    """

    step_height: float
    time: float
    rise_time: float

    def __init__(self, height: float = 0.05, time: float = 1.0, rise_time: float = 0.0) -> None:
        object.__setattr__(self, "step_height", _nonzero("height", height))
        object.__setattr__(self, "time", check_real("time", time))
        object.__setattr__(self, "rise_time", check_nonnegative("rise_time", rise_time))

    def __repr__(self) -> str:
        return (f"Step(height={self.step_height!r}, time={self.time!r}, "
                f"rise_time={self.rise_time!r})")

    @property
    def bandwidth(self) -> float | None:
        """2 / R [Hz] for a ramp of rise time R (a half-cosine); None for a true step (R = 0),
        a discontinuity by design."""
        return 2.0 / self.rise_time if self.rise_time > 0.0 else None

    def height(self, t: ArrayLike) -> np.ndarray:
        t = _times(t)
        if self.rise_time == 0.0:
            return np.where(t >= self.time, self.step_height, 0.0)
        frac = np.clip((t - self.time) / self.rise_time, 0.0, 1.0)
        return 0.5 * self.step_height * (1.0 - np.cos(math.pi * frac))

    def velocity(self, t: ArrayLike) -> np.ndarray:
        t = _times(t)
        if self.rise_time == 0.0:
            return np.zeros_like(t)
        frac = (t - self.time) / self.rise_time
        inside = (frac >= 0.0) & (frac <= 1.0)
        rate = math.pi / self.rise_time  # d(pi frac)/dt [rad/s]
        return np.where(inside, 0.5 * self.step_height * rate * np.sin(math.pi * frac), 0.0)


# ----------------------------------------------------------------------------- random roads

@dataclass(frozen=True, eq=False)
class HarmonicRoad(RoadRealisation):
    """A sum of cosines z_r(t) = sum_i amplitudes_i * cos(2 pi frequencies_i t + phases_i).

    ``height`` and ``velocity`` sum the harmonics directly, in chunks of times so that the
    temporaries stay below about 32 MB. If ``period`` is given, every frequency must be an
    integer multiple of 1 / period (within 1e-9 cycles, relative for large multiples), the road
    is periodic with that period, and :meth:`sample` uses one inverse real FFT of size
    M = period / dt whenever period / dt is within 1e-9 of an integer (and the FFT is cheaper
    than direct summation); samples beyond M repeat periodically. With a period, times are
    first reduced modulo the period (exactly, by ``fmod``) to keep the phase rounding small.

    Parameters
    ----------
    amplitudes : array_like
        Amplitudes A_i [m], 1-D, finite.
    frequencies : array_like
        Temporal frequencies f_i [Hz], finite and >= 0, same length.
    phases : array_like
        Phases phi_i [rad], finite, same length.
    period : float or None
        Common period [s] of all harmonics, > 0, or None if unknown (no FFT fast path).

    The arrays are stored as read-only float64 copies; equality compares values.
    """

    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    period: float | None = None
    _bins: np.ndarray | None = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        for name in ("amplitudes", "frequencies", "phases"):
            object.__setattr__(self, name, _readonly_vector(name, getattr(self, name), 1))
        if not self.amplitudes.size == self.frequencies.size == self.phases.size:
            raise ValueError(
                "amplitudes, frequencies and phases must have the same length, got "
                f"{self.amplitudes.size}, {self.frequencies.size}, {self.phases.size}")
        if np.any(self.frequencies < 0.0):
            raise ValueError("frequencies must be >= 0")
        bins = None
        if self.period is not None:
            period = check_positive("period", self.period)
            object.__setattr__(self, "period", period)
            multiples = self.frequencies * period
            bins = np.rint(multiples).astype(np.int64)
            bins.setflags(write=False)
            if np.any(np.abs(multiples - bins) > 1e-9 * np.maximum(1.0, multiples)):
                raise ValueError(f"period {period!r} s: frequencies must be integer multiples "
                                 "of 1 / period")
        object.__setattr__(self, "_bins", bins)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (self.period == other.period
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("amplitudes", "frequencies", "phases")))

    def __hash__(self) -> int:
        return hash((self.period, self.amplitudes.tobytes(), self.frequencies.tobytes(),
                     self.phases.tobytes()))

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:
        # rebuild through __init__ so that unpickled arrays are read-only again
        return type(self), (self.amplitudes, self.frequencies, self.phases, self.period)

    @property
    def rms(self) -> float:
        """Root-mean-square height over one period, sqrt(sum A_i^2 / 2) [m] (no f = 0 term)."""
        return float(np.sqrt(0.5 * np.sum(self.amplitudes**2)))

    def height(self, t: ArrayLike) -> np.ndarray:
        return self._direct(_times(t), derivative=False)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        return self._direct(_times(t), derivative=True)

    def _direct(self, t: np.ndarray, derivative: bool) -> np.ndarray:
        """Direct summation over the harmonics, chunked over the times."""
        flat = t.ravel()
        if self.period is not None:  # exact reduction into one period: smaller phase rounding
            flat = np.fmod(flat, self.period)
        out = np.empty(flat.size)
        omega = TWO_PI * self.frequencies
        weights = -self.amplitudes * omega if derivative else self.amplitudes
        chunk = max(1, _CHUNK_ELEMENTS // omega.size)
        for start in range(0, flat.size, chunk):
            arg = np.multiply.outer(flat[start:start + chunk], omega)
            arg += self.phases
            wave = np.sin(arg, out=arg) if derivative else np.cos(arg, out=arg)
            out[start:start + chunk] = wave @ weights
        return out.reshape(t.shape)

    def sample(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Heights [m] and velocities [m/s] at ``t0 + dt * arange(n)`` [s], by FFT if possible."""
        t = _sample_times(t0, dt, n)
        size = self._fft_size(float(dt), t.size)
        if size is None:
            return self.height(t), self.velocity(t)
        return self._sample_fft(float(t0), size, t.size)

    def _fft_size(self, dt: float, n: int) -> int | None:
        """FFT size M = period / dt if the fast path applies, else None."""
        if self.period is None or n == 0:
            return None
        ratio = self.period / dt
        size = round(ratio)
        if size < 2 or abs(ratio - size) > 1e-9 or size > 2**25:
            return None
        fft_cost = size * max(1.0, math.log2(size))
        return size if fft_cost <= 4.0 * n * self.amplitudes.size else None

    def _sample_fft(self, t0: float, size: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """One period on the grid t0 + j period / size by inverse real FFT, repeated to n."""
        start = math.fmod(t0, self.period)  # exact; the road is periodic
        coef = self.amplitudes * np.exp(1j * (self.phases + TWO_PI * self.frequencies * start))
        coefs = np.stack([coef, 1j * TWO_PI * self.frequencies * coef])  # height, velocity
        bins = self._bins % size  # aliasing onto the grid is exact for the sample values
        mirrored = 2 * bins > size  # e^{i 2 pi k j / M} = conj(e^{i 2 pi (M - k) j / M})
        bins = np.where(mirrored, size - bins, bins)
        coefs = np.where(mirrored, np.conj(coefs), coefs)
        n_bins = size // 2 + 1
        spectrum = np.empty((2, n_bins), dtype=np.complex128)
        for row in range(2):
            spectrum[row] = (np.bincount(bins, coefs[row].real, n_bins)
                             + 1j * np.bincount(bins, coefs[row].imag, n_bins))
        # irfft(X)_j = (X_0 + 2 Re sum_k X_k e^{i 2 pi k j / M} + X_{M/2} (-1)^j) / M: interior
        # bins need X = M c / 2, the DC and Nyquist bins (real part only used) X = M Re(c).
        spectrum *= 0.5 * size
        spectrum[:, 0] *= 2.0
        if size % 2 == 0:
            spectrum[:, -1] *= 2.0
        period_values = np.fft.irfft(spectrum, n=size, axis=-1)
        if n <= size:
            return period_values[0, :n].copy(), period_values[1, :n].copy()
        return np.resize(period_values[0], n), np.resize(period_values[1], n)


_GRID_TOLERANCE = 1e-9  # relative; how close to the grid a time counts as on it


@dataclass(frozen=True, init=False, eq=False, repr=False)
class FilteredNoiseRoad(RoadRealisation):
    """A road known on the grid t_j = j h, j = 0 .. n - 1, interpolated by cubic Hermite splines.

    On [t_j, t_{j+1}] the height is the cubic matching the heights and velocities at both ends,
    and the velocity is its exact derivative: the interpolant is C1, exact at the grid points,
    and consistent (velocity = d height / dt) everywhere. :meth:`sample` on a sub-grid of the
    grid returns the stored values themselves. Times outside [0, (n - 1) h] (beyond a rounding
    slack of 1e-9 h) raise ValueError.

    Parameters
    ----------
    heights : array_like
        Heights z_j [m] at the grid points, 1-D, finite, at least 2.
    velocities : array_like
        Velocities z'_j [m/s] at the grid points, same length.
    sample_interval : float
        Grid step h [s], > 0.

    The arrays are stored as read-only float64 copies; equality and hashing compare values.
    """

    heights: np.ndarray
    velocities: np.ndarray
    sample_interval: float

    def __init__(self, heights: ArrayLike, velocities: ArrayLike, sample_interval: float) -> None:
        z = _readonly_vector("heights", heights, 2)
        v = _readonly_vector("velocities", velocities, 2)
        if v.size != z.size:
            raise ValueError(f"velocities must have the same length as heights ({z.size}), "
                             f"got {v.size}")
        object.__setattr__(self, "heights", z)
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "sample_interval",
                           check_positive("sample_interval", sample_interval))

    def __repr__(self) -> str:
        return (f"FilteredNoiseRoad(<{self.heights.size} samples>, "
                f"sample_interval={self.sample_interval!r})")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (self.sample_interval == other.sample_interval
                and np.array_equal(self.heights, other.heights)
                and np.array_equal(self.velocities, other.velocities))

    def __hash__(self) -> int:
        return hash((self.sample_interval, self.heights.tobytes(), self.velocities.tobytes()))

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:
        # rebuild through __init__ so that unpickled arrays are read-only again
        return type(self), (self.heights, self.velocities, self.sample_interval)

    @property
    def end_time(self) -> float:
        """Last grid time (n - 1) h [s]; the realisation covers [0, end_time]."""
        return (self.heights.size - 1) * self.sample_interval

    def height(self, t: ArrayLike) -> np.ndarray:
        return self._hermite(_times(t), derivative=False)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        return self._hermite(_times(t), derivative=True)

    def _hermite(self, t: np.ndarray, derivative: bool) -> np.ndarray:
        """Cubic Hermite interpolant (or its derivative) at times ``t`` [s]."""
        h, last = self.sample_interval, self.heights.size - 1
        u = t / h  # time in grid steps
        if not np.all((u >= -_GRID_TOLERANCE) & (u <= last + _GRID_TOLERANCE)):  # also NaN
            raise ValueError(f"t outside the generated span [0, {self.end_time!r}] s of this "
                             "realisation (realise it with a longer duration)")
        j = np.clip(np.floor(u), 0, last - 1).astype(np.intp)
        s = u - j
        z0, z1 = self.heights[j], self.heights[j + 1]
        hv0, hv1 = h * self.velocities[j], h * self.velocities[j + 1]
        c2 = 3.0 * (z1 - z0) - 2.0 * hv0 - hv1  # z = z0 + s hv0 + s^2 c2 + s^3 c3
        c3 = -2.0 * (z1 - z0) + hv0 + hv1
        if derivative:
            return self.velocities[j] + s * (2.0 * c2 + 3.0 * s * c3) / h
        return z0 + s * (hv0 + s * (c2 + s * c3))

    def sample(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Heights [m] and velocities [m/s] at ``t0 + dt * arange(n)`` [s]: the stored grid
        values if ``t0`` and ``dt`` are whole multiples of the grid step (within 1e-9
        relative), else interpolated."""
        t = _sample_times(t0, dt, n)
        first, step = float(t0) / self.sample_interval, float(dt) / self.sample_interval
        start, stride = round(first), round(step)
        on_grid = (stride >= 1 and abs(first - start) <= _GRID_TOLERANCE * max(1.0, abs(first))
                   and abs(step - stride) <= _GRID_TOLERANCE * step)
        if not on_grid or t.size == 0:
            return self.height(t), self.velocity(t)
        stop = start + stride * (t.size - 1)
        if start < 0 or stop > self.heights.size - 1:
            raise ValueError(f"t outside the generated span [0, {self.end_time!r}] s of this "
                             "realisation (realise it with a longer duration)")
        rows = slice(start, stop + 1, stride)
        return self.heights[rows].copy(), self.velocities[rows].copy()


@dataclass(frozen=True)
class ISO8608(Road):
    """ISO 8608 random road (waviness-2 shaping filter by default, or harmonic superposition).

    Spatial one-sided displacement PSD Gd(n) = Gd(n0) (n / n0)^(-waviness) [m^3], n0 = 0.1
    cycles/m, with Gd(n0) the geometric mean of the class (see :data:`ISO8608_CLASS_GD`),
    band-limited to [n_min, n_max]. At speed V the temporal PSD is G(f) = Gd(f / V) / V.

    The realisations of the two methods differ at the band edges:

    * ``"filter"``: G(f) = b^2 / ((w^2 + a^2)(w^2 + c^2)), w = 2 pi f, a = 2 pi n_min V,
      c = 2 pi n_max V (see :mod:`mr_suspension_env.road_filter`): the ISO slope inside the
      band, rolling off smoothly (flat below n_min V, f^-4 above n_max V). Its variance
      (:meth:`variance`) is b^2 / (4 a c (a + c)), (pi / 2) / (1 - (n_min / n_max)^2) times
      (1.57 for the default band) the band integral of Gd, mostly from the power below n_min.
      Only waviness 2.
    * ``"harmonic"``: G(f) exactly inside the band, zero outside; any waviness.

    Parameters
    ----------
    road_class : str
        "A" (best) ... "H" (worst); case-insensitive, stored upper-case.
    speed : float
        Vehicle speed V [m/s], > 0.
    n_min, n_max : float
        Spatial frequency band [cycles/m], 0 < n_min < n_max.
    waviness : float
        Exponent w of the PSD, > 0 (ISO 8608: 2); must be 2 with method "filter".
    method : str
        "filter" (default) or "harmonic": how :meth:`realise` draws a road.
    """

    road_class: str = "C"
    speed: float = 20.0
    n_min: float = 0.011
    n_max: float = 2.83
    waviness: float = 2.0
    method: str = "filter"

    is_random: ClassVar[bool] = True
    _METHODS: ClassVar[tuple[str, ...]] = ("filter", "harmonic")

    def __post_init__(self) -> None:
        if not isinstance(self.road_class, str):
            raise TypeError(f"road_class must be a str, got {self.road_class!r}")
        road_class = self.road_class.strip().upper()
        if road_class not in ISO8608_CLASS_GD:
            raise ValueError(f"road_class must be one of {sorted(ISO8608_CLASS_GD)}, "
                             f"got {self.road_class!r}")
        object.__setattr__(self, "road_class", road_class)
        _set_floats(self, {"speed": check_positive, "n_min": check_positive, "n_max": check_positive,
                           "waviness": check_positive})
        if self.n_min >= self.n_max:
            raise ValueError(f"n_min must be < n_max, got n_min={self.n_min!r}, "
                             f"n_max={self.n_max!r}")
        if not isinstance(self.method, str):
            raise TypeError(f"method must be a str, got {self.method!r}")
        if self.method not in self._METHODS:
            raise ValueError(f"method must be one of {self._METHODS}, got {self.method!r}")
        if self.method == "filter" and self.waviness != 2.0:
            raise ValueError(f"waviness {self.waviness!r} is not supported by method=\"filter\" "
                             "(the shaping filter has waviness 2); use method=\"harmonic\"")

    @property
    def gd_n0(self) -> float:
        """Gd(n0) of the road class [m^3]."""
        return ISO8608_CLASS_GD[self.road_class]

    @property
    def bandwidth(self) -> float:
        """n_max V [Hz], the top of the ISO band (the shaping filter rolls off above it)."""
        return self.n_max * self.speed

    @property
    def frequency_band(self) -> tuple[float, float]:
        """Temporal band (n_min V, n_max V) [Hz]."""
        return self.n_min * self.speed, self.n_max * self.speed

    @property
    def filter_constants(self) -> tuple[float, float, float]:
        """Shaping-filter constants (a [1/s], b [m/s^1.5], c [1/s]) of this road."""
        return shaping_filter(self.speed, self.gd_n0, self.n_min, self.n_max, ISO8608_N0)

    def displacement_psd(self, n: ArrayLike) -> np.ndarray:
        """ISO 8608 spatial one-sided PSD Gd(n) [m^3] at spatial frequencies ``n`` > 0 [cycles/m].

        This is the unlimited ISO formula: it is not set to zero outside [n_min, n_max].
        """
        n = np.asarray(n, dtype=np.float64)
        if np.any(~(n > 0.0)):
            raise ValueError("n must be > 0 (spatial frequency in cycles/m)")
        return self.gd_n0 * (n / ISO8608_N0) ** (-self.waviness)

    def temporal_psd(self, f: ArrayLike) -> np.ndarray:
        """Temporal one-sided PSD [m^2/Hz] of the realisations at frequencies ``f`` >= 0 [Hz].

        Harmonic: G(f) = Gd(f / V) / V inside the band, zero outside. Filter: the filter's
        b^2 / ((w^2 + a^2)(w^2 + c^2)), w = 2 pi f.
        """
        if self.method == "filter":
            return filter_psd(f, *self.filter_constants)
        n = np.asarray(f, dtype=np.float64) / self.speed
        inside = (n >= self.n_min) & (n <= self.n_max)
        safe_n = np.where(inside, n, 1.0)
        return np.where(inside, self.displacement_psd(safe_n) / self.speed, 0.0)

    def variance(self) -> float:
        """Variance of the realisations' height [m^2].

        Harmonic: the integral of Gd over [n_min, n_max]. Filter: the stationary variance
        b^2 / (4 a c (a + c)), the integral of the filter's PSD over all frequencies.
        """
        if self.method == "filter":
            return float(stationary_covariance(*self.filter_constants)[0, 0])
        return float(self.band_power(np.array([self.n_min]), np.array([self.n_max]))[0])

    def band_power(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Integrals of Gd over the spatial bands [lo, hi] [m^2] (closed form, vectorised)."""
        w, n0 = self.waviness, ISO8608_N0
        if w == 1.0:
            return self.gd_n0 * n0 * np.log(hi / lo)
        return self.gd_n0 * n0**w * (hi ** (1.0 - w) - lo ** (1.0 - w)) / (1.0 - w)

    def filter_coefficients(self, h: float) -> np.ndarray:
        """Packed exact-step coefficients [PHI00, PHI01, PHI10, PHI11, L00, L10, L11] for the
        grid step ``h`` [s] > 0 (see :mod:`mr_suspension_env.road_filter`); read-only, cached."""
        self._require_filter("filter_coefficients")
        return _filter_coefficients(self, check_positive("h", h))

    def filter_start(self, rng: np.random.Generator) -> tuple[int, float, float]:
        """Start of a fresh filtered-noise stream: (key, z0 [m], v0 [m/s]).

        Draws, in this order, the stream key (uniform on all uint64, returned as a Python int;
        pass it to compiled code as ``np.uint64(key)``) and eta ~ N(0, I_2), and returns
        (z0, v0) = chol(P_inf) eta: a stationary start. The stream's grid point 0 is (z0, v0).
        """
        self._require_filter("filter_start")
        _check_rng(rng)
        key, eta0, eta1 = stream_draws(rng)
        c00, c10, c11 = self.start_factor
        return key, c00 * eta0, c10 * eta0 + c11 * eta1

    @property
    def start_factor(self) -> tuple[float, float, float]:
        """Lower Cholesky factor (c00, c10, c11) of the stationary covariance P_inf: the
        stream starts at (z0, v0) = (c00 eta0, c10 eta0 + c11 eta1) [m, m/s]."""
        self._require_filter("start_factor")
        return _start_factor(self)

    def _require_filter(self, what: str) -> None:
        if self.method != "filter":
            raise ValueError(f'{what} needs method="filter"; this road has '
                             f"method={self.method!r}")

    def realise(self, rng: np.random.Generator | None, duration: float,
                sample_interval: float | None = None) -> HarmonicRoad | FilteredNoiseRoad:
        """One realisation covering t in [0, ``duration``] [s], by the road's method.

        Filter: a :class:`FilteredNoiseRoad` on the grid h = ``sample_interval`` [s] (default
        :data:`DEFAULT_SAMPLE_INTERVAL`), grid points 0 .. ceil(duration / h) + 1, started with
        :meth:`filter_start` (the stream a kernel generates from the same ``rng``: grid point
        j >= 1 is the filter step from j - 1 with noise index j - 1).

        Harmonic (``sample_interval`` ignored): a :class:`HarmonicRoad` with period
        ``duration``. Spatial frequencies n_i = i dn, dn = 1 / (V duration), for all integers i
        with n_min <= n_i <= n_max; amplitudes A_i = sqrt(2 P_i), P_i the integral of Gd over
        the harmonic's bin [n_i - dn/2, n_i + dn/2] (the first bin from n_min, the last to
        n_max); phases uniform on [0, 2 pi) from ``rng``; temporal frequencies
        f_i = n_i V = i / duration. Its mean-square height over one period is exactly
        :meth:`variance`, the integral of Gd over the band.

        Raises
        ------
        TypeError
            If ``rng`` is not a ``numpy.random.Generator``.
        ValueError
            If ``duration`` (or ``sample_interval``) is not finite and > 0, or, harmonic, so
            short that no harmonic lies in the band.
        """
        _check_rng(rng)
        duration = _check_duration(duration)
        if self.method == "harmonic":
            return self._realise_harmonic(rng, duration)
        h = (DEFAULT_SAMPLE_INTERVAL if sample_interval is None
             else check_positive("sample_interval", sample_interval))
        coefficients = self.filter_coefficients(h)
        key, height0, velocity0 = self.filter_start(rng)
        n = math.ceil(duration / h) + 2
        values = np.empty((2, n))
        generate_filtered(coefficients, np.uint64(key), height0, velocity0, n, values)
        return FilteredNoiseRoad(values[0], values[1], h)

    def _realise_harmonic(self, rng: np.random.Generator, period: float) -> HarmonicRoad:
        """One harmonic-superposition realisation with period ``period`` [s] (see
        :meth:`realise`)."""
        dn = 1.0 / (self.speed * period)
        index = np.arange(max(1, math.floor(self.n_min / dn)), math.ceil(self.n_max / dn) + 1)
        n = index * dn
        keep = (n >= self.n_min) & (n <= self.n_max)
        if not np.any(keep):
            raise ValueError(
                f"duration {period!r} s is too short for n_min = {self.n_min} cycles/m at speed "
                f"{self.speed} m/s: no harmonic in the band (need a spatial resolution "
                f"1 / (speed * duration) <= n_max - n_min)")
        index, n = index[keep], n[keep]
        # Each harmonic carries the power of its bin [n_i - dn/2, n_i + dn/2], the first and last
        # bins stretched to n_min and n_max: the realisation's variance is the band's exactly
        # (a plain sqrt(2 Gd(n_i) dn) would drop the band below the first harmonic, a large
        # share of the variance on short episodes at low speed).
        edges = np.concatenate([[self.n_min], n[:-1] + 0.5 * dn, [self.n_max]])
        amplitudes = np.sqrt(2.0 * self.band_power(edges[:-1], edges[1:]))
        phases = rng.uniform(0.0, TWO_PI, size=index.size)
        return HarmonicRoad(amplitudes, index / period, phases, period=period)


_UINT64_MAX = np.iinfo(np.uint64).max


def _check_rng(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")


@lru_cache(maxsize=256)
def _filter_coefficients(road: ISO8608, h: float) -> np.ndarray:
    """Read-only packed coefficients of ``road`` at step ``h`` [s] (cached per road and h)."""
    coefficients = discretise(*road.filter_constants, h)
    coefficients.setflags(write=False)
    return coefficients


def stream_draws(rng: np.random.Generator) -> tuple[int, float, float]:
    """The draws that start a filtered-noise stream, in this order: the key (uniform on all
    uint64, as a Python int) and eta ~ N(0, I_2). ``ISO8608.filter_start`` and the simulation's
    batched resets both draw through here, so a seed gives the same road either way."""
    key = int(rng.integers(0, _UINT64_MAX, dtype=np.uint64, endpoint=True))
    eta0, eta1 = rng.standard_normal(2).tolist()
    return key, eta0, eta1


@lru_cache(maxsize=256)
def _start_factor(road: ISO8608) -> tuple[float, float, float]:
    """Lower Cholesky factor (c00, c10, c11) of ``road``'s P_inf (cached per road)."""
    chol = np.linalg.cholesky(stationary_covariance(*road.filter_constants))
    return float(chol[0, 0]), float(chol[1, 0]), float(chol[1, 1])


# ----------------------------------------------------------------------------- measured profiles

@dataclass(frozen=True, init=False, eq=False, repr=False)
class FromSamples(_DeterministicRoad):
    """A measured profile, linearly interpolated in distance x = speed * t.

    Outside the data (x < distance[0] or x > distance[-1]) the height is held at the end values
    and the velocity is 0. The velocity is slope * speed on each segment; at a sample point it is
    the slope of the segment to its right (a one-sided derivative).

    Parameters
    ----------
    distance : array_like
        Distances along the road [m], 1-D, finite, strictly increasing, at least 2 points.
    height : array_like
        Heights [m], finite, same length. Stored as the attribute ``heights`` (``height(t)``
        is the road-height method).
    speed : float
        Vehicle speed [m/s], > 0.

    The arrays are stored as read-only float64 copies; equality and hashing compare values.
    """

    distance: np.ndarray
    heights: np.ndarray
    speed: float
    _slopes: np.ndarray = field(init=False, repr=False, compare=False)

    def __init__(self, distance: ArrayLike, height: ArrayLike, speed: float) -> None:
        dist = _readonly_vector("distance", distance, 2)
        heights = _readonly_vector("height", height, 2)
        if heights.size != dist.size:
            raise ValueError(f"height must have the same length as distance ({dist.size}), "
                             f"got {heights.size}")
        if np.any(np.diff(dist) <= 0.0):
            raise ValueError("distance must be strictly increasing")
        object.__setattr__(self, "distance", dist)
        object.__setattr__(self, "heights", heights)
        object.__setattr__(self, "speed", check_positive("speed", speed))
        slopes = np.diff(heights) / np.diff(dist)
        slopes.setflags(write=False)
        object.__setattr__(self, "_slopes", slopes)

    @classmethod
    def from_csv(cls, path: str | PathLike[str], speed: float,
                 delimiter: str | None = ",") -> FromSamples:
        """Read a profile from a text file of two columns: distance [m], height [m].

        Blank lines and lines starting with "#" are ignored; a first line of two non-numeric
        fields is taken as a header (column names) and skipped. ``delimiter`` None splits on
        whitespace.

        Raises
        ------
        OSError
            If the file cannot be read.
        ValueError
            If a data line does not hold exactly two numbers, or the data are invalid
            (see the class).
        """
        rows: list[tuple[float, float]] = []
        with open(path, encoding="utf-8") as handle:
            lines = [(k, line.strip()) for k, line in enumerate(handle, start=1)]
        lines = [(k, line) for k, line in lines if line and not line.startswith("#")]
        for position, (number, line) in enumerate(lines):
            fields = [item.strip() for item in line.split(delimiter)]
            try:
                values = [float(item) for item in fields]
            except ValueError:
                if position == 0 and len(fields) == 2 and not any(_is_number(item) for item in fields):
                    continue  # the header: two column names
                what = ("is neither two numbers nor a header of two column names" if position == 0
                        else "is not numeric")
                raise ValueError(f"{path}: line {number} {what} (delimiter {delimiter!r}): {line!r}") from None
            if len(values) != 2:
                raise ValueError(f"{path}: line {number}: expected 2 columns (distance, height), "
                                 f"got {len(values)}: {line!r}")
            rows.append((values[0], values[1]))
        if len(rows) < 2:
            raise ValueError(f"{path}: need at least 2 data rows, got {len(rows)}")
        data = np.array(rows)
        return cls(data[:, 0], data[:, 1], speed)

    def __repr__(self) -> str:
        return (f"FromSamples(distance={self.distance!r}, height={self.heights!r}, "
                f"speed={self.speed!r})")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return (self.speed == other.speed and np.array_equal(self.distance, other.distance)
                and np.array_equal(self.heights, other.heights))

    def __hash__(self) -> int:
        return hash((self.speed, self.distance.tobytes(), self.heights.tobytes()))

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:
        # rebuild through __init__ so that unpickled arrays are read-only again
        return type(self), (self.distance, self.heights, self.speed)

    @property
    def bandwidth(self) -> float:
        """V / (2 dx) [Hz], the Nyquist frequency of the closest samples (dx the smallest spacing)."""
        return self.speed / (2.0 * float(np.min(np.diff(self.distance))))

    def height(self, t: ArrayLike) -> np.ndarray:
        return np.interp(self.speed * _times(t), self.distance, self.heights)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        x = self.speed * _times(t)
        segment = np.searchsorted(self.distance, x, side="right") - 1
        inside = (segment >= 0) & (segment < self.distance.size - 1)
        slopes = self._slopes[np.clip(segment, 0, self.distance.size - 2)]
        return np.where(inside, slopes * self.speed, 0.0)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- shortcuts

_ISO_SPEC = re.compile(r"iso-([a-h])(?:-(\d+(?:\.\d*)?))?", re.IGNORECASE)
_ACCEPTED_SPECS = ('"iso-A" ... "iso-H" (ISO 8608 class at 20 m/s)',
                   '"iso-<class>-<km/h>", e.g. "iso-C-72" (class C at 72 km/h)')


def make_road(spec: Road | str) -> Road:
    """A road from a :class:`Road` (returned as is) or a string shortcut.

    Accepted strings (case-insensitive): "iso-A" ... "iso-H", meaning ``ISO8608(class,
    speed=20.0)``, and "iso-<class>-<speed in km/h>", e.g. "iso-C-72" for class C at 72 km/h
    (20 m/s).

    Raises
    ------
    ValueError
        For an unknown string (the message lists the accepted forms) or a zero speed.
    TypeError
        If ``spec`` is neither a Road nor a str.
    """
    if isinstance(spec, Road):
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"spec must be a Road or a str, got {type(spec).__name__}")
    match = _ISO_SPEC.fullmatch(spec.strip())
    if match is None:
        raise ValueError(f"unknown road spec {spec!r}; accepted: {'; '.join(_ACCEPTED_SPECS)}")
    road_class, kmh = match.groups()
    speed = 20.0 if kmh is None else float(kmh) / 3.6
    return ISO8608(road_class.upper(), speed=speed)
