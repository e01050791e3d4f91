"""FG-ARI and mBO on hand-made masks."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.slots.metrics import (
    adjusted_rand_index,
    entity_scores,
    fg_ari,
    mbo,
    segmentation_scores,
)

TRUE = np.array([[[0, 0, 1, 1], [0, 0, 1, 1], [2, 2, 3, 3], [2, 2, 3, 3]]])


def test_perfect_and_relabelled_masks_score_one():
    assert fg_ari(TRUE, TRUE) == pytest.approx(1.0)
    assert fg_ari((TRUE + 5) % 7, TRUE) == pytest.approx(1.0)
    assert mbo(TRUE * 10, TRUE) == pytest.approx(1.0)


def test_background_is_ignored_by_fg_ari():
    pred = TRUE.copy()
    pred[TRUE == 0] = 1  # merging background into another segment does not change FG-ARI
    assert fg_ari(pred, TRUE) == pytest.approx(1.0)
    assert mbo(pred, TRUE) == pytest.approx((0.5 + 1 + 1) / 3)  # entity 1 IoU 4/8


def test_one_slot_everywhere():
    pred = np.zeros_like(TRUE)
    assert fg_ari(pred, TRUE) == pytest.approx(0.0)
    assert mbo(pred, TRUE) == pytest.approx(4 / 16)


def test_ari_matches_the_pair_counting_formula():
    import sklearn.metrics as sklearn

    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.integers(0, 4, 50), rng.integers(0, 3, 50)
        assert adjusted_rand_index(a, b) == pytest.approx(sklearn.adjusted_rand_score(a, b))


def test_groups_are_reported():
    scores = segmentation_scores(TRUE, TRUE)
    assert scores["bo_table"] == scores["bo_robot"] == scores["bo_objects"] == 1.0


def test_no_table_scores_ignore_how_the_table_is_split():
    # table (1) on the left half, robot (2) and an object (3) on the right; the prediction splits
    # the table in two but groups the robot and the object exactly
    true = np.array([[[1, 1, 2, 2], [1, 1, 3, 3]]])
    pred = np.array([[[0, 1, 2, 2], [0, 1, 3, 3]]])
    scores = entity_scores(pred, true)
    assert scores["fg_ari_no_table"] == pytest.approx(1.0)
    assert scores["mbo_no_table"] == pytest.approx(1.0)
    assert scores["fg_ari"] < 1.0 and scores["mbo"] < 1.0
