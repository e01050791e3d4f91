"""DVC stage `render@<suite>`: scripted-expert demonstrations into data/demos/<suite>."""

import typer

from pipeline.cli import render

if __name__ == "__main__":
    typer.run(render)
