"""DVC stage `evaluate@<encoder>-<seed>`: live rollouts of a trained policy under every condition."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["evaluate", *sys.argv[1:]], prog_name="stages/evaluate.py")
