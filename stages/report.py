"""DVC stage `report`: tables, charts and galleries from every evaluation."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["report", *sys.argv[1:]], prog_name="stages/report.py")
