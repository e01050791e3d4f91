"""DVC stage `pretrain@<name>`: fit one slot model on cached backbone features of robot video."""

import typer

from pipeline.slots.cli import pretrain

if __name__ == "__main__":
    typer.run(pretrain)
