"""The quarter-car laws at every corner of the half and full car (PerCornerController, the
registry's vehicles)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from benchmarks.compare.catalogue import benchmark_observation
import controllers as c
import mr_suspension_env  # noqa: F401  (registers the envs)
from controllers.per_corner import PerCornerController
from controllers.registry import get, names
from env_helpers import Shifted
from mr_suspension_env.roads import ISO8608
from mr_suspension_env.simulation import Simulation, make_task
from mr_suspension_env.vehicles import full_car


# one xdist worker runs every vehicle test: the vehicle kernel compiles once (about a minute)
pytestmark = pytest.mark.xdist_group("vehicles")

def test_each_corner_reads_its_own_signals_under_the_quarter_cars_names() -> None:
    """Per corner, the law's current is the quarter-car law's on that corner's signals, bit for
    bit; single observations and batches; shapes (corners,) and (n, corners)."""
    env = gym.make("MRFullCar-v0", duration=0.2).unwrapped
    obs, _ = env.reset(seed=3)
    policy = get("skyhook").make(env)
    assert isinstance(policy, PerCornerController)
    for _ in range(10):
        obs, *_ = env.step(policy.predict(obs)[0])
    action, _ = policy.predict(obs)
    batch, _ = policy.predict(np.stack([obs, obs]))
    assert action.shape == (4,) and batch.shape == (2, 4) and np.array_equal(batch[1], action)
    names_ = env.observation_names
    for k, suffix in enumerate(("fl", "fr", "rl", "rr")):
        quarter_names = ("deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel", "current")
        description = c.EnvDescription(quarter_names, env.task.control_dt, env.task.damper,
                                       env.task.vehicle.corners[k].params)
        single = c.SkyhookController(description).predict(
            np.array([obs[names_.index(f"{q}_{suffix}")] for q in quarter_names]))[0]
        assert action[k] == single[0]


def test_per_corner_skyhook_on_the_decoupled_full_car_is_the_quarter_cars_skyhook() -> None:
    """Decoupling inertias, identical tracks: the closed loop of per-corner skyhook commands at
    every corner the currents the quarter-car skyhook commands on that corner's road (to the
    rounding of the vehicle kernel, 1e-9 of the range)."""
    vehicle = full_car().decoupled()
    road = ISO8608("C", speed=15.0, method="harmonic")
    env = gym.make("MRFullCar-v0", vehicle=vehicle, road=road, track_coherence="identical",
                   duration=1.0).unwrapped
    obs, _ = env.reset(seed=21)
    policy = get("skyhook").make(env, c_sky=c.DEFAULT_SKYHOOK_C_SKY)  # the quarter car's tuned gain
    currents = []
    for _ in range(env.max_steps):
        action, _ = policy.predict(obs)
        currents.append(action.copy())
        obs, *_ = env.step(action)
    currents = np.array(currents)
    (track, _) = env.task.realise_tracks(np.random.default_rng(21))
    for k, corner in enumerate(vehicle.corners):
        task = make_task(params=corner.params, road=Shifted(track, env.task.axle_delays[k]), duration=1.0,
                         observation=("deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel", "current"))
        sim = Simulation(task, 1)
        sim.reset_car(0, np.random.default_rng(0))
        law = c.SkyhookController(c.EnvDescription(task.observation_names, task.control_dt, task.damper, corner.params))
        observation = sim.observation()
        for step in range(env.max_steps):
            current = law.predict(observation[0])[0][0]
            assert abs(current - currents[step, k]) <= 1e-9 * 3.0, (k, step)
            sim.cars.command[0] = currents[step, k]  # the vehicle's command, so the runs stay together
            observation, _ = sim.advance()


def test_the_registry_knows_which_laws_run_on_vehicles() -> None:
    per_corner = names(vehicle="full")
    assert {"passive-0A", "skyhook", "groundhook", "hybrid", "add", "sh-add", "sensitivity"} <= set(per_corner)
    assert "mpc" not in per_corner  # (the LQRs run on the whole vehicle: tests/test_vehicle_lqr.py)
    env = gym.make("MRHalfCar-v0", duration=0.1)
    with pytest.raises(ValueError, match="mpc.*quarter car.*half car"):
        get("mpc").make(env)
    for name in per_corner:
        spec = get(name)
        law_env = gym.make("MRHalfCar-v0", duration=0.1, **spec.env_kwargs(benchmark_observation("half")))
        policy = spec.make(law_env)
        obs, _ = law_env.reset(seed=0)
        action, _ = policy.predict(obs)
        assert action.shape == (2,) and np.all((action >= 0.0) & (action <= 3.0)), name
    with pytest.raises(ValueError, match="action='current'"):
        get("skyhook").make(gym.make("MRHalfCar-v0", action="force"))
    quarter = gym.make("MRQuarterCar-v0")
    assert type(get("skyhook").make(quarter)).__name__ == "SkyhookController"


def test_per_corner_laws_run_in_the_native_vector_env_and_sb3_evaluate_policy() -> None:
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = gym.make_vec("MRFullCar-v0", num_envs=3, vectorization_mode="vector_entry_point", duration=0.5)
    policy = get("skyhook").make(venv)
    obs, _ = venv.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (3, 4)
    single = gym.make("MRHalfCar-v0", duration=0.5)
    mean, _ = evaluate_policy(get("sh-add").make(single), single, n_eval_episodes=2)
    assert np.isfinite(mean)
