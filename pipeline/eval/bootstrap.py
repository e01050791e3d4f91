"""Intervals whose units are the design's: a two-level bootstrap over policy seeds and scenes.

An evaluation has two sources of chance: the training run (the policy seed) and the scene a rollout
starts in (its task layout, condition draw and start state, all fixed by the rollout seed). The
episodes of one stratum (task, condition) form a grid of policy seeds x scene slots. A resample
draws policy seeds with replacement, once for every stratum (a seed is one training run over all
tasks), then scenes with replacement, keeping all episodes of a scene together: `crossed` grids
share their scenes across policy seeds (column c is one scene for every row), `nested` grids give
every policy seed its own scenes (scenes are drawn per drawn seed). A scene rolled out under
several conditions of its task (the same rollout seeds) is one unit for all of them: the strata
of a task that hold the same cells share one draw. A paired difference is one grid of
encoder-minus-reference outcomes on the same cells, so both encoders get the same seeds and
scenes. Where every outcome of every stratum of a column agrees, resampling has no spread; that
interval is a Wilson bound on each stratum's scenes per policy seed (`agreed`).
Shape legend: R resamples, S strata, P policy seeds, C scene slots per seed.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import binomtest

from pipeline.errors import InputError
from pipeline.eval.columns import Stratum

Cell = tuple[int, int]  # policy seed, rollout seed


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval (or, where `agreed`, its Wilson bound)."""

    value: float
    lo: float
    hi: float
    agreed: bool = False  # every outcome agreed: Wilson score bounds, not bootstrap percentiles


@dataclass(frozen=True)
class Design:
    """Outcomes on the evaluation's grid: per stratum a (P, C) array, rows in `seeds` order."""

    strata: list[Stratum]
    seeds: list[int]
    grids: list[np.ndarray]
    crossed: bool  # scenes shared by every policy seed (else each seed has its own)
    cells: list[list[list[Cell]]]  # per stratum and row: (policy seed, rollout seed) per column

    @property
    def groups(self) -> list[int]:
        """Per stratum, its scene group: strata of one task holding the same cells (the same
        scenes under several conditions) share one group and so one scene draw."""
        found: dict[tuple, int] = {}
        keys = [(s[0], str(c)) for s, c in zip(self.strata, self.cells, strict=True)]
        return [found.setdefault(key, len(found)) for key in keys]

    @property
    def scenes(self) -> list[int]:
        """Scenes per policy seed in each stratum (C): the n of the Wilson bound, which does not
        count one training run's episodes as independent of each other."""
        return [g.shape[1] for g in self.grids]

    def distinct_scenes(self, weights: np.ndarray) -> int:
        """Distinct scenes behind the strata `weights` uses (a scene under several conditions
        counts once): C per scene group when crossed, P x C when nested."""
        used = {g: grid for g, grid, w in zip(self.groups, self.grids, weights, strict=True) if w}
        return sum(grid.shape[1] if self.crossed else grid.size for grid in used.values())

    def minus(self, other: Design) -> Design:
        """The paired difference grid; both designs must hold the same cells."""
        if self.cells != other.cells:
            raise InputError("paired designs differ in their (policy seed, rollout seed) cells")
        grids = [a - b for a, b in zip(self.grids, other.grids, strict=True)]
        return Design(self.strata, self.seeds, grids, self.crossed, self.cells)


def design_of(rows: Iterable[dict[str, Any]]) -> Design:
    """The grid of episode rows (`task`, `condition`, `seed` the rollout seed, `policy_seed`,
    `success`; `policy_seed` defaults to 0). Every stratum must hold every policy seed with the
    same number of scenes; a scene rolled out twice for one policy seed is refused."""
    found: dict[Stratum, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        stratum = (str(row["task"]), str(row["condition"]))
        policy_seed, scene = int(row.get("policy_seed", 0)), int(row["seed"])
        if scene in found[stratum][policy_seed]:
            raise InputError(f"stratum {stratum}: policy seed {policy_seed} rolled out scene "
                             f"{scene} twice; a scene counts once per policy seed")  # fmt: skip
        found[stratum][policy_seed][scene] = float(row["success"])
    if not found:
        raise InputError("no episodes to estimate from")
    strata = sorted(found)
    seeds = sorted({p for s in strata for p in found[s]})
    crossed = len(seeds) == 1 or all(
        set(found[s].get(p, {})) == set(found[s].get(seeds[0], {})) for s in strata for p in seeds
    )
    grids, cells = [], []
    for s in strata:
        by_seed = found[s]
        if sorted(by_seed) != seeds or len({len(v) for v in by_seed.values()}) != 1:
            counts = {p: len(by_seed.get(p, {})) for p in seeds}
            raise InputError(f"stratum {s}: scenes per policy seed differ ({counts}); every "
                             "policy seed needs the same number of rollouts")  # fmt: skip
        rows_cells = [[(p, c) for c in sorted(by_seed[p])] for p in seeds]
        cells.append(rows_cells)
        grids.append(np.array([[by_seed[p][c] for p, c in row] for row in rows_cells]))
    return Design(strata, seeds, grids, crossed, cells)


def point_means(design: Design) -> np.ndarray:
    """(S,) the mean outcome of each stratum."""
    return np.array([g.mean() for g in design.grids])


def resampled_means(
    design: Design,
    resamples: int,
    rng: np.random.Generator,
    seeds: bool = True,
    scenes: bool = True,
) -> np.ndarray:
    """(R, S) stratum means of resampled designs; `seeds` / `scenes` False keeps that level
    fixed."""
    n_seeds = len(design.seeds)
    picked = (
        rng.integers(0, n_seeds, (resamples, n_seeds))
        if seeds
        else np.broadcast_to(np.arange(n_seeds), (resamples, n_seeds))
    )  # (R, P)
    means = np.empty((resamples, len(design.grids)))  # (R, S)
    draws: dict[int, np.ndarray] = {}  # scene group -> its (R, 1 or P, C) scene draw
    for s, (grid, group) in enumerate(zip(design.grids, design.groups, strict=True)):
        rows = grid[picked]  # (R, P, C)
        if not scenes:
            means[:, s] = rows.mean((1, 2))
            continue
        n_scenes = grid.shape[1]
        shape = (resamples, 1, n_scenes) if design.crossed else (resamples, n_seeds, n_scenes)
        columns = draws.setdefault(group, rng.integers(0, n_scenes, shape))
        means[:, s] = np.take_along_axis(rows, np.broadcast_to(columns, rows.shape), 2).mean((1, 2))
    return means


def percentile_intervals(
    point: np.ndarray, means: np.ndarray, weights: dict[str, np.ndarray], confidence: float
) -> dict[str, Interval]:
    """name -> `point @ w` with the percentile interval of the (R, S) resampled `means @ w`."""
    alpha = (1 - confidence) / 2
    out = {}
    for name, w in weights.items():
        lo, hi = np.quantile(means @ w, [alpha, 1 - alpha])
        out[name] = Interval(float(point @ w), float(lo), float(hi))
    return out


def agreement_bounds(
    values: list[float],
    scenes: list[int],
    weights: np.ndarray,
    confidence: float,
    differences: bool = False,
) -> tuple[float, float]:
    """(lo, hi) for strata whose outcomes all equal one value c, weighted; u is the Wilson score
    upper bound on 0 other outcomes in the stratum's n scenes. A success rate gets c -/+ u in
    [0, 1]; a paired difference gets c -/+ (1 + |c|) u in [-1, 1]."""
    floor = -1.0 if differences else 0.0
    lo = hi = 0.0
    for c, n, w in zip(values, scenes, weights, strict=True):
        if w == 0:
            continue
        u = binomtest(0, n).proportion_ci(confidence, method="wilson").high
        span = (1 + abs(c)) * u if differences else u
        lo += w * max(floor, c - span)
        hi += w * min(1.0, c + span)
    return lo, hi


def intervals(
    design: Design,
    weights: dict[str, np.ndarray],
    confidence: float,
    resamples: int,
    rng: np.random.Generator,
    differences: bool = False,
) -> dict[str, Interval]:
    """name -> the weighted mean of the strata means with its two-level bootstrap interval;
    a name whose weighted strata each hold one value throughout gets `agreement_bounds`.
    Outcomes are successes (0 / 1), or with `differences` paired differences (-1 / 0 / 1)."""
    point = point_means(design)
    found = percentile_intervals(point, resampled_means(design, resamples, rng), weights,
                                 confidence)  # fmt: skip
    for name, w in weights.items():
        used = [g for g, x in zip(design.grids, w, strict=True) if x > 0]
        if used and all(np.all(g == g.flat[0]) for g in used):
            lo, hi = agreement_bounds([float(g.flat[0]) for g in design.grids], design.scenes,
                                      w, confidence, differences)  # fmt: skip
            found[name] = Interval(found[name].value, lo, hi, agreed=True)
    return found


def seed_variance_share(
    design: Design, weights: dict[str, np.ndarray], resamples: int, rng: np.random.Generator
) -> dict[str, float]:
    """name -> the share of the estimate's variance that the training runs carry, by moments:
    each policy seed's own estimate T_p (its rows alone) varies across seeds by its training
    run and by its scenes; the scenes' part, v_p, is a scene-only bootstrap of T_p, so the runs'
    part is var(T_p) - mean(v_p), at least 0, and the share is that over var(T_p) in total. It
    reads each seed's scenes as its own (the evaluate stage's design); with scenes shared across
    seeds it is a lower bound. NaN with one policy seed."""
    n_seeds = len(design.seeds)
    if n_seeds < 2:
        return {name: float("nan") for name in weights}
    per_seed = np.stack([[g[p].mean() for g in design.grids] for p in range(n_seeds)])  # (P, S)
    within = []
    for p in range(n_seeds):
        one = Design(design.strata, [design.seeds[p]], [g[p : p + 1] for g in design.grids],
                     True, [c[p : p + 1] for c in design.cells])  # fmt: skip
        within.append(resampled_means(one, resamples, rng, seeds=False))  # (R, S)
    out = {}
    for name, w in weights.items():
        between = float(np.var(per_seed @ w, ddof=1))
        scenes = float(np.mean([np.var(m @ w) for m in within]))
        runs = max(0.0, between - scenes)
        out[name] = runs / (runs + scenes) if runs + scenes > 0 else float("nan")
    return out
