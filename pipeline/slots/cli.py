"""`manirep pretrain`: a typer sub-app the main CLI mounts (`app.add_typer(slots_app)` or the
command alone), and that `stages/pretrain.py` runs for the DVC stage `pretrain@<name>`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(
    help="Object-centric slot models: pretraining on robot video.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def pretrain_section(params: Path, name: str) -> Any:
    """The `pretrain.<name>` section of the params file as a `PretrainConfig`."""
    from pipeline.config import ConfigError, from_mapping, read_yaml
    from pipeline.slots.config import PretrainConfig

    sections = read_yaml(params).get("pretrain") or {}
    if name not in sections:
        raise ConfigError(f"{params} has no pretrain.{name} section; it has {sorted(sections)}")
    return from_mapping(PretrainConfig, sections[name], where=f"{params}:pretrain.{name}")


@app.command()
def pretrain(
    name: Annotated[str, typer.Option(help="A section under `pretrain:` in the params file.")],
    params: Annotated[Path, typer.Option("--params", "-p", help="The params file to read.")] = Path(
        "params.yaml"
    ),
    demos: Annotated[
        Path | None, typer.Option(help="Demo store used when the section lists no sources.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Checkpoint folder [default: data/models/slots/<name>].")
    ] = None,
    metrics: Annotated[Path | None, typer.Option(help="Where to write the metrics JSON.")] = None,
    cache: Annotated[Path, typer.Option(help="Folder of backbone feature caches.")] = Path(
        "data/cache/slots"
    ),
    progress: Annotated[bool, typer.Option(help="Show progress bars.")] = True,
) -> None:
    """Pretrain a slot model (DINOSAUR / VIDEOSAUR) on cached backbone features of robot video."""
    from pipeline.config import ConfigError
    from pipeline.registry import UnknownNameError
    from pipeline.slots.pretrain import pretrain as run
    from pipeline.storage import StoreError

    try:
        cfg = pretrain_section(params, name)
        result = run(cfg, out or Path("data/models/slots") / name, demos, cache, progress)
    except (
        ConfigError,
        UnknownNameError,
        StoreError,
        FileNotFoundError,
        ValueError,
        KeyError,
    ) as error:
        typer.secho(f"error: {error}", fg=typer.colors.RED, err=True)
        raise typer.Exit(code=2) from None
    learned, kmeans = result.get("learned", {}), result.get("kmeans", {})
    typer.echo(
        f"{name}: {result['steps']} steps at {result['steps_per_second']} steps/s, loss "
        f"{result['final_loss']:.4f}; FG-ARI {learned.get('fg_ari')} "
        f"(k-means {kmeans.get('fg_ari')}), "
        f"mBO {learned.get('mbo')} (k-means {kmeans.get('mbo')})"
    )
    if metrics is not None:
        metrics.parent.mkdir(parents=True, exist_ok=True)
        metrics.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    app()
