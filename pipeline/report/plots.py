"""Bar charts with error bars (mean +/- std over seeds) per encoder and table column."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def bar_chart(
    table: dict[str, dict[str, tuple[float, float]]], columns: list[str], out: Path, title: str
) -> Path:
    """Grouped bars: one group per column, one bar per encoder."""
    encoders = list(table)
    width = 0.8 / max(1, len(encoders))
    fig, ax = plt.subplots(figsize=(3.4 + 1.4 * len(columns), 3.6))
    x = np.arange(len(columns))
    for i, encoder in enumerate(encoders):
        means = [table[encoder].get(c, (np.nan, 0))[0] for c in columns]
        stds = [table[encoder].get(c, (np.nan, 0))[1] for c in columns]
        ax.bar(
            x + (i - (len(encoders) - 1) / 2) * width,
            means,
            width,
            yerr=stds,
            capsize=3,
            label=encoder,
        )
    ax.set_xticks(x, columns)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
