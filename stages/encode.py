"""DVC stage `encode@<encoder>`: one frozen encoder over the demo store into a feature store."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["encode", *sys.argv[1:]], prog_name="stages/encode.py")
