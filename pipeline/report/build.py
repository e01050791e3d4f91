"""The report: Markdown and a self-contained HTML page (images inlined, renders offline).

Sections: in-distribution success per environment (one column per suite), the slot models'
held-out segmentation beside their policies' success, then for each suite:
generalization (Distractors / Textures / Lighting / Overall / ID), the difference of each encoder
against a reference on paired episodes, success per task in distribution; then bar charts
(whiskers: bootstrap intervals over policy seeds and scenes), the condition galleries, the slot mask
galleries, rollout videos.
"""

from __future__ import annotations

import base64
import html
import json
import os
import platform
import shutil
from datetime import date
from pathlib import Path
from typing import Any

from pipeline.config import ReportConfig
from pipeline.errors import MissingInputError
from pipeline.report.paired import (
    Interval,
    agreed_note,
    compare_to_reference,
    comparison_metrics,
    difference_markdown,
    load_episodes,
    median_width_ratio,
    policy_comparisons,
    success_intervals,
    units_note,
)
from pipeline.report.plots import bar_chart, difference_chart
from pipeline.report.slot_models import slot_model_table
from pipeline.report.summary import summary_markdown
from pipeline.report.tables import (
    COLUMNS,
    SUITE_TITLES,
    environment_table,
    generalization_table,
    load_summaries,
    markdown,
    per_task_table,
)


def _machine() -> str:
    model = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                 if line.startswith("model name")]  # fmt: skip
        model = f"{names[0]}, " if names else ""
    return f"{model}{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()}"


def _inline_png(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img src="data:image/png;base64,{data}" style="max-width:100%">'


def _md_to_html_table(md: str) -> str:
    rows = [
        r.strip().strip("|").split("|")
        for r in md.splitlines()
        if r.strip() and not r.startswith("|---")
    ]
    head, body = rows[0], rows[1:]

    def cell(text: str, tag: str) -> str:
        text = html.escape(text.strip())
        if text.startswith("**") and text.endswith("**"):
            text = f"<b>{text[2:-2]}</b>"
        return f"<{tag}>{text}</{tag}>"

    out = ["<table>", "<tr>" + "".join(cell(h, "th") for h in head) + "</tr>"]
    out += ["<tr>" + "".join(cell(c, "td") for c in row) + "</tr>" for row in body]
    return "\n".join(out + ["</table>"])


def _intervals(
    episodes: dict[str, list[dict[str, Any]]], settings: ReportConfig
) -> tuple[dict[str, dict[str, Interval]], dict[str, dict[str, Interval]]]:
    """encoder -> column -> interval, and encoder -> task -> interval in distribution."""
    columns, tasks = {}, {}
    for encoder, rows in episodes.items():
        columns[encoder], tasks[encoder] = success_intervals(
            rows, settings.confidence, settings.resamples
        )
    return columns, tasks


def _policy_section(
    suite: str,
    episodes: dict[str, list[dict]],
    columns: list[str],
    out: Path,
    settings: ReportConfig,
) -> tuple[list[str], list[str], list[Path], dict[str, Any]]:
    """Each other network against BAKU on the same representation: rows `<encoder>+<policy>`
    minus `<encoder>` on paired episodes (nothing when no encoder has both)."""
    md: list[str] = []
    body: list[str] = []
    charts: list[Path] = []
    metrics: dict[str, Any] = {}
    name, level = SUITE_TITLES.get(suite, suite), settings.confidence
    for policy, table in policy_comparisons(episodes, level, settings.resamples).items():
        title = (f"{name}: {policy.upper()} minus BAKU on the same representation, on paired "
                 f"episodes ({level:.0%} paired bootstrap interval)")  # fmt: skip
        note = (f"Success of the {policy.upper()} policy minus the BAKU policy trained on the same "
                f"frozen features [interval]; P = P({policy.upper()} > BAKU) + 0.5 P(tie); bold: "
                "the interval excludes 0.")  # fmt: skip
        table_md = difference_markdown(table, columns)
        note += agreed_note(table)
        chart = out / f"{suite}-{policy}-vs-baku.png"
        subject = f"{name}: {policy.upper()}'s success"
        charts.append(difference_chart(table, columns, chart, "BAKU", level, subject))
        md += [f"## {title}", "", note, "", table_md, ""]
        body += [f"<h2>{html.escape(title)}</h2>", f"<p>{html.escape(note)}</p>",
                 _md_to_html_table(table_md)]  # fmt: skip
        metrics[policy] = comparison_metrics(table)
    return md, body, charts, metrics


def _suite_section(
    suite: str, root: Path, out: Path, settings: ReportConfig, header: str
) -> tuple[list[str], list[str], list[Path], dict[str, Any], str]:
    """One suite's part of the report: Markdown lines, HTML parts, charts, metrics and its
    README results block."""
    summaries = load_summaries(root)
    name = SUITE_TITLES.get(suite, suite)
    general, tasks = generalization_table(summaries), per_task_table(summaries)
    task_names = sorted({t for row in tasks.values() for t in row})
    columns = [c for c in COLUMNS if any(c in row for row in general.values())]
    episodes = load_episodes(root)
    column_ci, task_ci = _intervals(episodes, settings)
    level, ref = settings.confidence, settings.reference
    charts = [
        bar_chart(general, columns, out / f"{suite}-generalization.png",
                  f"{name}: success under visual shifts", column_ci, level),
        bar_chart(tasks, task_names, out / f"{suite}-per_task.png",
                  f"{name}: in-distribution success per task", task_ci, level),
    ]  # fmt: skip
    paired = compare_to_reference(episodes, ref, level, settings.resamples)
    heading = (f"{name}: difference vs {ref} on paired episodes "
               f"({level:.0%} paired bootstrap interval)")  # fmt: skip
    if paired is None:
        note = f"No episodes of the reference encoder {ref} under {root}: no comparison."
        paired_md, paired_html = [note], [f"<p>{html.escape(note)}</p>"]
    else:
        note = (f"Encoder minus {ref} success [interval]; P = P(encoder > {ref}) + 0.5 P(tie) over "
                "paired episodes (same task, condition, rollout seed, policy seed); bold: the "
                "interval excludes 0. " + units_note(paired))  # fmt: skip
        ratio = median_width_ratio(paired)
        if ratio is not None:
            note += (f" Pairing the episodes makes the median interval {ratio:.2f} of the width "
                     "of an unpaired interval on the same episodes.")  # fmt: skip
        table_md = difference_markdown(paired, columns)
        note += agreed_note(paired)
        chart = out / f"{suite}-difference.png"
        charts.append(difference_chart(paired, columns, chart, ref, level))
        paired_md = [note, "", table_md]
        paired_html = [f"<p>{html.escape(note)}</p>", _md_to_html_table(table_md)]
    general_title = f"{name}: generalization (mean ± std over seeds)"
    tasks_title = f"{name}: in-distribution success per task"
    policy_md, policy_html, policy_charts, by_policy = _policy_section(
        suite, episodes, columns, out, settings
    )
    charts += policy_charts
    md = ["", f"## {general_title}", "", markdown(general, columns), "", f"## {heading}", "",
          *paired_md, "", *policy_md, f"## {tasks_title}", "", markdown(tasks, task_names),
          ""]  # fmt: skip
    body = [
        f"<h2>{html.escape(general_title)}</h2>",
        _md_to_html_table(markdown(general, columns)),
        f"<h2>{html.escape(heading)}</h2>",
        *paired_html,
        *policy_html,
        f"<h2>{html.escape(tasks_title)}</h2>",
        _md_to_html_table(markdown(tasks, task_names)),
    ]
    metrics: dict[str, Any] = {
        encoder: {c: round(v[0], 4) for c, v in row.items()} for encoder, row in general.items()
    }
    if by_policy:
        metrics["difference_vs_baku"] = by_policy
    metrics["difference_vs_reference"] = {"reference": ref, "confidence": level} | (
        {"skipped": "no episodes of the reference"} if paired is None
        else {"encoders": comparison_metrics(paired),
              "median_width_ratio": median_width_ratio(paired)}
    )  # fmt: skip
    block = summary_markdown(name, general, paired, columns, settings, header)
    return md, body, charts, metrics, block


def _slot_models_section(
    scores: dict[str, dict[str, Any]], general: dict[str, dict[str, Any]]
) -> tuple[list[str], list[str]]:
    """Markdown lines and HTML parts of the slot models' table (nothing without slot models)."""
    if not scores:
        return [], []
    title = "Slot models: held-out segmentation and their policies' success"
    note = ("FG-ARI and mBO of each model's masks on held-out demonstration frames, beside k-means "
            "and oracle (ground-truth) slots on the same frames at the same number of slots; bold: "
            "above k-means. Success: the policies trained on the model's slots, mean ± std over "
            "seeds.")  # fmt: skip
    table = slot_model_table(scores, general)
    md = ["", f"## {title}", "", note, "", table]
    body = [f"<h2>{html.escape(title)}</h2>", f"<p>{html.escape(note)}</p>",
            _md_to_html_table(table)]  # fmt: skip
    return md, body


def _copy_images(images: list[Path], out: Path) -> list[Path]:
    """Copies of the existing `images` in `out`; same-named ones get their folder's name first."""
    kept = []
    for image in (i for i in images if i.is_file()):
        same_name = sum(i.name == image.name for i in images) > 1
        kept.append(out / (f"{image.parent.name}-{image.name}" if same_name else image.name))
        if image.resolve() != kept[-1].resolve():
            shutil.copyfile(image, kept[-1])
    return kept


def _suite_scale(suite: str, found: dict[str, list[dict]]) -> str:
    """How many seeds and in-distribution episodes a suite's rows rest on (a slice suite may have
    fewer seeds than a main one)."""
    seeds = max(len(rows) for rows in found.values())
    runs = [r for rows in found.values() for r in rows]
    id_episodes = max(r["conditions"].get("id", {}).get("episodes") or 0 for r in runs)
    return (f"{suite}: up to {seeds} seed(s) per encoder, {id_episodes} in-distribution "
            "episodes per seed")  # fmt: skip


def build_report(
    evals: dict[str, Path],
    out: Path,
    images: list[Path],
    title: str,
    settings: ReportConfig | None = None,
    slot_scores: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Write `<out>/report.md`, `<out>/report.html`, charts and copies of `images`; returns
    metrics per suite. `evals` maps each suite to its `<encoder>/<seed>/summary.json` folder;
    `settings` (default `ReportConfig()`) names the reference and the intervals' level;
    `slot_scores` (model -> its `segmentation.json`) adds the slot models' table."""
    settings = settings or ReportConfig()
    summaries = {suite: load_summaries(root) for suite, root in evals.items()}
    empty = [str(root) for suite, root in evals.items() if not summaries[suite]]
    if empty or not evals:
        raise MissingInputError(
            f"no evaluation summaries under {empty or '(no suite)'}; run the evaluate stages"
        )
    out.mkdir(parents=True, exist_ok=True)
    general = {suite: generalization_table(found) for suite, found in summaries.items()}
    environments = environment_table(general)
    env_columns = list(dict.fromkeys(c for row in environments.values() for c in row))
    scale = "; ".join(_suite_scale(suite, found) for suite, found in summaries.items())
    header = f"{date.today().isoformat()}, {_machine()}; {scale}"
    md_parts, html_parts, charts, metrics, blocks = [], [], [], {}, []
    for suite, root in evals.items():
        md, body, suite_charts, metrics[suite], block = _suite_section(
            suite, root, out, settings, f"{header} ({title})"
        )
        blocks.append(block)
        md_parts += md
        html_parts += body
        charts += suite_charts
    kept = _copy_images(images, out)
    videos = [
        Path(os.path.relpath(v, out))
        for root in evals.values()
        for v in sorted(root.glob("*/*/videos/*.mp4"))
        if not v.parent.parent.name.startswith(".")
    ]  # an unfinished evaluation's: skipped
    env_title = "Success per environment, in distribution (mean ± std over seeds)"
    slots_md, slots_html = _slot_models_section(slot_scores or {}, general)
    md = [f"# {title}", "", header, "", f"## {env_title}", "",
          markdown(environments, env_columns), *slots_md, *md_parts]  # fmt: skip
    md += [f"![{p.stem}]({p.name})" for p in charts + kept]
    md += ["", "## Rollout videos", ""] + [
        f"- [{'/'.join(v.parts[-5:-2])}/{v.name}]({v})" for v in videos
    ]
    (out / "report.md").write_text("\n".join(md) + "\n")
    env_table = _md_to_html_table(markdown(environments, env_columns))
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(header)}</p>",
            f"<h2>{html.escape(env_title)}</h2>", env_table, *slots_html, *html_parts]  # fmt: skip
    body += [f"<h3>{html.escape(p.stem)}</h3>{_inline_png(p)}" for p in charts + kept]
    body += (
        ["<h2>Rollout videos</h2><ul>"]
        + [f'<li><a href="{html.escape(str(v))}">{html.escape(v.name)}</a></li>' for v in videos]
        + ["</ul>"]
    )
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}"
    )
    (out / "report.html").write_text(f"<!doctype html><html><head><meta charset='utf-8'>"
                                     f"<title>{html.escape(title)}</title>"
                                     f"<style>{style}</style></head>"
                                     f"<body>{''.join(body)}</body></html>")  # fmt: skip
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "summary.md").write_text(blocks[0])  # the main suite's
    return metrics
