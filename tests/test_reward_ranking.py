"""The default reward ranks the classical laws as the benchmark does: by a_w, with DLC no worse
than passive 0 A, on the training roads (ISO 8608 B-D at 36-108 km/h, training seeds)."""

from __future__ import annotations

import numpy as np

import controllers as c
from mr_suspension_env import MRQuarterCarVectorEnv
from mr_suspension_env.seeds import training_seed

from mr_suspension_env.suites import training_roads

LAWS = {
    "passive-0A": lambda env: c.PassiveController(env, current=0.0),
    "passive-1A": lambda env: c.PassiveController(env, current=1.0),
    "passive-3A": lambda env: c.PassiveController(env, current=3.0),
    "skyhook-1500": lambda env: c.SkyhookController(env, c_sky=1500.0),
    "skyhook-3000": lambda env: c.SkyhookController(env, c_sky=3000.0),
    "skyhook-5000": lambda env: c.SkyhookController(env, c_sky=5000.0),
    "groundhook": lambda env: c.GroundhookController(env),
}


def test_return_ranks_the_laws_as_a_w_with_dlc_no_worse_than_passive() -> None:
    roads = training_roads(24)
    returns, a_w, dlc = {}, {}, {}
    for name, make in LAWS.items():
        env = MRQuarterCarVectorEnv(24, road=roads, autoreset_mode="SameStep",
                                    observation=("deflection_rate", "body_vel", "wheel_vel", "current"))
        law = make(env)
        obs, _ = env.reset(seed=training_seed(0, 0, 24))
        total = np.zeros(24)
        for _ in range(env.max_steps):
            obs, reward, _, _, info = env.step(law.predict(obs)[0])
            total += reward
        metrics = info["final_info"]["episode_metrics"]
        returns[name], a_w[name], dlc[name] = total.mean(), metrics["body_acc_wk_rms"].mean(), metrics["dlc"].mean()
    # the benchmark's order: feasible laws (DLC <= passive 0 A) by a_w, then the others by a_w
    feasible = {name: dlc[name] <= dlc["passive-0A"] for name in LAWS}
    by_benchmark = sorted(LAWS, key=lambda name: (not feasible[name], a_w[name]))
    by_return = sorted(LAWS, key=lambda name: -returns[name])
    assert by_return == by_benchmark, (returns, a_w, dlc)
    assert by_benchmark[0].startswith("skyhook")  # the ranking is not trivially passive-first
