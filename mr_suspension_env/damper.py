"""Damper models: force F(v, I), its analytic derivatives, and the exact force-to-current inverse.

Every model here is *affine in the current*:

    F(v, I) = A(v) + I B(v),      v = z_s' - z_u' [m/s],  I in [0, I_max] [A],  F [N]

with A and B polynomials of degree <= 6 in v (eq. 3), so one packed table serves every model:
``damper_force`` in the dynamics core, ``damper_parts`` (with the slopes) for the controllers.
F > 0 pushes the body down and the wheel up, i.e. opposes a positive deflection rate (eq. 1).

* ``PolynomialMRDamper``: the paper's eq. (3) with the Table 2 coefficients. The polynomial was
  fitted to peak forces at peak test velocities up to 0.6 m/s (Fig. 3) and misbehaves outside
  that range (for I >= 2 A the slope dF/dv turns negative near |v| = 1 m/s, and the force grows
  like v^5 beyond 1.5 m/s). By default A and B are therefore evaluated on |v| <= v_fit = 0.6 m/s
  and continued linearly with their boundary slopes beyond, which keeps F and dF/dv continuous
  (C1) at +-v_fit. ``extrapolation="polynomial"`` gives the raw polynomial everywhere, for
  exact reproduction of the paper.
  The fit is not dissipative in a thin sliver near v = 0: F(0, I) = b_0 I = 11.6 I N, so for
  small negative v with I > 0 (about -0.0074 < v < 0 m/s at 3 A) the damper pushes in the
  direction of motion and delivers power. It is a property of the published model, kept as is.
* ``LinearDamper(c)``: a passive viscous damper F = c v (Fig. 6); the current has no effect.

The current lag (``time_constant`` > 0) makes the applied current a state of the plant:
dI/dt = (I_command - I) / time_constant. 0 (the default) is the paper: the command applies at once.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from .params import check_nonnegative, check_positive, check_real

__all__ = [
    "Damper",
    "PolynomialMRDamper",
    "LinearDamper",
    "TABLE2_A",
    "TABLE2_B",
    "damper_parts",
    "damper_force",
    "N_COEFFS",
]

#: Table 2 of the paper: a_k [N s^k / m^k] and b_k [N s^k / (m^k A)], k = 0..6.
TABLE2_A: tuple[float, ...] = (0.0, 989.1, 17.4, -316.3, 19.0, 98.1, 1.1)
TABLE2_B: tuple[float, ...] = (11.6, 1228.5, -56.0, -970.5, 52.2, 254.3, -16.9)

N_COEFFS = 7  # polynomial degree 6
# Layout of the packed damper table passed to the compiled kernels:
# [a_0..a_6, b_0..b_6, v_fit, dA/dv(+v_fit), dA/dv(-v_fit), dB/dv(+v_fit), dB/dv(-v_fit)]
# (v_fit = inf: the raw polynomial everywhere, and the edge slopes 0: nothing continues)
_V_FIT = 2 * N_COEFFS
_A_SLOPE_HI, _A_SLOPE_LO, _B_SLOPE_HI, _B_SLOPE_LO = range(_V_FIT + 1, _V_FIT + 5)
TABLE_SIZE = 2 * N_COEFFS + 5


@njit(cache=True, inline="always")
def _fitted(v: float, table: NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """(edge, e2, beyond, A(edge), B(edge)): v clamped to [-v_fit, v_fit], its square, the
    excess beyond the fitted range (0 inside) and eq. (3)'s polynomials at the clamped value.
    Estrin's scheme (a shorter chain of dependent operations than Horner's, which matters
    inside RK4) and selects instead of branches, so that batch loops vectorise."""
    v_fit = table[_V_FIT]
    edge = v if v < v_fit else v_fit
    edge = edge if edge > -v_fit else -v_fit
    e2 = edge * edge
    e4 = e2 * e2
    a_val = ((table[0] + table[1] * edge) + e2 * (table[2] + table[3] * edge)
             + e4 * ((table[4] + table[5] * edge) + e2 * table[6]))
    b_val = ((table[7] + table[8] * edge) + e2 * (table[9] + table[10] * edge)
             + e4 * ((table[11] + table[12] * edge) + e2 * table[13]))
    return edge, e2, v - edge, a_val, b_val


@njit(cache=True, inline="always")
def damper_parts(v: float, table: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """A(v), B(v), dA/dv, dB/dv of F = A + I B: eq. (3), continued linearly beyond +-v_fit.

    (10) dF/dv = dA/dv + I dB/dv,   (11) dF/dI = B(v).
    """
    edge, e2, beyond, a_val, b_val = _fitted(v, table)
    e4 = e2 * e2
    a_slope = ((table[1] + 2.0 * table[2] * edge) + e2 * (3.0 * table[3] + 4.0 * table[4] * edge)
               + e4 * (5.0 * table[5] + 6.0 * table[6] * edge))
    b_slope = ((table[8] + 2.0 * table[9] * edge) + e2 * (3.0 * table[10] + 4.0 * table[11] * edge)
               + e4 * (5.0 * table[12] + 6.0 * table[13] * edge))
    return a_val + a_slope * beyond, b_val + b_slope * beyond, a_slope, b_slope


@njit(cache=True, inline="always")
def damper_force(v: float, current: float, table: NDArray[np.float64]) -> float:
    """F(v, I) [N], eq. (3), continued linearly beyond +-v_fit: ``damper_parts``' force with
    the continuation's slopes read from the table (constants), so the dynamics evaluate two
    polynomials instead of four."""
    _, _, beyond, a_val, b_val = _fitted(v, table)
    high = v > 0.0
    a_slope = table[_A_SLOPE_HI] if high else table[_A_SLOPE_LO]
    b_slope = table[_B_SLOPE_HI] if high else table[_B_SLOPE_LO]
    return (a_val + a_slope * beyond) + current * (b_val + b_slope * beyond)


def _with_edge_slopes(head: NDArray[np.float64]) -> NDArray[np.float64]:
    """The packed table from [a_0..a_6, b_0..b_6, v_fit]: appends the edge slopes."""
    table = np.concatenate([head, np.zeros(4)])
    v_fit = head[_V_FIT]
    if math.isfinite(v_fit):
        for index, edge in ((_A_SLOPE_HI, v_fit), (_A_SLOPE_LO, -v_fit)):
            _, _, a_slope, b_slope = damper_parts(edge, table)
            table[index] = a_slope
            table[index + 2] = b_slope
    return table


@njit(cache=True)
def _evaluate(v: NDArray[np.float64], current: NDArray[np.float64], table: NDArray[np.float64],
              force: NDArray[np.float64], d_dv: NDArray[np.float64], d_di: NDArray[np.float64]) -> None:
    for i in range(v.size):
        a_val, b_val, a_slope, b_slope = damper_parts(v[i], table)
        force[i] = a_val + current[i] * b_val
        d_dv[i] = a_slope + current[i] * b_slope
        d_di[i] = b_val


@njit(cache=True)
def _invert_one(desired: float, v: float, table: NDArray[np.float64], max_current: float,
                tolerance: float) -> tuple[float, bool]:
    a_val, b_val, _, _ = damper_parts(v, table)
    at_max = a_val + max_current * b_val
    outside = desired < min(a_val, at_max) or desired > max(a_val, at_max)
    if b_val == 0.0:  # the current has no effect at this velocity
        return 0.0, outside
    nearest = min(max((desired - a_val) / b_val, 0.0), max_current)
    # the least current whose force is within the tolerance of the nearest feasible one
    return (max(nearest - tolerance / abs(b_val), 0.0) if tolerance > 0.0 else nearest), outside


@njit(cache=True)
def _invert(desired: NDArray[np.float64], v: NDArray[np.float64], table: NDArray[np.float64],
            max_current: float, tolerance: float, out: NDArray[np.float64], outside: NDArray[np.bool_]) -> None:
    for i in range(v.size):
        out[i], outside[i] = _invert_one(desired[i], v[i], table, max_current, tolerance)


def _as_float_array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return array


def _read_only(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.setflags(write=False)
    return array


def _result(array: NDArray[np.float64]) -> NDArray[np.float64] | float:
    return float(array) if array.ndim == 0 else array


class Damper(abc.ABC):
    """Base of the current-affine damper models. Subclasses define ``table``, ``max_current``
    and ``time_constant``; the methods below are shared by all of them."""

    max_current: float
    time_constant: float

    @property
    @abc.abstractmethod
    def table(self) -> NDArray[np.float64]:
        """Packed coefficients for the compiled kernels (read-only; layout above TABLE_SIZE)."""

    def _evaluate(self, v: ArrayLike, current: ArrayLike):
        v_arr, i_arr = np.broadcast_arrays(_as_float_array("v", v), _as_float_array("current", current))
        shape = v_arr.shape
        flat_v = np.ascontiguousarray(v_arr).ravel()
        flat_i = np.ascontiguousarray(i_arr).ravel()
        force, d_dv, d_di = (np.empty(flat_v.size) for _ in range(3))
        _evaluate(flat_v, flat_i, self.table, force, d_dv, d_di)
        return force.reshape(shape), d_dv.reshape(shape), d_di.reshape(shape)

    def force(self, v: ArrayLike, current: ArrayLike) -> NDArray[np.float64] | float:
        """Damper force F(v, I) [N] for deflection rate v [m/s] and current I [A] (broadcast)."""
        return _result(self._evaluate(v, current)[0])

    def dforce_dv(self, v: ArrayLike, current: ArrayLike) -> NDArray[np.float64] | float:
        """dF/dv [N s/m], eq. (10)."""
        return _result(self._evaluate(v, current)[1])

    def dforce_dcurrent(self, v: ArrayLike) -> NDArray[np.float64] | float:
        """dF/dI [N/A], eq. (11); independent of I because F is affine in I."""
        return _result(self._evaluate(v, 0.0)[2])

    def current_for_force(self, desired_force: ArrayLike, v: ArrayLike,
                          tolerance: float = 0.0) -> NDArray[np.float64] | float:
        """The current [A] whose force at v is closest to ``desired_force`` [N].

        Exact inverse of the affine map, I = (F - A(v)) / B(v), clipped to [0, max_current]:
        because F is affine in I the clipped value gives the nearest feasible force. Where
        B(v) = 0 (the current has no effect, e.g. a linear damper) it returns 0 A. With a
        ``tolerance`` [N] > 0, the least current whose force lies within it of the nearest
        feasible force (near v = 0, where |B| is small, many currents give nearly that force).
        """
        return self.realise(desired_force, v, tolerance)[0]

    def realise(self, desired_force: ArrayLike, v: ArrayLike, tolerance: float = 0.0
                ) -> tuple[NDArray[np.float64] | float, NDArray[np.bool_] | bool]:
        """(:meth:`current_for_force`, whether each desired force lies outside the feasible
        range between the forces at 0 A and at max_current) in one pass."""
        tolerance = check_nonnegative("tolerance", tolerance)  # a force [N]
        f_arr, v_arr = np.broadcast_arrays(_as_float_array("desired_force", desired_force),
                                           _as_float_array("v", v))
        shape = v_arr.shape
        out = np.empty(v_arr.size)
        outside = np.empty(v_arr.size, dtype=np.bool_)
        self.realise_into(np.ascontiguousarray(f_arr).ravel(), np.ascontiguousarray(v_arr).ravel(), float(tolerance),
                          out, outside)
        flags = outside.reshape(shape)
        return _result(out.reshape(shape)), (bool(flags) if flags.ndim == 0 else flags)

    def realise_into(self, desired_force: NDArray[np.float64], v: NDArray[np.float64], tolerance: float,
                     out: NDArray[np.float64], outside: NDArray[np.bool_]) -> None:
        """:meth:`realise` into ``out`` and ``outside`` without checks (1-D float64 arrays of one
        size, finite; the env's per-step path)."""
        _invert(desired_force, v, self.table, self.max_current, tolerance, out, outside)

    def current_for_scalar(self, desired_force: float, v: float, tolerance: float) -> tuple[float, bool]:
        """:meth:`realise` of one finite force [N] at one deflection rate [m/s], unchecked (the
        single env's per-step path): (current [A], whether the force is outside the feasible range)."""
        return _invert_one(desired_force, v, self.table, self.max_current, tolerance)

    def force_limits(self, v: ArrayLike) -> tuple[NDArray[np.float64] | float, NDArray[np.float64] | float]:
        """(F at 0 A, F at max_current) [N] at deflection rate v: the feasible forces lie between."""
        return self.force(v, 0.0), self.force(v, self.max_current)


@dataclass(frozen=True)
class PolynomialMRDamper(Damper):
    """The paper's MR damper, eq. (3) with Table 2 coefficients.

    Attributes
    ----------
    a, b : tuple of 7 floats
        Coefficients a_k [N (s/m)^k] and b_k [N (s/m)^k / A] of eq. (3); default Table 2.
    v_fit : float
        Edge of the fitted velocity range [m/s] (0.6 m/s, the largest peak test velocity of
        Fig. 3). Beyond +-v_fit the force continues linearly (C1) unless
        ``extrapolation="polynomial"``.
    extrapolation : "linear" or "polynomial"
        "linear" (default, robust) or "polynomial" (the raw sixth-order fit everywhere).
    max_current : float
        Largest coil current [A] (3 A in the paper).
    time_constant : float
        First-order lag of the applied current [s]; 0 (the paper) applies commands at once,
        10-15 ms is typical of automotive MR dampers.
    """

    a: tuple[float, ...] = TABLE2_A
    b: tuple[float, ...] = TABLE2_B
    v_fit: float = 0.6
    extrapolation: Literal["linear", "polynomial"] = "linear"
    max_current: float = 3.0
    time_constant: float = 0.0

    def __post_init__(self) -> None:
        for name in ("a", "b"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
                raise TypeError(f"{name} must be a sequence of {N_COEFFS} coefficients, got {value!r}")
            coeffs = tuple(check_real(f"{name}[{k}]", c) for k, c in enumerate(value))
            if len(coeffs) != N_COEFFS:
                raise ValueError(f"{name} must have {N_COEFFS} coefficients (degree 6), got {len(coeffs)}")
            object.__setattr__(self, name, coeffs)
        object.__setattr__(self, "v_fit", check_positive("v_fit", self.v_fit))
        if self.extrapolation not in ("linear", "polynomial"):
            raise ValueError(f"extrapolation must be 'linear' or 'polynomial', got {self.extrapolation!r}")
        object.__setattr__(self, "max_current", check_positive("max_current", self.max_current))
        object.__setattr__(self, "time_constant", check_nonnegative("time_constant", self.time_constant))

    @cached_property
    def table(self) -> NDArray[np.float64]:
        v_fit = math.inf if self.extrapolation == "polynomial" else self.v_fit
        return _read_only(_with_edge_slopes(np.array(self.a + self.b + (v_fit,), dtype=np.float64)))


@dataclass(frozen=True)
class LinearDamper(Damper):
    """A passive viscous damper F = c v (the paper's Fig. 6); the current is ignored.

    Attributes
    ----------
    damping : float
        c [N s/m], > 0.
    max_current : float
        Upper bound of the (ineffective) current [A], so the env's action space stays [0, 3] A.
    """

    damping: float = 1500.0
    max_current: float = 3.0

    time_constant = 0.0  # no coil: nothing lags

    def __post_init__(self) -> None:
        object.__setattr__(self, "damping", check_positive("damping", self.damping))
        object.__setattr__(self, "max_current", check_positive("max_current", self.max_current))

    @cached_property
    def table(self) -> NDArray[np.float64]:
        table = np.zeros(TABLE_SIZE)
        table[1] = self.damping
        table[_V_FIT] = math.inf
        return _read_only(table)
