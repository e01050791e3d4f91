"""DVC stage `plots_template`: the offline HTML template for `dvc plots show`."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["plots-template", *sys.argv[1:]], prog_name="stages/plots_template.py")
