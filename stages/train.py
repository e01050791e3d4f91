"""DVC stages `train@<suite>-<encoder>-<seed>`, `train_act@...`: BAKU or ACT from features."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["train", *sys.argv[1:]], prog_name="stages/train.py")
