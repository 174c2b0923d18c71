"""The seed plan: its ranges are pairwise disjoint, and every consumer draws from its own range."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mr_suspension_env import evaluation, seeds, suites
from mr_suspension_env.seeds import (EVALUATION_SEEDS, RUN_SEEDS, SEED_PLAN, TRAINING_BLOCK,
                                     TRAINING_EVALUATION_BLOCK, TRAINING_EVALUATION_SEEDS, TRAINING_SEED_LIMIT,
                                     TRAINING_SEEDS, TUNING_SEEDS, evaluation_seed, training_evaluation_seed,
                                     training_seed, tuning_seed)


def test_the_ranges_are_pairwise_disjoint() -> None:
    assert set(SEED_PLAN) == {"training", "training evaluation", "tuning", "evaluation"}
    for a, b in itertools.combinations(SEED_PLAN.values(), 2):
        assert not a.overlaps(b), (a, b)
        assert not (a.start in b or b.start in a or a.stop - 1 in b or b.stop - 1 in a)
    ordered = sorted(SEED_PLAN.values(), key=lambda r: r.start)
    assert all(left.stop <= right.start for left, right in zip(ordered, ordered[1:]))
    assert all(r.stop <= TRAINING_SEED_LIMIT for r in SEED_PLAN.values() if r is not EVALUATION_SEEDS)
    assert EVALUATION_SEEDS.start >= TRAINING_SEED_LIMIT


def test_every_run_seed_has_its_own_blocks_inside_its_ranges() -> None:
    assert RUN_SEEDS * TRAINING_BLOCK == len(TRAINING_SEEDS)
    assert RUN_SEEDS * TRAINING_EVALUATION_BLOCK == len(TRAINING_EVALUATION_SEEDS)
    blocks = []
    for run in range(RUN_SEEDS):
        first = training_seed(run, 0, 16)
        last = training_seed(run, TRAINING_BLOCK // 16 - 1, 16) + 15
        evaluation_first = training_evaluation_seed(run, TRAINING_EVALUATION_BLOCK)
        assert first in TRAINING_SEEDS and last in TRAINING_SEEDS
        assert evaluation_first in TRAINING_EVALUATION_SEEDS
        assert evaluation_first + TRAINING_EVALUATION_BLOCK - 1 in TRAINING_EVALUATION_SEEDS
        blocks.append((first, last + 1))
    for (a0, a1), (b0, b1) in itertools.combinations(blocks, 2):
        assert a1 <= b0 or b1 <= a0
    # sessions of one run never reuse a seed
    sessions = [set(range(training_seed(3, k, 100), training_seed(3, k, 100) + 100)) for k in range(40)]
    assert len(set().union(*sessions)) == 40 * 100


def test_requests_beyond_a_range_raise_naming_the_fix() -> None:
    with pytest.raises(ValueError, match=rf"run seed must be an int in \[0, {RUN_SEEDS}\)"):
        training_seed(RUN_SEEDS, 0, 16)
    with pytest.raises(ValueError, match="resume fewer times or start a new run seed"):
        training_seed(0, TRAINING_BLOCK // 16, 16)
    with pytest.raises(ValueError, match="num_envs"):
        training_evaluation_seed(0, TRAINING_EVALUATION_BLOCK + 1)
    with pytest.raises(ValueError, match="leave the tuning range"):
        tuning_seed(len(TUNING_SEEDS) // seeds.CASE_STRIDE, 0)
    with pytest.raises(ValueError, match="at most 1000 seeds"):
        evaluation_seed(0, 1000)


def test_the_benchmark_draws_from_the_evaluation_range() -> None:
    assert evaluation.evaluation_seed is evaluation_seed
    all_seeds = [evaluation_seed(c, k) for c in range(len(suites.ROAD_SUITE)) for k in range(1000)]
    assert len(set(all_seeds)) == len(all_seeds) and all(s in EVALUATION_SEEDS for s in all_seeds)

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 1), np.float32), state

    result = evaluation.evaluate_policy_on_suite(lambda env: Zero(), name="0 A", cases=suites.QUICK_SUITE,
                                                 n_seeds=2, env_kwargs={"duration": 0.05})
    assert all(int(s) in EVALUATION_SEEDS for s in result.seeds.ravel())


def test_the_tuner_draws_from_the_tuning_range() -> None:
    from benchmarks.tuning import points

    drawn = points.tuning_seeds(1000)
    assert drawn.shape == (len(suites.TUNING_ROADS), 1000)
    assert len(np.unique(drawn)) == drawn.size and all(int(s) in TUNING_SEEDS for s in drawn.ravel())
    assert drawn.min() == TUNING_SEEDS.start


def test_the_trainer_draws_from_the_training_ranges() -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks.train.sb3.config import TrainingConfig

    for run in (0, 1, RUN_SEEDS - 1):
        config = TrainingConfig(seed=run, num_envs=16, eval_envs=32)
        assert config.training_seed(0) in TRAINING_SEEDS and config.training_seed(5) + 15 in TRAINING_SEEDS
        assert config.evaluation_seed() in TRAINING_EVALUATION_SEEDS
        assert config.evaluation_seed() + 31 in TRAINING_EVALUATION_SEEDS
