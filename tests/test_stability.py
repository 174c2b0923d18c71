"""Tests of the RK4 step limit (``stability``): RK4's stability region, closed forms for the
linear passive car and the current lag, the default MR car against direct linearisations, and
the free response just inside and just outside the limit (linearised and nonlinear)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mr_suspension_env.damper import LinearDamper, PolynomialMRDamper
from mr_suspension_env.dynamics import QuarterCarModel
from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.roads import Sine
from mr_suspension_env.simulation import Simulation, SuspensionTask
from mr_suspension_env.stability import (RK4_IMAGINARY_LIMIT, RK4_REAL_LIMIT, check_sim_dt,
                                         max_stable_sim_dt, rk4_amplification, rk4_step_limits,
                                         stability_limit)

TABLE1 = QuarterCarParams()
DEFAULT = QuarterCarModel()


def first_exit(direction: complex) -> float:
    """Independent t*: the smallest positive root of |R(t u)|^2 - 1, a degree-8 polynomial in t."""
    coeffs = np.array([1.0, 1.0, 1 / 2, 1 / 6, 1 / 24]) * direction ** np.arange(5)  # R(t u) in t
    poly = np.polynomial.polynomial
    square = poly.polymul(coeffs, np.conj(coeffs)).real
    square[0] -= 1.0
    roots = poly.polyroots(square[1:])  # the root t = 0 divided out
    real = roots[(np.abs(roots.imag) < 1e-9) & (roots.real > 1e-9)].real
    return float(real.min())


def explicit_a(p: QuarterCarParams, c: float) -> np.ndarray:
    """d/dt (z_s, z_s', z_u, z_u') of eqs. (1)-(2) with F = c v, written out."""
    ms, mu, ks, kt, ct = p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness, p.tire_damping
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-ks / ms, -c / ms, ks / ms, c / ms],
        [0.0, 0.0, 0.0, 1.0],
        [ks / mu, c / mu, -(ks + kt) / mu, -(c + ct) / mu],
    ])


def amplification_matrix(a: np.ndarray, h: float) -> np.ndarray:
    """RK4's one-step matrix for x' = A x: I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24."""
    z = h * a
    eye = np.eye(a.shape[-1])
    return eye + z @ (eye + z @ (eye / 2 + z @ (eye / 6 + z / 24)))


def spectral_radius(m: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


# ============================================================================ RK4's region

def test_closed_forms_on_the_axes() -> None:
    # |R(iy)|^2 = 1 - y^6/72 + y^8/576 <= 1 iff y <= sqrt(8); R(-x) = 1 iff x^3 - 4x^2 + 12x - 24 = 0
    assert abs(rk4_amplification(1j * RK4_IMAGINARY_LIMIT)) == pytest.approx(1.0, abs=1e-14)
    assert rk4_amplification(-RK4_REAL_LIMIT).real == pytest.approx(1.0, abs=1e-14)
    assert np.polyval([1.0, -4.0, 12.0, -24.0], RK4_REAL_LIMIT) == pytest.approx(0.0, abs=1e-12)
    limits = rk4_step_limits([70j, -70j, -200.0, 0.0, 1e-7, 3.0, 0.0 + 0j])
    np.testing.assert_allclose(limits[:3], [RK4_IMAGINARY_LIMIT / 70, RK4_IMAGINARY_LIMIT / 70,
                                            RK4_REAL_LIMIT / 200], rtol=1e-14)
    assert np.all(np.isinf(limits[3:]))  # no limit from zero (an integrator) or growing modes


def test_tiny_real_parts_near_the_imaginary_axis() -> None:
    # with Re z > 0 the region excludes a neighbourhood of 0, so a naive first exit along
    # the ray of 1e-12 + 70j would be about 1e-3 of the true limit; noise is taken as 0
    for re in (1e-12, 1e-300, 0.0, -1e-300, -1e-12):
        assert rk4_step_limits(re + 70j) * 70 == pytest.approx(RK4_IMAGINARY_LIMIT, rel=1e-9)
    # a genuinely growing oscillation is limited by its imaginary part alone
    assert rk4_step_limits(5.0 + 70j) == pytest.approx(RK4_IMAGINARY_LIMIT / 70, rel=1e-14)


def test_step_limits_match_the_polynomial_roots_and_bound_an_interval() -> None:
    angles = np.linspace(math.pi / 2 + 1e-6, math.pi, 401)
    directions = np.exp(1j * angles)
    t_star = rk4_step_limits(directions)
    expected = np.array([first_exit(u) for u in directions])
    np.testing.assert_allclose(t_star, expected, rtol=1e-11)
    # inside on the whole segment [0, t*], outside on (t*, 3.2]: one interval per ray
    s = np.linspace(0.0, 1.0, 2001)[1:]
    inside = np.abs(rk4_amplification(directions[:, None] * t_star[:, None] * s)) <= 1.0 + 1e-12
    assert np.all(inside)
    beyond = t_star[:, None] * (1.0 + 1e-9) + (3.2 - t_star[:, None]) * s
    assert np.all(np.abs(rk4_amplification(directions[:, None] * beyond)) > 1.0)
    # the documented range of t* over the left half-plane
    assert 2.6155 < t_star.min() < 2.6157 and 2.9600 < t_star.max() < 2.9602
    # and the scale: h |lambda| = t*
    assert rk4_step_limits(50.0 * directions[17]) == pytest.approx(t_star[17] / 50.0, rel=1e-14)


# ============================================================================ closed forms

@pytest.mark.parametrize("params", [TABLE1, QuarterCarParams(tire_damping=300.0)],
                         ids=["table 1", "tire damping"])
@pytest.mark.parametrize("c", [300.0, 1500.0, 4000.0, 8000.0])
def test_linear_passive_car_against_the_explicit_matrix(params: QuarterCarParams, c: float) -> None:
    model = QuarterCarModel(params, LinearDamper(c))
    a = explicit_a(params, c)
    a_model, _ = model.linearize(model.equilibrium(0.0), 0.0)
    np.testing.assert_allclose(a_model, a, rtol=1e-8, atol=1e-8 * np.abs(a).max())
    eigenvalues = np.linalg.eigvals(a)
    per_mode = [first_exit(lam / abs(lam)) / abs(lam) for lam in eigenvalues]
    limit = stability_limit(model)
    assert limit.sim_dt == pytest.approx(min(per_mode), rel=1e-9)
    assert limit.eigenvalue == pytest.approx(eigenvalues[int(np.argmin(per_mode))], rel=1e-7)


def test_undamped_limit_is_two_sqrt_two_over_the_wheel_hop_frequency() -> None:
    # c -> 0: purely imaginary modes, the undamped frequencies from
    # m_s m_u w^4 - [k_s (m_s + m_u) + k_t m_s] w^2 + k_s k_t = 0
    ms, mu, ks, kt = 390.0, 41.0, 25e3, 170e3
    w_wheel = math.sqrt(max(np.roots([ms * mu, -(ks * (ms + mu) + kt * ms), ks * kt]).real))
    model = QuarterCarModel(TABLE1, LinearDamper(1e-6))
    assert max_stable_sim_dt(model) == pytest.approx(RK4_IMAGINARY_LIMIT / w_wheel, rel=1e-8)


def test_current_lag_eigenvalue() -> None:
    # the lag -1/tau is an eigenvalue of the 5 x 5 A; at tau = 5 ms it binds: 2.785 tau
    fast = stability_limit(QuarterCarModel(TABLE1, PolynomialMRDamper(time_constant=0.005)))
    assert fast.sim_dt == pytest.approx(RK4_REAL_LIMIT * 0.005, rel=1e-9)
    assert fast.eigenvalue == pytest.approx(-200.0, rel=1e-9)
    # at 15 ms (41.8 ms) the mechanics bind, as without a lag
    slow = max_stable_sim_dt(QuarterCarModel(TABLE1, PolynomialMRDamper(time_constant=0.015)))
    assert slow == pytest.approx(max_stable_sim_dt(DEFAULT), rel=1e-9)


# ============================================================================ the MR car

def direct_limits(model: QuarterCarModel, currents: np.ndarray, rate: float) -> np.ndarray:
    """Limit per current from one ``linearize`` per current (no interpolation)."""
    out = []
    for current in currents:
        state = model.equilibrium(current)
        state[1] = rate
        a, _ = model.linearize(state, current)
        out.append(rk4_step_limits(np.linalg.eigvals(a)).min())
    return np.array(out)


def test_default_model_limit() -> None:
    limit = stability_limit(DEFAULT)
    assert limit.sim_dt == pytest.approx(0.039564, abs=5e-7)
    assert limit.eigenvalue == pytest.approx(-32.19 + 58.13j, abs=0.01)
    assert limit.current == pytest.approx(1.3) and limit.regime == "tire on the road"
    assert max_stable_sim_dt(DEFAULT) == limit.sim_dt
    # the same as one linearize per grid current (equilibrium and both extreme-slope rates)
    grid = np.linspace(0.0, 3.0, 61)
    damper = DEFAULT.damper
    v = np.linspace(-0.6, 0.6, 2401)
    slopes = np.stack([damper.dforce_dv(v, 0.0), damper.dforce_dv(v, 3.0)])
    rates = [0.0, v[np.argmax(slopes) % v.size], v[np.argmin(slopes) % v.size]]
    direct = min(direct_limits(DEFAULT, grid, rate).min() for rate in rates)
    assert limit.sim_dt == pytest.approx(direct, rel=1e-9)
    # the fit is steepest off v = 0, so the equilibria alone give a (slightly) larger limit
    assert damper.dforce_dv(rates[1], 3.0) > damper.dforce_dv(0.0, 3.0)
    assert limit.sim_dt <= direct_limits(DEFAULT, grid, 0.0).min()


def test_every_damper_slope_of_the_fitted_range_is_covered() -> None:
    # Away from the bump stops and lift-off the Jacobian's eigenvalues depend on the operating
    # point only through s = dF/dv, so LinearDamper(s) over the whole range of s reached for
    # |v| <= 0.6 m/s, 0 <= I <= 3 A (673 .. 4677 N s/m) must not go below the limit found; the
    # limit is not monotonic in s (it has an interior minimum near 2600 N s/m), hence the scan.
    damper = DEFAULT.damper
    v = np.linspace(-0.6, 0.6, 1201)
    slopes = np.concatenate([damper.dforce_dv(v, 0.0), damper.dforce_dv(v, 3.0)])
    limit = max_stable_sim_dt(DEFAULT)
    scan = [max_stable_sim_dt(QuarterCarModel(TABLE1, LinearDamper(s)))
            for s in np.linspace(slopes.min(), slopes.max(), 300)]
    assert min(scan) >= limit * (1 - 1e-4)  # the 61-current grid resolves the minimum to 1e-4
    assert min(scan) <= limit * (1 + 1e-3)


def test_bump_stops_and_lift_off_regimes() -> None:
    bump = stability_limit(QuarterCarModel(TABLE1.replace(bump_stops=True)))
    assert bump.regime == "bump stop engaged" and bump.sim_dt < max_stable_sim_dt(DEFAULT)
    # tire off the road: the free wheel's double zero eigenvalue imposes nothing, the damper's
    # fast real relative mode at 3 A does: lambda^2 + s mu lambda + k_s mu = 0, mu = 1/m_s + 1/m_u
    lifted = stability_limit(QuarterCarModel(TABLE1.replace(tire_lift_off=True)))
    assert lifted.regime == "tire off the road" and lifted.current == 3.0
    mu = 1.0 / 390.0 + 1.0 / 41.0
    s = DEFAULT.damper.dforce_dv(lifted.deflection_rate, 3.0)
    fast = min(np.roots([1.0, s * mu, 25e3 * mu]).real)
    assert lifted.eigenvalue == pytest.approx(fast, rel=1e-7)
    assert lifted.sim_dt == pytest.approx(RK4_REAL_LIMIT / -fast, rel=1e-7)


# ============================================================================ free responses

def operating_jacobians(model: QuarterCarModel) -> list[np.ndarray]:
    out = []
    for current in np.linspace(0.0, model.damper.max_current, 61):
        for rate in (0.0, -0.0155, -0.6):
            state = model.equilibrium(current)
            state[1] = rate
            out.append(model.linearize(state, current)[0])
    return out


@pytest.mark.parametrize("model", [DEFAULT, QuarterCarModel(TABLE1, LinearDamper(1500.0)),
                                   QuarterCarModel(TABLE1, PolynomialMRDamper(time_constant=0.005))],
                         ids=["MR damper", "linear damper", "MR damper, 5 ms lag"])
def test_amplification_matrix_at_the_boundary(model: QuarterCarModel) -> None:
    limit = stability_limit(model)
    inside = 0.999 * limit.sim_dt
    assert max(spectral_radius(amplification_matrix(a, inside)) for a in operating_jacobians(model)) <= 1.0
    state = model.equilibrium(limit.current)
    state[1] = limit.deflection_rate
    a, _ = model.linearize(state, limit.current)
    assert spectral_radius(amplification_matrix(a, 1.001 * limit.sim_dt)) > 1.0 + 1e-4


def rk4_free_response(model: QuarterCarModel, current: float, h: float, steps: int,
                      start: np.ndarray) -> np.ndarray:
    """|state - equilibrium| after each step of RK4 on the model's nonlinear rhs (flat road)."""
    eq = model.equilibrium(current)
    x = eq + start
    out = []
    for _ in range(steps):
        k1 = model.rhs(x, current)
        k2 = model.rhs(x + 0.5 * h * k1, current)
        k3 = model.rhs(x + 0.5 * h * k2, current)
        k4 = model.rhs(x + h * k3, current)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out.append(np.max(np.abs(x - eq)[:4]))  # [m] and [m/s] alike: only ratios are used
    return np.array(out)


@pytest.mark.parametrize("model", [DEFAULT, QuarterCarModel(TABLE1, LinearDamper(1500.0))],
                         ids=["MR damper", "linear damper"])
def test_nonlinear_free_response_at_the_boundary(model: QuarterCarModel) -> None:
    limit = stability_limit(model)
    amplitude = 1e-9  # a small deflection, at rest: the linear range of the MR damper
    start = np.array([amplitude, 0.0, -amplitude, 0.0, 0.0])
    steps = 3000
    h = 0.999 * limit.sim_dt
    early = slice(0, steps // 10)
    inside_rhs = rk4_free_response(model, limit.current, h, steps, start)
    assert np.all(np.isfinite(inside_rhs)) and max(inside_rhs[steps // 2:]) < max(inside_rhs[early])
    task = dict(damper=model.damper, road=Sine(0.0, 1.0), sim_dt=h, control_dt=h, duration=steps * h)
    if h >= 0.04:  # the env also runs ISO 2631-1's Wk at sim_dt, which is unstable from 0.04 s
        with pytest.raises(ValueError, match="too coarse for the ISO 2631-1 Wk filter"):
            SuspensionTask(**task)
    else:  # just inside: the kernel itself (Simulation) on a flat road, the current held
        sim = Simulation(SuspensionTask(**task), 1)
        sim.reset_car(0, np.random.default_rng(0))
        equilibrium = model.equilibrium(limit.current)
        sim.state[:, 0] = equilibrium + start
        sim.command[:] = limit.current
        size = []
        for _ in range(steps):
            sim.advance()
            size.append(np.max(np.abs(sim.state[:4, 0] - equilibrium[:4])))
        np.testing.assert_allclose(inside_rhs, size, rtol=1e-6, atol=1e-6 * max(size))  # same RK4
    # just outside: the same RK4 on the nonlinear rhs grows, steadily, by orders of magnitude
    outside = rk4_free_response(model, limit.current, 1.001 * limit.sim_dt, steps, start)
    assert outside[-1] > 1e3 * max(outside[early]) and outside[-1] > 10.0 * outside[steps // 2]


# ============================================================================ the check

def test_check_sim_dt() -> None:
    limit = max_stable_sim_dt(DEFAULT)
    check_sim_dt(DEFAULT, 0.001)
    check_sim_dt(DEFAULT, limit)  # exactly at the limit: accepted, no hidden margin
    with pytest.raises(ValueError) as info:
        check_sim_dt(DEFAULT, 0.05)
    message = str(info.value)
    assert "sim_dt = 0.05 s" in message and "0.039564 s" in message
    assert "-32.19+58.13j 1/s" in message and "I = 1.3 A" in message
    assert "Choose sim_dt <= 0.03956 s" in message
    check_sim_dt(DEFAULT, 0.03956)  # the advice passes
    with pytest.raises(ValueError, match="sim_dt"):
        check_sim_dt(DEFAULT, math.nextafter(limit, 1.0))
    with pytest.raises(ValueError, match="sim_dt"):
        check_sim_dt(DEFAULT, -0.001)
    with pytest.raises(TypeError, match="sim_dt"):
        check_sim_dt(DEFAULT, "0.001")
    with pytest.raises(TypeError, match="QuarterCarModel"):
        check_sim_dt(TABLE1, 0.001)  # type: ignore[arg-type]


def test_current_grid_argument() -> None:
    coarse = max_stable_sim_dt(DEFAULT, currents=[0.0, 3.0])
    assert coarse == pytest.approx(max_stable_sim_dt(DEFAULT, currents=[0.0, 3.0]))
    assert coarse >= max_stable_sim_dt(DEFAULT)  # fewer currents, fewer constraints
    assert max_stable_sim_dt(DEFAULT, currents=[1.3]) == pytest.approx(max_stable_sim_dt(DEFAULT))
    for bad in ([], [-0.1], [3.5], [[1.0]]):
        with pytest.raises(ValueError, match="currents"):
            max_stable_sim_dt(DEFAULT, currents=bad)
    with pytest.raises(ValueError, match="currents"):
        max_stable_sim_dt(DEFAULT, currents=[math.nan])


def test_cached_per_model() -> None:
    from mr_suspension_env.stability import _cached_limit

    params = TABLE1.replace(sprung_mass=391.0)  # a model no other test has computed
    first = max_stable_sim_dt(QuarterCarModel(params))
    hits = _cached_limit.cache_info().hits
    for _ in range(3):
        assert max_stable_sim_dt(QuarterCarModel(params)) == first  # an equal model...
    assert _cached_limit.cache_info().hits == hits + 3             # ...is served by the cache