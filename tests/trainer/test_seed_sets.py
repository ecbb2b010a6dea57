"""The training, validation, test and paper seed sets are disjoint, and `train` never flies a reserved one."""

from __future__ import annotations

import pytest

import core.seeds as seeds
import trainer.train as train_mod
from core.config import load
from core.seeds import (
    BC_OFFSET_CHECKED,
    SEED_SETS,
    final_test_seeds,
    heldout_test_seeds,
    paper_seeds,
    reserved_seeds,
    seed_set,
    training_seed,
    validation_seeds,
)


def test_the_held_out_sets_are_disjoint_and_sized_as_documented():
    val, test, paper = set(validation_seeds()), set(heldout_test_seeds()), set(paper_seeds())
    final = set(final_test_seeds())
    assert len(val) == seeds.VALIDATION_SIZE >= 100 and len(test) == seeds.TEST_SIZE == 20 and len(paper) == 20
    assert len(final) == seeds.FINAL_TEST_SIZE >= 200
    assert val.isdisjoint(test) and val.isdisjoint(paper) and test.isdisjoint(paper)
    assert final.isdisjoint(val | test | paper)
    # the first 20 validation seeds are issue 24's validation set: the set grew, its old seeds kept their place
    assert validation_seeds(20) == validation_seeds()[:20]
    assert [seed_set(name, 5) for name in SEED_SETS] == [paper_seeds(5), validation_seeds(5), heldout_test_seeds(5),
                                                         final_test_seeds(5)]
    with pytest.raises(ValueError, match="'train'"):
        seed_set("train", 3)


def test_training_seeds_miss_every_held_out_seed():
    reserved = reserved_seeds()
    assert len(reserved) == 4 * (seeds.VALIDATION_SIZE + seeds.TEST_SIZE + seeds.FINAL_TEST_SIZE + seeds.PAPER_SIZE)
    for s in range(1, 11):  # the training seeds of a recipe, and the pre-training rollouts' episodes
        drawn = {training_seed(s, k) for k in (*range(2000), *range(BC_OFFSET_CHECKED, BC_OFFSET_CHECKED + 50))}
        assert reserved.isdisjoint(drawn)


def test_train_flies_only_training_seeds_and_refuses_a_reserved_one(tmp_path, monkeypatch):
    flown = []
    real_engine = train_mod.BatchEngine  # what training's episodes fly on (a batch of one, by default)

    def spy(cfg, seeds, ticks=None):
        flown.extend(seeds)
        return real_engine(cfg, seeds, ticks)

    monkeypatch.setattr(train_mod, "BatchEngine", spy)
    cfg = load(None, {"world": {"grid": 40, "ticks": 20}, "drones": {"count": 4, "base_x": 4, "base_y": 4},
                      "train": {"episodes": 2, "hidden": [16], "batch": 16, "learning_starts": 32, "eval_episodes": 2,
                                "eval_every": 1, "init": "heuristic", "bc_episodes": 1, "bc_updates": 2}})
    train_mod.train(cfg, tmp_path / "ok", seed=3, progress=False)
    evaluation = set(validation_seeds(2))
    training = [s for s in flown if s not in evaluation]
    assert training == [training_seed(3, train_mod.BC_EPISODE_OFFSET), training_seed(3, 0), training_seed(3, 1)]
    assert set(training).isdisjoint(reserved_seeds())

    monkeypatch.setattr(seeds, "training_seed", lambda seed, episode: validation_seeds(1)[0])
    with pytest.raises(ValueError, match="validation/test/paper seed"):
        train_mod.train(cfg, tmp_path / "refused", seed=3, progress=False)
