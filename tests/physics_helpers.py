"""Independent reference formulas shared by the physics tests.

Nothing here is taken from the package under test: the paper's Table 2 is typed again from the
paper, the transfer functions and closed forms are those of docs/physics.md (the passive linear
quarter car), and the reference right-hand side is written out from eqs. (1)-(2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.roads import Road, RoadRealisation
from mr_suspension_env.simulation import Simulation

TWO_PI = 2.0 * math.pi

# Table 2 of the paper, typed again (k = 0..6).
PAPER_A = (0.0, 989.1, 17.4, -316.3, 19.0, 98.1, 1.1)
PAPER_B = (11.6, 1228.5, -56.0, -970.5, 52.2, 254.3, -16.9)


# ----------------------------------------------------------------------------- damper by hand

def raw_polynomial(coeffs: Sequence[float], v: np.ndarray | float) -> np.ndarray:
    """sum_k coeffs[k] v^k (no extrapolation)."""
    return np.polynomial.polynomial.polyval(v, coeffs)


def raw_polynomial_slope(coeffs: Sequence[float], v: np.ndarray | float) -> np.ndarray:
    """d/dv sum_k coeffs[k] v^k."""
    return np.polynomial.polynomial.polyval(v, np.polynomial.polynomial.polyder(coeffs))


def paper_force(v, current, v_fit: float | None = 0.6) -> np.ndarray:
    """Eq. (3) with Table 2; beyond +-v_fit A and B continue along their tangents at +-v_fit
    (the documented "linear" extrapolation); v_fit None: the raw polynomial everywhere."""
    v = np.asarray(v, dtype=float)
    current = np.asarray(current, dtype=float)
    if v_fit is None:
        return raw_polynomial(PAPER_A, v) + current * raw_polynomial(PAPER_B, v)
    edge = np.clip(v, -v_fit, v_fit)
    a = raw_polynomial(PAPER_A, edge) + raw_polynomial_slope(PAPER_A, edge) * (v - edge)
    b = raw_polynomial(PAPER_B, edge) + raw_polynomial_slope(PAPER_B, edge) * (v - edge)
    return a + current * b


# ----------------------------------------------------------------------------- linear quarter car

def characteristic_polynomial(p: QuarterCarParams, c: float) -> np.ndarray:
    """Coefficients (highest power first) of D(s) of docs/physics.md for a linear damper c."""
    ms, mu, ks, kt = p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness
    return np.array([ms * mu, c * (ms + mu), ks * (ms + mu) + kt * ms, c * kt, ks * kt])


def transfer_functions(p: QuarterCarParams, c: float, f) -> dict[str, np.ndarray]:
    """Complex responses per unit road displacement at frequencies f [Hz] (docs/physics.md):
    body_acc = s^2 Z_s/Z_r, deflection = (Z_s - Z_u)/Z_r, tire_force = k_t (Z_r - Z_u)/Z_r."""
    ms, ks, kt = p.sprung_mass, p.spring_stiffness, p.tire_stiffness
    s = 1j * TWO_PI * np.asarray(f, dtype=float)
    d = np.polyval(characteristic_polynomial(p, c), s)
    zs = kt * (c * s + ks) / d
    zu = kt * (ms * s**2 + c * s + ks) / d
    return {"body_acc": s**2 * zs, "deflection": -kt * ms * s**2 / d, "tire_force": kt * (1.0 - zu)}


def white_velocity_variances(p: QuarterCarParams, c: float, g0: float) -> dict[str, float]:
    """Closed-form stationary variances for a white road velocity of one-sided PSD g0 (docs/physics.md)."""
    ms, mu, ks, kt = p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness
    return {"body_acc": g0 * (c**2 * kt + ks**2 * (ms + mu)) / (4.0 * c * ms**2),
            "deflection": g0 * (ms + mu) / (4.0 * c)}


# ----------------------------------------------------------------------------- signal analysis

def fit_sine(t: np.ndarray, y: np.ndarray, f: float) -> complex:
    """Least-squares fit y ~ a cos(w t) + b sin(w t) + offset; returns the phasor a - i b
    (so |result| is the amplitude, and y ~ Re(result e^{i w t}))."""
    w = TWO_PI * f
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, -b)


def mechanical_energy(p: QuarterCarParams, state: np.ndarray, road_height=0.0) -> np.ndarray:
    """Kinetic plus elastic energy [J] about static equilibrium (no bump stops), rows STATE_NAMES."""
    zs, vs, zu, vu = state[0], state[1], state[2], state[3]
    return (0.5 * p.sprung_mass * vs**2 + 0.5 * p.unsprung_mass * vu**2
            + 0.5 * p.spring_stiffness * (zs - zu) ** 2
            + 0.5 * p.tire_stiffness * (zu - road_height) ** 2)


# ----------------------------------------------------------------------------- reference plant

def reference_rhs(p: QuarterCarParams, force: Callable[[float, float], float],
                  road: RoadRealisation) -> Callable:
    """f(t, y, current) for scipy: eqs. (1)-(2) written out, with the documented options
    (bump stops beyond +-stroke, tire contact force >= 0 with lift-off, tire damping)."""
    ms, mu, ks, kt, ct = (p.sprung_mass, p.unsprung_mass, p.spring_stiffness,
                          p.tire_stiffness, p.tire_damping)

    def rhs(t, y, current):
        zs, vs, zu, vu = y[0], y[1], y[2], y[3]
        zr = float(road.height(t))
        vr = float(road.velocity(t))
        d = zs - zu
        f_spring = ks * d
        if p.bump_stops and abs(d) > p.stroke:
            f_spring += math.copysign(p.bump_stop_stiffness * (abs(d) - p.stroke), d)
        f_susp = f_spring + force(vs - vu, current)
        f_tire = kt * (zr - zu) + ct * (vr - vu)
        if p.tire_lift_off:
            f_tire = max(f_tire, -p.static_load)
        return [vs, -f_susp / ms, vu, (f_susp + f_tire) / mu]

    return rhs


# ----------------------------------------------------------------------------- simulation driver

class FixedPeriodRoad(Road):
    """A random road realised with its own period (not the episode length), so that an
    episode can contain a transient followed by whole periods of the periodic steady state."""

    is_random = True

    def __init__(self, base: Road, period: float) -> None:
        self.base = base
        self.period = period

    def realise(self, rng, duration, sample_interval=None):
        return self.base.realise(rng, self.period, sample_interval=sample_interval)


def run(sim: Simulation, commands=None, rows: Sequence[int] | None = None) -> np.ndarray:
    """Advance every car through the whole episode; commands (n_steps,) or (n_steps, n) [A]
    held per period (default 0). Returns the signals after every period, shape
    (n_steps, len(rows), n) (all signal rows by default)."""
    n_steps = sim.task.n_steps
    out = []
    for k in range(n_steps):
        if commands is not None:
            sim.command[:] = commands[k]
        sim.advance()
        out.append(sim.signals.copy() if rows is None else sim.signals[list(rows)].copy())
    return np.array(out)


def end_times(sim: Simulation) -> np.ndarray:
    """Time [s] at the end of every control period."""
    return (np.arange(sim.task.n_steps) + 1) * sim.task.control_dt
