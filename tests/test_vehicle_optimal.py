"""The vehicle's offline bound: its CasADi model is the env (the same metrics of any currents),
the optimum beats the laws on its road and replays through the env to 1e-6, its limits hold."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the envs)
from controllers.registry import get
from mr_suspension_env.vehicles.simulation import VehicleTask

pytest.importorskip("casadi", reason="the bound needs CasADi (the optimal extra)")
from mr_suspension_env.vehicles.optimal import (  # noqa: E402
    episode_road, evaluate_vehicle_currents, optimal_vehicle_currents)

pytestmark = pytest.mark.xdist_group("vehicles")
ENV_ID = {"half": "MRHalfCar-v0", "full": "MRFullCar-v0"}


def _replay(vehicle: str, duration: float, seed: int, currents: np.ndarray) -> dict:
    env = gym.make(ENV_ID[vehicle], duration=duration)
    env.reset(seed=seed)
    for k in range(currents.shape[1]):
        *_, info = env.step(currents[:, k].astype(np.float32))
    return info["episode_metrics"]


@pytest.mark.parametrize("vehicle", ["half", "full"])
def test_the_model_scores_any_currents_as_the_env(vehicle: str) -> None:
    task = VehicleTask(vehicle=vehicle, duration=1.0)
    road = episode_road(task, 11)
    currents = np.random.default_rng(0).uniform(0.0, 3.0, (task.n_corners, task.n_steps))
    currents = currents.astype(np.float32).astype(np.float64)  # (what the env's float32 action holds)
    ours = evaluate_vehicle_currents(task, road, currents)
    env = _replay(vehicle, 1.0, 11, currents)
    assert set(ours) <= set(env)
    for key, value in ours.items():
        assert value == pytest.approx(env[key], rel=1e-6), key


def test_bad_input_is_refused_with_the_fix() -> None:
    task = VehicleTask(vehicle="half", duration=0.2)
    road = episode_road(task, 0)
    with pytest.raises(ValueError, match="objective must be one of"):
        optimal_vehicle_currents(task, road, "comfort")
    with pytest.raises(ValueError, match=r"episode_road\(task, seed\)"):
        optimal_vehicle_currents(VehicleTask(vehicle="half", duration=0.4), road)
    with pytest.raises(ValueError, match=r"shape"):
        evaluate_vehicle_currents(task, road, np.zeros(task.n_steps))
    with pytest.raises(NotImplementedError, match="action='force'"):
        episode_road(VehicleTask(vehicle="half", duration=0.2, action="force"), 0)


@pytest.mark.slow
def test_the_half_cars_bound_beats_the_laws_replays_in_the_env_and_keeps_its_limits() -> None:
    duration, seed = 0.5, 5
    task = VehicleTask(vehicle="half", duration=duration)
    road = episode_road(task, seed)
    result = optimal_vehicle_currents(task, road, "a_v")
    assert result.success, result.status
    replay = _replay("half", duration, seed, result.currents)
    assert replay["a_v"] == pytest.approx(result.metric, rel=1e-6)
    law_env = gym.make(ENV_ID["half"], duration=duration)
    for name in ("passive-0A", "modal-skyhook", "skyhook"):
        law = get(name).make(law_env)
        obs, _ = law_env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = law_env.step(law.predict(obs)[0])
            done = terminated or truncated
        assert result.metric < info["episode_metrics"]["a_v"], name
    passive = _replay("half", duration, seed, np.zeros_like(result.currents))
    limits = [passive["dlc_f"], passive["dlc_r"]]
    bounded = optimal_vehicle_currents(task, road, "a_v", dlc_limit=limits, deflection_limit=0.02)
    again = _replay("half", duration, seed, bounded.currents)
    assert again["dlc_f"] <= limits[0] * (1 + 1e-6) and again["dlc_r"] <= limits[1] * (1 + 1e-6)
    assert max(again["deflection_max_f"], again["deflection_max_r"]) <= 0.02 * (1 + 1e-6)
    assert bounded.metric >= result.metric * (1 - 1e-9)
