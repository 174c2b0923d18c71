"""Tests of the controllers package: the policy API, each law against hand-computed values, the
sensitivity estimates of eqs. (7)-(15) against finite differences, SB3's evaluate_policy, and
the stability claim of eq. (27).

Expected values are computed here independently of the package: the damper polynomial of eq. (3)
is evaluated from Table 2 typed again below, and plant equations are written out by hand.
"""

from __future__ import annotations

import math
import re

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import mr_suspension_env
from mr_suspension_env import PolynomialMRDamper, QuarterCarParams
from mr_suspension_env.dynamics import QuarterCarModel

import controllers as C
from controllers import (ADDController, ClippedLQRController, EnvDescription, GroundhookController,
                         HybridController, PassiveController, SensitivityController, SHADDController,
                         SkyhookController)

# Table 2 of the paper, typed again (independent of mr_suspension_env.damper).
A_K = (0.0, 989.1, 17.4, -316.3, 19.0, 98.1, 1.1)
B_K = (11.6, 1228.5, -56.0, -970.5, 52.2, 254.3, -16.9)
MS, MU, KS, KT = 390.0, 41.0, 25_000.0, 170_000.0   # Table 1
DT = 0.005                                          # the env's default control period
FULL_OBS = ("deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel", "current",
            "tire_deflection")


def poly(coeffs, v):
    return sum(c * v ** k for k, c in enumerate(coeffs))


def dpoly(coeffs, v):
    return sum(k * c * v ** (k - 1) for k, c in enumerate(coeffs) if k > 0)


def force(v, current):  # eq. (3), inside the fitted range |v| <= 0.6 m/s
    return poly(A_K, v) + current * poly(B_K, v)


def current_for(desired, v):  # exact inverse of the affine map, clipped to [0, 3] A
    return min(max((desired - poly(A_K, v)) / poly(B_K, v), 0.0), 3.0)


@pytest.fixture(scope="module")
def env():
    e = gym.make("MRQuarterCar-v0", observation=FULL_OBS)
    yield e
    e.close()


@pytest.fixture(scope="module")
def default_env():
    e = gym.make("MRQuarterCar-v0")
    yield e
    e.close()


def obs_of(env, **values):
    """An observation vector (float64) with the named signals set and the others 0."""
    names = env.unwrapped.observation_names
    obs = np.zeros(len(names))
    for name, value in values.items():
        obs[names.index(name)] = value
    return obs


def act(controller, env, **values) -> float:
    action, state = controller.predict(obs_of(env, **values))
    assert action.shape == (1,) and action.dtype == np.float32 and state is None
    return float(action[0])


ALL_LAWS = [PassiveController, SkyhookController, SensitivityController, GroundhookController,
            HybridController, ADDController, SHADDController, ClippedLQRController]


# ------------------------------------------------------------------------------ the API

def test_exports_and_constants() -> None:
    for name in C.__all__:
        assert hasattr(C, name), name
    assert C.PAPER_SKYHOOK_C_SKY == 1500.0
    assert (C.PAPER_SENSITIVITY_MU1, C.PAPER_SENSITIVITY_MU2) == (0.5, 25.0)
    assert set(C.CONTROLLERS.values()) == set(ALL_LAWS)
    for cls in ALL_LAWS:
        assert "eq" in cls.__doc__ or "docs/physics.md" in cls.__doc__, cls


@pytest.mark.parametrize("cls", ALL_LAWS)
def test_reads_public_description_from_any_env(cls, env) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    vec = gym.make_vec("MRQuarterCar-v0", num_envs=2, observation=FULL_OBS)
    sync = gym.make_vec("MRQuarterCar-v0", num_envs=2, vectorization_mode="sync", observation=FULL_OBS)
    dummy = DummyVecEnv([lambda: gym.make("MRQuarterCar-v0", observation=FULL_OBS)])
    desc = EnvDescription(FULL_OBS, DT, PolynomialMRDamper(), QuarterCarParams())
    for source in (env, env.unwrapped, vec, sync, dummy, desc):
        controller = cls(source)
        assert controller.observation_names == FULL_OBS
        assert controller.control_dt == DT
        assert controller.max_current == 3.0
        assert not any(value is source for value in vars(controller).values())  # no env kept
    vec.close()
    sync.close()
    dummy.close()


@pytest.mark.parametrize("cls, missing", [
    (SkyhookController, "body_vel"), (SensitivityController, "deflection"),
    (GroundhookController, "wheel_vel"), (HybridController, "body_vel"),
    (ADDController, "body_acc"), (SHADDController, "body_acc"), (ClippedLQRController, "deflection")])
def test_missing_signal_raises_clear_error(cls, missing) -> None:
    names = tuple(n for n in FULL_OBS if n != missing)
    e = gym.make("MRQuarterCar-v0", observation=names)
    with pytest.raises(ValueError, match=rf"{missing}.*observation="):
        cls(e)


def test_lqr_needs_tire_deflection_not_in_default_observation(default_env) -> None:
    with pytest.raises(ValueError, match="tire_deflection"):
        ClippedLQRController(default_env)


@pytest.mark.parametrize("cls, kwargs", [
    (PassiveController, {"currnet": 1.0}), (SkyhookController, {"csky": 1.0}),
    (SensitivityController, {"mu3": 1.0}), (GroundhookController, {"c_sky": 1.0}),
    (HybridController, {"beta": 0.5}), (ADDController, {"alpha": 1.0}),
    (SHADDController, {"c_sky": 1.0}), (ClippedLQRController, {"Q": 1.0})])
def test_unknown_kwargs_raise_type_error(cls, kwargs, env) -> None:
    with pytest.raises(TypeError):
        cls(env, **kwargs)


def test_gains_are_keyword_only(env) -> None:
    with pytest.raises(TypeError):
        SkyhookController(env, 1500.0)  # type: ignore[misc]


@pytest.mark.parametrize("cls, name, bad", [
    (PassiveController, "current", -0.1), (PassiveController, "current", 3.5),
    (PassiveController, "current", math.nan),
    (SkyhookController, "c_sky", -1.0), (SkyhookController, "c_sky", math.inf),
    (SkyhookController, "c_sky", math.nan),
    (SensitivityController, "mu1", -0.5), (SensitivityController, "mu2", math.nan),
    (SensitivityController, "leak", -1.0), (SensitivityController, "initial_current", 4.0),
    (GroundhookController, "c_gnd", -1.0), (HybridController, "gain", math.inf),
    (HybridController, "alpha", 1.5), (HybridController, "alpha", -0.5),
    (SHADDController, "alpha", -0.01)])
def test_invalid_gains_raise_value_error_naming_the_gain(cls, name, bad, env) -> None:
    with pytest.raises(ValueError, match=name):
        cls(env, **{name: bad})


def test_check_gain_follows_the_package_convention() -> None:
    # mr_suspension_env.validation: TypeError for the wrong kind, ValueError for a bad value
    assert C.check_gain("g", np.float32(2.0)) == 2.0 and C.check_gain("g", np.array(2)) == 2.0
    assert C.check_gain("g", -1.5, nonnegative=False) == -1.5
    assert C.check_gain("g", 3.0, maximum=3.0) == 3.0
    for bad in ("1.0", [1.0], None, True, np.bool_(False), 1j):
        with pytest.raises(TypeError, match=r"\bg must be a real number"):
            C.check_gain("g", bad)
    for bad, kwargs, requirement in [(math.nan, {}, "finite"), (-1.0, {}, ">= 0"),
                                     (0.0, {"positive": True}, "> 0"),
                                     (3.5, {"maximum": 3.0}, "<= 3.0")]:
        with pytest.raises(ValueError, match=rf"\bg must be {re.escape(requirement)}"):
            C.check_gain("g", bad, **kwargs)


def test_invalid_choices_and_types(env) -> None:
    with pytest.raises(ValueError, match="mode"):
        SkyhookController(env, mode="semi")
    with pytest.raises(ValueError, match="velocity"):
        SensitivityController(env, velocity="abs")
    with pytest.raises(TypeError, match="c_sky"):
        SkyhookController(env, c_sky="1500")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="nominal_params"):
        SensitivityController(env, nominal_params={"sprung_mass": 390.0})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown LQR weight"):
        ClippedLQRController(env, weights={"comfort": 1.0})
    with pytest.raises(ValueError, match="deflection"):
        ClippedLQRController(env, weights={"deflection": -1.0})


@pytest.mark.parametrize("cls", ALL_LAWS)
def test_non_finite_or_misshapen_observation_raises(cls, env) -> None:
    controller = cls(env)
    obs = obs_of(env, deflection=0.01)
    for bad in (math.nan, math.inf):
        broken = obs.copy()
        broken[0] = bad
        with pytest.raises(ValueError, match="finite"):
            controller.predict(broken)
    with pytest.raises(ValueError, match="shape"):
        controller.predict(obs[:-1])
    with pytest.raises(ValueError, match="shape"):
        controller.predict(np.zeros((2, 3, len(obs))))
    with pytest.raises(ValueError, match="episode_start"):
        controller.predict(np.stack([obs, obs]), episode_start=np.array([True, False, True]))


@pytest.mark.parametrize("cls", ALL_LAWS)
def test_batches_equal_row_by_row_calls_and_stay_in_range(cls, env) -> None:
    rng = np.random.default_rng(7)
    names = env.unwrapped.observation_names
    scale = {"deflection": 0.02, "deflection_rate": 0.3, "body_vel": 0.2, "body_acc": 3.0,
             "wheel_vel": 0.5, "current": 1.0, "tire_deflection": 0.005}
    n, steps = 5, 30
    obs = rng.normal(size=(steps, n, len(names))) * np.array([scale[k] for k in names])
    obs[..., names.index("current")] = 1.0
    batch = cls(env)
    singles = [cls(env) for _ in range(n)]
    for k in range(steps):
        actions, state = batch.predict(obs[k].astype(np.float32), state="s", episode_start=None)
        assert actions.shape == (n, 1) and actions.dtype == np.float32 and state == "s"
        assert np.all((actions >= 0.0) & (actions <= 3.0))
        for i in range(n):
            single, _ = singles[i].predict(obs[k, i].astype(np.float32))
            assert single.shape == (1,)
            np.testing.assert_array_equal(actions[i], single)


def test_batch_size_change_reinitialises_and_episode_start_resets_rows(env) -> None:
    ctrl = SensitivityController(env)
    x1 = np.array([[0.010, -0.004], [0.012, -0.006], [0.015, -0.002], [0.013, 0.001]])
    ref0, ref1 = SensitivityController(env), SensitivityController(env)
    for k in range(3):
        out, _ = ctrl.predict(np.stack([obs_of(env, deflection=x) for x in x1[k]]),
                              episode_start=np.array([k == 0, k == 0]))
        np.testing.assert_array_equal(out[0], ref0.predict(obs_of(env, deflection=x1[k, 0]))[0])
        np.testing.assert_array_equal(out[1], ref1.predict(obs_of(env, deflection=x1[k, 1]))[0])
    # row 0 starts a new episode, row 1 continues
    fresh = SensitivityController(env)
    out, _ = ctrl.predict(np.stack([obs_of(env, deflection=x) for x in x1[3]]),
                          episode_start=np.array([True, False]))
    np.testing.assert_array_equal(out[0], fresh.predict(obs_of(env, deflection=x1[3, 0]))[0])
    np.testing.assert_array_equal(out[1], ref1.predict(obs_of(env, deflection=x1[3, 1]))[0])
    assert ctrl.deflection_rate_estimate[0] == 0.0          # first step: x1' = 0
    assert ctrl.deflection_rate_estimate[1] == pytest.approx((x1[3, 1] - x1[2, 1]) / DT)
    # a scalar episode_start resets every row; reset() too
    ctrl.predict(np.stack([obs_of(env, deflection=0.02)] * 2), episode_start=True)
    assert np.all(ctrl.deflection_rate_estimate == 0.0)
    # another batch size re-initialises every row
    ctrl.predict(np.stack([obs_of(env, deflection=0.02)] * 3))
    assert ctrl.batch_size == 3 and np.all(ctrl.body_vel_estimate == 0.0)
    ctrl.reset()
    assert np.all(ctrl.current == 0.0)


# ------------------------------------------------------------------------------ each law

def test_passive(env) -> None:
    for current in (0.0, 1.7, 3.0):
        assert act(PassiveController(env, current=current), env, deflection_rate=0.3) == pytest.approx(current)
    out, _ = PassiveController(env, current=2.0).predict(np.zeros((4, len(FULL_OBS))))
    np.testing.assert_array_equal(out, np.full((4, 1), 2.0, np.float32))


def test_skyhook_continuous_hand_values(env) -> None:
    sky = SkyhookController(env, c_sky=1500.0)
    # z_s' v > 0: desired F = 1500 * 0.2 = 300 N at v = 0.1, inside the damper's range
    expected = (300.0 - poly(A_K, 0.1)) / poly(B_K, 0.1)
    assert 0.0 < expected < 3.0
    assert act(sky, env, body_vel=0.2, deflection_rate=0.1) == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(1.5138, abs=1e-3)  # (300 - 98.77) / 132.93
    # the realised force is the desired one
    assert force(0.1, expected) == pytest.approx(300.0, rel=1e-9)
    # same in rebound (both negative)
    expected = (-300.0 - poly(A_K, -0.1)) / poly(B_K, -0.1)
    assert act(sky, env, body_vel=-0.2, deflection_rate=-0.1) == pytest.approx(expected, rel=1e-6)
    # beyond the 3 A curve (1500 N > F(0.1, 3 A) = 497.6 N): 3 A
    assert force(0.1, 3.0) < 1500.0
    assert act(sky, env, body_vel=1.0, deflection_rate=0.1) == 3.0
    # desired force below the 0 A curve (|-75 N| < |F(-0.1, 0 A)| = 98.4 N): 0 A, not negative
    assert (-75.0 - poly(A_K, -0.1)) / poly(B_K, -0.1) < 0.0
    assert act(sky, env, body_vel=-0.05, deflection_rate=-0.1) == 0.0
    # z_s' v < 0 and z_s' v = 0: the minimum, 0 A
    assert act(sky, env, body_vel=0.2, deflection_rate=-0.1) == 0.0
    assert act(sky, env, body_vel=-0.2, deflection_rate=0.1) == 0.0
    assert act(sky, env, body_vel=0.0, deflection_rate=0.1) == 0.0
    # gain scales the desired force
    assert act(SkyhookController(env, c_sky=3000.0), env, body_vel=0.1, deflection_rate=0.1) == \
        pytest.approx(current_for(300.0, 0.1), rel=1e-6)


def test_skyhook_on_off(env) -> None:
    sky = SkyhookController(env, mode="on_off")
    assert act(sky, env, body_vel=0.01, deflection_rate=0.2) == 3.0
    assert act(sky, env, body_vel=-0.01, deflection_rate=-0.2) == 3.0
    assert act(sky, env, body_vel=0.01, deflection_rate=-0.2) == 0.0
    assert act(sky, env, body_vel=0.0, deflection_rate=0.2) == 0.0


def test_groundhook_hand_values(env) -> None:
    gnd = GroundhookController(env, c_gnd=1500.0)
    # -z_u' v > 0: desired F = -1500 * (-0.2) = 300 N at v = 0.1
    assert act(gnd, env, wheel_vel=-0.2, deflection_rate=0.1) == pytest.approx(current_for(300.0, 0.1), rel=1e-6)
    assert act(gnd, env, wheel_vel=0.2, deflection_rate=-0.1) == pytest.approx(current_for(-300.0, -0.1), rel=1e-6)
    assert act(gnd, env, wheel_vel=0.2, deflection_rate=0.1) == 0.0
    assert act(gnd, env, wheel_vel=-2.0, deflection_rate=0.1) == 3.0
    on_off = GroundhookController(env, mode="on_off")
    assert act(on_off, env, wheel_vel=-0.01, deflection_rate=0.1) == 3.0
    assert act(on_off, env, wheel_vel=0.01, deflection_rate=0.1) == 0.0


def test_hybrid_hand_values(env) -> None:
    hyb = HybridController(env, gain=4000.0, alpha=0.5)
    # both active: F = 4000 (0.5 * 0.05 + 0.5 * 0.05) = 200 N at v = 0.1
    assert act(hyb, env, body_vel=0.05, wheel_vel=-0.05, deflection_rate=0.1) == \
        pytest.approx(current_for(200.0, 0.1), rel=1e-6)
    # only the skyhook term (z_u' v > 0 switches groundhook off): F = 4000 * 0.5 * 0.15 = 300 N
    assert act(hyb, env, body_vel=0.15, wheel_vel=0.05, deflection_rate=0.1) == \
        pytest.approx(current_for(300.0, 0.1), rel=1e-6)
    # neither: 0 A (also inside the sliver -0.0094 < v < 0 where F = 0 would need I > 0)
    assert act(hyb, env, body_vel=-0.05, wheel_vel=0.05, deflection_rate=0.1) == 0.0
    assert act(hyb, env, body_vel=0.05, wheel_vel=-0.05, deflection_rate=-0.005) == 0.0
    # alpha = 1 is skyhook with c_sky = gain, alpha = 0 groundhook with c_gnd = gain
    for values in ({"body_vel": 0.2, "wheel_vel": 0.1, "deflection_rate": 0.1},
                   {"body_vel": -0.3, "wheel_vel": 0.1, "deflection_rate": -0.4},
                   {"body_vel": 0.05, "wheel_vel": -0.2, "deflection_rate": 0.25}):
        assert act(HybridController(env, gain=2000.0, alpha=1.0), env, **values) == \
            act(SkyhookController(env, c_sky=2000.0), env, **values)
        assert act(HybridController(env, gain=2000.0, alpha=0.0), env, **values) == \
            act(GroundhookController(env, c_gnd=2000.0), env, **values)


def test_add_hand_values(env) -> None:
    add = ADDController(env)
    assert act(add, env, body_acc=1.0, deflection_rate=0.1) == 3.0
    assert act(add, env, body_acc=-1.0, deflection_rate=-0.1) == 3.0
    assert act(add, env, body_acc=-1.0, deflection_rate=0.1) == 0.0
    assert act(add, env, body_acc=1.0, deflection_rate=0.0) == 0.0


def test_sh_add_switches_between_skyhook_and_add(env) -> None:
    # z_s' = 0.1, z_s'' = -1, v = 0.1: skyhook says high (z_s' v > 0), ADD says low (z_s'' v < 0)
    values = {"body_vel": 0.1, "body_acc": -1.0, "deflection_rate": 0.1}
    # alpha = 0.044: 0.1^2 - 0.044^2 * 1 = 0.0081 > 0 -> skyhook -> 3 A
    assert act(SHADDController(env, alpha=0.044), env, **values) == 3.0
    # alpha = 0.5: 0.01 - 0.25 < 0 -> ADD -> 0 A
    assert act(SHADDController(env, alpha=0.5), env, **values) == 0.0
    # the other way round: z_s'' v > 0, z_s' v < 0
    values = {"body_vel": -0.1, "body_acc": 1.0, "deflection_rate": 0.1}
    assert act(SHADDController(env, alpha=0.044), env, **values) == 0.0
    assert act(SHADDController(env, alpha=0.5), env, **values) == 3.0


def test_lqr_design_and_law(env) -> None:
    lqr = ClippedLQRController(env)
    d = lqr.design
    c0 = A_K[1]  # dF/dv at v = 0, 0 A
    assert d.c0 == pytest.approx(c0)
    A = np.array([[0, 1, 0, -1],
                  [-KS / MS, -c0 / MS, 0, c0 / MS],
                  [0, 0, 0, 1],
                  [KS / MU, c0 / MU, -KT / MU, -c0 / MU]])
    B = np.array([[0], [-1 / MS], [0], [1 / MU]])
    np.testing.assert_allclose(d.A, A, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d.B, B, rtol=1e-12)
    # the cross-term CARE solved another way: remove N by the change u = v - R^-1 N^T x
    import scipy.linalg
    Rinv = np.linalg.inv(d.R)
    P = scipy.linalg.solve_continuous_are(A - B @ Rinv @ d.N.T, B, d.Q - d.N @ Rinv @ d.N.T, d.R)
    K = Rinv @ (B.T @ P + d.N.T)
    np.testing.assert_allclose(d.K, K, rtol=1e-4)
    assert np.all(d.closed_loop_eigenvalues.real < 0.0)
    # the cost weights: z_s''^2 = (C x + D u)^2 with C, D the body row
    w = C.DEFAULT_LQR_WEIGHTS
    np.testing.assert_allclose(d.R, [[w["body_acc"] / MS ** 2 + w["force"]]], rtol=1e-9)
    # the law on a constructed state: u = -K x, F_des = c0 v + u, I = clipped inverse
    x = np.array([0.004, 0.05, -0.002, -0.03])
    v = x[1] - x[3]
    desired = c0 * v - float(d.K[0] @ x)
    got = act(lqr, env, deflection=x[0], body_vel=x[1], tire_deflection=x[2], wheel_vel=x[3])
    assert got == pytest.approx(current_for(desired, v), rel=1e-5, abs=1e-6)
    # a desired force beyond either curve clips: at v = 0.02 m/s the feasible forces are
    # F(0.02, 0 A) = 19.8 N to F(0.02, 3 A) = 128 N; x1 = +-5 cm asks for about -+600 N
    for x1, expected in ((0.05, 0.0), (-0.05, 3.0)):
        xs = np.array([x1, 0.01, 0.0, -0.01])
        desired = c0 * 0.02 - float(d.K[0] @ xs)
        assert (desired < force(0.02, 0.0)) if expected == 0.0 else (desired > force(0.02, 3.0))
        got = act(lqr, env, deflection=xs[0], body_vel=xs[1], tire_deflection=xs[2], wheel_vel=xs[3])
        assert got == expected


# ------------------------------------------------------------------------------ sensitivity law

def test_sensitivity_two_steps_by_hand(env) -> None:
    ctrl = SensitivityController(env, mu1=0.5, mu2=25.0, initial_current=1.0)
    I0 = 1.0
    # step 0 (first of the episode): x1' = 0, z_s' = 0, s = s' = 0
    x1a = 0.01
    out0 = act(ctrl, env, deflection=x1a, current=2.9)  # the observed current is not read
    acc0 = -(KS * x1a + force(0.0, I0)) / MS                           # eq. (7)
    s_acc0 = -poly(B_K, 0.0) / MS                                      # eq. (14) with s = s' = 0
    rate0 = -2 * 0.5 * acc0 * s_acc0 + 25.0 * 0.0                      # eq. (15)
    I1 = I0 + DT * rate0
    assert out0 == pytest.approx(I1, rel=1e-6)
    assert ctrl.body_acc_estimate[0] == pytest.approx(acc0)
    assert ctrl.sensitivity_acc[0] == pytest.approx(s_acc0)
    # step 1: x1' = (0.0105 - 0.01) / dt = 0.1 m/s
    x1b = 0.0105
    out1 = act(ctrl, env, deflection=x1b, current=0.0)
    v = (x1b - x1a) / DT
    acc1 = -(KS * (x1a + x1b) / 2 + force(v, I1)) / MS                 # eq. (7), mid-period
    vel1 = DT * acc1                                                   # midpoint rule
    c = dpoly(A_K, v) + I1 * dpoly(B_K, v)                             # eq. (10)
    g = poly(B_K, v)                                                   # eq. (11)
    # trapezoidal step of (14) from (0, 0): solve [[1, -h], [h k/m, 1 + h c/m]] y = (0, -dt g/m)
    h = DT / 2
    M = np.array([[1.0, -h], [h * KS / MS, 1 + h * c / MS]])
    s1, sd1 = np.linalg.solve(M, [0.0, -DT * g / MS])
    s_acc1 = -(c * sd1 / 2 + KS * s1 / 2 + g) / MS                     # (14) at the mean of old, new
    assert s_acc1 == pytest.approx(sd1 / DT)
    rate1 = -2 * 0.5 * acc1 * s_acc1 + 25.0 * vel1
    assert ctrl.deflection_rate_estimate[0] == pytest.approx(v)
    assert ctrl.body_vel_estimate[0] == pytest.approx(vel1)
    assert ctrl.sensitivity[0] == pytest.approx(s1)
    assert ctrl.sensitivity_rate[0] == pytest.approx(sd1)
    assert ctrl.sensitivity_acc[0] == pytest.approx(s_acc1)
    assert ctrl.body_acc_estimate[0] == pytest.approx(acc1)
    assert ctrl.current_rate[0] == pytest.approx(rate1)
    assert out1 == pytest.approx(min(max(I1 + DT * rate1, 0.0), 3.0), rel=1e-6)


def test_sensitivity_absolute_reading(env) -> None:
    signed = SensitivityController(env, mu1=0.0, mu2=25.0)
    absolute = SensitivityController(env, mu1=0.0, mu2=25.0, velocity="absolute", initial_current=1.0)
    signed1 = SensitivityController(env, mu1=0.0, mu2=25.0, initial_current=1.0)
    for x1 in (0.0, -0.001, -0.002, -0.003):  # k_s x1 < 0: the body accelerates up, z_s' > 0
        act(signed, env, deflection=x1)
        a = act(absolute, env, deflection=x1)
        b = act(signed1, env, deflection=x1)
    assert signed.body_vel_estimate[0] > 0 and a == pytest.approx(b)
    for x1 in (0.02, 0.03, 0.04, 0.05, 0.06, 0.07):  # now the body moves down, z_s' < 0
        a = act(absolute, env, deflection=x1)
        b = act(signed1, env, deflection=x1)
    assert absolute.body_vel_estimate[0] < 0
    assert absolute.current_rate[0] == pytest.approx(25.0 * abs(absolute.body_vel_estimate[0]))
    assert a > 1.0 > b


def test_sensitivity_clamp_leaves_no_windup(env) -> None:
    ctrl = SensitivityController(env, mu1=C.PAPER_SENSITIVITY_MU1, mu2=C.PAPER_SENSITIVITY_MU2)
    currents, rates = [], []
    # 2 s with the spring compressed (x1 < 0): z_s'' > 0, z_s' grows, I' > 0, saturation at 3 A
    for _ in range(400):
        currents.append(act(ctrl, env, deflection=-0.03))
        rates.append(ctrl.current_rate[0])
    assert currents[-1] == 3.0 and rates[-1] > 0 and sum(c == 3.0 for c in currents) > 200
    assert np.all(np.array(currents) <= 3.0)
    # then extended (x1 > 0): z_s'' < 0, z_s' falls; the current leaves 3 A as soon as I' < 0
    for _ in range(1000):
        currents.append(act(ctrl, env, deflection=0.03))
        rates.append(ctrl.current_rate[0])
        if rates[-1] < 0:
            break
    assert rates[-1] < 0 and rates[-2] >= 0
    assert currents[-2] == 3.0
    assert currents[-1] == pytest.approx(3.0 + DT * rates[-1], rel=1e-6)  # integrator was 3 A
    assert currents[-1] < 3.0


def _prescribed_wheel(t):
    """z_u(t), z_u'(t): smooth start (z_u = z_u' = 0 at t = 0), body and wheel-hop content."""
    parts = ((0.01, 1.3), (0.002, 7.0))
    z = sum(a * (1 - np.cos(2 * np.pi * f * t)) for a, f in parts)
    zd = sum(a * 2 * np.pi * f * np.sin(2 * np.pi * f * t) for a, f in parts)
    return z, zd


def _body_with_sensitivity(t, y, current, damper):
    """Eq. (1) with the wheel prescribed (assumption 12-13), plus eq. (14) when y has 4 entries."""
    zu, zud = _prescribed_wheel(t)
    zs, vs = y[0], y[1]
    v = vs - zud
    out = [vs, -(KS * (zs - zu) + force(v, current)) / MS]                       # eq. (1)
    if len(y) == 4:
        s, sd = y[2], y[3]
        out += [sd, -((dpoly(A_K, v) + current * dpoly(B_K, v)) * sd + KS * s + poly(B_K, v)) / MS]  # (14)
    return out


@pytest.mark.parametrize("current", [0.0, 1.0, 2.5])
def test_sensitivity_matches_finite_difference_with_prescribed_wheel(current, env) -> None:
    T = 2.0
    tk = np.arange(0.0, T + DT / 2, DT)
    kw = dict(rtol=1e-10, atol=1e-13, t_eval=tk, method="DOP853")
    damper = env.unwrapped.damper
    dI = 1e-3  # central difference (F is affine in I, so I - dI < 0 is a valid evaluation)
    zp = solve_ivp(_body_with_sensitivity, (0, T), [0.0, 0.0], args=(current + dI, damper), **kw).y[0]
    zm = solve_ivp(_body_with_sensitivity, (0, T), [0.0, 0.0], args=(current - dI, damper), **kw).y[0]
    s_fd = (zp - zm) / (2 * dI)
    nominal = solve_ivp(_body_with_sensitivity, (0, T), [0.0] * 4, args=(current, damper),
                        dense_output=True, **kw)
    # (a) eq. (14) along the nominal trajectory with the exact x1' equals the finite difference
    # (measured: 3.6e-7 relative at 1 A)
    scale = np.abs(s_fd).max()
    assert scale > 1e-3
    np.testing.assert_allclose(nominal.y[2], s_fd, atol=2e-5 * scale)
    # (b) the controller's own online estimate (mu = 0: the current stays put), fed the sampled
    # deflection only: backward-difference x1' and the trapezoidal step of (14)
    # (measured: max error 6.0e-4, 4.2e-4, 3.9e-4 of max |s| at 0, 1, 2.5 A)
    ctrl = SensitivityController(env, mu1=0.0, mu2=0.0, initial_current=current)
    x1 = nominal.y[0] - _prescribed_wheel(tk)[0]
    s_online, acc_online, vel_online = [], [], []
    for x in x1:
        assert act(ctrl, env, deflection=x) == pytest.approx(current)
        s_online.append(ctrl.sensitivity[0])
        acc_online.append(ctrl.body_acc_estimate[0])
        vel_online.append(ctrl.body_vel_estimate[0])
    np.testing.assert_allclose(s_online, s_fd, atol=3e-3 * scale)
    # (c) its estimates of z_s'' (eq. 7, at the middle of each period; at t = 0 on the first
    # step) and of z_s' (the midpoint-rule integral) with the exact model (no mismatch).
    t_mid = np.concatenate([[0.0], tk[1:] - DT / 2])
    acc_true = np.array([_body_with_sensitivity(t, nominal.sol(t)[:2], current, damper)[1] for t in t_mid])
    vel_true = nominal.y[1]

    def rel_rms(estimate, true):
        return float(np.sqrt(np.mean((np.asarray(estimate) - true) ** 2) / np.mean(true ** 2)))

    print(f"\nat {current} A: s error {np.abs(np.array(s_online) - s_fd).max() / scale:.2e} of max |s|; "
          f"RMS relative error z_s'' {rel_rms(acc_online, acc_true):.4f}, z_s' {rel_rms(vel_online, vel_true):.4f}")
    # measured: RMS error / RMS value 6e-4, 1.2e-3, 1.6e-3 (z_s'') and 1e-4, 1e-4, 2e-4 (z_s')
    # at 0, 1, 2.5 A
    assert rel_rms(acc_online, acc_true) < 5e-3
    assert rel_rms(vel_online, vel_true) < 1e-3


def test_sensitivity_step_with_exact_midpoint_rate() -> None:
    """``sensitivity_step`` with the exact x1' at each midpoint: second order in dt."""
    damper = PolynomialMRDamper()
    current, T = 1.0, 2.0
    kw = dict(rtol=1e-10, atol=1e-13, method="DOP853", dense_output=True)
    nominal = solve_ivp(_body_with_sensitivity, (0, T), [0.0] * 4, args=(current, damper), **kw)
    errors = []
    for dt in (0.01, 0.005):
        s = sd = 0.0
        err = 0.0
        for k in range(1, round(T / dt) + 1):
            t_mid = (k - 0.5) * dt
            v = nominal.sol(t_mid)[1] - _prescribed_wheel(t_mid)[1]
            s, sd, _ = C.sensitivity_step(s, sd, v, current, dt, MS, KS, damper)
            err = max(err, abs(float(s) - nominal.sol(k * dt)[2]))
        errors.append(err / np.abs(nominal.y[2]).max())
    assert errors[1] < 1e-3
    assert 3.0 < errors[0] / errors[1] < 5.0  # halving dt divides the error by ~4


def test_sensitivity_assumption_versus_full_plant() -> None:
    """How far the paper's s (wheel unaffected by I, eqs. 12-13) is from the full plant's dz_s/dI.

    Two full simulations of eqs. (1)-(2) (the env's own QuarterCarModel.rhs, road
    z_r = 10 mm (1 - cos 2 pi 1.3 t) + 2 mm (1 - cos 2 pi 7 t) + 1 mm (1 - cos 2 pi 11 t), from rest)
    at I +- dI give the true sensitivity; eq. (14) along the nominal full trajectory with the
    exact x1' gives the paper's. Measured over 3 s: RMS difference / RMS true = 0.33, 0.24, 0.19
    at 0, 1, 2.5 A (max 0.38, 0.25, 0.21 of max |s|); correlation 0.94, 0.98, 0.99. Over 2 s
    at 1 A (this test): see the assertions. The neglected wheel response is a 20-35 % error.
    """
    params, damper = QuarterCarParams(), PolynomialMRDamper()
    model = QuarterCarModel(params, damper)
    parts = ((0.01, 1.3), (0.002, 7.0), (0.001, 11.0))

    def road(t):
        return (sum(a * (1 - np.cos(2 * np.pi * f * t)) for a, f in parts),
                sum(a * 2 * np.pi * f * np.sin(2 * np.pi * f * t) for a, f in parts))

    def full(t, y, current):
        zr, zrd = road(t)
        dz = model.rhs(np.array([y[0], y[1], y[2], y[3], current]), current, zr, zrd)  # eqs. (1)-(2)
        out = list(dz[:4])
        if len(y) == 6:
            v = y[1] - y[3]
            out += [y[5], -(damper.dforce_dv(v, current) * y[5] + KS * y[4] + damper.dforce_dcurrent(v)) / MS]
        return out

    T, current, dI = 2.0, 1.0, 1e-3
    tk = np.arange(0.0, T + DT / 2, DT)
    kw = dict(rtol=1e-9, atol=1e-12, t_eval=tk, method="DOP853")
    zp = solve_ivp(full, (0, T), [0.0] * 4, args=(current + dI,), **kw).y[0]
    zm = solve_ivp(full, (0, T), [0.0] * 4, args=(current - dI,), **kw).y[0]
    s_true = (zp - zm) / (2 * dI)
    s_paper = solve_ivp(full, (0, T), [0.0] * 6, args=(current,), **kw).y[4]
    rel_rms = np.sqrt(np.mean((s_paper - s_true) ** 2) / np.mean(s_true ** 2))
    corr = np.corrcoef(s_paper, s_true)[0, 1]
    print(f"\nfull plant vs eq. (14) at {current} A over {T} s: RMS difference {rel_rms:.3f} of RMS s, "
          f"correlation {corr:.3f}")
    assert 0.1 < rel_rms < 0.4   # measured 0.24: a real but moderate error
    assert corr > 0.9


def test_leak_bounds_the_body_velocity_drift_under_mismatch() -> None:
    """Figs. 11-14's mismatch (plant 450 kg / 22 kN/m, controller 390 kg / 25 kN/m): the pure
    integral of eq. (7) drifts; a leak of 0.5 1/s keeps the estimate near z_s'.
    Measured (seed 3, 10 s): RMS error 0.058 (leak 0) vs 0.028 (leak 0.5) m/s, RMS z_s' 0.089 m/s;
    with the nominal plant (no mismatch) the pure integrator's RMS error is 0.00016 m/s."""
    plant = QuarterCarParams(sprung_mass=450.0, spring_stiffness=22_000.0)
    env = mr_suspension_env.make(params=plant)
    errors = {}
    for leak in (0.0, 0.5):
        ctrl = SensitivityController(env, mu1=C.PAPER_SENSITIVITY_MU1, mu2=C.PAPER_SENSITIVITY_MU2, leak=leak, nominal_params=QuarterCarParams())
        obs, _ = env.reset(seed=3)
        done, err, true = False, [], []
        k_vel = env.unwrapped.observation_names.index("body_vel")
        while not done:
            action, _ = ctrl.predict(obs)
            err.append(ctrl.body_vel_estimate[0] - obs[k_vel])
            true.append(obs[k_vel])
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        errors[leak] = np.sqrt(np.mean(np.square(err)))
        rms_true = np.sqrt(np.mean(np.square(true)))
    print(f"\nz_s' estimate under mismatch, 10 s: RMS error {errors[0.0]:.4f} (leak 0), "
          f"{errors[0.5]:.4f} (leak 0.5) m/s; RMS z_s' {rms_true:.4f} m/s")
    assert errors[0.5] < 0.6 * errors[0.0]


# ------------------------------------------------------------------------------ with the env

def _episode_metrics(env, controller, seed):
    obs, _ = env.reset(seed=seed)
    controller.reset()
    done = False
    while not done:
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return info["episode_metrics"]


def test_skyhook_beats_passive_on_iso_c(default_env) -> None:
    """Seeded ISO 8608 class C roads at 20 m/s (default env), 10 s, the same seeds for both:
    the tuned skyhook (DEFAULT_SKYHOOK_C_SKY) has the lower RMS body acceleration on each."""
    for seed in (0, 1, 2):
        passive = _episode_metrics(default_env, PassiveController(default_env), seed=seed)["body_acc_rms"]
        skyhook = _episode_metrics(default_env, SkyhookController(default_env), seed=seed)["body_acc_rms"]
        assert skyhook < passive, (seed, skyhook, passive)


def test_vector_env_rows_match_single_envs() -> None:
    """Sub-env i of the native vector env (seed s + i) reproduces the single env with seed s + i:
    a controller on the batch gives the actions of one controller per single env."""
    n, seed = 3, 11
    vec = gym.make_vec("MRQuarterCar-v0", num_envs=n, duration=0.5)
    ctrl = SensitivityController(vec)
    obs, _ = vec.reset(seed=seed)
    batch_actions = []
    for _ in range(100):
        action, _ = ctrl.predict(obs)
        batch_actions.append(action)
        obs, *_ = vec.step(action)
    vec.close()
    batch_actions = np.array(batch_actions)
    for i in range(n):
        single = mr_suspension_env.make(duration=0.5)
        single_ctrl = SensitivityController(single)
        obs, _ = single.reset(seed=seed + i)
        for k in range(100):
            action, _ = single_ctrl.predict(obs)
            np.testing.assert_allclose(action, batch_actions[k, i], rtol=1e-5, atol=1e-6)
            obs, *_ = single.step(action)


def test_native_vector_env_autoreset_recipe() -> None:
    """NEXT_STEP autoreset: episode_start = the done flags of the step before the last one.
    Two 10-step episodes per sub-env match one controller per single env reset twice."""
    n, seed, steps = 2, 21, 10
    vec = gym.make_vec("MRQuarterCar-v0", num_envs=n, duration=steps * DT)
    ctrl = SensitivityController(vec)
    obs, _ = vec.reset(seed=seed)
    done_before = np.ones(n, dtype=bool)   # the first observation starts an episode
    done_last = np.zeros(n, dtype=bool)
    used = []                              # (obs, action) the env did not ignore
    for _ in range(2 * steps + 1):
        action, _ = ctrl.predict(obs, episode_start=done_before)
        if not done_last.any():
            used.append(action.copy())
        done_before = done_last
        obs, _, terminated, truncated, _ = vec.step(action)
        done_last = terminated | truncated
    vec.close()
    assert len(used) == 2 * steps
    for i in range(n):
        single = mr_suspension_env.make(duration=steps * DT)
        single_ctrl = SensitivityController(single)
        k = 0
        for episode in range(2):
            obs, _ = single.reset(seed=seed + i) if episode == 0 else single.reset()
            single_ctrl.reset()
            done = False
            while not done:
                action, _ = single_ctrl.predict(obs)
                np.testing.assert_allclose(action, used[k][i], rtol=1e-5, atol=1e-6)
                obs, _, terminated, truncated, _ = single.step(action)
                done = terminated or truncated
                k += 1


@pytest.mark.parametrize("cls", ALL_LAWS)
def test_evaluate_policy_runs_each_controller(cls) -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make():
        return mr_suspension_env.make(duration=0.5, observation=FULL_OBS)

    vec = DummyVecEnv([make, make])
    controller = cls(vec)
    rewards, lengths = evaluate_policy(controller, vec, n_eval_episodes=4, warn=False,
                                       return_episode_rewards=True)
    assert len(rewards) == 4 and all(n == 100 for n in lengths) and np.all(np.isfinite(rewards))
    vec.close()
    single = make()
    mean, std = evaluate_policy(cls(single), single, n_eval_episodes=2, warn=False)
    assert np.isfinite(mean) and np.isfinite(std)


# ------------------------------------------------------------------------------ eq. (27)

def _analytic_jacobian(current: float, mu2: float) -> np.ndarray:
    """Eq. (27) by hand at X_e: the -2 mu1 z_s'' s'' term has zero derivative there (both factors
    vanish), so mu1 does not enter."""
    c = A_K[1] + current * B_K[1]   # dF/dv at v = 0
    b0, b1 = B_K[0], B_K[1]         # dF/dI at v = 0 and its slope in v
    return np.array([
        [0, 1, 0, -1, 0, 0, 0],
        [-KS / MS, -c / MS, 0, c / MS, -b0 / MS, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
        [KS / MU, c / MU, -KT / MU, -c / MU, b0 / MU, 0, 0],
        [0, mu2, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 1],
        [0, -b1 / MS, 0, b1 / MS, 0, -KS / MS, -c / MS],
    ], dtype=float)


@pytest.mark.parametrize("current", np.linspace(0.0, 3.0, 7))
def test_eq27_stability_claim(current) -> None:
    """Paper: rows 1, 3, 5 of J are dependent (a continuum of equilibria in x5: one zero
    eigenvalue) and over 0-3 A all other eigenvalues have negative real parts. True numerically.
    Measured (mu1 = 0.5, mu2 = 25): the slowest nonzero pair has real part -0.97 (0 A) to
    -5.99 (3 A) 1/s; the wheel-hop pair -12.4 +- 67.6j (0 A) to -57.0 +- 11.0j (3 A)."""
    params, damper = QuarterCarParams(), PolynomialMRDamper()
    lin = C.sensitivity_closed_loop_jacobian(params, damper, current, mu1=0.5, mu2=25.0)
    # X_e is an equilibrium of the 7-state right-hand side
    x_e = lin.equilibrium
    np.testing.assert_allclose(x_e, [-(A_K[0] + B_K[0] * current) / KS, 0, 0, 0, current, -B_K[0] / KS, 0])
    assert np.abs(lin.residual).max() < 1e-12
    # the finite-difference Jacobian equals eq. (27) written by hand
    J = _analytic_jacobian(current, 25.0)
    np.testing.assert_allclose(lin.jacobian, J, rtol=1e-6, atol=1e-6)
    # rows 1, 3, 5 dependent: row 5 = mu2 (row 1 + row 3); rank 6; the null vector is dX_e/dx5
    np.testing.assert_allclose(J[4], 25.0 * (J[0] + J[2]))
    assert np.linalg.matrix_rank(J) == 6
    null = np.array([-B_K[0] / KS, 0, 0, 0, 1, 0, 0])
    np.testing.assert_allclose(J @ null, 0.0, atol=1e-12)
    # eigenvalues: one zero, the rest in the open left half-plane (from the hand-built J)
    eig = np.linalg.eigvals(J)
    zero = np.abs(eig) < 1e-9
    assert zero.sum() == 1
    assert np.all(eig[~zero].real < -0.5)
    np.testing.assert_allclose(np.sort_complex(lin.eigenvalues), np.sort_complex(eig), atol=1e-5)
    assert lin.zero_eigenvalue_count() == 1 and lin.is_paper_claim_true()
    # block-triangular structure: (s, s') do not feed back at X_e, so their eigenvalues are the
    # sensitivity oscillator's, m_s l^2 + c l + k_s = 0
    c = A_K[1] + current * B_K[1]
    sens = np.roots([MS, c, KS])
    for root in sens:
        assert np.min(np.abs(eig - root)) < 1e-8


def test_eq27_mu2_zero_and_absolute_reading() -> None:
    params, damper = QuarterCarParams(), PolynomialMRDamper()
    # mu2 = 0: row 5 is zero (still one zero eigenvalue); the rest are the passive plant's
    lin = C.sensitivity_closed_loop_jacobian(params, damper, 1.0, mu1=0.5, mu2=0.0)
    assert np.allclose(lin.jacobian[4], 0.0) and lin.is_paper_claim_true()
    # velocity="absolute": |x2| has no derivative at 0; the central difference gives 0, as mu2 = 0
    lin_abs = C.sensitivity_closed_loop_jacobian(params, damper, 1.0, velocity="absolute")
    np.testing.assert_allclose(lin_abs.jacobian, lin.jacobian, atol=1e-9)
