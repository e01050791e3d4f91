"""Bootstrap intervals over episodes and seeds, and paired comparisons against a reference encoder.

Every encoder is rolled out from the same rollout seeds and scene draws, so two encoders' episodes
pair up by key (task, condition, rollout seed, policy seed). A table column's success is the mean
over its conditions of the mean over tasks (Overall: the mean of the shifted columns), as in the
paper's tables; the bootstrap resamples episodes (each one rollout of one policy seed) within each
(task, condition) stratum and recomputes that weighted mean, so strata keep their sizes. Where
every episode of every stratum in a column agrees (say, no success in any), resampling has no
spread to find; such an interval is the Wilson score bound of each stratum's n episodes instead,
weighted as the column, and is marked `agreed`.
Shape legend: R resamples, S strata, n episodes of one stratum.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from scipy.stats import binomtest

from pipeline.errors import InputError
from pipeline.report.tables import COLUMNS, column_of, markdown_grid

Key = tuple[str, str, int, int]  # task, condition, rollout seed, policy seed
Stratum = tuple[str, str]  # task, condition
SHIFTED = ("Distractors", "Textures", "Lighting")
AGREED_MARK = "†"
AGREED_NOTE = (
    "†: every episode pair of the cell agreed, so resampling has no spread; the interval is the "
    "Wilson score bound of each task and condition's n pairs, weighted as the cell."
)


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval (or, where `agreed`, its Wilson bound)."""

    value: float
    lo: float
    hi: float
    agreed: bool = False  # every episode agreed: Wilson score bounds, not bootstrap percentiles


@dataclass(frozen=True)
class Comparison:
    """One encoder minus the reference in one column, on paired episodes."""

    difference: Interval
    p_improvement: float
    episodes: int
    unpaired: Interval  # the same difference with the two rows resampled independently

    @property
    def width_ratio(self) -> float:
        """Paired interval width over the unpaired one on the same episodes (below 1: narrower)."""
        wide = self.unpaired.hi - self.unpaired.lo
        paired = 0.0 if self.difference.agreed else self.difference.hi - self.difference.lo
        return paired / wide if wide > 0 else 1.0

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies wholly above or below 0."""
        return self.difference.lo > 0 or self.difference.hi < 0


def load_episodes(root: Path) -> dict[str, list[dict[str, Any]]]:
    """encoder -> its episode rows, from every `<root>/<encoder>/<seed>/episodes.parquet`."""
    found: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(root.glob("*/*/episodes.parquet")):
        for row in pq.read_table(path).to_pylist():
            found[str(row["encoder"])].append(row)
    return dict(found)


def episode_key(row: dict[str, Any]) -> Key:
    """The key two encoders' rollouts of the same scene share."""
    return (str(row["task"]), str(row["condition"]), int(row["seed"]), int(row["policy_seed"]))


def keyed(rows: list[dict[str, Any]], encoder: str) -> dict[Key, dict[str, Any]]:
    """key -> row; a key seen twice is refused."""
    out: dict[Key, dict[str, Any]] = {}
    for row in rows:
        key = episode_key(row)
        if key in out:
            raise InputError(f"{encoder}: episode {key} appears twice; evaluations overlap")
        out[key] = row
    return out


def column_weights(strata: list[Stratum]) -> dict[str, np.ndarray]:
    """column -> (S,) weights over strata: equal per condition of the column, equal per task of
    a condition; Overall is the mean of the shifted columns present."""
    tasks_of: dict[str, int] = defaultdict(int)
    for _, condition in strata:
        tasks_of[condition] += 1
    conditions_of: dict[str, set[str]] = defaultdict(set)
    for _, condition in strata:
        conditions_of[column_of(condition)].add(condition)
    weights: dict[str, np.ndarray] = {}
    for column, conditions in conditions_of.items():
        weights[column] = np.array(
            [1 / (len(conditions) * tasks_of[c]) if c in conditions else 0.0 for _, c in strata]
        )
    shifted = [weights[c] for c in SHIFTED if c in weights]
    if shifted:
        weights["Overall"] = np.mean(shifted, axis=0)
    return {c: weights[c] for c in COLUMNS if c in weights}


def task_weights(strata: list[Stratum], condition: str = "id") -> dict[str, np.ndarray]:
    """task -> (S,) one-hot weights on its stratum under `condition`."""
    return {
        task: np.array([float(s == (task, condition)) for s in strata])
        for task, c in sorted(strata)
        if c == condition
    }


def stratified_bootstrap(
    values: list[np.ndarray],
    weights: dict[str, np.ndarray],
    confidence: float,
    resamples: int,
    rng: np.random.Generator,
    differences: bool = False,
) -> dict[str, Interval]:
    """name -> weighted mean of the strata means with its percentile interval; `values` holds
    one (n,) array per stratum (n may differ), resampled with replacement within its stratum.
    Values are success outcomes (0 / 1), or with `differences` paired differences of them
    (-1 / 0 / 1); a name whose weighted strata each hold one value gets `agreement_bounds`."""
    point = np.array([v.mean() for v in values])  # (S,)
    found = weighted_intervals(point, resampled_means(values, resamples, rng), weights, confidence)
    for name, w in weights.items():
        used = [v for v, x in zip(values, w, strict=True) if x > 0]
        if used and all(np.all(v == v[0]) for v in used):
            lo, hi = agreement_bounds(values, w, confidence, differences)
            found[name] = Interval(found[name].value, lo, hi, agreed=True)
    return found


def agreement_bounds(
    values: list[np.ndarray], weights: np.ndarray, confidence: float, differences: bool = False
) -> tuple[float, float]:
    """(lo, hi) for strata that each hold n copies of one value c, weighted; u is the Wilson
    score upper bound on 0 other outcomes in n. A success rate gets c -/+ u in [0, 1]: the
    Wilson interval of 0 or n successes in n. A paired difference gets c -/+ (1 + |c|) u in
    [-1, 1]: a share of at most u other pairs moves it by at most that much."""
    floor = -1.0 if differences else 0.0
    lo = hi = 0.0
    for v, w in zip(values, weights, strict=True):
        if w == 0:
            continue
        c = float(v[0])
        u = binomtest(0, len(v)).proportion_ci(confidence, method="wilson").high
        span = (1 + abs(c)) * u if differences else u
        lo += w * max(floor, c - span)
        hi += w * min(1.0, c + span)
    return lo, hi


def resampled_means(
    values: list[np.ndarray], resamples: int, rng: np.random.Generator
) -> np.ndarray:
    """(R, S) stratum means, each stratum resampled with replacement within itself."""
    means = np.empty((resamples, len(values)))  # (R, S)
    for s, v in enumerate(values):
        means[:, s] = v[rng.integers(0, len(v), (resamples, len(v)))].mean(1)
    return means


def weighted_intervals(
    point: np.ndarray, means: np.ndarray, weights: dict[str, np.ndarray], confidence: float
) -> dict[str, Interval]:
    """name -> `point @ w` with the percentile interval of the (R, S) resampled `means @ w`."""
    alpha = (1 - confidence) / 2
    out = {}
    for name, w in weights.items():
        lo, hi = np.quantile(means @ w, [alpha, 1 - alpha])
        out[name] = Interval(float(point @ w), float(lo), float(hi))
    return out


def by_stratum(rows: Iterable[dict[str, Any]]) -> dict[Stratum, list[dict[str, Any]]]:
    """(task, condition) -> its rows, strata sorted."""
    groups: dict[Stratum, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[(str(row["task"]), str(row["condition"]))].append(row)
    return dict(sorted(groups.items()))


def success_intervals(
    rows: list[dict[str, Any]], confidence: float, resamples: int, seed: int = 0
) -> tuple[dict[str, Interval], dict[str, Interval]]:
    """One encoder's success per table column and per task in distribution, with intervals."""
    groups = by_stratum(rows)
    strata = list(groups)
    values = [np.array([float(r["success"]) for r in g]) for g in groups.values()]
    weights = column_weights(strata) | {f"task:{t}": w for t, w in task_weights(strata).items()}
    rng = np.random.default_rng(seed)
    found = stratified_bootstrap(values, weights, confidence, resamples, rng)
    columns = {c: v for c, v in found.items() if not c.startswith("task:")}
    tasks = {c.removeprefix("task:"): v for c, v in found.items() if c.startswith("task:")}
    return columns, tasks


def pair_up(
    encoder: str, rows: list[dict[str, Any]], reference: str, reference_rows: list[dict[str, Any]]
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(encoder row, reference row) for each of the encoder's episodes; refuses episodes the
    reference lacks (or whose scene draw differs), naming how many and one key."""
    mine, theirs = keyed(rows, encoder), keyed(reference_rows, reference)
    missing = [k for k in mine if k not in theirs]
    if missing:
        raise InputError(
            f"{len(missing)} of {encoder}'s {len(mine)} episodes have no {reference} episode of "
            f"the same (task, condition, rollout seed, policy seed), e.g. {missing[0]}; evaluate "
            f"{reference} with the same evaluate settings and policy seeds"
        )
    drawn = [k for k in mine if mine[k].get("condition_value") != theirs[k].get("condition_value")]
    if drawn:
        raise InputError(
            f"{len(drawn)} of {encoder}'s episodes were drawn in another scene than {reference}'s "
            f"of the same key, e.g. {drawn[0]}; evaluate both with the same evaluate settings"
        )
    return [(mine[k], theirs[k]) for k in sorted(mine)]


def paired_differences(
    pairs: list[tuple[dict[str, Any], dict[str, Any]]],
    confidence: float,
    resamples: int,
    seed: int = 0,
) -> dict[str, Comparison]:
    """column -> encoder minus reference success, its paired interval and P(improvement), and
    the unpaired interval of the same difference (each row resampled on its own) beside it."""
    groups: dict[Stratum, list[tuple[float, float]]] = defaultdict(list)
    for mine, ref in pairs:
        groups[(str(mine["task"]), str(mine["condition"]))].append(
            (float(mine["success"]), float(ref["success"]))
        )
    strata = sorted(groups)
    outcomes = [np.array(groups[s]) for s in strata]  # each (n, 2): encoder, reference
    diffs = [o[:, 0] - o[:, 1] for o in outcomes]
    wins = np.array([np.mean(d > 0) + 0.5 * np.mean(d == 0) for d in diffs])  # (S,)
    weights = column_weights(strata)
    rng = np.random.default_rng(seed)
    found = stratified_bootstrap(diffs, weights, confidence, resamples, rng, differences=True)
    apart = resampled_means([o[:, 0] for o in outcomes], resamples, rng) - resampled_means(
        [o[:, 1] for o in outcomes], resamples, rng
    )  # (R, S)
    point = np.array([d.mean() for d in diffs])  # (S,)
    unpaired = weighted_intervals(point, apart, weights, confidence)
    return {
        c: Comparison(
            found[c],
            float(wins @ w),
            int(sum(len(d) for d, x in zip(diffs, w, strict=True) if x)),
            unpaired[c],
        )
        for c, w in weights.items()
    }


def compare_to_reference(
    episodes: dict[str, list[dict[str, Any]]], reference: str, confidence: float, resamples: int
) -> dict[str, dict[str, Comparison]] | None:
    """encoder -> column -> comparison with `reference`; None when the reference has no episodes."""
    if reference not in episodes:
        return None
    return {
        encoder: paired_differences(
            pair_up(encoder, rows, reference, episodes[reference]), confidence, resamples
        )
        for encoder, rows in episodes.items()
        if encoder != reference
    }


def policy_comparisons(
    episodes: dict[str, list[dict[str, Any]]], confidence: float, resamples: int
) -> dict[str, dict[str, dict[str, Comparison]]]:
    """policy -> encoder -> column -> row `<encoder>+<policy>` minus row `<encoder>` (BAKU) on
    paired episodes, for every encoder evaluated with both networks."""
    found: dict[str, dict[str, dict[str, Comparison]]] = defaultdict(dict)
    for row, rows in sorted(episodes.items()):
        encoder, _, policy = row.rpartition("+")
        if encoder and encoder in episodes:
            pairs = pair_up(row, rows, encoder, episodes[encoder])
            found[policy][encoder] = paired_differences(pairs, confidence, resamples)
    return dict(found)


def median_width_ratio(table: dict[str, dict[str, Comparison]]) -> float | None:
    """The median over the cells of paired over unpaired interval width; cells whose unpaired
    interval has no width (every resample alike) are left out; None when no cell is left."""
    ratios = [v.width_ratio for row in table.values() for v in row.values()
              if v.unpaired.hi > v.unpaired.lo]  # fmt: skip
    return float(np.median(ratios)) if ratios else None


def difference_markdown(table: dict[str, dict[str, Comparison]], columns: list[str]) -> str:
    """A Markdown table of `difference [lo, hi]; P=p` cells, bold where the interval excludes 0."""

    def cell(row: dict[str, Comparison], c: str) -> str:
        if c not in row:
            return ""
        d = row[c].difference
        mark = AGREED_MARK if d.agreed else ""
        text = f"{d.value:+.2f} [{d.lo:+.2f}, {d.hi:+.2f}]{mark}; P={row[c].p_improvement:.2f}"
        return f"**{text}**" if row[c].excludes_zero else text

    return markdown_grid({e: [cell(r, c) for c in columns] for e, r in table.items()}, columns)


def any_agreed(table: dict[str, dict[str, Comparison]]) -> bool:
    """Whether some cell's difference is an `agreed` bound rather than a bootstrap interval."""
    return any(v.difference.agreed for row in table.values() for v in row.values())


def agreed_note(table: dict[str, dict[str, Comparison]]) -> str:
    """The footnote for cells marked `AGREED_MARK` (" " + the note), or "" when there are none."""
    return f" {AGREED_NOTE}" if any_agreed(table) else ""


def comparison_metrics(table: dict[str, dict[str, Comparison]]) -> dict[str, Any]:
    """The comparisons as plain numbers for the metrics JSON."""
    return {
        encoder: {
            c: {
                "difference": round(v.difference.value, 4),
                "lo": round(v.difference.lo, 4),
                "hi": round(v.difference.hi, 4),
                "p_improvement": round(v.p_improvement, 4),
                "episodes": v.episodes,
                "unpaired_lo": round(v.unpaired.lo, 4),
                "unpaired_hi": round(v.unpaired.hi, 4),
                "width_ratio": round(v.width_ratio, 4),
                "agreed": v.difference.agreed,
            }  # fmt: skip
            for c, v in row.items()
        }
        for encoder, row in table.items()
    }
