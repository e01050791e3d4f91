"""DVC stage `train@<encoder>-<seed>`: a BAKU-style policy from cached features."""

import typer

from pipeline.cli import train

if __name__ == "__main__":
    typer.run(train)
