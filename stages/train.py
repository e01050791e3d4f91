"""DVC stage `train@<encoder>-<seed>`: a BAKU-style policy from cached features."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["train", *sys.argv[1:]], prog_name="stages/train.py")
