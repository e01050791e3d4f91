"""Paired comparisons against a reference encoder, and each encoder's success with intervals.

Two encoders' rollouts pair up by key (task, condition, rollout seed, policy seed): the same
policy seed index rolls out in the same scenes for every encoder. A table column's success is
the mean over its conditions of the mean over tasks (Overall: the mean of the shifted columns),
as in the paper's tables. Intervals come from `pipeline.eval.bootstrap`: policy seeds and scenes
are resampled whole, the same ones for both encoders of a pair.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from pipeline.errors import InputError
from pipeline.eval.bootstrap import (
    Interval,
    design_of,
    intervals,
    percentile_intervals,
    point_means,
    resampled_means,
    seed_variance_share,
)
from pipeline.eval.columns import column_weights, task_weights
from pipeline.report.tables import markdown_grid

Key = tuple[str, str, int, int]  # task, condition, rollout seed, policy seed
AGREED_MARK = "†"
AGREED_NOTE = (
    "†: every episode pair of the cell agreed, so resampling has no spread; the interval is the "
    "Wilson score bound of each task and condition's scenes, weighted as the cell."
)


@dataclass(frozen=True)
class Comparison:
    """One encoder minus the reference in one column, on paired episodes."""

    difference: Interval
    p_improvement: float
    episodes: int
    unpaired: Interval  # the same difference with the two rows resampled independently
    scenes: int = 0  # distinct scenes behind the cell
    seeds: int = 0  # policy seeds behind the cell
    seed_share: float = float("nan")  # share of the bootstrap variance the policy seeds carry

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


def success_intervals(
    rows: list[dict[str, Any]], confidence: float, resamples: int, seed: int = 0
) -> tuple[dict[str, Interval], dict[str, Interval]]:
    """One encoder's success per table column and per task in distribution, with intervals."""
    design = design_of(rows)
    weights = column_weights(design.strata) | {
        f"task:{t}": w for t, w in task_weights(design.strata).items()
    }
    found = intervals(design, weights, confidence, resamples, np.random.default_rng(seed))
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
    """column -> encoder minus reference success, its paired interval and P(improvement), the
    unpaired interval of the same difference (each encoder resampled on its own) beside it, and
    the share of the paired interval's variance that the policy seeds carry."""
    mine, ref = design_of([m for m, _ in pairs]), design_of([r for _, r in pairs])
    diff = mine.minus(ref)
    weights = column_weights(diff.strata)
    rng = np.random.default_rng(seed)
    found = intervals(diff, weights, confidence, resamples, rng, differences=True)
    apart = resampled_means(mine, resamples, rng) - resampled_means(ref, resamples, rng)  # (R, S)
    unpaired = percentile_intervals(point_means(diff), apart, weights, confidence)
    shares = seed_variance_share(diff, weights, resamples, rng)
    wins = np.array([np.mean(g > 0) + 0.5 * np.mean(g == 0) for g in diff.grids])  # (S,)
    return {
        c: Comparison(
            found[c],
            float(wins @ w),
            int(sum(g.size for g, x in zip(diff.grids, w, strict=True) if x)),
            unpaired[c],
            diff.distinct_scenes(w),
            len(diff.seeds),
            shares[c],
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


def units_note(table: dict[str, dict[str, Comparison]]) -> str:
    """What the intervals resample, how many units stand behind a cell, and which level carries
    most of the Overall column's variance."""
    cells = [row.get("Overall") or next(iter(row.values())) for row in table.values() if row]
    if not cells:
        return ""
    shares = [c.seed_share for c in cells if np.isfinite(c.seed_share)]
    seeds, scenes = max(c.seeds for c in cells), max(c.scenes for c in cells)
    text = (
        f"Intervals resample the {seeds} policy seeds (training runs) and, within each task and "
        f"condition, the scenes (all episodes of a scene together; {scenes} distinct scenes "
        "behind an Overall cell, a scene under several conditions counted once), the same ones "
        "for both encoders."
    )
    if shares:
        share = float(np.median(shares))
        level = "training runs (policy seeds)" if share > 0.5 else "scenes"
        text += (
            f" The {level} carry most of the variance: the runs' share, by moments, is "
            f"{share:.0%} in the median Overall cell."
        )
    return text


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
                "scenes": v.scenes,
                "policy_seeds": v.seeds,
                "seed_share": round(v.seed_share, 4),
            }  # fmt: skip
            for c, v in row.items()
        }
        for encoder, row in table.items()
    }
