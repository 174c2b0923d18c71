"""The largest physics step ``sim_dt`` for which the env's fixed-step RK4 is stable.

Classical RK4 multiplies a mode x' = lambda x by R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 per step,
z = h lambda; the step h is stable for the mode when |R(h lambda)| <= 1. Along a ray from the
origin into the left half-plane that set is one interval [0, t*/|lambda|] (t* between 2.616 and
2.96; 2 sqrt(2) on the imaginary axis, 2.785 on the negative real axis), so each eigenvalue of the
plant's Jacobian limits h to t*/|lambda|, and the plant to the smallest of those.

The quarter car is nonlinear, so the limit is taken over operating points, each linearised with
``QuarterCarModel.linearize`` (the current lag -1/tau is an eigenvalue when the damper has one):

* currents: a grid over [0, damper.max_current] (61 points by default, endpoints included);
* deflection rates: 0 (the static equilibrium ``model.equilibrium(I)``) and the two rates at
  which the damper slope dF/dv is largest and smallest over the fitted range |v| <= v_fit (the
  slope of the Table 2 fit is not largest at v = 0, and the limit is not monotonic in it);
* contact regimes: the tire on the road; with the options enabled also the bump stops engaged
  and the tire off the road (which removes k_t but not the damper: at 3 A its fast real mode
  gives the smallest limit).

It is therefore a limit for small motions about these states, not a proof for large ones. The
Jacobian is affine in the current (F is), so each (rate, regime) is linearised at 0 A, at
max_current and halfway (which must agree with the interpolation, else every grid current is
linearised), and interpolated over the grid. Between grid currents the limit can be lower, by
about 1e-4 (relative) for the default model at 61 points. Results are cached per model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dynamics import QuarterCarModel
from .validation import check_array, check_positive

__all__ = [
    "RK4_IMAGINARY_LIMIT",
    "RK4_REAL_LIMIT",
    "DEFAULT_CURRENT_POINTS",
    "StabilityLimit",
    "rk4_amplification",
    "rk4_step_limits",
    "stability_limit",
    "max_stable_sim_dt",
    "check_sim_dt",
]

#: h |lambda| <= 2 sqrt(2) for a purely imaginary eigenvalue (|R(iy)|^2 = 1 - y^6/72 + y^8/576).
RK4_IMAGINARY_LIMIT = 2.0 * math.sqrt(2.0)
#: h |lambda| <= 2.7853 for a negative real one: the real root of x^3 - 4 x^2 + 12 x - 24 = 0.
RK4_REAL_LIMIT = 2.785293563405282
#: Currents of the default grid, 0 .. max_current.
DEFAULT_CURRENT_POINTS = 61

_T_LOW, _T_HIGH = 2.61, 2.97  # bounds of t* over the closed left half-plane (2.6156 .. 2.9601)
_RAY_END = 3.2        # |z| beyond which every left-half-plane ray is outside (max t* = 2.961)
_RAY_SAMPLES = 64     # coarse scan for the first exit, then bisection to machine precision
_BISECTIONS = 48      # halves the 0.05 bracket to below the rounding of t*
_AFFINE_RTOL = 1e-6   # relative mismatch of the halfway Jacobian that rejects interpolation
_RATE_SAMPLES = 2401  # deflection rates searched for the extreme damper slopes


def rk4_amplification(z: ArrayLike) -> NDArray[np.complex128]:
    """RK4's stability function R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (z = h lambda)."""
    z = np.asarray(z, dtype=np.complex128)
    return 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))


def rk4_step_limits(eigenvalues: ArrayLike) -> NDArray[np.float64]:
    """The largest step h [s] with |R(s lambda)| <= 1 for all 0 <= s <= h, per eigenvalue
    lambda [1/s] (any shape); inf where there is no limit.

    Re(lambda) > 0 is taken as 0: such a mode grows in the plant itself, at any step, and only
    its oscillation is limited (2 sqrt(2) / |Im lambda|). This also keeps rounding noise off the
    imaginary axis, where the region is not star-shaped: for Re z > 0 it excludes the
    neighbourhood of 0. A zero eigenvalue (an integrator: a free wheel) imposes no limit.
    """
    lam = np.asarray(eigenvalues, dtype=np.complex128)
    re = np.minimum(lam.real, 0.0)
    modulus = np.hypot(re, lam.imag)
    limits = np.full(lam.shape, np.inf)
    on_axis = (re == 0.0) & (modulus > 0.0)
    limits[on_axis] = RK4_IMAGINARY_LIMIT / modulus[on_axis]
    left = re < 0.0
    if np.any(left):
        direction = (re[left] + 1j * lam.imag[left]) / modulus[left]
        t = np.linspace(0.0, _RAY_END, _RAY_SAMPLES + 1)[1:]
        outside = np.abs(rk4_amplification(direction[:, None] * t[None, :])) > 1.0
        first = np.argmax(outside, axis=1)  # every ray is outside at _RAY_END
        lo = np.where(first > 0, t[first - 1], 0.0)
        hi = t[first]
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            out = np.abs(rk4_amplification(direction * mid)) > 1.0
            hi = np.where(out, mid, hi)
            lo = np.where(out, lo, mid)
        limits[left] = lo / modulus[left]
    return limits


@dataclass(frozen=True)
class StabilityLimit:
    """The RK4 step limit of a model and the mode that sets it.

    Attributes
    ----------
    sim_dt : float
        Largest stable step [s] (inf if nothing limits it).
    eigenvalue : complex
        The limiting eigenvalue [1/s] of the plant's Jacobian.
    current : float
        Applied current of that operating point [A].
    deflection_rate : float
        Deflection rate z_s' - z_u' of that operating point [m/s] (0: static equilibrium).
    regime : str
        "tire on the road", "bump stop engaged", "tire off the road" or both of the latter.
    """

    sim_dt: float
    eigenvalue: complex
    current: float
    deflection_rate: float
    regime: str

    def describe(self) -> str:
        """The limiting mode and its operating point, for messages."""
        lam = self.eigenvalue
        return (f"eigenvalue {lam.real:.4g}{lam.imag:+.4g}j 1/s (|lambda| = {abs(lam):.4g} rad/s) "
                f"of the linearisation at I = {self.current:.4g} A, deflection rate "
                f"{self.deflection_rate:.4g} m/s, {self.regime}")


def _regimes(model: QuarterCarModel) -> list[tuple[str, float, float]]:
    """(name, extra deflection [m], wheel height [m]) of each contact regime to linearise."""
    p = model.params
    stop = 1.1 * p.stroke            # 10 % of the stroke into the bump stop
    lifted = 2.0 * p.static_load / p.tire_stiffness  # the wheel twice its static tire deflection up
    regimes = [("tire on the road", 0.0, 0.0)]
    if p.bump_stops:
        regimes.append(("bump stop engaged", stop, 0.0))
    if p.tire_lift_off:
        regimes.append(("tire off the road", 0.0, lifted))
    if p.bump_stops and p.tire_lift_off:
        regimes.append(("bump stop engaged, tire off the road", stop, lifted))
    return regimes


def _extreme_slope_rates(model: QuarterCarModel) -> list[float]:
    """Deflection rates [m/s] at which dF/dv is largest and smallest over the fitted range
    (at 0 A or max_current: dF/dv is affine in I, so its extremes lie on those edges)."""
    v_fit = getattr(model.damper, "v_fit", None)
    if v_fit is None or not math.isfinite(v_fit):
        return []  # no fitted range (a linear damper: the slope is the same everywhere)
    v = np.linspace(-v_fit, v_fit, _RATE_SAMPLES)
    slopes = np.stack([np.asarray(model.damper.dforce_dv(v, current), dtype=np.float64)
                       for current in (0.0, model.damper.max_current)])
    rates = [float(v[np.unravel_index(np.argmax(slopes), slopes.shape)[1]]),
             float(v[np.unravel_index(np.argmin(slopes), slopes.shape)[1]])]
    return [rate for rate in dict.fromkeys(rates) if rate != 0.0]


def _jacobians(model: QuarterCarModel, currents: NDArray[np.float64], rate: float,
               deflection: float, wheel: float) -> NDArray[np.float64]:
    """State Jacobians A at every current (stacked), at the operating point: the equilibrium at
    that current moved by ``deflection`` and ``wheel`` [m], with deflection rate ``rate``."""

    def linearised(current: float) -> NDArray[np.float64]:
        state = model.equilibrium(current)
        state[0] += deflection + wheel  # body_pos
        state[2] += wheel               # wheel_pos
        state[1] = rate                 # body_vel (the wheel at rest)
        return model.linearize(state, current)[0]

    top = model.damper.max_current
    low, high, half = linearised(0.0), linearised(top), linearised(0.5 * top)
    scale = max(float(np.max(np.abs(low))), float(np.max(np.abs(high))))
    if np.max(np.abs(half - 0.5 * (low + high))) <= _AFFINE_RTOL * scale:
        weights = (currents / top)[:, None, None]
        return low[None] + weights * (high - low)[None]
    return np.stack([linearised(float(current)) for current in currents])


@lru_cache(maxsize=256)
def _cached_limit(model: QuarterCarModel, currents: tuple[float, ...]) -> StabilityLimit:
    return _compute_limit(model, np.array(currents))


def _compute_limit(model: QuarterCarModel, currents: NDArray[np.float64]) -> StabilityLimit:
    rates = [0.0, *_extreme_slope_rates(model)]
    points = [(regime, deflection, wheel, rate) for regime, deflection, wheel in _regimes(model)
              for rate in rates]
    jacobians = np.concatenate([_jacobians(model, currents, rate, deflection, wheel)
                                for _, deflection, wheel, rate in points])
    eigenvalues = np.linalg.eigvals(jacobians).ravel()  # (point, current, mode) flattened
    # t* lies in [_T_LOW, _T_HIGH] on every ray: only modes within that ratio of the fastest
    # can set the limit, so only those are searched (one of each conjugate pair)
    modulus = np.hypot(np.minimum(eigenvalues.real, 0.0), eigenvalues.imag)
    candidates = np.flatnonzero((modulus >= (_T_LOW / _T_HIGH) * modulus.max())
                                & (eigenvalues.imag >= 0.0))
    limits = rk4_step_limits(eigenvalues[candidates])
    best = candidates[int(np.argmin(limits))]
    if not math.isfinite(float(limits.min())):
        return StabilityLimit(math.inf, 0j, 0.0, 0.0, points[0][0])
    p, k, _ = np.unravel_index(best, (len(points), currents.size, jacobians.shape[-1]))
    regime, _, _, rate = points[p]
    return StabilityLimit(float(limits.min()), complex(eigenvalues[best]), float(currents[k]),
                          rate, regime)


def _current_grid(model: QuarterCarModel, currents: ArrayLike | None) -> tuple[float, ...]:
    top = model.damper.max_current
    if currents is None:
        return tuple(np.linspace(0.0, top, DEFAULT_CURRENT_POINTS).tolist())
    grid = check_array("currents", currents, ndim=1)
    if grid.size == 0:
        raise ValueError("currents must hold at least one current [A]")
    if np.any(grid < 0.0) or np.any(grid > top):
        raise ValueError(f"currents must lie in [0, max_current] = [0, {top!r}] A, got "
                         f"{grid.min()!r} .. {grid.max()!r}")
    return tuple(grid.tolist())


def stability_limit(model: QuarterCarModel, currents: ArrayLike | None = None) -> StabilityLimit:
    """The RK4 step limit of ``model`` and its limiting mode, over the current grid
    ``currents`` [A] (default: 61 points over [0, max_current]); see the module docstring."""
    if not isinstance(model, QuarterCarModel):
        raise TypeError(f"model must be a QuarterCarModel, got {type(model).__name__}")
    grid = _current_grid(model, currents)
    try:
        hash(model)
    except TypeError:  # an unhashable (user-defined) damper: compute without the cache
        return _compute_limit(model, np.array(grid))
    return _cached_limit(model, grid)


def max_stable_sim_dt(model: QuarterCarModel, currents: ArrayLike | None = None) -> float:
    """The largest RK4 step [s] that is stable for every linearisation of ``model`` over the
    current grid ``currents`` [A] (default 61 points over [0, max_current]); see the module."""
    return stability_limit(model, currents).sim_dt


def check_sim_dt(model: QuarterCarModel, sim_dt: float) -> None:
    """Raise ValueError if ``sim_dt`` [s] exceeds the RK4 limit of ``model``.

    The refusal is exact, with no safety factor: a margin is the caller's choice. The limit
    holds for small motions about the linearised operating points (see the module docstring).
    """
    sim_dt = check_positive("sim_dt", sim_dt)
    limit = stability_limit(model)
    if sim_dt > limit.sim_dt:
        raise ValueError(
            f"sim_dt = {sim_dt!r} s is above the RK4 stability limit of this quarter car, "
            f"{limit.sim_dt:.6g} s, so the integration diverges; the limit is set by the "
            f"{limit.describe()}. Choose sim_dt <= {_round_down(limit.sim_dt)!r} s.")


def _round_down(value: float, digits: int = 4) -> float:
    """``value`` > 0 rounded down to ``digits`` significant digits (a step that passes)."""
    quantum = 10.0 ** (math.floor(math.log10(value)) - digits + 1)
    result = float(f"{math.floor(value / quantum) * quantum:.{digits}g}")
    return result if result <= value else float(f"{result - quantum:.{digits}g}")
