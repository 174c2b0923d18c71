"""mr-train-agent's options for what works here: the env's reward by default, separate actor and
critic networks, validated policy_kwargs, frozen exploration, named lengths, the update-to-data
ratio; and the rl_zoo3 files of the shipped PPO agents."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from benchmarks.train.sb3 import cli as train_agent  # noqa: E402
from benchmarks.train.sb3.config import ConfigError, TrainingConfig  # noqa: E402
from benchmarks.train.sb3.models import make_train_env, new_model  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

SMALL = ["--num-envs", "2", "--duration", "0.2"]


def _config(*argv: str) -> TrainingConfig:
    return train_agent.config_from_args(train_agent.build_parser().parse_args([*SMALL, *argv]))


def test_the_default_run_trains_on_the_env_s_own_reward():
    config = _config()
    assert config.algo == "ppo" and "reward_weights" not in config.env_kwargs
    assert config.wk_shaping is False and config.reward_scale is None and config.twin_current is None
    env = make_train_env(config)
    assert env.venv.venv.__class__.__name__ == "SB3VecEnvAdapter"  # VecNormalize(VecMonitor(adapter))
    env.close()


def test_a_linear_actor_with_an_mlp_critic():
    config = _config("--actor-net", "linear", "--critic-net", "32,32")
    model = new_model(config, make_train_env(config))
    assert len(model.policy.mlp_extractor.policy_net) == 0
    assert [m.out_features for m in model.policy.mlp_extractor.value_net if hasattr(m, "out_features")] == [32, 32]
    sac = _config("--algo", "sac", "--actor-net", "", "--critic-net", "16")
    model = new_model(sac, make_train_env(sac))
    assert len(model.actor.latent_pi) == 0 and model.critic.q_networks[0][0].out_features == 16


def test_policy_kwargs_are_checked_by_building_the_model(tmp_path: Path, refused):
    config = _config("--policy-kwargs", '{"activation_fn": "ReLU", "ortho_init": false}')
    model = new_model(config, make_train_env(config))
    assert model.policy.activation_fn.__name__ == "ReLU" and model.policy.ortho_init is False
    out = str(tmp_path / "run")
    refused(train_agent.main, [*SMALL, "--policy-kwargs", '{"activation_fn": "Sigmoidal"}', "--out", out],
            "activation_fn must name a torch.nn module")
    refused(train_agent.main, [*SMALL, "--policy-kwargs", '{"no_such_option": 1}', "--out", out],
            "SB3 cannot build PPO")
    refused(train_agent.main, [*SMALL, "--policy-kwargs", '{"net_arch": [8]}', "--out", out],
            "give actor_net and critic_net")
    assert not (tmp_path / "run" / "model.zip").exists()


def test_each_length_has_its_own_name(tmp_path: Path, refused):
    assert _config("--rollout-steps", "40").hyperparameters["n_steps"] == 40
    assert _config("--algo", "td3", "--n-step-return", "3").hyperparameters["n_steps"] == 3
    out = str(tmp_path / "run")
    refused(train_agent.main, [*SMALL, "--n-steps", "5", "--out", out], "--rollout-steps")
    refused(train_agent.main, [*SMALL, "--algo", "sac", "--rollout-steps", "5", "--out", out],
            "--rollout-steps does not apply to sac")
    refused(train_agent.main, [*SMALL, "--n-step-return", "5", "--out", out], "--n-step-return does not apply to ppo")


def test_the_update_to_data_ratio():
    ppo = _config("--rollout-steps", "100", "--batch-size", "50", "--n-epochs", "4")
    assert ppo.update_to_data == pytest.approx(4 / 50)
    sac = _config("--algo", "sac", "--num-envs", "16", "--gradient-steps", "2", "--train-freq", "4")
    assert sac.update_to_data == pytest.approx(2 / (4 * 16))
    assert "update-to-data" in train_agent.build_parser().format_help()


def test_a_frozen_exploration_std_does_not_learn():
    """With freeze_log_std (the PPO default) log_std keeps log_std_init through training; without
    it, PPO learns it."""
    stds = {}
    for frozen in ("true", "false"):
        config = _config("--rollout-steps", "40", "--batch-size", "40", "--log-std-init", "-2.5",
                         "--freeze-log-std", frozen, "--learning-rate", "0.01")
        model = new_model(config, make_train_env(config))
        model.learn(160)
        stds[frozen] = model.policy.log_std.detach().numpy()
    assert np.all(stds["true"] == -2.5) and not np.all(stds["false"] == -2.5)
    with pytest.raises(ConfigError, match="freeze_log_std needs a learned log_std"):
        config = _config("--algo", "sac", "--freeze-log-std", "true")
        new_model(config, make_train_env(config))


def test_old_net_arch_is_shorthand_for_both_networks():
    config = TrainingConfig(algo="td3", hyperparameters={"net_arch": [8, 8]})
    assert config.hyperparameters["actor_net"] == (8, 8) == config.hyperparameters["critic_net"]
    with pytest.raises(ConfigError, match="not both"):
        TrainingConfig(hyperparameters={"net_arch": [8], "actor_net": []})
    with pytest.raises(ConfigError, match="positive layer sizes"):
        TrainingConfig(hyperparameters={"critic_net": [0]})


# ------------------------------------------------------------------------------------ rl_zoo3

def test_the_committed_rl_zoo3_files_are_the_presets():
    pytest.importorskip("yaml")
    from benchmarks.train.sb3.zoo import main as zoo_main

    assert zoo_main([]) == 0


@pytest.mark.slow
def test_rl_zoo3_trains_the_preset_with_a_frozen_std_and_the_run_imports_as_an_agent(tmp_path: Path):
    """A short rl_zoo3 run of sb3_default's file (fewer steps and envs): the model keeps the
    preset's networks and its frozen exploration std, acts in [-1, 1] (RescaleAction), and the
    import writes an agent folder that acts like the rl_zoo3 model and is scored on the held-out roads."""
    pytest.importorskip("rl_zoo3")
    from stable_baselines3 import PPO

    from benchmarks.train.sb3.zoo import main as zoo_main
    from benchmarks.train.sb3.zoo import preset_config
    from controllers.agents import load_agent

    root = Path(__file__).resolve().parents[1]
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "MRQuarterCar-v0",
               "--gym-packages", "mr_suspension_env", "--conf-file", str(root / "agents/sb3_default/rl_zoo3.yml"),
               "--seed", "3", "-f", str(tmp_path), "-n", "800", "--eval-freq", "-1",
               "--hyperparams", "n_steps:100", "batch_size:200", "n_envs:2"]
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    run = next(tmp_path.glob("ppo/MRQuarterCar-v0_*"))
    model = PPO.load(run / "MRQuarterCar-v0.zip")
    hp = preset_config("sb3_default").hyperparameters
    assert np.all(model.policy.log_std.detach().numpy() == hp["log_std_init"])
    assert len(model.policy.mlp_extractor.policy_net) == len(hp["actor_net"]) * 2
    assert json.loads(json.dumps(model.n_steps)) == 100
    assert model.action_space.low.tolist() == [-1.0] and model.action_space.high.tolist() == [1.0]

    out = tmp_path / "agent"
    assert zoo_main(["--import-run", str(run), "--out", str(out), "--held-out-seeds", "1"]) == 0
    assert "run seed 3" in (out / "held_out.md").read_text()
    with pytest.raises(SystemExit) as exit_info:  # a second import does not overwrite the first
        zoo_main(["--import-run", str(run), "--out", str(out)])
    assert exit_info.value.code == 2
    env = gym.make("MRQuarterCar-v0", **preset_config("sb3_default").env_kwargs)
    policy = load_agent(env, out)
    obs, _ = env.reset(seed=5)
    statistics = VecNormalize.load(str(run / "MRQuarterCar-v0" / "vecnormalize.pkl"), DummyVecEnv([lambda: env]))
    unit, _ = model.predict(statistics.normalize_obs(obs[None]), deterministic=True)
    force, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_allclose(force, -4000.0 + (np.clip(unit[0], -1, 1) + 1.0) / 2.0 * 8000.0, rtol=1e-5)


def test_a_privileged_critic_sees_what_the_actor_does_not():
    """--actor-observation: the action does not depend on the other columns, the value does; the
    saved model loads with its policy class and columns."""
    import torch

    from controllers.agents.policies import PrivilegedCriticPolicy

    config = _config("--observation", "deflection,deflection_rate,body_vel,road_preview", "--env-kwargs",
                     '{"preview_time": 0.5, "preview_points": 5}', "--actor-observation", "deflection_rate,body_vel",
                     "--critic-net", "8")
    env = make_train_env(config)
    model = new_model(config, env)
    assert isinstance(model.policy, PrivilegedCriticPolicy) and model.policy.actor_columns == (1, 2)
    obs = torch.zeros((2, 8))
    obs[1, [0, 3, 4, 5, 6, 7]] = 5.0  # only the columns the actor does not see differ
    with torch.no_grad():
        actions = model.policy.get_distribution(obs).distribution.mean
        values = model.policy.predict_values(obs)
    assert torch.equal(actions[0], actions[1]) and not torch.equal(values[0], values[1])
    with pytest.raises(ConfigError, match="actor_observation"):
        bad = _config("--actor-observation", "road_preview")
        new_model(bad, make_train_env(bad))


def test_a_privileged_critic_model_round_trips(tmp_path: Path):
    from stable_baselines3 import PPO

    config = _config("--actor-observation", "body_vel", "--rollout-steps", "20", "--batch-size", "20")
    model = new_model(config, make_train_env(config))
    model.learn(40)
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip")
    assert loaded.policy.actor_columns == model.policy.actor_columns
    obs = np.random.default_rng(0).normal(size=(3, 6)).astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_per_term_normalisation_divides_each_term_by_its_running_std():
    from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
    from benchmarks.train.sb3.wrappers import VecTermNormalize
    from mr_suspension_env.step import REWARD_TERM_KEYS

    with pytest.raises(ValueError, match="infos='full'"):
        VecTermNormalize(SB3VecEnvAdapter(2, duration=0.1))
    with pytest.raises(ValueError, match="twin"):
        VecTermNormalize(SB3VecEnvAdapter(2, duration=0.1, infos="full", twin_current=0.0))
    env = VecTermNormalize(SB3VecEnvAdapter(3, duration=0.1, infos="full"))
    env.seed(2)
    env.reset()
    terms, rewards = [], []
    for action in np.random.default_rng(3).uniform(-1, 1, (30, 3, 1)).astype(np.float32):
        _, reward, _, infos = env.step(action)
        terms.append([[info[k] for k in REWARD_TERM_KEYS] for info in infos])
        rewards.append(reward)
    terms = np.array(terms)
    std = np.sqrt(terms.reshape(-1, len(REWARD_TERM_KEYS)).var(axis=0) + 1e-8)
    # after the last update the statistics are those of all the steps seen
    expected = (terms[-1] / std).sum(axis=1)
    assert np.allclose(rewards[-1], expected, rtol=1e-5)
    with pytest.raises(ConfigError, match="do not combine"):
        TrainingConfig(twin_current=0.0, term_normalisation=True)
