"""DVC stage `pretrain@<name>`: fit one slot model on cached backbone features of robot video."""

import sys

from pipeline.cli import app

if __name__ == "__main__":
    app(["pretrain", *sys.argv[1:]], prog_name="stages/pretrain.py")
