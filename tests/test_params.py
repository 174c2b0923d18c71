"""Tests of QuarterCarParams (Table 1, validation, derived frequencies) and of the step checks."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from mr_suspension_env import params as params_module
from mr_suspension_env import validation as v
from mr_suspension_env.dynamics import physics_substeps
from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.simulation import SuspensionTask

POSITIVE_FIELDS = ("sprung_mass", "unsprung_mass", "spring_stiffness", "tire_stiffness", "stroke",
                   "bump_stop_stiffness", "gravity")
NONNEGATIVE_FIELDS = ("tire_damping",)
BOOL_FIELDS = ("bump_stops", "tire_lift_off")


def test_defaults_are_table_1() -> None:
    p = QuarterCarParams()
    assert (p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness) == (
        390.0, 41.0, 25_000.0, 170_000.0)
    assert p.tire_damping == 0.0  # the paper has none
    assert p.bump_stops is False and p.tire_lift_off is False  # not in the paper
    assert p.gravity == 9.81 and p.stroke == 0.1


def test_derived_quantities() -> None:
    p = QuarterCarParams()
    ms, mu, ks, kt = 390.0, 41.0, 25e3, 170e3
    assert p.static_load == pytest.approx((ms + mu) * 9.81, rel=1e-15)
    assert p.body_frequency == pytest.approx(math.sqrt(ks * kt / (ks + kt) / ms) / (2 * math.pi), rel=1e-14)
    assert p.wheel_hop_frequency == pytest.approx(math.sqrt((ks + kt) / mu) / (2 * math.pi), rel=1e-14)
    assert p.invariant_frequency == pytest.approx(math.sqrt(kt / mu) / (2 * math.pi), rel=1e-14)
    # The exact undamped modes of the two-mass system, roots in w^2 of
    # m_s m_u w^4 - [k_s (m_s + m_u) + k_t m_s] w^2 + k_s k_t = 0 (D(s) of docs/physics.md, c = 0):
    # the one-mass formulas above approximate them to the coupling, k_s / k_t ~ 15 %, squared
    # and shared between the modes: 0.15 % (body) and 0.1 % (wheel) here, within 0.5 %.
    w2 = np.sort(np.roots([ms * mu, -(ks * (ms + mu) + kt * ms), ks * kt]).real)
    body, wheel = np.sqrt(w2) / (2 * math.pi)  # 1.188 Hz, 10.99 Hz
    assert p.body_frequency == pytest.approx(body, rel=5e-3)
    assert p.wheel_hop_frequency == pytest.approx(wheel, rel=5e-3)
    # docs/physics.md: body about 1.19 Hz, wheel hop about 11.0 Hz, invariant point 10.25 Hz
    assert p.body_frequency == pytest.approx(1.2, abs=0.015)
    assert p.wheel_hop_frequency == pytest.approx(11.0, abs=0.1)
    assert p.invariant_frequency == pytest.approx(10.25, abs=0.005)
    assert p.tire_stiffness / p.sprung_mass == pytest.approx(435.9, abs=0.05)
    # they follow the parameters
    q = p.replace(sprung_mass=450.0, gravity=9.80665)
    assert q.static_load == pytest.approx(491.0 * 9.80665, rel=1e-15)
    assert q.body_frequency < p.body_frequency
    assert q.invariant_frequency == p.invariant_frequency


def test_frozen_and_converted_to_float() -> None:
    p = QuarterCarParams(sprung_mass=400, tire_stiffness=np.float32(2e5), stroke=np.int64(1))
    assert type(p.sprung_mass) is float and p.sprung_mass == 400.0
    assert type(p.tire_stiffness) is float and type(p.stroke) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.sprung_mass = 1.0  # type: ignore[misc]
    assert QuarterCarParams() == QuarterCarParams()
    assert hash(QuarterCarParams()) == hash(QuarterCarParams())


@pytest.mark.parametrize("field", POSITIVE_FIELDS)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_positive_fields_reject_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        QuarterCarParams(**{field: value})


@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf])
def test_tire_damping_rejects_bad_values(value: float) -> None:
    with pytest.raises(ValueError, match="tire_damping"):
        QuarterCarParams(tire_damping=value)
    assert QuarterCarParams(tire_damping=0).tire_damping == 0.0


@pytest.mark.parametrize("field", POSITIVE_FIELDS + NONNEGATIVE_FIELDS)
@pytest.mark.parametrize("value", [True, False, "390", None, 1j, [1.0]])
def test_numeric_fields_reject_non_reals(field: str, value: object) -> None:
    with pytest.raises(TypeError, match=field):
        QuarterCarParams(**{field: value})


@pytest.mark.parametrize("field", BOOL_FIELDS)
@pytest.mark.parametrize("value", [1, 0, "yes", None, np.bool_(True)])
def test_bool_fields_reject_non_bools(field: str, value: object) -> None:
    with pytest.raises(TypeError, match=field):
        QuarterCarParams(**{field: value})


def test_replace() -> None:
    p = QuarterCarParams()
    q = p.replace(sprung_mass=450.0, spring_stiffness=22_000.0, tire_lift_off=True)
    assert (q.sprung_mass, q.spring_stiffness, q.tire_lift_off) == (450.0, 22_000.0, True)
    assert q.unsprung_mass == p.unsprung_mass and q.tire_stiffness == p.tire_stiffness
    assert p.sprung_mass == 390.0 and p.tire_lift_off is False  # the original is unchanged
    assert p.replace() == p
    with pytest.raises(TypeError, match="spring_rate"):
        p.replace(spring_rate=1.0)
    with pytest.raises(TypeError, match="unknown"):
        p.replace(sprung_mass=400.0, mass=1.0)
    with pytest.raises(ValueError, match="sprung_mass"):  # validated again
        p.replace(sprung_mass=-400.0)
    with pytest.raises(TypeError, match="bump_stops"):
        p.replace(bump_stops="on")


# ----------------------------------------------------------------------------- step sizes

@pytest.mark.parametrize("control_dt, sim_dt, n", [
    (0.005, 0.001, 5), (0.003, 0.001, 3),  # 0.003 / 0.001 = 2.9999999999999996 in floating point
    (0.001, 0.001, 1), (0.01, 0.0002, 50), (0.02, 0.001, 20), (0.007, 0.0001, 70),
])
def test_physics_substeps(control_dt: float, sim_dt: float, n: int) -> None:
    assert physics_substeps(control_dt, sim_dt) == n
    assert SuspensionTask(control_dt=control_dt, sim_dt=sim_dt, duration=100 * control_dt).n_sub == n


@pytest.mark.parametrize("control_dt, sim_dt", [
    (0.005, 0.002), (0.001, 0.005), (0.005, 0.003), (0.0015, 0.001), (0.005, 0.0049),
])
def test_physics_substeps_rejects_non_multiples(control_dt: float, sim_dt: float) -> None:
    with pytest.raises(ValueError, match="whole multiple"):
        physics_substeps(control_dt, sim_dt)
    with pytest.raises(ValueError, match="control_dt"):
        SuspensionTask(control_dt=control_dt, sim_dt=sim_dt, duration=1.0)


@pytest.mark.parametrize("kwargs, field", [
    (dict(sim_dt=0.0), "sim_dt"), (dict(sim_dt=-0.001), "sim_dt"), (dict(sim_dt=math.nan), "sim_dt"),
    (dict(control_dt=0.0), "control_dt"), (dict(control_dt=math.inf), "control_dt"),
    (dict(duration=0.0), "duration"), (dict(duration=10.0025), "duration"),
])
def test_task_rejects_bad_times(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SuspensionTask(**kwargs)


def test_physics_substeps_validates_its_arguments() -> None:
    with pytest.raises(ValueError, match="sim_dt"):
        physics_substeps(0.005, 0.0)
    with pytest.raises(ValueError, match="control_dt"):
        physics_substeps(-0.005, 0.001)
    with pytest.raises(TypeError, match="control_dt"):
        physics_substeps(True, 0.001)


# ----------------------------------------------------------------------------- validation

def test_params_re_exports_the_validators() -> None:
    for name in ("check_real", "check_positive", "check_nonnegative"):
        assert getattr(params_module, name) is getattr(v, name)


@pytest.mark.parametrize("value", [2, 2.0, np.float32(2.0), np.int64(2), np.array(2.0), np.array(2)])
def test_scalar_checks_accept_real_numbers(value: object) -> None:
    for check in (v.check_real, v.check_positive, v.check_nonnegative):
        result = check("x", value)
        assert type(result) is float and result == 2.0


@pytest.mark.parametrize("value", [True, np.bool_(False), "2.0", None, 2j, [2.0], (2.0,),
                                   np.array([2.0]), np.array("2.0")])
def test_scalar_checks_raise_type_error_for_the_wrong_kind(value: object) -> None:
    for check in (v.check_real, v.check_positive, v.check_nonnegative):
        with pytest.raises(TypeError, match=r"\bgain must be a real number"):
            check("gain", value)


@pytest.mark.parametrize("check, bad, requirement", [
    (v.check_real, math.nan, "finite"), (v.check_real, -math.inf, "finite"),
    (v.check_positive, 0.0, "> 0"), (v.check_positive, -1e-300, "> 0"),
    (v.check_nonnegative, -1.0, ">= 0"), (v.check_nonnegative, math.inf, "finite"),
])
def test_scalar_checks_raise_value_error_for_bad_values(check, bad, requirement: str) -> None:
    with pytest.raises(ValueError, match=rf"\bgain must be {re.escape(requirement)}"):
        check("gain", bad)


def test_scalar_bounds() -> None:
    assert v.check_real("x", -1.0, low=-1.0, high=1.0) == -1.0
    assert v.check_nonnegative("x", 0.0, high=0.0) == 0.0
    with pytest.raises(ValueError, match=r"x must be >= -1.0, got -1.5"):
        v.check_real("x", -1.5, low=-1.0)
    with pytest.raises(ValueError, match=r"x must be <= 3.0, got 3.5"):
        v.check_positive("x", 3.5, high=3.0)
    with pytest.raises(ValueError, match=r"x must be > 0"):
        v.check_positive("x", -3.5, high=3.0)


def test_count_and_bool_checks() -> None:
    assert v.check_count("n", 3) == 3 and type(v.check_count("n", np.int32(3))) is int
    assert v.check_count("n", 0) == 0
    with pytest.raises(ValueError, match=r"n must be >= 1, got 0"):
        v.check_count("n", 0, minimum=1)
    for bad in (3.0, True, "3", None):
        with pytest.raises(TypeError, match=r"\bn must be an int"):
            v.check_count("n", bad)
    assert v.check_bool("flag", True) is True and v.check_bool("flag", False) is False
    for bad in (1, 0, "yes", None, np.bool_(True)):
        with pytest.raises(TypeError, match=r"\bflag must be True or False"):
            v.check_bool("flag", bad)


def test_array_check() -> None:
    x = np.arange(6.0).reshape(2, 3)
    assert v.check_array("x", x) is x  # a float64 array is not copied
    ints = v.check_array("x", [[1, 2, 3], [4, 5, 6]], ndim=2, shape=(None, 3))
    assert ints.dtype == np.float64 and ints.shape == (2, 3)
    assert v.check_array("x", 1.5).shape == ()
    assert v.check_array("x", [1.0], ndim=(1, 2)).shape == (1,)
    for bad in ([1j], ["a"], [True], [None], None):
        with pytest.raises(TypeError, match=r"\bx must be an array of real numbers"):
            v.check_array("x", bad)
    with pytest.raises(ValueError, match=r"\bx must be a rectangular"):
        v.check_array("x", [[1.0, 2.0], [3.0]])
    with pytest.raises(ValueError, match=r"\bx must be 1-D or 2-D, got shape \(\)"):
        v.check_array("x", 1.0, ndim=(1, 2))
    with pytest.raises(ValueError, match=r"\bx must have shape \(n, 2\) \(n: any length\), got \(2, 3\)"):
        v.check_array("x", x, shape=(None, 2))
    with pytest.raises(ValueError, match=r"\bx must have shape \(3,\)"):
        v.check_array("x", x, shape=(3,))
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match=r"\bx must not contain NaN or inf"):
            v.check_array("x", [0.0, bad])
