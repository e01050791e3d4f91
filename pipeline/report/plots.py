"""Bar charts per encoder and table column, with bootstrap interval whiskers, and the paired
differences against a reference encoder."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.report.paired import Comparison, Interval, any_agreed  # noqa: E402


def _save(fig: plt.Figure, out: Path) -> Path:
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _whiskers(mean: float, interval: Interval | None) -> tuple[float, float]:
    """(below, above) whisker lengths; 0 where there is no interval."""
    if interval is None or np.isnan(mean):
        return 0.0, 0.0
    return max(0.0, mean - interval.lo), max(0.0, interval.hi - mean)


def _draw_whiskers(
    ax: plt.Axes,
    at: np.ndarray,
    values: list[float],
    err: np.ndarray,
    agreed: list[bool],
    horizontal: bool = False,
) -> None:
    """Interval whiskers at `at`: solid for bootstrap intervals, dotted where every episode
    agreed (a Wilson bound; see `pipeline.report.paired`)."""
    for dotted in (False, True):
        pick = np.array([a == dotted for a in agreed])
        if not pick.any():
            continue
        xy = (
            (np.asarray(values)[pick], at[pick])
            if horizontal
            else (at[pick], np.asarray(values)[pick])
        )
        bars = {"xerr" if horizontal else "yerr": err[:, pick]}
        found = ax.errorbar(*xy, **bars, fmt="none", ecolor="black", capsize=3, elinewidth=1)
        if dotted:
            found[2][0].set_linestyle(":")


def _agreed(interval: Interval | None) -> bool:
    return bool(interval is not None and interval.agreed)


def _color(row: Comparison | None) -> str:
    """Green above 0, red below, gray where the interval holds 0."""
    if row is not None and row.difference.lo > 0:
        return "tab:green"
    if row is not None and row.difference.hi < 0:
        return "tab:red"
    return "tab:gray"


def bar_chart(
    table: dict[str, dict[str, tuple[float, float]]],
    columns: list[str],
    out: Path,
    title: str,
    intervals: dict[str, dict[str, Interval]] | None = None,
    confidence: float = 0.95,
) -> Path:
    """Grouped bars: one group per column, one bar per encoder (the table's mean); whiskers are
    `intervals` (bootstrap over policy seeds and scenes), absent for encoders without episodes."""
    intervals = intervals or {}
    encoders = list(table)
    width = 0.8 / max(1, len(encoders))
    fig, ax = plt.subplots(figsize=(3.4 + 1.4 * len(columns), 3.6))
    x = np.arange(len(columns))
    for i, encoder in enumerate(encoders):
        means = [table[encoder].get(c, (np.nan, 0))[0] for c in columns]
        own = intervals.get(encoder, {})
        err = np.array(
            [_whiskers(m, own.get(c)) for m, c in zip(means, columns, strict=True)]
        ).T  # (2, columns)
        at = x + (i - (len(encoders) - 1) / 2) * width
        ax.bar(at, means, width, label=encoder)
        _draw_whiskers(ax, at, means, err, [_agreed(own.get(c)) for c in columns])
    ax.set_xticks(x, columns)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"success rate ({confidence:.0%} bootstrap CI)")
    marked = any(v.agreed for row in intervals.values() for v in row.values())
    dotted = "\ndotted: every episode agreed, so the Wilson bound" if marked else ""
    ax.set_title(f"{title}\nwhiskers: {confidence:.0%} bootstrap interval over policy seeds "
                 f"and scenes{dotted}", fontsize=9)  # fmt: skip
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _save(fig, out)


def difference_chart(
    table: dict[str, dict[str, Comparison]],
    columns: list[str],
    out: Path,
    reference: str,
    confidence: float = 0.95,
    subject: str = "Success",
) -> Path:
    """One panel per column: a horizontal bar per encoder (its success minus the reference's on
    paired episodes) with the paired interval as whiskers; `subject` names what is compared."""
    encoders = list(table)
    fig, axes = plt.subplots(
        1, len(columns), figsize=(1.6 + 2.4 * len(columns), 1.8 + 0.35 * len(encoders)),
        sharey=True, squeeze=False,
    )  # fmt: skip
    y = np.arange(len(encoders))
    for ax, column in zip(axes[0], columns, strict=True):
        rows = [table[e].get(column) for e in encoders]
        values = [r.difference.value if r else np.nan for r in rows]
        err = np.array(
            [_whiskers(v, r.difference if r else None) for v, r in zip(values, rows, strict=True)]
        ).T
        colors = [_color(r) for r in rows]
        ax.barh(y, values, color=colors)
        _draw_whiskers(ax, y, values, err, [_agreed(r.difference if r else None) for r in rows],
                       horizontal=True)  # fmt: skip
        ax.axvline(0, color="black", lw=0.8)
        ax.set_title(column, fontsize=9)
        ax.set_xlabel("Δ success", fontsize=8)
    axes[0][0].set_yticks(y, encoders, fontsize=8)
    axes[0][0].invert_yaxis()
    dotted = "; dotted: every pair agreed, so the Wilson bound" if any_agreed(table) else ""
    title = (
        f"{subject} minus {reference}'s on paired episodes ({confidence:.0%} paired bootstrap CI"
        f"{dotted})"
    )
    # wrapped to the figure's width (about 13 characters an inch at 9 pt): one column is narrow
    fig.suptitle(textwrap.fill(title, width=int(13 * fig.get_figwidth())), fontsize=9)
    return _save(fig, out)
