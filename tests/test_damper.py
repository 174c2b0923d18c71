"""Tests of mr_suspension_env.damper against the paper's eq. (3) / Table 2 evaluated by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from mr_suspension_env.damper import (TABLE2_A, TABLE2_B, LinearDamper, PolynomialMRDamper,
                                      damper_force, damper_parts)

from physics_helpers import PAPER_A, PAPER_B, paper_force, raw_polynomial, raw_polynomial_slope

MR = PolynomialMRDamper()
RAW = PolynomialMRDamper(extrapolation="polynomial")
V_FIT = 0.6
EPS = np.finfo(float).eps


def scale_of(coeffs_a, coeffs_b, v, current):
    """sum_k |a_k + b_k I| |v|^k: the size of the terms, for rounding tolerances."""
    v = np.abs(np.asarray(v, dtype=float))
    return sum((abs(a) + abs(b) * current) * v**k for k, (a, b) in enumerate(zip(coeffs_a, coeffs_b)))


# ----------------------------------------------------------------------------- Table 2

def test_module_table_is_table_2() -> None:
    assert TABLE2_A == PAPER_A
    assert TABLE2_B == PAPER_B
    assert MR.a == PAPER_A and MR.b == PAPER_B
    assert MR.v_fit == 0.6 and MR.max_current == 3.0 and MR.time_constant == 0.0
    assert MR.extrapolation == "linear"


def test_force_reproduces_table_2_by_hand() -> None:
    # v = 0.3 m/s, I = 1 A: sum_k (a_k + b_k) 0.3^k, the sums a_k + b_k read off Table 2:
    # 11.6, 2217.6, -38.6, -1286.8, 71.2, 352.4, -15.8; powers 1, .3, .09, .027, .0081, .00243,
    # .000729; terms 11.6 + 665.28 - 3.474 - 34.7436 + 0.57672 + 0.856332 - 0.0115182
    by_hand = 640.0839338
    assert (11.6 + 2217.6 * 0.3 - 38.6 * 0.09 - 1286.8 * 0.027 + 71.2 * 0.0081 + 352.4 * 0.00243
            - 15.8 * 0.000729) == pytest.approx(by_hand, abs=1e-9)
    assert MR.force(0.3, 1.0) == pytest.approx(by_hand, rel=1e-13)
    # v = -0.45 m/s, I = 2.5 A and a few more inside the fitted range, by explicit powers
    for v, current in [(-0.45, 2.5), (0.1, 0.0), (0.6, 3.0), (-0.6, 0.7), (0.0, 2.0), (0.05, 1.7)]:
        want = sum((a + b * current) * v**k for k, (a, b) in enumerate(zip(PAPER_A, PAPER_B)))
        assert MR.force(v, current) == pytest.approx(want, rel=1e-13, abs=1e-12)
    # zero current is the lowest curve for v > 0 (B(v) > 0 there; "passive")
    v = np.linspace(0.01, 0.6, 60)
    assert np.all(MR.force(v, 0.0) < MR.force(v, 1.0))
    assert np.all(MR.force(v, 1.0) < MR.force(v, 3.0))


def test_non_dissipative_sliver_near_zero_velocity() -> None:
    for current in (0.0, 0.5, 1.0, 2.0, 3.0):
        assert MR.force(0.0, current) == pytest.approx(11.6 * current, rel=1e-15, abs=0)  # b_0 I
    # at 3 A the force stays positive (pushing along a negative v: power F v < 0) down to
    # v = -0.0074 m/s (docs/physics.md, two digits)
    root = brentq(lambda v: MR.force(v, 3.0), -0.05, -1e-6, xtol=1e-14)
    assert root == pytest.approx(-0.0074, abs=0.00005)
    v = np.linspace(root * 0.99, -1e-6, 50)
    assert np.all(MR.force(v, 3.0) * v < 0.0)
    # the zero-current curve is dissipative everywhere (A(v) v >= 0), in both extrapolations
    v = np.linspace(-2.0, 2.0, 4001)
    assert np.all(MR.force(v, 0.0) * v >= 0.0)
    assert np.all(RAW.force(v, 0.0) * v >= 0.0)


# ----------------------------------------------------------------------------- derivatives

def velocity_grid() -> np.ndarray:
    v = np.linspace(-1.5, 1.5, 121)
    return v[np.abs(np.abs(v) - V_FIT) > 1e-4]  # not at the kink of F'' (F is only C1 there)


@pytest.mark.parametrize("damper", [MR, RAW], ids=["linear", "polynomial"])
@pytest.mark.parametrize("current", [0.0, 1.0, 2.2, 3.0])
def test_dforce_dv_matches_central_differences(damper: PolynomialMRDamper, current: float) -> None:
    v = velocity_grid()
    h = 1e-6
    fd = (damper.force(v + h, current) - damper.force(v - h, current)) / (2 * h)
    # central differences: truncation h^2 |F'''| / 6 < 1e-12 * 3e4 / 6 = 5e-9 N s/m; rounding
    # eps |F| / h < 2.2e-16 * 1e4 / 1e-6 = 2e-6 N s/m (|F| < 10 kN on this grid)
    np.testing.assert_allclose(damper.dforce_dv(v, current), fd, rtol=0, atol=5e-6)
    # eq. (10) by hand: sum k (a_k + b_k I) v^(k-1), evaluated at the clamped v for "linear"
    edge = np.clip(v, -V_FIT, V_FIT) if damper is MR else v
    want = raw_polynomial_slope(PAPER_A, edge) + current * raw_polynomial_slope(PAPER_B, edge)
    np.testing.assert_allclose(damper.dforce_dv(v, current), want, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("damper", [MR, RAW], ids=["linear", "polynomial"])
def test_dforce_dcurrent_matches_differences(damper: PolynomialMRDamper) -> None:
    v = velocity_grid()
    h = 1e-3
    fd = (damper.force(v, 1.5 + h) - damper.force(v, 1.5 - h)) / (2 * h)
    # F is affine in I: the difference quotient is exact up to rounding eps |F| / h ~ 2e-9
    np.testing.assert_allclose(damper.dforce_dcurrent(v), fd, rtol=0, atol=1e-8)
    # eq. (11): B(v) = sum b_k v^k (continued linearly beyond v_fit for "linear")
    want = paper_force(v, 1.0, v_fit=V_FIT if damper is MR else None) - paper_force(
        v, 0.0, v_fit=V_FIT if damper is MR else None)
    np.testing.assert_allclose(damper.dforce_dcurrent(v), want, rtol=1e-12, atol=1e-9)
    # independent of the current (affine force)
    np.testing.assert_allclose(damper.force(v, 2.0) - damper.force(v, 0.0),
                               2.0 * damper.dforce_dcurrent(v), rtol=1e-12, atol=1e-9)


# ----------------------------------------------------------------------------- extrapolation

@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("current", [0.0, 1.5, 3.0])
def test_linear_extension_is_c1_at_v_fit(sign: float, current: float) -> None:
    edge = sign * V_FIT
    value = raw_polynomial(PAPER_A, edge) + current * raw_polynomial(PAPER_B, edge)
    slope = raw_polynomial_slope(PAPER_A, edge) + current * raw_polynomial_slope(PAPER_B, edge)
    assert MR.force(edge, current) == pytest.approx(value, rel=1e-13)
    delta = 1e-9
    inside, outside = edge - sign * delta, edge + sign * delta
    # value continuous: both sides within |F'| delta (+ rounding) of the edge value
    for v in (inside, outside):
        assert abs(MR.force(v, current) - value) <= abs(slope) * delta * 1.01 + 1e-11
    # slope continuous: both one-sided slopes are the polynomial's slope at the edge
    assert MR.dforce_dv(outside, current) == pytest.approx(slope, rel=1e-12)
    assert MR.dforce_dv(inside, current) == pytest.approx(slope, rel=1e-8)  # |F''| delta ~ 1e-5
    h = 1e-6
    from_outside = sign * (MR.force(edge + sign * h, current) - MR.force(edge, current)) / h
    from_inside = sign * (MR.force(edge, current) - MR.force(edge - sign * h, current)) / h
    # outside the force is linear (exact up to rounding eps |F| / h ~ 4e-7); inside the
    # one-sided quotient errs by h |F''| / 2 < 1e-6 * 2e4 / 2 = 0.01 N s/m
    assert from_outside == pytest.approx(slope, abs=1e-5)
    assert from_inside == pytest.approx(slope, abs=0.01)
    # beyond the edge: F continues along the tangent (exactly linear)
    for extra in (0.1, 0.4, 0.9, 3.0):
        v = edge + sign * extra
        assert MR.force(v, current) == pytest.approx(value + slope * sign * extra, rel=1e-12)
        assert MR.dforce_dv(v, current) == pytest.approx(slope, rel=1e-12)


def test_polynomial_extrapolation_is_the_raw_sum_everywhere() -> None:
    v = np.linspace(-2.0, 2.0, 81)  # includes +-1.5 m/s
    for current in (0.0, 1.0, 2.0, 3.0):
        want = raw_polynomial(PAPER_A, v) + current * raw_polynomial(PAPER_B, v)
        # Estrin (package) vs Horner (numpy): rounding of the terms, eps * sum |term| each
        tol = 1e-13 * scale_of(PAPER_A, PAPER_B, v, current) + 1e-12
        assert np.all(np.abs(RAW.force(v, current) - want) <= tol)
        assert RAW.force(1.5, current) == pytest.approx(
            sum((a + b * current) * 1.5**k for k, (a, b) in enumerate(zip(PAPER_A, PAPER_B))), rel=1e-13)
    # the documented misbehaviour of the raw fit, which the default extension avoids
    assert RAW.dforce_dv(1.0, 2.0) < 0.0 and RAW.dforce_dv(1.0, 3.0) < 0.0
    assert RAW.force(2.0, 3.0) == pytest.approx(10e3, rel=0.02)  # "about 10 kN"
    v_out = np.linspace(0.6, 3.0, 49)
    assert np.all(MR.dforce_dv(v_out, 3.0) > 0.0) and np.all(MR.dforce_dv(-v_out, 3.0) > 0.0)
    # the extensions do differ there (the raw fit sags after its negative-slope stretch)
    assert abs(MR.force(1.5, 3.0) - RAW.force(1.5, 3.0)) > 0.2 * RAW.force(1.5, 3.0)
    # inside the fitted range both are the same
    v_in = np.linspace(-0.6, 0.6, 25)
    np.testing.assert_allclose(MR.force(v_in, 2.0), RAW.force(v_in, 2.0), rtol=1e-14, atol=1e-12)


def test_other_v_fit() -> None:
    damper = PolynomialMRDamper(v_fit=0.3)
    for v in (0.5, -0.8):
        edge = math.copysign(0.3, v)
        want = paper_force(v, 2.0, v_fit=0.3)
        assert damper.force(v, 2.0) == pytest.approx(float(want), rel=1e-12)
        assert damper.force(v, 2.0) != pytest.approx(MR.force(v, 2.0), rel=1e-3)
        assert damper.dforce_dv(v, 2.0) == pytest.approx(
            float(raw_polynomial_slope(PAPER_A, edge) + 2.0 * raw_polynomial_slope(PAPER_B, edge)),
            rel=1e-12)


# ----------------------------------------------------------------------------- inverse

def test_current_for_force_inverts_the_force() -> None:
    v = np.linspace(-1.2, 1.2, 97)[:, None]
    current = np.linspace(0.0, 3.0, 13)[None, :]
    force = MR.force(v, current)
    back = MR.current_for_force(force, v)
    assert back.shape == (97, 13)
    # the force is met to rounding
    np.testing.assert_allclose(MR.force(v, back), force, rtol=1e-12, atol=1e-9)
    # and the current itself where dF/dI = B(v) is not tiny: |dI| ~ eps (|F| + |A|) / |B|
    b = np.broadcast_to(MR.dforce_dcurrent(v), back.shape)
    sensitive = np.abs(b) > 10.0
    assert sensitive.mean() > 0.9
    tol = 8 * EPS * (np.abs(force) + np.abs(MR.force(v, 0.0))) / np.maximum(np.abs(b), 1e-300) + 1e-14
    assert np.all(np.abs(back - current)[sensitive] <= np.broadcast_to(tol, back.shape)[sensitive])


def test_current_for_force_clips_to_the_feasible_band() -> None:
    v = np.array([-1.0, -0.3, -0.05, 0.0, 0.02, 0.3, 1.0])
    f0, f3 = MR.force_limits(v)
    np.testing.assert_array_equal(f0, MR.force(v, 0.0))
    np.testing.assert_array_equal(f3, MR.force(v, 3.0))
    lo, hi = np.minimum(f0, f3), np.maximum(f0, f3)
    for desired in (hi + 50.0, lo - 50.0, hi + 1e4, lo - 1e4):
        got = MR.current_for_force(desired, v)
        assert np.all((got == 0.0) | (got == 3.0))
        # the nearest feasible force (F is affine, monotone in I at each v)
        reached = MR.force(v, got)
        np.testing.assert_allclose(np.abs(reached - desired),
                                   np.minimum(np.abs(f0 - desired), np.abs(f3 - desired)), rtol=1e-12)
    # where B(v) > 0 (v > -0.0094 m/s) a too-large force needs 3 A; where B(v) < 0, 0 A
    b = MR.dforce_dcurrent(v)
    np.testing.assert_array_equal(MR.current_for_force(hi + 50.0, v), np.where(b > 0, 3.0, 0.0))
    # inside the band the current is strictly between
    mid = MR.current_for_force(0.5 * (lo + hi), v)
    np.testing.assert_allclose(mid, 1.5, rtol=1e-9)
    # a smaller max_current clips there
    small = PolynomialMRDamper(max_current=1.0)
    assert small.current_for_force(MR.force(0.3, 2.0), 0.3) == 1.0
    assert small.force_limits(0.3)[1] == pytest.approx(MR.force(0.3, 1.0), rel=1e-15)


def test_linear_damper() -> None:
    damper = LinearDamper(1500.0)
    v = np.linspace(-2.0, 2.0, 41)
    for current in (0.0, 1.7, 3.0):
        np.testing.assert_allclose(damper.force(v, current), 1500.0 * v, rtol=1e-15, atol=0)
        np.testing.assert_allclose(damper.dforce_dv(v, current), 1500.0, rtol=1e-15)
    np.testing.assert_array_equal(damper.dforce_dcurrent(v), 0.0)
    np.testing.assert_array_equal(damper.current_for_force(1500.0 * v + 100.0, v), 0.0)
    assert damper.current_for_force(-20.0, 0.3) == 0.0
    f0, f3 = damper.force_limits(0.2)
    assert f0 == f3 == pytest.approx(300.0, rel=1e-15)
    assert damper.time_constant == 0.0 and damper.max_current == 3.0
    assert LinearDamper().damping == 1500.0


# ----------------------------------------------------------------------------- shapes

def test_vectorisation_and_broadcasting() -> None:
    assert isinstance(MR.force(0.3, 1.0), float)
    assert isinstance(MR.dforce_dv(0.3, 1.0), float)
    assert isinstance(MR.dforce_dcurrent(0.3), float)
    assert isinstance(MR.current_for_force(100.0, 0.3), float)
    v = np.linspace(-1.0, 1.0, 5)
    assert MR.force(v, 2.0).shape == (5,)
    assert MR.force(list(v), 2.0).shape == (5,)
    col, row = v[:, None], np.array([[0.0, 1.0, 2.5, 3.0]])
    grid = MR.force(col, row)
    assert grid.shape == (5, 4)
    for i in range(5):
        for j in range(4):
            assert grid[i, j] == MR.force(float(v[i]), float(row[0, j]))
    assert MR.dforce_dv(col, row).shape == (5, 4)
    np.testing.assert_array_equal(MR.dforce_dv(col, row)[:, 2], MR.dforce_dv(v, 2.5))
    assert MR.dforce_dcurrent(np.zeros((2, 3))).shape == (2, 3)
    assert MR.current_for_force(np.array([[100.0], [200.0]]), v).shape == (2, 5)
    f0, f3 = MR.force_limits(v)
    assert f0.shape == f3.shape == (5,)
    # non-contiguous and integer inputs
    wide = np.linspace(-1.0, 1.0, 10)
    np.testing.assert_array_equal(MR.force(wide[::2], 1.0), MR.force(wide[::2].copy(), 1.0))
    assert MR.force(0, 1) == MR.force(0.0, 1.0)
    np.testing.assert_array_equal(MR.force(np.ones((3, 2, 4)), 1.0), MR.force(1.0, np.ones((3, 2, 4))))
    with pytest.raises(ValueError):
        MR.force(np.zeros(3), np.zeros(4))  # shapes that do not broadcast


def test_compiled_kernels() -> None:
    table = MR.table
    assert table.shape == (19,)  # a, b, v_fit and the four edge slopes of the continuation
    for v in (-1.3, -0.6, -0.2, 0.0, 0.37, 0.6, 0.95):
        a, b, da, db = damper_parts(v, table)
        edge = min(max(v, -V_FIT), V_FIT)
        want_a = raw_polynomial(PAPER_A, edge) + raw_polynomial_slope(PAPER_A, edge) * (v - edge)
        want_b = raw_polynomial(PAPER_B, edge) + raw_polynomial_slope(PAPER_B, edge) * (v - edge)
        assert a == pytest.approx(want_a, rel=1e-13, abs=1e-12)
        assert b == pytest.approx(want_b, rel=1e-13, abs=1e-12)
        assert da == pytest.approx(raw_polynomial_slope(PAPER_A, edge), rel=1e-13)
        assert db == pytest.approx(raw_polynomial_slope(PAPER_B, edge), rel=1e-13)
        for current in (0.0, 1.2, 3.0):
            # Estrin's scheme vs Horner's: the same number to rounding of the terms
            assert damper_force(v, current, table) == pytest.approx(
                a + current * b, rel=0, abs=1e-14 * scale_of(PAPER_A, PAPER_B, max(abs(v), 0.6), current) + 1e-13)
    linear = LinearDamper(800.0).table
    assert damper_force(0.25, 2.0, linear) == pytest.approx(200.0, rel=1e-15)
    assert damper_parts(0.25, linear) == pytest.approx((200.0, 0.0, 800.0, 0.0), rel=1e-15)
    assert np.isinf(RAW.table[14]) and np.all(RAW.table[15:] == 0.0)  # raw polynomial: no edge
    for v in (-1.3, 0.0, 0.95, 2.0):  # and no continuation: damper_force is the polynomial
        a, b, _, _ = damper_parts(v, RAW.table)
        assert damper_force(v, 3.0, RAW.table) == pytest.approx(a + 3.0 * b, rel=1e-13)


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize("kwargs, field", [
    (dict(a=PAPER_A[:6]), "a"),
    (dict(a=PAPER_A + (0.0,)), "a"),
    (dict(b=PAPER_B[:3]), "b"),
    (dict(b=()), "b"),
    (dict(a=(math.nan,) + PAPER_A[1:]), r"a\[0\]"),
    (dict(b=PAPER_B[:4] + (math.inf,) + PAPER_B[5:]), r"b\[4\]"),
    (dict(v_fit=0.0), "v_fit"),
    (dict(v_fit=-0.6), "v_fit"),
    (dict(v_fit=math.nan), "v_fit"),
    (dict(v_fit=math.inf), "v_fit"),
    (dict(extrapolation="cubic"), "extrapolation"),
    (dict(extrapolation="Linear"), "extrapolation"),
    (dict(extrapolation=None), "extrapolation"),
    (dict(time_constant=-0.01), "time_constant"),
    (dict(time_constant=math.nan), "time_constant"),
    (dict(max_current=0.0), "max_current"),
    (dict(max_current=-3.0), "max_current"),
])
def test_invalid_mr_parameters_raise_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        PolynomialMRDamper(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    (dict(a=(True,) + PAPER_A[1:]), r"a\[0\]"),
    (dict(b=PAPER_B[:6] + ("1",)), r"b\[6\]"),
    (dict(v_fit="0.6"), "v_fit"),
    (dict(time_constant=True), "time_constant"),
])
def test_wrong_types_raise_type_error(kwargs: dict, field: str) -> None:
    with pytest.raises(TypeError, match=field):
        PolynomialMRDamper(**kwargs)


@pytest.mark.parametrize("damping", [0.0, -1500.0, math.nan, math.inf])
def test_invalid_linear_damping(damping: float) -> None:
    with pytest.raises(ValueError, match="damping"):
        LinearDamper(damping)


def test_valid_variants_construct() -> None:
    assert PolynomialMRDamper(time_constant=0.015).time_constant == 0.015
    assert PolynomialMRDamper(a=list(PAPER_A)).a == PAPER_A  # stored as a tuple of floats
    assert PolynomialMRDamper(a=np.array(PAPER_A)).a == PAPER_A


@pytest.mark.parametrize("call", [
    lambda: MR.force(math.nan, 1.0),
    lambda: MR.force(np.array([0.1, math.inf]), 1.0),
    lambda: MR.force(-math.inf, 1.0),
    lambda: MR.force(0.1, math.nan),
    lambda: MR.dforce_dv(math.nan, 1.0),
    lambda: MR.dforce_dcurrent(math.inf),
    lambda: MR.current_for_force(100.0, math.nan),
    lambda: MR.current_for_force(math.nan, 0.1),
    lambda: MR.force_limits(math.nan),
    lambda: LinearDamper().force(math.nan, 0.0),
], ids=["nan v", "inf in array", "-inf v", "nan current", "dF/dv", "dF/dI", "inverse v",
        "inverse force", "limits", "linear"])
def test_non_finite_inputs_raise(call) -> None:
    with pytest.raises(ValueError, match="finite"):
        call()


@pytest.mark.parametrize("value", [5.0, None])
def test_non_sequence_coefficients_raise_naming_the_field(value: object) -> None:
    with pytest.raises((TypeError, ValueError), match=r"^a\b"):
        PolynomialMRDamper(a=value)


def test_force_tolerance_picks_the_least_current_within_it_of_the_nearest_force():
    """realise(): the nearest-force current with tolerance 0; with a tolerance, the least current
    whose force is within it of the nearest feasible force; the outside flag is the comparison
    with the forces at 0 A and I_max."""
    damper = PolynomialMRDamper()
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.uniform(-0.02, 0.01, 400), rng.uniform(-1.0, 1.0, 400)])
    desired = rng.uniform(-1500.0, 1500.0, v.size)
    exact, outside = damper.realise(desired, v)
    low, high = (np.minimum(*damper.force_limits(v)), np.maximum(*damper.force_limits(v)))
    assert np.array_equal(outside, (desired < low) | (desired > high))
    assert np.array_equal(exact, damper.current_for_force(desired, v))
    nearest_force = damper.force(v, exact)
    for tolerance in (0.5, 10.0):
        least = damper.current_for_force(desired, v, tolerance)
        assert np.all(least <= exact) and np.all(least >= 0.0)
        assert np.all(np.abs(damper.force(v, least) - nearest_force) <= tolerance * (1 + 1e-9))
        # a little less current leaves the tolerance (unless already at 0 A)
        inside = least > 1e-6
        below = damper.force(v[inside], least[inside] - 1e-6)
        assert np.all(np.abs(below - nearest_force[inside]) > tolerance)
    # 0 N asked near v = 0 where B(v) is small: the exact inverse commands I_max, a 10 N tolerance 0 A
    assert damper.current_for_force(0.0, -0.008) == damper.max_current
    assert damper.current_for_force(0.0, -0.008, 10.0) == 0.0
    with pytest.raises(ValueError, match="tolerance"):
        damper.current_for_force(0.0, 0.1, -1.0)


def test_force_tolerance_is_a_force_action_option():
    from mr_suspension_env.env import MRQuarterCarEnv

    with pytest.raises(ValueError, match="force_tolerance belongs to the force action"):
        MRQuarterCarEnv(force_tolerance=1.0)
    with pytest.raises(ValueError, match="force_tolerance"):
        MRQuarterCarEnv(action="force", force_tolerance=-1.0)
    exact, tolerant = MRQuarterCarEnv(action="force"), MRQuarterCarEnv(action="force", force_tolerance=50.0)
    exact.reset(seed=3)
    tolerant.reset(seed=3)
    currents = []
    for env in (exact, tolerant):
        currents.append([env.step(np.array([0.0], np.float32))[4]["current"] for _ in range(200)])
    assert currents[1][0] <= currents[0][0] and sum(currents[1]) < 0.5 * sum(currents[0])
