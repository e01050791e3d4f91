"""DVC stage `encode@<encoder>`: one frozen encoder over the demo store into a feature store."""

import typer

from pipeline.cli import encode

if __name__ == "__main__":
    typer.run(encode)
