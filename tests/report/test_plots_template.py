"""The `dvc plots show` template: DVC accepts it and the page it fills loads nothing remote."""

from __future__ import annotations

import re

from dvc_render.html import render_html
from dvc_render.vega import VegaRenderer

from pipeline.report.plots_template import write_plots_template


def test_filled_page_is_offline_and_embeds_the_plot(tmp_path):
    template = write_plots_template(tmp_path / "template.html")
    datapoints = [{"step": s, "train_loss": 1.0 / (s + 1), "rev": "workspace"} for s in range(5)]
    renderer = VegaRenderer(datapoints, "log.csv", x="step", y="train_loss")
    page = tmp_path / "out" / "index.html"
    render_html([renderer], page, html_template=str(template))
    text = page.read_text()
    assert not re.search(r"<script[^>]+src=", text)  # no external script
    assert "cdn.jsdelivr" not in text and "{plot_divs}" not in text
    assert "window.vegaEmbed" in text and "vegaEmbed('#log_csv'" in text
