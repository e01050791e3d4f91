"""DVC stage `evaluate@<encoder>-<seed>`: live rollouts of a trained policy under every condition."""

import typer

from pipeline.cli import evaluate

if __name__ == "__main__":
    typer.run(evaluate)
