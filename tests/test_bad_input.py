"""Every bad input gets one clear line: each command's bad flags exit 2 with one line naming the
flag, the value and what is allowed; malformed agent files are refused naming the file and the
key; the env refuses what it cannot run and says how to fix it."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the env)
from benchmarks.compare import cli as compare
from benchmarks.limit import suite as limit_suite
from benchmarks.paper import figures as paper
from benchmarks.reporting import interval_text
from benchmarks.train.ars import cli as train_ars
from benchmarks.tuning import cli as tuning
from controllers.agents import SHIPPED_AGENTS_FOLDER, AgentFileError, load_agent
from mr_suspension_env import Chirp, FromSamples, MRQuarterCarEnv, MRQuarterCarVectorEnv, Sine
from mr_suspension_env.evaluation import summarise

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def a_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("f") / "not-a-folder"
    path.write_text("x")
    return path


COMPARE = [
    (["--seeds", "0"], "--seeds", ">= 1, got 0"),
    (["--seeds", "-2"], "--seeds", ">= 1"),
    (["--seeds", "1.5"], "--seeds", "whole number"),
    (["--duration", "0.005"], "--duration", "shorter than two control periods"),
    (["--duration", "0.0123"], "--duration", "whole multiple of control_dt"),
    (["--duration", "nan"], "--duration", "finite"),
    (["--policies", "skyhook", "skyhook"], "--policies", "repeat ['skyhook']"),
    (["--roads", "bump-50mm", "bump-50mm"], "--roads", "repeat"),
    (["--agent", "no/such/folder"], "--agent", "not found"),
    (["--agent", "docs"], "--agent", "is not an agent folder"),
    (["--unit-roads", "0"], "--unit-roads", ">= 1"),
    (["--workers", "0"], "--workers", ">= 1"),
    (["--ray-timeout", "-1"], "--ray-timeout", "> 0"),
]


@pytest.mark.parametrize(("argv", "flag", "fragment"), COMPARE)
def test_compare_flags(argv: list[str], flag: str, fragment: str, refused, tmp_path: Path) -> None:
    refused(compare.main, [*argv, "--out", str(tmp_path)], flag, fragment)


def test_an_output_folder_that_is_a_file_or_cannot_be_written(refused, a_file: Path) -> None:
    refused(compare.main, ["--out", str(a_file)], "--out", "is a file")
    refused(compare.main, ["--out", str(a_file / "below")], "--out", "cannot be written")
    refused(train_ars.main, ["--out", str(a_file)], "is a file")
    refused(tuning.main, ["--out", str(a_file)], "is a file")
    refused(paper.main, ["--out", str(a_file)], "is a file")


ARS = [
    (["--seeds", "0,0"], "--seeds", "repeat"),
    (["--seed", "-1"], "--seed", ">= 0"),
    (["--iterations", "0"], "--iterations", ">= 1"),
    (["--learning-rate", "-1"], "--learning-rate", "> 0"),
    (["--delta-std", "inf"], "--delta-std", "finite"),
    (["--eval-every", "-1"], "--eval-every", ">= 0"),
    (["--throughput-steps", "-5"], "--throughput-steps", ">= 0"),
    (["--env-kwargs", "[1, 2]"], "--env-kwargs", "JSON object"),
    (["--top-directions", "99"], "top_directions", "must be <= directions"),
]


@pytest.mark.parametrize(("argv", "flag", "fragment"), ARS)
def test_train_ars_flags(argv: list[str], flag: str, fragment: str, refused, tmp_path: Path) -> None:
    refused(train_ars.main, [*argv, "--out", str(tmp_path)], flag, fragment)


SB3 = [
    (["--gamma", "1.5"], "--gamma", "<= 1.0"),
    (["--gamma", "0"], "--gamma", "(0, 1]"),
    (["--gae-lambda", "-0.1"], "--gae-lambda", "(0, 1]"),
    (["--ent-coef", "-1"], "--ent-coef", ">= 0"),
    (["--ent-coef", "auto_-1"], "--ent-coef", "> 0"),
    (["--threads", "0"], "--threads", ">= 1"),
    (["--learning-rate", "nan"], "--learning-rate", "finite"),
    (["--learning-rate", "0"], "--learning-rate", "> 0"),
    (["--max-minutes", "-1"], "--max-minutes", ">= 0"),
    (["--max-minutes", "inf"], "--max-minutes", "finite"),
    (["--eval-envs", "0"], "--eval-envs", ">= 1"),
    (["--num-envs", "0"], "--num-envs", ">= 1"),
    (["--total-steps", "0"], "--total-steps", ">= 1"),
    (["--env-kwargs", '{"sim_dt": -1}'], "sim_dt", "> 0"),
    (["--resume", "--overwrite"], "--resume", "give one"),
]


@pytest.mark.parametrize(("argv", "flag", "fragment"), SB3)
def test_train_agent_flags(argv: list[str], flag: str, fragment: str, refused, tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks.train.sb3 import cli as train_agent

    refused(train_agent.main, [*argv, "--out", str(tmp_path)], flag, fragment)


def test_the_other_commands_flags(refused, tmp_path: Path) -> None:
    refused(tuning.main, ["--seeds", "0", "--out", str(tmp_path)], "--seeds", ">= 1")
    refused(tuning.main, ["--samples", "0", "--out", str(tmp_path)], "--samples", ">= 1")
    refused(limit_suite.main, ["--seeds", "0"], "--seeds", ">= 1")
    refused(limit_suite.main, ["--roads", "moon"], "unknown road ['moon']")


def test_evaluating_a_broken_agent_exits_with_the_whole_reason(refused, tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks.train.sb3 import cli as train_agent

    broken = _linear_copy(tmp_path)
    (broken / "linear_policy.json").write_text('{"weights": [[1, 2]], "obs_mean": [0], "obs_std": [1]}')
    refused(train_agent.main, ["--evaluate", str(broken)], "--evaluate", str(broken / "linear_policy.json"),
            "'weights[0]' must be a list of 14 numbers")
    refused(train_agent.main, ["--evaluate", str(tmp_path / "missing")], "--evaluate", "not found")


# ------------------------------------------------------------------------------ agent files

def _linear_copy(tmp_path: Path) -> Path:
    folder = tmp_path / "agent"
    folder.mkdir()
    for name in ("observation_names.json", "linear_policy.json"):
        (folder / name).write_bytes((SHIPPED_AGENTS_FOLDER / "ars_default" / name).read_bytes())
    return folder


def _env() -> MRQuarterCarVectorEnv:
    meta = json.loads((SHIPPED_AGENTS_FOLDER / "ars_default" / "observation_names.json").read_text())
    return MRQuarterCarVectorEnv(1, **{k: v for k, v in meta["env_kwargs"].items()})


def _broken_policy(policy: dict) -> list[tuple[str, str, str]]:
    weights = policy["weights"]
    return [
        ("truncated", json.dumps(policy)[:200], "is it truncated"),
        ("empty", "", "is empty"),
        ("binary", "\x00\x01\x02", "not valid JSON"),
        ("a list", "[]", "must hold a JSON object"),
        ("no weights", json.dumps({**policy, "weights": None} | {}).replace('"weights": null, ', ""), "'weights'"),
        ("ragged", json.dumps({**policy, "weights": [weights[0][:-1]]}), "'weights[0]' must be a list of 14"),
        ("booleans", json.dumps({**policy, "weights": [[True] * len(weights[0])]}), "'weights[0]' must hold finite"),
        ("strings", json.dumps({**policy, "obs_mean": ["0"] * len(policy["obs_mean"])}), "'obs_mean' must hold"),
        ("zero std", json.dumps({**policy, "obs_std": [0.0] * len(policy["obs_std"])}), "'obs_std' must be > 0"),
    ]


@pytest.mark.parametrize("case", range(9))
def test_a_malformed_linear_policy_file_is_named_with_its_key(case: int, tmp_path: Path) -> None:
    folder = _linear_copy(tmp_path)
    policy = json.loads((folder / "linear_policy.json").read_text())
    what, text, fragment = _broken_policy(policy)[case]
    (folder / "linear_policy.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(AgentFileError) as refused:
        load_agent(_env(), folder)
    assert str(folder / "linear_policy.json") in str(refused.value) and fragment in str(refused.value), what


@pytest.mark.parametrize(("entry", "value", "fragment"), [
    ("observation_names", "deflection", "'observation_names' must be a non-empty list"),
    ("observation_names", [], "'observation_names' must be a non-empty list"),
    ("algo", 3, "'algo' must be a string"),
    ("action", [1, 2], "'action' must be an object"),
    ("action", {"env_low": [1.0], "env_high": [0.0]}, "'action' is not an action box"),
    ("env_kwargs", "force", "'env_kwargs' must be an object"),
])
def test_a_malformed_meta_file_is_named_with_its_key(entry: str, value: object, fragment: str,
                                                    tmp_path: Path) -> None:
    folder = _linear_copy(tmp_path)
    meta = json.loads((folder / "observation_names.json").read_text())
    (folder / "observation_names.json").write_text(json.dumps({**meta, entry: value}))
    with pytest.raises(AgentFileError) as refused:
        load_agent(_env(), folder)
    assert str(folder / "observation_names.json") in str(refused.value) and fragment in str(refused.value)


def _sb3_copy(tmp_path: Path, name: str = "td3_default") -> Path:
    folder = tmp_path / name
    folder.mkdir(parents=True)
    for file in ("observation_names.json", "model.zip", "vecnormalize.pkl"):
        (folder / file).write_bytes((SHIPPED_AGENTS_FOLDER / name / file).read_bytes())
    return folder


def test_a_zip_or_pickle_that_does_not_load_or_names_another_algorithm(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from controllers.agents import AgentFolder

    env = MRQuarterCarVectorEnv(1, **AgentFolder.open(SHIPPED_AGENTS_FOLDER / "td3_default").evaluation_env_kwargs())
    folder = _sb3_copy(tmp_path)
    (folder / "model.zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(AgentFileError, match=r"model\.zip is not a Stable-Baselines3 model zip"):
        load_agent(env, folder)
    folder = _sb3_copy(tmp_path / "b")
    meta = json.loads((folder / "observation_names.json").read_text())
    (folder / "observation_names.json").write_text(json.dumps({**meta, "algo": "sac"}))
    with pytest.raises(AgentFileError, match=r"'algo' is 'sac' but .*model\.zip holds a 'td3' model"):
        load_agent(env, folder)
    folder = _sb3_copy(tmp_path / "c")
    (folder / "vecnormalize.pkl").write_bytes(pickle.dumps({"not": "a VecNormalize"})[:-3])
    with pytest.raises(AgentFileError, match=r"vecnormalize\.pkl is not a VecNormalize pickle"):
        load_agent(env, folder)
    folder = _sb3_copy(tmp_path / "d")
    with zipfile.ZipFile(folder / "model.zip", "a") as archive:
        archive.writestr("policy.pth", b"not torch")
    with pytest.raises(AgentFileError, match=r"does not load as a TD3 model"):
        load_agent(env, folder)


# ------------------------------------------------------------------------------ the env

@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64, np.int32, np.uint8])
def test_every_real_dtype_acts_in_the_vector_env_as_in_the_single_env(dtype: type) -> None:
    vector, single = MRQuarterCarVectorEnv(2), MRQuarterCarEnv()
    obs, _ = vector.reset(seed=3)
    single.reset(seed=3)
    for _ in range(5):
        obs, *_ = vector.step(np.full((2, 1), 1, dtype=dtype))
        alone, *_ = single.step(np.full((1,), 1, dtype=dtype))
    np.testing.assert_array_equal(obs[0], alone)


def test_complex_and_boolean_actions_raise_type_errors() -> None:
    vector, single = MRQuarterCarVectorEnv(2), MRQuarterCarEnv()
    vector.reset(seed=0)
    single.reset(seed=0)
    for bad in (np.full((2, 1), 1 + 1j), np.ones((2, 1), dtype=bool), np.array([["a"], ["b"]])):
        with pytest.raises(TypeError, match="real numbers"):
            vector.step(bad)
    for bad in (np.array([1 + 0j]), 1j, np.array([True]), "1"):
        with pytest.raises(TypeError, match="real numbers"):
            single.step(bad)


def test_reset_options_must_be_a_mapping() -> None:
    with pytest.raises(TypeError, match="options must be a mapping"):
        MRQuarterCarEnv().reset(options=["road"])
    with pytest.raises(TypeError, match="options must be a mapping"):
        MRQuarterCarVectorEnv(2).reset(options="road")


def test_a_tiny_sim_dt_names_the_wk_filter() -> None:
    for sim_dt in (1e-9, 1e-12):
        with pytest.raises(ValueError, match="too small for the ISO 2631-1 Wk filter"):
            MRQuarterCarEnv(sim_dt=sim_dt, control_dt=sim_dt, duration=100 * sim_dt)
    MRQuarterCarEnv(sim_dt=1e-6, control_dt=1e-6, duration=1e-3)  # still fine


def test_noise_and_weights_that_overflow_are_refused_or_end_the_episode() -> None:
    with pytest.raises(ValueError, match=r"observation_noise\['body_vel'\] must be <= 1e\+30"):
        MRQuarterCarEnv(observation_noise={"body_vel": 1e35})
    env = MRQuarterCarEnv(reward_weights={"comfort": 1e308, "comfort_wk": 1e308})
    env.reset(seed=0)
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(np.array([3.0], np.float32))
        if terminated:
            break
    assert terminated and info["non_finite_state"] and np.isfinite(reward)


def test_a_road_above_the_nyquist_rate_of_the_half_step_grid_warns() -> None:
    with pytest.warns(UserWarning, match="above the Nyquist rate 1000 Hz"):
        MRQuarterCarEnv(road=Sine(0.001, 1500.0))
    with pytest.warns(UserWarning, match="aliased"):
        MRQuarterCarVectorEnv(2, road=Chirp(0.001, 1.0, 5000.0, 1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MRQuarterCarEnv(road=Sine(0.001, 900.0))
        MRQuarterCarEnv(road="iso-C-108")


def test_human_rendering_is_gymnasiums_wrapper_around_the_frames() -> None:
    """There is no native window: gym.make(..., render_mode="human") wraps the rgb_array frames in
    Gymnasium's HumanRendering (pygame), and the env alone names both modes."""
    from gymnasium.wrappers import HumanRendering

    env = gym.make("MRQuarterCar-v0", render_mode="human")
    assert isinstance(env, HumanRendering) and env.unwrapped.render_mode == "rgb_array"
    with pytest.raises(ValueError, match="HumanRendering"):
        MRQuarterCarEnv(render_mode="human")


def test_the_demo_by_path_says_how_to_run_it() -> None:
    result = subprocess.run([sys.executable, "mr_suspension_env/demo.py"], cwd=ROOT, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2 and result.stderr.strip() == "run it as `mr-demo` or `python -m mr_suspension_env.demo`"


def test_from_csv_refuses_a_header_it_cannot_parse(tmp_path: Path) -> None:
    path = tmp_path / "road.csv"
    path.write_text("distance,height\n0,0\n1,0.01\n2,0\n")
    assert FromSamples.from_csv(path, speed=10.0).distance.tolist() == [0.0, 1.0, 2.0]
    for first in ("0;0", "distance", "x,y,z", "1,height"):
        path.write_text(f"{first}\n1,0.01\n2,0\n3,0\n")
        with pytest.raises(ValueError, match="line 1 is neither two numbers nor a header"):
            FromSamples.from_csv(path, speed=10.0)


def test_one_seed_has_no_interval() -> None:
    mean, half = summarise(np.array([0.7]))
    assert mean == 0.7 and np.isnan(half)
    assert interval_text(0.7, half) == "0.7 ± n/a" and interval_text(0.7, 0.0) == "0.7 ± 0"
    assert interval_text(0.7, 0.01) == "0.7 ± 0.01"
