"""The two-level bootstrap: its grid, its units, and its coverage on simulated evaluations with a
policy-seed and a scene random effect (the old episode-level method's coverage printed beside)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from pipeline.errors import InputError
from pipeline.eval.bootstrap import design_of, intervals, resampled_means, seed_variance_share
from pipeline.eval.columns import column_weights

TASKS = ("a", "b", "c")
CONDITIONS = ("id", "distractors-easy", "distractors-hard", "textures", "lighting")
SEEDS, SCENES = 3, 3  # the default profile: 3 policy seeds, 3 rollouts per task and condition
# logit-scale standard deviations: a training run's offset, a scene's difficulty (shared by both
# encoders of a pair), a scene's encoder-specific part
SD_SEED, SD_SCENE, SD_SCENE_ENCODER = 0.25, 1.5, 0.7
DELTA, BASE = 0.6, np.linspace(-1.5, 1.0, len(TASKS) * len(CONDITIONS))


def simulate(
    rng: np.random.Generator, nested: bool, sd_seed: float = SD_SEED
) -> tuple[list[dict], list[dict]]:
    """Episode rows of an encoder and the reference, in the evaluate stage's design: a task's
    scenes are the same under every condition; `nested`: each policy seed its own scenes (the
    stage's), else the same scenes for every seed (evaluations before it)."""
    encoder, reference = [], []
    offsets = rng.normal(0, sd_seed, (2, SEEDS))  # (encoder / reference, P)
    slots = SEEDS * SCENES if nested else SCENES
    for t, task in enumerate(TASKS):
        shared = rng.normal(0, SD_SCENE, slots)  # a scene's difficulty, under every condition
        own = rng.normal(0, SD_SCENE_ENCODER, (2, slots))
        for c, condition in enumerate(CONDITIONS):
            s = t * len(CONDITIONS) + c
            for p in range(SEEDS):
                for j in range(SCENES):
                    k = p * SCENES + j if nested else j
                    for e, out in enumerate((encoder, reference)):
                        logit = BASE[s] + DELTA * (e == 0) + offsets[e, p] + shared[k] + own[e, k]
                        success = rng.random() < expit(logit)
                        out.append({"task": task, "condition": condition, "seed": 1000 + k,
                                    "policy_seed": p, "success": success})  # fmt: skip
    return encoder, reference


def true_difference(column: str, sd_seed: float = SD_SEED) -> float:
    """The column's expected encoder-minus-reference success, by Monte Carlo over every level."""
    rng = np.random.default_rng(99)
    n = 400_000
    sd = np.hypot(np.hypot(sd_seed, SD_SCENE), SD_SCENE_ENCODER)  # the levels add on the logit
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


def coverage(
    nested: bool, datasets: int = 500, column: str = "Overall", sd_seed: float = SD_SEED
) -> tuple[float, float]:
    """(new, old) share of 95% intervals that hold the true difference."""
    rng = np.random.default_rng(7 if nested else 8)
    truth, new_hits, old_hits = true_difference(column, sd_seed), 0, 0
    for _ in range(datasets):
        encoder, reference = simulate(rng, nested, sd_seed)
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


def test_three_seeds_cannot_see_a_large_training_run_effect():
    """What the intervals do not cover (docs/pipeline.md): seed effects of sd 0.8 on the logit."""
    new, old = coverage(True, datasets=300, sd_seed=0.8)
    print(f"\n95% coverage with a large seed effect (300 simulated evaluations): two-level "
          f"{new:.3f}, episode bootstrap {old:.3f}")  # fmt: skip
    assert old < new < 0.92


@pytest.mark.parametrize("sd_seed,low,high", [(0.0, 0.0, 0.15), (1.5, 0.5, 1.0)])
def test_the_training_runs_share_of_the_variance_follows_the_seed_effect(sd_seed, low, high):
    rng = np.random.default_rng(3)
    shares = []
    for _ in range(40):
        encoder, reference = simulate(rng, True, sd_seed)
        diff = design_of(encoder).minus(design_of(reference))
        w = {"Overall": column_weights(diff.strata)["Overall"]}
        shares.append(seed_variance_share(diff, w, 300, rng)["Overall"])
    assert low <= float(np.median(shares)) <= high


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
    assert shared.grids[0].shape == (2, 3) and shared.scenes == own.scenes == [3]
    assert shared.distinct_scenes(np.ones(1)) == 3 and own.distinct_scenes(np.ones(1)) == 6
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
    assert seed_variance_share(by_seed, {"all": np.ones(1)}, 500, rng)["all"] == 1.0
    # scene 10 always succeeds, for every seed: resampled means are multiples of 1/3, never 1/6
    by_scene = design_of(rows(lambda p, c: c == 10))
    means = resampled_means(by_scene, 2000, rng)[:, 0]
    assert np.allclose((means * 3) % 1, 0)


def test_a_scene_under_several_conditions_is_one_unit():
    """The same scenes under id and lighting: one draw for both, so a column averaging them
    moves as the scenes do (a scene that succeeds under both conditions stays one unit)."""
    both = rows(lambda p, c: c == 10) + [
        {**r, "condition": "lighting"} for r in rows(lambda p, c: c == 10)
    ]
    design = design_of(both)
    assert design.groups == [0, 0]
    means = resampled_means(design, 2000, np.random.default_rng(1))
    np.testing.assert_array_equal(means[:, 0], means[:, 1])
    assert design.distinct_scenes(np.ones(2)) == 3
