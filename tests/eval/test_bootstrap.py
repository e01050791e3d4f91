"""The two-level bootstrap: its grid, its units, and its coverage on simulated evaluations with a
policy-seed and a scene random effect (the old episode-level method's coverage printed beside)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from pipeline.errors import InputError
from pipeline.eval.bootstrap import design_of, intervals, resampled_means, variance_shares
from pipeline.eval.columns import column_weights

TASKS = ("a", "b", "c")
CONDITIONS = ("id", "distractors-easy", "distractors-hard", "textures", "lighting")
SEEDS, SCENES = 3, 3  # the default profile: 3 policy seeds, 3 rollouts per task and condition
# logit-scale standard deviations: a training run's offset, a scene's difficulty (shared by both
# encoders of a pair), a scene's encoder-specific part
SD_SEED, SD_SCENE, SD_SCENE_ENCODER = 0.25, 1.5, 0.7
DELTA, BASE = 0.6, np.linspace(-1.5, 1.0, len(TASKS) * len(CONDITIONS))


def simulate(rng: np.random.Generator, nested: bool) -> tuple[list[dict], list[dict]]:
    """Episode rows of an encoder and the reference; `nested`: each policy seed its own scenes."""
    encoder, reference = [], []
    offsets = rng.normal(0, SD_SEED, (2, SEEDS))  # (encoder / reference, P)
    strata = [(t, c) for t in TASKS for c in CONDITIONS]
    for s, (task, condition) in enumerate(strata):
        slots = SEEDS * SCENES if nested else SCENES
        shared = rng.normal(0, SD_SCENE, slots)
        own = rng.normal(0, SD_SCENE_ENCODER, (2, slots))
        for p in range(SEEDS):
            for j in range(SCENES):
                k = p * SCENES + j if nested else j
                for e, out in enumerate((encoder, reference)):
                    logit = BASE[s] + DELTA * (e == 0) + offsets[e, p] + shared[k] + own[e, k]
                    success = rng.random() < expit(logit)
                    out.append({"task": task, "condition": condition, "seed": 1000 + k,
                                "policy_seed": p, "success": success})  # fmt: skip
    return encoder, reference


def true_difference(column: str) -> float:
    """The column's expected encoder-minus-reference success, by Monte Carlo over every level."""
    rng = np.random.default_rng(99)
    n = 400_000
    sd = np.hypot(np.hypot(SD_SEED, SD_SCENE), SD_SCENE_ENCODER)  # the levels add on the logit
    z = rng.normal(0, sd, (2, n))
    strata = [(t, c) for t in TASKS for c in CONDITIONS]
    w = column_weights(strata)[column]
    per = np.array([np.mean(expit(b + DELTA + z[0]) - expit(b + z[1])) for b in BASE])
    return float(per @ w)


def old_interval(encoder: list[dict], reference: list[dict], w: np.ndarray, rng) -> tuple:
    """The previous report's method: episodes resampled one by one within (task, condition),
    policy seeds never resampled."""
    strata = sorted({(r["task"], r["condition"]) for r in encoder})
    diffs = [np.array([float(a["success"]) - float(b["success"])
                       for a, b in zip(encoder, reference, strict=True)
                       if (a["task"], a["condition"]) == s]) for s in strata]  # fmt: skip
    means = np.stack([d[rng.integers(0, len(d), (1000, len(d)))].mean(1) for d in diffs], 1)
    return tuple(np.quantile(means @ w, [0.025, 0.975]))


def coverage(nested: bool, datasets: int = 500, column: str = "Overall") -> tuple[float, float]:
    """(new, old) share of 95% intervals that hold the true difference."""
    rng = np.random.default_rng(7 if nested else 8)
    truth, new_hits, old_hits = true_difference(column), 0, 0
    for _ in range(datasets):
        encoder, reference = simulate(rng, nested)
        diff = design_of(encoder).minus(design_of(reference))
        w = column_weights(diff.strata)
        found = intervals(diff, {column: w[column]}, 0.95, 1000, rng, differences=True)[column]
        new_hits += found.lo <= truth <= found.hi
        lo, hi = old_interval(encoder, reference, w[column], rng)
        old_hits += lo <= truth <= hi
    return new_hits / datasets, old_hits / datasets


@pytest.mark.parametrize("nested", [True, False], ids=["own-scenes", "shared-scenes"])
def test_two_level_intervals_cover_a_known_difference(nested):
    new, old = coverage(nested)
    print(
        f"\n95% coverage over 500 simulated evaluations ({'own' if nested else 'shared'} scenes "
        f"per policy seed): two-level bootstrap {new:.3f}, episode bootstrap {old:.3f}"
    )
    assert 0.92 <= new <= 0.98
    assert old < new - 0.03  # the episode-level method is overconfident on the same data


def rows(success, seeds=(0, 1), scenes=(10, 11, 12), nested=False):
    return [{"task": "t", "condition": "id", "seed": c + (100 * p if nested else 0),
             "policy_seed": p, "success": success(p, c)}
            for p in seeds for c in scenes]  # fmt: skip


def test_the_grid_knows_shared_and_own_scenes():
    shared, own = (
        design_of(rows(lambda p, c: c == 10)),
        design_of(rows(lambda p, c: 0, nested=True)),
    )
    assert shared.crossed and not own.crossed
    assert shared.grids[0].shape == (2, 3) and shared.scenes == [3] and own.scenes == [6]
    np.testing.assert_array_equal(shared.grids[0], [[1, 0, 0], [1, 0, 0]])


def test_a_scene_counted_twice_or_a_missing_seed_is_refused():
    twice = rows(lambda p, c: 1) + rows(lambda p, c: 1, seeds=(0,), scenes=(10,))
    with pytest.raises(InputError, match=r"rolled out scene 10 twice"):
        design_of(twice)
    uneven = rows(lambda p, c: 1) + [{"task": "t", "condition": "lighting", "seed": 1,
                                      "policy_seed": 0, "success": 1}]  # fmt: skip
    with pytest.raises(InputError, match=r"scenes per policy seed differ \(\{0: 1, 1: 0\}\)"):
        design_of(uneven)


def test_scenes_move_whole_and_seeds_are_resampled():
    # policy seed 1 always succeeds, seed 0 never: only resampling seeds moves the mean
    by_seed = design_of(rows(lambda p, c: p == 1))
    rng = np.random.default_rng(0)
    assert np.ptp(resampled_means(by_seed, 500, rng, seeds=False)) == 0
    assert np.ptp(resampled_means(by_seed, 500, rng, scenes=False)) > 0
    shares = variance_shares(by_seed, {"all": np.ones(1)}, 500, rng)
    assert shares["all"]["seed_share"] == pytest.approx(1.0)
    # scene 10 always succeeds, for every seed: resampled means are multiples of 1/3, never 1/6
    by_scene = design_of(rows(lambda p, c: c == 10))
    means = resampled_means(by_scene, 2000, rng)[:, 0]
    assert np.allclose((means * 3) % 1, 0)
    assert variance_shares(by_scene, {"all": np.ones(1)}, 500, rng)["all"][
        "seed_share"
    ] == pytest.approx(0, abs=1e-12)
