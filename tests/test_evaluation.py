"""The evaluation harness and the sinusoidal frequency response."""

from __future__ import annotations

import numpy as np
import pytest

from mr_suspension_env import LinearDamper, QuarterCarParams
from mr_suspension_env.evaluation import evaluate_policy_on_suite, summarise
from mr_suspension_env.seeds import EVALUATION_SEED_BASE, TRAINING_SEED_LIMIT, evaluation_seed
from mr_suspension_env.suites import QUICK_SUITE, ROAD_SUITE
from mr_suspension_env.frequency_response import first_harmonic, frequency_response


class ConstantCurrent:
    def __init__(self, env, current: float) -> None:
        self.current = current

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.full((observation.shape[0], 1), self.current, np.float32), state


def test_suite_names_and_seed_ranges() -> None:
    names = [case.name for case in ROAD_SUITE]
    assert len(names) == len(set(names)) == 19
    assert {f"iso-{c}-{v}" for c in "ABCDE" for v in (36, 72, 108)} <= set(names)
    seeds = {evaluation_seed(c, k) for c in range(len(ROAD_SUITE)) for k in range(20)}
    assert len(seeds) == 20 * len(ROAD_SUITE)
    assert min(seeds) >= EVALUATION_SEED_BASE > TRAINING_SEED_LIMIT


def test_same_seeds_for_every_policy_and_reproducible() -> None:
    soft = evaluate_policy_on_suite(lambda env: ConstantCurrent(env, 0.0), name="soft",
                                    cases=QUICK_SUITE, n_seeds=2, env_kwargs={"duration": 2.0},
                                    record=("road_height",))
    hard = evaluate_policy_on_suite(lambda env: ConstantCurrent(env, 3.0), name="hard",
                                    cases=QUICK_SUITE, n_seeds=2, env_kwargs={"duration": 2.0},
                                    record=("road_height",))
    again = evaluate_policy_on_suite(lambda env: ConstantCurrent(env, 0.0), name="soft",
                                     cases=QUICK_SUITE, n_seeds=2, env_kwargs={"duration": 2.0})
    np.testing.assert_array_equal(soft.records["road_height"], hard.records["road_height"])
    np.testing.assert_array_equal(soft.seeds, hard.seeds)
    iso = soft.cases.index("iso-C-72")
    assert soft.records["road_height"][100, iso, 0] != soft.records["road_height"][100, iso, 1]
    for key in soft.metrics:
        np.testing.assert_array_equal(soft.metrics[key], again.metrics[key])
    assert soft.metrics["body_acc_wk_rms"].shape == (2, 2)
    # 3 A is the hard setting: less deflection on the ISO road than 0 A
    assert hard.metrics["deflection_rms"][iso].mean() < soft.metrics["deflection_rms"][iso].mean()


def test_summarise_matches_the_t_interval() -> None:
    values = np.array([1.0, 2.0, 3.0, 4.0])
    mean, half = summarise(values)
    assert mean == 2.5
    assert half == pytest.approx(3.182446305284263 * np.std(values, ddof=1) / 2.0)  # t(0.975, 3)
    mean, half = summarise(np.array([5.0]))
    assert mean == 5.0 and np.isnan(half)  # one sample: no interval


def test_first_harmonic_of_a_known_signal() -> None:
    t = np.arange(0, 2.0, 0.001)
    signal = 0.3 * np.sin(2 * np.pi * 5 * t + 0.4) + 0.1 * np.sin(2 * np.pi * 15 * t) + 2.0
    assert first_harmonic(signal, t, 5.0) == pytest.approx(0.3, rel=1e-9)


def test_frequency_response_of_the_linear_quarter_car() -> None:
    """Against the analytic |s^2 Z_s/Z_r| of docs/physics.md: the same steady state to 1e-5."""
    p = QuarterCarParams()
    c = 1200.0
    frequencies = np.array([0.7, 1.3, 3.0, 8.0, 11.0, 18.0])
    gains = frequency_response(lambda env: ConstantCurrent(env, 0.0), frequencies, [0.01],
                               env_kwargs={"damper": LinearDamper(c), "control_dt": 0.001},
                               settle=8.0, measure=4.0)
    s = 2j * np.pi * frequencies
    ms, mu, ks, kt = p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness
    d = ms * mu * s**4 + c * (ms + mu) * s**3 + (ks * (ms + mu) + kt * ms) * s**2 + c * kt * s + ks * kt
    acc = np.abs(s**2 * kt * (c * s + ks) / d)
    travel = np.abs(-kt * ms * s**2 / d)
    # RK4 at 1 ms: the phase error at 18 Hz is ~(w dt)^4/120 ~ 1e-6; the slowest transient
    # (body mode, decay ~ 1 s) is e^-8 ~ 3e-4 of its start after 8 s, and the fit over
    # whole periods rejects most of what is left: 1e-4 covers both with margin.
    np.testing.assert_allclose(gains["body_acc"][0], acc, rtol=1e-4)
    np.testing.assert_allclose(gains["deflection"][0], travel, rtol=1e-4)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        evaluate_policy_on_suite(lambda env: ConstantCurrent(env, 0.0), name="x", n_seeds=0)
    with pytest.raises(ValueError, match="record"):
        evaluate_policy_on_suite(lambda env: ConstantCurrent(env, 0.0), name="x", record=("speed",))
    with pytest.raises(ValueError, match="period"):
        frequency_response(lambda env: ConstantCurrent(env, 0.0), [0.1], [0.01], settle=0.0, measure=1.0)
