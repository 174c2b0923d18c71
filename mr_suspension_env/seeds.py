"""The seed plan: which road seeds tuning, training, training-time evaluation and the benchmark use.

Every road realisation is drawn from an integer seed. Each purpose owns one half-open range of
seeds, and the ranges are pairwise disjoint, so that no road a controller was tuned on or an
agent was trained on is ever scored by the benchmark (or by the held-out evaluation during
training). Every consumer draws its seeds through the functions below, which raise if a request
would leave its range.

=======================  =======================  ==============================================
purpose                  range                    drawn by
=======================  =======================  ==============================================
training                 [0, 400,000)             :func:`training_seed` (run, session, sub-env)
training evaluation      [400,000, 500,000)       :func:`training_evaluation_seed` (run, sub-env)
tuning                   [500,000, 600,000)       :func:`tuning_seed` (road case, k)
benchmark evaluation     [10,000,000, 11,000,000) :func:`evaluation_seed` (suite case, k)
=======================  =======================  ==============================================

A training run with run seed r owns the block of ``TRAINING_BLOCK`` training seeds starting at
``r * TRAINING_BLOCK`` (its k-th resumed session starts ``k * num_envs`` further on) and the block
of ``TRAINING_EVALUATION_BLOCK`` evaluation seeds starting at ``400,000 + r *
TRAINING_EVALUATION_BLOCK``: runs with different seeds never share a road seed either.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "SeedRange",
    "TRAINING_SEEDS",
    "TRAINING_EVALUATION_SEEDS",
    "TUNING_SEEDS",
    "EVALUATION_SEEDS",
    "SEED_PLAN",
    "TRAINING_BLOCK",
    "TRAINING_EVALUATION_BLOCK",
    "RUN_SEEDS",
    "CASE_STRIDE",
    "EVALUATION_SEED_BASE",
    "TUNING_SEED_BASE",
    "TRAINING_SEED_LIMIT",
    "training_seed",
    "training_evaluation_seed",
    "tuning_seed",
    "evaluation_seed",
]


@dataclass(frozen=True)
class SeedRange:
    """The half-open range [start, stop) of road seeds of one purpose."""

    purpose: str
    start: int
    stop: int

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.stop:
            raise ValueError(f"a seed range needs 0 <= start < stop, got [{self.start}, {self.stop})")

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.start <= seed < self.stop

    def __len__(self) -> int:
        return self.stop - self.start

    def overlaps(self, other: SeedRange) -> bool:
        return self.start < other.stop and other.start < self.stop

    def check(self, first: int, count: int = 1) -> int:
        """``first`` if the ``count`` seeds ``first, ..., first + count - 1`` are all in range."""
        if count < 1 or first < self.start or first + count > self.stop:
            raise ValueError(f"{self.purpose} seeds [{first}, {first + count}) leave the {self.purpose} "
                             f"range [{self.start:,}, {self.stop:,}) of mr_suspension_env.seeds")
        return first


TRAINING_SEEDS = SeedRange("training", 0, 400_000)
TRAINING_EVALUATION_SEEDS = SeedRange("training evaluation", 400_000, 500_000)
TUNING_SEEDS = SeedRange("tuning", 500_000, 600_000)
EVALUATION_SEEDS = SeedRange("evaluation", 10_000_000, 11_000_000)
#: Every range of the plan, by purpose.
SEED_PLAN: dict[str, SeedRange] = {r.purpose: r for r in (
    TRAINING_SEEDS, TRAINING_EVALUATION_SEEDS, TUNING_SEEDS, EVALUATION_SEEDS)}

#: Training seeds per run seed (sessions x sub-envs of one run must fit in it).
TRAINING_BLOCK = 4_000
#: Training-evaluation seeds per run seed (the held-out evaluation's sub-envs must fit in it).
TRAINING_EVALUATION_BLOCK = 1_000
#: Number of run seeds: a run seed is in [0, RUN_SEEDS).
RUN_SEEDS = len(TRAINING_SEEDS) // TRAINING_BLOCK
#: Seeds per road case of the tuning and benchmark suites (the k-th seed of case c is base + CASE_STRIDE c + k).
CASE_STRIDE = 1_000

EVALUATION_SEED_BASE = EVALUATION_SEEDS.start
TUNING_SEED_BASE = TUNING_SEEDS.start
#: Every seed but the benchmark's is below this (tuning, training and training evaluation).
TRAINING_SEED_LIMIT = 1_000_000


def _check_run_seed(run_seed: int) -> None:
    if isinstance(run_seed, bool) or not isinstance(run_seed, int) or not 0 <= run_seed < RUN_SEEDS:
        raise ValueError(f"the run seed must be an int in [0, {RUN_SEEDS}), got {run_seed!r}")


def _check_count(what: str, count: int, limit: int) -> None:
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= limit:
        raise ValueError(f"{what} must be an int in [1, {limit:,}], got {count!r}")


def training_seed(run_seed: int, session: int, num_envs: int) -> int:
    """First road seed of session ``session`` (0 for a new run, k for its k-th resume) of training
    run ``run_seed`` with ``num_envs`` sub-envs; sub-env i starts from this seed + i."""
    _check_run_seed(run_seed)
    _check_count("num_envs", num_envs, TRAINING_BLOCK)
    if isinstance(session, bool) or not isinstance(session, int) or session < 0:
        raise ValueError(f"the session must be an int >= 0, got {session!r}")
    if (session + 1) * num_envs > TRAINING_BLOCK:
        raise ValueError(f"session {session} of a run with {num_envs} sub-envs needs training seeds beyond "
                         f"the run's block of {TRAINING_BLOCK:,}: resume fewer times or start a new run seed")
    return TRAINING_SEEDS.check(run_seed * TRAINING_BLOCK + session * num_envs, num_envs)


def training_evaluation_seed(run_seed: int, num_envs: int) -> int:
    """First road seed of the held-out evaluation env (``num_envs`` sub-envs) of training run
    ``run_seed``; sub-env i drives this seed + i at every evaluation."""
    _check_run_seed(run_seed)
    _check_count("the evaluation env's num_envs", num_envs, TRAINING_EVALUATION_BLOCK)
    first = TRAINING_EVALUATION_SEEDS.start + run_seed * TRAINING_EVALUATION_BLOCK
    return TRAINING_EVALUATION_SEEDS.check(first, num_envs)


def _case_seed(seeds: SeedRange, case_index: int, k: int) -> int:
    if not 0 <= k < CASE_STRIDE:
        raise ValueError(f"at most {CASE_STRIDE} seeds per road case, got index {k}")
    if case_index < 0:
        raise ValueError(f"the case index must be >= 0, got {case_index}")
    return seeds.check(seeds.start + CASE_STRIDE * case_index + k)


def tuning_seed(case_index: int, k: int) -> int:
    """Road seed of the k-th realisation of the tuner's road case ``case_index``."""
    return _case_seed(TUNING_SEEDS, int(case_index), int(k))


def evaluation_seed(case_index: int, k: int) -> int:
    """Road seed of the k-th evaluation run of benchmark suite case ``case_index``."""
    return _case_seed(EVALUATION_SEEDS, int(case_index), int(k))
