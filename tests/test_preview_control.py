"""Controllers that see the road ahead: PreviewLQR against the clipped LQR and the closed-form
preview integral; MPC against feedback laws on the same road."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from controllers import ClippedLQRController
from controllers import PassiveController
from controllers import SkyhookController
from controllers.preview_lqr import PreviewLQRController, preview_gains
from mr_suspension_env import MRQuarterCarEnv
from mr_suspension_env.roads import DEFAULT_SAMPLE_INTERVAL, ISO8608

LQR_OBS = ("deflection", "body_vel", "tire_deflection", "wheel_vel", "road_velocity",
           "road_velocity_preview")


def _env(**kwargs) -> MRQuarterCarEnv:
    return MRQuarterCarEnv(observation=LQR_OBS, preview_time=0.3, preview_points=30, **kwargs)


def test_zero_preview_is_the_clipped_lqr() -> None:
    env = _env()
    preview, clipped = PreviewLQRController(env, preview_time=0.0), ClippedLQRController(env)
    obs = np.random.default_rng(0).normal(0.0, [0.01, 0.1, 0.002, 0.3, 0.1] + [0.1] * 30, (500, 35))
    np.testing.assert_array_equal(preview.predict(obs)[0], clipped.predict(obs)[0])
    no_preview_env = MRQuarterCarEnv(observation=LQR_OBS[:4])  # no preview at all: the same law
    np.testing.assert_array_equal(PreviewLQRController(no_preview_env).predict(obs[:, :4])[0],
                                  clipped.predict(obs)[0])


def test_preview_gains_integrate_the_costate() -> None:
    """For a constant road velocity the trapezoid sum of the gains over [0, T] is the closed form
    R^-1 B^T (A_c^T)^-1 (exp(A_c^T T) - I) P E of the co-state integral, to the trapezoid rule's
    error (omega dt)^2 / 12 ~ 1e-5 for the 64 rad/s wheel mode at dt = 0.2 ms."""
    design = ClippedLQRController(_env()).design
    road_input = np.array([0.0, 0.0, -1.0, 0.0])
    horizon = 0.5
    offsets = np.arange(0, 2501) * (horizon / 2500)
    total = preview_gains(design, road_input, offsets).sum()
    a_t = (design.A - design.B @ design.K).T
    integral = np.linalg.solve(a_t, scipy.linalg.expm(a_t * horizon) - np.eye(4))
    exact = np.linalg.solve(design.R, design.B.T)[0] @ integral @ design.P @ road_input
    assert total == pytest.approx(exact, rel=1e-4)
    with pytest.raises(ValueError, match="equally spaced"):
        preview_gains(design, road_input, np.array([0.0, 0.1, 0.3]))


def test_preview_lowers_the_lq_cost_of_the_linear_plant() -> None:
    """On the linear plant of the design with an ideal actuator (no clipping), the LQ cost over
    an ISO road is lower with the preview feedforward than without: the law is the optimum for
    a road known over the window."""
    env = _env()
    controller = PreviewLQRController(env)
    design, gains = controller.design, controller._gains
    offsets = np.concatenate([[0.0], np.asarray(env.unwrapped.preview_offsets)])
    road = ISO8608("C", 20.0).realise(np.random.default_rng(4), 6.5, sample_interval=DEFAULT_SAMPLE_INTERVAL)
    dt = 0.001
    ad = scipy.linalg.expm(design.A * dt)
    bd = np.linalg.solve(design.A, (ad - np.eye(4)) @ np.column_stack([design.B[:, 0], [0, 0, -1, 0]]))
    costs = []
    for use_preview in (0.0, 1.0, -1.0):  # none, the law, the law with the wrong sign
        x, cost = np.zeros(4), 0.0
        for k in range(6000):
            t = k * dt
            u = -(design.K[0] @ x)
            u -= use_preview * (gains @ road.velocity(t + offsets))
            w = road.velocity(t + 0.5 * dt)
            # exact zero-order hold of u and w over the step
            x = ad @ x + bd[:, 0] * u + bd[:, 1] * w
            cost += (x @ design.Q @ x + design.R[0, 0] * u * u + 2 * u * (x @ design.N[:, 0])) * dt
        costs.append(cost)
    assert costs[1] < costs[0] < costs[2]


def test_preview_lqr_improves_on_the_clipped_lqr_on_the_mr_damper() -> None:
    env = _env(duration=4.0, road="iso-C-72")
    scores = {}
    for name, law in (("lqr", ClippedLQRController(env)), ("preview", PreviewLQRController(env))):
        values = []
        for seed in range(2):
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(law.predict(obs)[0])
                done = terminated or truncated
            values.append(info["episode_metrics"]["body_acc_wk_rms"])
        scores[name] = np.mean(values)
    assert scores["preview"] < scores["lqr"]


def test_preview_lqr_bad_input() -> None:
    env = _env()
    with pytest.raises(ValueError, match="beyond the env's preview"):
        PreviewLQRController(env, preview_time=0.5)
    with pytest.raises(ValueError, match="preview_time"):
        PreviewLQRController(env, preview_time=-0.1)


@pytest.mark.slow
def test_mpc_beats_feedback_laws_on_its_objective() -> None:
    pytest.importorskip("casadi")
    from controllers.mpc import MPCController

    obs_names = ("body_pos", "body_vel", "wheel_pos", "wheel_vel", "deflection", "deflection_rate",
                 "road_height", "road_velocity", "road_preview", "road_velocity_preview")
    env = MRQuarterCarEnv(observation=obs_names, preview_time=0.05, preview_points=10, duration=0.6,
                          road="iso-D")
    mpc = MPCController(env)
    assert mpc.n_periods == 10
    scores = {}
    for name, law in (("passive", PassiveController(env, current=0.0)), ("skyhook", SkyhookController(env)),
                      ("mpc", mpc)):
        obs, _ = env.reset(seed=1)
        done = False
        while not done:
            action = law.predict(obs)[0]
            assert 0.0 <= action[0] <= 3.0
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        scores[name] = info["episode_metrics"]["body_acc_rms"]
    assert scores["mpc"] < min(scores["passive"], scores["skyhook"])
    assert mpc.solves == env.max_steps and mpc.seconds_per_step > 0.0
    with pytest.raises(ValueError, match="road ahead"):
        MPCController(MRQuarterCarEnv())
    with pytest.raises(ValueError, match="horizon"):
        MPCController(env, horizon=0.0123)
    sparse = MRQuarterCarEnv(observation=obs_names, preview_time=0.05, preview_points=5)  # 10 ms apart
    with pytest.raises(ValueError, match="one of the env's preview points"):
        MPCController(sparse, horizon=0.015)  # whole periods, but between two preview points
