"""The README's results block, written from the report's own tables: the main suite's
generalization table (mean ± std over seeds) and its differences against the reference with
their two-level intervals, under one line saying where and when they were measured.
`splice` puts it between the README's markers, so the README's numbers are never typed by hand.
"""

from __future__ import annotations

from pipeline.config import ReportConfig
from pipeline.errors import InputError
from pipeline.report.paired import Comparison, agreed_note, difference_markdown, units_note
from pipeline.report.tables import markdown as mean_std_markdown

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def summary_markdown(
    name: str,
    general: dict[str, dict[str, tuple[float, float]]],
    paired: dict[str, dict[str, Comparison]] | None,
    columns: list[str],
    settings: ReportConfig,
    header: str,
) -> str:
    """The results block of one suite, from the tables its report section computed."""
    lines = [f"{name}, {header}. Mean ± std over policy seeds:", "",
             mean_std_markdown(general, columns)]  # fmt: skip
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
