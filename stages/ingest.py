"""DVC stage `ingest@<suite>`: released demonstrations re-rendered into data/demos/<suite>."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["ingest", *sys.argv[1:]], prog_name="stages/ingest.py")
