"""The README's results block, written from the report's own tables: the main suite's
generalization table (mean ± std over seeds) and its differences against the reference with
their two-level intervals, under one line saying where and when they were measured.
`splice` puts it between the README's markers, so the README's numbers are never typed by hand.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.config import ReportConfig
from pipeline.errors import InputError
from pipeline.report.paired import (
    agreed_note,
    compare_to_reference,
    difference_markdown,
    load_episodes,
    units_note,
)
from pipeline.report.tables import COLUMNS, SUITE_TITLES, generalization_table, load_summaries
from pipeline.report.tables import markdown as mean_std_markdown

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def summary_markdown(suite: str, root: Path, settings: ReportConfig, header: str) -> str:
    """The results block of one suite's evaluations under `root`."""
    general = generalization_table(load_summaries(root))
    columns = [c for c in COLUMNS if any(c in row for row in general.values())]
    name = SUITE_TITLES.get(suite, suite)
    lines = [f"{name}, {header}. Mean ± std over policy seeds:", "",
             mean_std_markdown(general, columns)]  # fmt: skip
    paired = compare_to_reference(load_episodes(root), settings.reference, settings.confidence,
                                  settings.resamples)  # fmt: skip
    if paired:
        lines += ["", f"Minus {settings.reference} on paired episodes, {settings.confidence:.0%} "
                  f"intervals (bold: excludes 0). {units_note(paired)}{agreed_note(paired)}", "",
                  difference_markdown(paired, columns)]  # fmt: skip
    return "\n".join(lines) + "\n"


def splice(readme: str, block: str) -> str:
    """`readme` with the text between its results markers replaced by `block`."""
    marked = readme.count(BEGIN) == 1 and readme.count(END) == 1
    if not marked or readme.index(BEGIN) > readme.index(END):
        raise InputError(f"the README must hold one {BEGIN} line before one {END} line")
    head, rest = readme.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{block}{END}{tail}"
