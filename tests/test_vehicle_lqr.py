"""The vehicle's linear model, clipped LQR and preview LQR against independent references: the
linear model against M, K and C assembled from the parameters, the LQR and its feedforward on
the decoupled half car against the quarter car's at each corner."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the envs)
from controllers.lqr import DEFAULT_LQR_WEIGHTS, ClippedLQRController, lqr_design
from controllers.per_corner import PerCornerController
from controllers.preview_lqr import preview_gains
from benchmarks.compare.catalogue import benchmark_observation
from controllers.registry import get
from controllers.vehicle_lqr import VehicleLQRController, VehiclePreviewLQRController
from mr_suspension_env.vehicles.linear import linearize_vehicle
from mr_suspension_env.vehicles.params import full_car, half_car
from mr_suspension_env.vehicles.simulation import VehicleTask

pytestmark = pytest.mark.xdist_group("vehicles")

LQR_OBSERVATION = ("deflection", "tire_deflection", "body_vel", "wheel_vel", "deflection_rate")


def _analytic_a(vehicle, c0: float) -> np.ndarray:
    """A of x = (q~, t, q', z_u') from the mass, stiffness and damping matrices."""
    jac = np.array([[1.0, -c.x, c.y][:len(vehicle.dofs)] for c in vehicle.corners])
    dofs, n = jac.shape[1], jac.shape[0]
    m = np.diag([vehicle.sprung_mass, vehicle.pitch_inertia or 0.0, vehicle.roll_inertia or 0.0][:dofs])
    k_s = np.diag([c.params.spring_stiffness for c in vehicle.corners])
    k_t = np.diag([c.params.tire_stiffness for c in vehicle.corners])
    c_t = np.diag([c.params.tire_damping for c in vehicle.corners])
    m_u = np.diag([c.params.unsprung_mass for c in vehicle.corners])
    c_s = c0 * np.eye(n)
    # strut force (damper sign) f = k_s d + c_s v, d = J q~ - t, v = J q' - z_u'; tyre -k_t t - c_t z_u'
    a = np.zeros((2 * (dofs + n), 2 * (dofs + n)))
    a[:dofs, dofs + n:2 * dofs + n] = np.eye(dofs)
    a[dofs:dofs + n, 2 * dofs + n:] = np.eye(n)
    minv = np.linalg.inv(m)
    a[dofs + n:2 * dofs + n, :dofs] = -minv @ jac.T @ k_s @ jac
    a[dofs + n:2 * dofs + n, dofs:dofs + n] = minv @ jac.T @ k_s
    a[dofs + n:2 * dofs + n, dofs + n:2 * dofs + n] = -minv @ jac.T @ c_s @ jac
    a[dofs + n:2 * dofs + n, 2 * dofs + n:] = minv @ jac.T @ c_s
    mu_inv = np.linalg.inv(m_u)
    a[2 * dofs + n:, :dofs] = mu_inv @ k_s @ jac
    a[2 * dofs + n:, dofs:dofs + n] = -mu_inv @ (k_s + k_t)
    a[2 * dofs + n:, dofs + n:2 * dofs + n] = mu_inv @ c_s @ jac
    a[2 * dofs + n:, 2 * dofs + n:] = -mu_inv @ (c_s + c_t)
    return a


@pytest.mark.parametrize("vehicle", ["half", "full"])
def test_the_kernels_linearisation_is_the_assembled_linear_vehicle(vehicle: str) -> None:
    task = VehicleTask(vehicle=vehicle)
    model = linearize_vehicle(task)
    c0 = float(task.damper.dforce_dv(0.0, 0.0))
    expected = _analytic_a(task.vehicle, c0)
    assert np.allclose(model.A, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_the_decoupled_half_cars_lqr_is_the_quarter_cars_at_each_corner() -> None:
    env = gym.make("MRHalfCar-v0", vehicle=half_car().decoupled(), observation=LQR_OBSERVATION)
    vehicle_law = VehicleLQRController(env, weights=DEFAULT_LQR_WEIGHTS)  # the quarter car's weights
    per_corner = PerCornerController(env, ClippedLQRController)
    obs, _ = env.reset(seed=3)
    gap, between = 0.0, 0
    for _ in range(600):
        ours, theirs = vehicle_law.predict(obs)[0], per_corner.predict(obs)[0]
        gap = max(gap, float(np.abs(ours - theirs).max()))
        between += int(np.count_nonzero((theirs > 0.0) & (theirs < 3.0)))
        obs, *_ = env.step(ours)
    assert between > 100, "the currents hardly leave the bounds: the comparison checks little"
    assert gap <= 1e-6 * 3.0


def test_the_full_car_needs_a_force_weight_and_its_closed_loop_is_stable() -> None:
    env = gym.make("MRFullCar-v0", observation=LQR_OBSERVATION)
    with pytest.raises(ValueError, match=r"weights\['force'\] > 0"):
        VehicleLQRController(env, weights={"force": 0.0})
    law = VehicleLQRController(env)
    assert law.design.closed_loop_eigenvalues.real.max() < 0.0
    with pytest.raises(TypeError, match="ClippedLQRController"):
        VehicleLQRController(gym.make("MRQuarterCar-v0"))
    with pytest.raises(ValueError, match="tire_deflection"):
        VehicleLQRController(gym.make("MRFullCar-v0"))


def _preview_env(preview_time: float = 0.1):
    return gym.make("MRHalfCar-v0", vehicle=half_car().decoupled(), speed=20.0,
                    observation=(*LQR_OBSERVATION, "road_velocity", "road_velocity_preview"),
                    preview_time=preview_time, preview_points=int(round(preview_time / 0.005)))


def _force(law, names, **entries):
    obs = np.zeros((1, len(names)))
    for name, value in entries.items():
        obs[0, names.index(name)] = value
    return law.ideal_forces(obs)[0]


def test_the_decoupled_half_cars_feedforward_is_the_quarter_cars_at_each_wheel() -> None:
    """Front wheel: the quarter car's preview gains over the camera's 0.1 s; rear wheel: over
    L / V + 0.1 s (its front wheel's road remembered, then the camera), on the same 5 ms grid;
    no wheel's road moves the other strut."""
    env = _preview_env()
    names = env.unwrapped.observation_names
    law = VehiclePreviewLQRController(env, weights=DEFAULT_LQR_WEIGHTS)
    corner = env.unwrapped.task.vehicle.corners[0].params
    design = lqr_design(corner, env.unwrapped.task.damper)
    road_input = np.array([0.0, 0.0, -1.0, corner.tire_damping / corner.unsprung_mass])
    dt, delay = 0.005, env.unwrapped.task.axle_delays[1]
    steps = int(round(delay / dt))
    assert steps * dt == pytest.approx(delay)
    front = preview_gains(design, road_input, dt * np.arange(21))
    rear = preview_gains(design, road_input, dt * np.arange(steps + 21))
    scale = np.abs(rear).max()
    for j in range(1, 21):  # the camera's points ahead of the front wheel
        u = _force(law, names, **{f"road_velocity_preview_f_{j}": 1.0})
        assert u == pytest.approx([-front[j], -rear[steps + j]], abs=1e-9 * scale)
    assert _force(law, names, road_velocity_r=1.0) == pytest.approx([0.0, -rear[0]], abs=1e-9 * scale)
    law.reset()
    # the front wheel's road now, then remembered: the rear strut meets it steps periods later
    impulse = np.zeros((1, len(names)))
    impulse[0, names.index("road_velocity_f")] = 1.0
    response = [law.ideal_forces(impulse)[0, 1]] + [law.ideal_forces(np.zeros_like(impulse))[0, 1]
                                                 for _ in range(steps + 2)]
    expected = [-rear[steps - m] for m in range(steps)] + [0.0] * 3  # at m = steps it is the rear's own road
    assert np.allclose(response, expected, rtol=0.0, atol=1e-9 * scale)
    assert np.abs(rear[:steps]).max() > 0.05 * scale, "the front-to-rear part of the gains is negligible"


def test_an_episode_start_forgets_the_remembered_road() -> None:
    env = _preview_env()
    names = env.unwrapped.observation_names
    law = VehiclePreviewLQRController(env, preview_time=0.0)
    impulse = np.zeros((2, len(names)))
    impulse[:, names.index("road_velocity_f")] = 1.0
    law.predict(impulse)
    zeros = np.zeros_like(impulse)
    law.predict(zeros, episode_start=np.array([True, False]))
    u = law.ideal_forces(zeros)
    assert u[0, 1] == 0.0 and u[1, 1] != 0.0
    with pytest.raises(ValueError, match="front_to_rear"):
        VehiclePreviewLQRController(env, preview_time=0.0, front_to_rear=False)
    with pytest.raises(ValueError, match="beyond the env's camera preview"):
        VehiclePreviewLQRController(env, preview_time=0.2)


@pytest.mark.parametrize("name", ["clipped-lqr", "preview-lqr"])
def test_the_registrys_lqrs_run_on_the_vehicles(name: str) -> None:
    spec = get(name)
    for vehicle in ("half", "full"):
        assert vehicle in spec.vehicles
        kwargs = spec.env_kwargs(benchmark_observation(vehicle))
        env = gym.make_vec({"half": "MRHalfCar-v0", "full": "MRFullCar-v0"}[vehicle], num_envs=2, **kwargs)
        law = spec.make(env)
        obs, _ = env.reset(seed=0)
        for _ in range(5):
            action, _ = law.predict(obs)
            assert action.shape == (2, *env.single_action_space.shape)
            assert np.all((action >= 0.0) & (action <= 3.0))
            obs, *_ = env.step(action)
        assert getattr(law, "sees_road_ahead", False) == spec.preview
