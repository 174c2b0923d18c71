"""The modal skyhook of the half and full car (sky-dampers on heave, pitch and roll)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the envs)
from controllers.modal_skyhook import DEFAULT_MODAL_ZETA, ModalSkyhookController
from controllers.registry import get, names
from controllers.skyhook import DEFAULT_SKYHOOK_C_SKY
from mr_suspension_env.roads import Sine
from mr_suspension_env.vehicles import full_car

# one xdist worker runs every vehicle test: the vehicle kernel compiles once (about a minute)
pytestmark = pytest.mark.xdist_group("vehicles")


def test_heave_only_on_the_decoupled_full_car_is_per_corner_skyhook() -> None:
    """Decoupling inertias, every corner on the same road at the same time (a sine whose period
    is the front-to-rear delay, on both tracks): the body only heaves, and the heave sky-damper
    with the quarter-car skyhook's damping ratio commands per-corner skyhook's currents in the
    closed loop, at every corner and step (to 1e-9 of the range)."""
    vehicle = full_car().decoupled()
    speed = 14.0
    road = Sine(0.02, frequency=speed / vehicle.wheelbase)
    runs = {}
    for name, gains in (("skyhook", {"c_sky": DEFAULT_SKYHOOK_C_SKY}),
                        ("modal-skyhook", {"zeta_heave": DEFAULT_MODAL_ZETA, "zeta_pitch": 0.0, "zeta_roll": 0.0})):
        env = gym.make("MRFullCar-v0", vehicle=vehicle, road=road, speed=speed, duration=1.0).unwrapped
        obs, _ = env.reset(seed=0)
        policy = get(name).make(env, **gains)
        currents = []
        for _ in range(env.max_steps):
            action, _ = policy.predict(obs)
            currents.append(action)
            obs, *_ = env.step(action)
        runs[name] = np.array(currents)
    assert runs["skyhook"].max() > 0.5 and runs["skyhook"].min() == 0.0  # the law acts, and switches off
    np.testing.assert_allclose(runs["modal-skyhook"], runs["skyhook"], rtol=0, atol=1e-9 * 3.0)


@pytest.mark.parametrize("env_id", ["MRHalfCar-v0", "MRFullCar-v0"])
def test_the_allocation_gives_the_requested_modal_force_when_the_struts_can(env_id: str) -> None:
    """J^T f reproduces any heave/pitch/roll force set, and where every strut's share lies
    between its damper's 0 A and 3 A forces at its deflection rate, the currents realise it: the
    damper forces at those currents give back the requested set (1e-9 relative)."""
    env = gym.make(env_id, duration=0.1).unwrapped
    policy = ModalSkyhookController(env)
    kinematics = env.task.vehicle.kinematics
    rng = np.random.default_rng(4)
    modal = rng.normal(size=(2000, kinematics.shape[1])) * [1000.0, 1500.0, 800.0][:kinematics.shape[1]]
    forces = policy.strut_forces(modal)
    np.testing.assert_allclose(forces @ kinematics, modal, rtol=1e-12, atol=1e-9)
    damper = env.task.damper
    rates = np.sign(forces) * rng.uniform(0.05, 0.5, size=forces.shape)  # each strut moving the force's way
    low, high = damper.force_limits(rates)
    reachable = np.all((np.minimum(low, high) < forces) & (forces < np.maximum(low, high)), axis=1)
    assert reachable.sum() >= 20
    currents = damper.current_for_force(forces[reachable], rates[reachable])
    realised = damper.force(rates[reachable], currents)
    np.testing.assert_allclose(realised @ kinematics, modal[reachable], rtol=1e-9, atol=1e-6)


def test_modal_damping_follows_the_damping_ratios() -> None:
    """c = 2 zeta sqrt(k m) per mode; the default ratio is the tuned skyhook's on the paper's
    quarter car, so on the symmetric full car the heave damper is four corners' c_sky."""
    env = gym.make("MRFullCar-v0", duration=0.1).unwrapped
    policy = ModalSkyhookController(env)
    vehicle = env.task.vehicle
    k = vehicle.corners[0].params.spring_stiffness
    np.testing.assert_allclose(policy.sky_damping[0], 4 * DEFAULT_SKYHOOK_C_SKY, rtol=1e-12)
    x, y = vehicle.corners[0].x, vehicle.corners[0].y
    np.testing.assert_allclose(policy.sky_damping[1:], [2 * DEFAULT_MODAL_ZETA * np.sqrt(4 * k * x**2 * vehicle.pitch_inertia),
                                                       2 * DEFAULT_MODAL_ZETA * np.sqrt(4 * k * y**2 * vehicle.roll_inertia)],
                               rtol=1e-12)


def test_bad_use_is_refused_with_the_fix() -> None:
    half = gym.make("MRHalfCar-v0", duration=0.1)
    with pytest.raises(ValueError, match="zeta_roll applies to the full car"):
        ModalSkyhookController(half, zeta_roll=0.3)
    with pytest.raises(ValueError, match="zeta_heave"):
        ModalSkyhookController(half, zeta_heave=-1.0)
    with pytest.raises(TypeError, match="SkyhookController"):
        ModalSkyhookController(gym.make("MRQuarterCar-v0"))
    with pytest.raises(ValueError, match="body_vel"):
        ModalSkyhookController(gym.make("MRHalfCar-v0", duration=0.1, observation=("deflection_rate",)))
    with pytest.raises(ValueError, match="runs on the half and full car"):
        get("modal-skyhook").make(gym.make("MRQuarterCar-v0"))
    assert "modal-skyhook" in names(vehicle="full") and "modal-skyhook" not in names(vehicle="quarter")
    obs, _ = half.reset(seed=1)
    policy = get("modal-skyhook").make(half)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and action.dtype == np.float32 and half.action_space.contains(action)
    assert policy.predict(np.stack([obs] * 3))[0].shape == (3, 2)
