"""DVC stages `evaluate@<suite>-<encoder>-<seed>`, `evaluate_act@...`: live rollouts."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["evaluate", *sys.argv[1:]], prog_name="stages/evaluate.py")
