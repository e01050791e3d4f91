"""An HTML template for `dvc plots show` that renders offline.

DVC's stock page loads Vega, Vega-Lite and Vega-Embed from a CDN; this template inlines the same
libraries (bundled by vl-convert) and leaves out DVC's `{scripts}` placeholder, so the page makes
no network request. `.dvc/config` points `plots.html_template` at the file this writes.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.storage import atomic_write_text

PLACEHOLDER = "{plot_divs}"
PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>manirep: DVC plots</title>
<script>
{bundle}
</script>
<style>
body {{ font-family: sans-serif; margin: 1.5em; }}
table {{ border-spacing: 15px; }}
</style>
</head>
<body>
<h1>manirep: DVC plots</h1>
{placeholder}
</body>
</html>
"""


def plots_template() -> str:
    """The template text: the bundled libraries exposed as `vegaEmbed`, `vega`, `vegaLite`."""
    import vl_convert

    bundle = vl_convert.javascript_bundle()
    if PLACEHOLDER in bundle:  # DVC substitutes by plain string replacement
        raise RuntimeError(f"the bundled JavaScript contains DVC's placeholder {PLACEHOLDER}")
    return PAGE.format(bundle=bundle, placeholder=PLACEHOLDER)


def write_plots_template(path: Path) -> Path:
    """Write the offline template to `path` (atomically) and return it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, plots_template())
    return path
