"""The disjoint seed sets, each fixed by a rule written here before any training (issues 24 and 43).

- **training**: episode ``k`` of a run trained with ``--seed S`` flies ``training_seed(S, k)``, hashed from
  (S, STREAM_TRAINER).  A recipe's networks are trained with S = 1, 2, 3, ...
- **validation**: ``validation_seeds()``, the first ``VALIDATION_SIZE`` (100) seeds of the (0, STREAM_TRAIN_EVAL)
  stream; its first 20 were issue 24's validation set.  Every choice (the shipped network, lambda, fusion
  mode, options) is made on it.  ``train``'s learning curve flies its first ``train.eval_episodes`` (a fixed
  subset, the same for every run: the seeds it always used).
- **test** (spent): ``heldout_test_seeds()``, the first ``TEST_SIZE`` (20) seeds of the (0, STREAM_TEST) stream:
  issue 24's final table was flown on it; kept so that its history recomputes, never chosen on.
- **final_test**: ``final_test_seeds()``, the first ``FINAL_TEST_SIZE`` (200) seeds of the (0, STREAM_FINAL_TEST)
  stream, a stream no earlier commit drew from.  Nothing is tuned on it; it gives issue 43's final table
  once, in a commit after the one that fixes the shipped choice.
- **paper**: ``paper_seeds()``, ``episode_seed(0, k)``, the paper protocol's 20 episodes of ``experiment
  paper`` and ``sim --seed 0``.  Earlier sessions chose scenarios/train.toml on them (docs/RESULTS.md says so).

``tests/trainer/test_seed_sets.py`` checks that they are disjoint; ``train`` refuses to fly a reserved seed.
"""

from __future__ import annotations

import functools

import numpy as np

from .counter_rng import STREAM_TRAIN_EVAL, STREAM_TRAINER, episode_seed, hash64

STREAM_TEST = 6  # the test set's stream tag (no other use of tag 6 hashes a 2-word key)
STREAM_FINAL_TEST = 7  # the final test set's (no other use of tag 7 hashes a 2-word key)
VALIDATION_SIZE = 100
TEST_SIZE = 20
FINAL_TEST_SIZE = 200
PAPER_SIZE = 20
PAPER_BASE_SEED = 0  # `experiment paper`'s --seed default
SEED_SETS = ("paper", "validation", "test", "final_test")
SET_SIZES = {"paper": PAPER_SIZE, "validation": VALIDATION_SIZE, "test": TEST_SIZE, "final_test": FINAL_TEST_SIZE}
BC_OFFSET_CHECKED = 1_000_000  # trainer.train.BC_EPISODE_OFFSET: the pre-training rollouts' episodes, checked here


def _stream_base(stream: int) -> int:
    return int(hash64(0, stream) >> np.uint64(1))


def training_seed(seed: int, episode: int) -> int:
    """The seed of training episode ``episode`` of a run trained with ``--seed seed``."""
    return episode_seed(int(hash64(seed, STREAM_TRAINER) >> np.uint64(1)), episode)


def validation_seeds(count: int = VALIDATION_SIZE) -> list[int]:
    """The validation set (its first ``count`` seeds): where every choice is made."""
    base = _stream_base(STREAM_TRAIN_EVAL)
    return [episode_seed(base, k) for k in range(count)]


def heldout_test_seeds(count: int = TEST_SIZE) -> list[int]:
    """The test set (its first ``count`` seeds): flown once, for the final numbers."""
    base = _stream_base(STREAM_TEST)
    return [episode_seed(base, k) for k in range(count)]


def final_test_seeds(count: int = FINAL_TEST_SIZE) -> list[int]:
    """The final test set (its first ``count`` seeds): issue 43's table, flown once."""
    base = _stream_base(STREAM_FINAL_TEST)
    return [episode_seed(base, k) for k in range(count)]


def paper_seeds(count: int = PAPER_SIZE, base_seed: int = PAPER_BASE_SEED) -> list[int]:
    """The paper protocol's episode seeds (``experiment paper --seed base_seed``)."""
    return [episode_seed(base_seed, k) for k in range(count)]


def seed_set(name: str, count: int, base_seed: int = PAPER_BASE_SEED) -> list[int]:
    """The first ``count`` seeds of the set ``name`` (``paper`` starts from ``base_seed``)."""
    if name == "paper":
        return paper_seeds(count, base_seed)
    if name == "validation":
        return validation_seeds(count)
    if name == "test":
        return heldout_test_seeds(count)
    if name == "final_test":
        return final_test_seeds(count)
    raise ValueError(f"seed set {name!r} is not one of {SEED_SETS}")


@functools.cache
def reserved_seeds() -> frozenset[int]:
    """Every seed a training run must never fly: the validation, test, final test and paper sets (generously
    sized)."""
    return frozenset(validation_seeds(4 * VALIDATION_SIZE) + heldout_test_seeds(4 * TEST_SIZE)
                     + final_test_seeds(4 * FINAL_TEST_SIZE) + paper_seeds(4 * PAPER_SIZE))


def unreserved_training_seed(seed: int, episode: int) -> int:
    """:func:`training_seed`, never one of the validation, test or paper seeds: a run that would fly one stops
    with an error instead (what `train` and `experiment reward-terms` fly)."""
    s = training_seed(seed, episode)
    if s in reserved_seeds():
        raise ValueError(f"training seed {seed}, episode {episode} draws {s}, a validation/test/paper seed")
    return s
