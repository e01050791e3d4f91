"""The report: Markdown and a self-contained HTML page (images inlined, renders offline).

Sections: generalization (Distractors / Textures / Lighting / Overall / ID), success per task in
distribution, bar charts, the condition gallery, the slot mask galleries, rollout videos.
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

from pipeline.errors import MissingInputError
from pipeline.report.plots import bar_chart
from pipeline.report.tables import (
    COLUMNS,
    environment_table,
    generalization_table,
    load_summaries,
    markdown,
    per_task_table,
)


def _machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()}"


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


def build_report(
    eval_root: Path, out: Path, images: list[Path], title: str, suite: str = "metaworld"
) -> dict[str, Any]:
    """Write `<out>/report.md`, `<out>/report.html`, charts and copies of `images`; returns metrics."""
    summaries = load_summaries(eval_root)
    if not summaries:
        raise MissingInputError(
            f"no evaluation summaries under {eval_root}; run the evaluate stages"
        )
    out.mkdir(parents=True, exist_ok=True)
    general = generalization_table(summaries)
    tasks = per_task_table(summaries)
    environments = environment_table({suite: general})
    env_columns = list(next(iter(environments.values()), {}))
    task_names = sorted({t for row in tasks.values() for t in row})
    columns = [c for c in COLUMNS if any(c in row for row in general.values())]
    charts = [bar_chart(general, columns, out / "generalization.png", "Success under visual shifts"),
              bar_chart(tasks, task_names, out / "per_task.png", "In-distribution success per task")]  # fmt: skip
    kept = []
    for image in (i for i in images if i.is_file()):
        same_name = sum(i.name == image.name for i in images) > 1
        kept.append(out / (f"{image.parent.name}-{image.name}" if same_name else image.name))
        if image.resolve() != kept[-1].resolve():
            shutil.copyfile(image, kept[-1])
    videos = [Path(os.path.relpath(v, out)) for v in sorted(eval_root.glob("*/*/videos/*.mp4"))]
    seeds = sorted({len(runs) for runs in summaries.values()})
    episodes = {
        r["encoder"]: r["conditions"].get("id", {}).get("episodes")
        for runs in summaries.values()
        for r in runs[:1]
    }
    header = (f"{date.today().isoformat()}, {_machine()}; {seeds[-1]} seed(s) per encoder, "
              f"{max(v or 0 for v in episodes.values())} in-distribution episodes per seed")  # fmt: skip
    md = [f"# {title}", "", header, "", "## Success per environment, in distribution (mean ± std over seeds)",
          "", markdown(environments, env_columns), "", "## Generalization (mean ± std over seeds)", "",
          markdown(general, columns), "", "## In-distribution success per task", "",
          markdown(tasks, task_names), ""]  # fmt: skip
    md += [f"![{p.stem}]({p.name})" for p in charts + kept]
    md += ["", "## Rollout videos", ""] + [
        f"- [{v.parent.parent.parent.name}/{v.parent.parent.name}/{v.name}]({v})" for v in videos
    ]
    (out / "report.md").write_text("\n".join(md) + "\n")
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(header)}</p>",
            "<h2>Success per environment, in distribution (mean ± std over seeds)</h2>",
            _md_to_html_table(markdown(environments, env_columns)),
            "<h2>Generalization (mean ± std over seeds)</h2>", _md_to_html_table(markdown(general, columns)),
            "<h2>In-distribution success per task</h2>", _md_to_html_table(markdown(tasks, task_names))]  # fmt: skip
    body += [f"<h3>{html.escape(p.stem)}</h3>{_inline_png(p)}" for p in charts + kept]
    body += (
        ["<h2>Rollout videos</h2><ul>"]
        + [f'<li><a href="{html.escape(str(v))}">{html.escape(v.name)}</a></li>' for v in videos]
        + ["</ul>"]
    )
    style = "body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}"
    (out / "report.html").write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
                                     f"<style>{style}</style></head><body>{''.join(body)}</body></html>")  # fmt: skip
    metrics = {
        encoder: {c: round(v[0], 4) for c, v in row.items()} for encoder, row in general.items()
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
