"""DVC stage `render@<suite>`: scripted-expert demonstrations into data/demos/<suite>."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["render", *sys.argv[1:]], prog_name="stages/render.py")
