"""The `manirep` command line. DVC stages in `stages/` call these same commands."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import replace
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from pipeline.errors import InputError, OutputExistsError, RunFailed

if TYPE_CHECKING:
    from pipeline.config import Params

app = typer.Typer(
    help="manirep: which visual representation (global, dense, slots) makes manipulation policies "
    "learn and generalise best. Stages run through `dvc repro`; these commands run one piece.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts show [default: ...] literally
)

ParamsOption = Annotated[Path, typer.Option("--params", "-p", help="The params file to read.")]
DemosOption = Annotated[Path | None, typer.Option(help="Demo store [default: data/demos/<suite>].")]
SuiteOption = Annotated[
    str | None,
    typer.Option(help="A suite of `sweep.suites` or `sweep.slice.suites` [default: the first "
                 "of `sweep.suites`]; dvc.yaml gives each."),
]
MetricsOption = Annotated[Path | None, typer.Option(help="Where to write the run's metrics JSON.")]
PolicyTypeOption = Annotated[
    str | None,
    typer.Option(help="The network, baku or act [default: `train.policy`]; another than baku is "
                      "the report's row <encoder>+<policy>, under that name in the default paths."),
]  # fmt: skip
ProgressOption = Annotated[bool, typer.Option(help="Show a progress bar.")]


def clear_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn the project's own errors into a one-line message and exit code 2.

    Only `ManirepError` (bad input, a missing or damaged store, weights that cannot be found) is
    caught: anything else is a bug and keeps its traceback.
    """
    from pipeline.errors import ManirepError

    @wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ManirepError as error:
            typer.secho(f"error: {error}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=2) from None

    return run


def write_metrics(path: Path | None, metrics: dict[str, Any]) -> None:
    """Write a metrics JSON (for `dvc metrics show`)."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(metrics, indent=2) + "\n")


@app.command()
@clear_errors
def render(
    suite: Annotated[
        str,
        typer.Option(help="The `render.<name>` section to use: a suite, or a store of extra "
                     "video whose section names its `suite:`."),
    ] = "metaworld",
    params: ParamsOption = Path("params.yaml"),
    out: Annotated[
        Path | None, typer.Option(help="Store path [default: data/demos/<suite>].")
    ] = None,
    previews: Annotated[
        Path | None,
        typer.Option(
            help="Folder for one contact sheet per task [default: data/previews/<suite>]."
        ),
    ] = None,
    metrics: MetricsOption = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing store once the new one is done.")
    ] = False,
    progress: ProgressOption = True,
) -> None:
    """Render scripted-expert demonstrations into a demo store (resumes an interrupted run)."""
    from pipeline.config import load_params
    from pipeline.demos.preview import write_contact_sheets
    from pipeline.demos.reader import DemoStore
    from pipeline.demos.render import render_demos
    from pipeline.envs import SUITES

    cfg = load_params(params).render
    from pipeline.demos.render import check_request

    if suite not in cfg:
        raise InputError(f"{params} has no render.{suite} section; it has {sorted(cfg)}")
    section, simulator = cfg[suite], cfg[suite].suite or suite
    SUITES.get(simulator)
    out = out or Path("data/demos") / suite
    check_request(simulator, section)  # unknown tasks and cameras fail before any env is built
    summary = render_demos(
        simulator, section, out, scenes_for(simulator, section), overwrite, progress
    )
    sheets = write_contact_sheets(DemoStore(out), previews or Path("data/previews") / suite)
    typer.echo(
        f"{summary.episodes} episodes ({summary.rendered_episodes} rendered now), "
        f"{summary.frames} steps, {summary.retries} retries, "
        f"{summary.steps_per_second:.1f} steps/s -> {out}; contact sheets: {sheets[0].parent}"
    )
    for task, (ok, n) in summary.tries.items():
        typer.echo(f"  expert on {task}: {ok}/{n} tries succeeded ({ok / n:.0%})")
    write_metrics(metrics, summary.as_dict())


def scenes_for(suite: str, cfg: Any) -> Any:
    """The scene factory of a render section: its condition, drawn from its pool."""
    from pipeline.envs.base import RenderSettings
    from pipeline.envs.scenes import ConditionScene

    settings = RenderSettings(cfg.cameras, *cfg.resolution, cfg.quality, cfg.segmentation)
    return ConditionScene(cfg.condition, cfg.pool, settings, suite, episodes="demo")


@app.command()
@clear_errors
def encode(
    encoder: Annotated[
        str, typer.Option(help="A name under `encoders:` or `pretrain:` in the params file.")
    ],
    params: ParamsOption = Path("params.yaml"),
    suite: SuiteOption = None,
    demos: DemosOption = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Feature store [default: data/features/<suite>/<encoder>.zarr]."),
    ] = None,
    metrics: MetricsOption = None,
    overwrite: Annotated[
        bool, typer.Option(help="Replace an existing store once the new one is done.")
    ] = False,
    progress: ProgressOption = True,
) -> None:
    """Run one frozen encoder over a demo store into a feature store (resumes an interrupted
    run)."""
    from pipeline.config import load_params
    from pipeline.demos.reader import DemoStore
    from pipeline.features.encode import encode_store
    from pipeline.zoo import build_encoder

    cfg = load_params(params).for_suite(suite)
    family, options = cfg.encoder_options(encoder)
    suite = cfg.encode.suite
    store = DemoStore(demos or Path("data/demos") / suite)
    built = build_encoder(family, options)
    out = out or Path("data/features") / suite / f"{encoder}.zarr"
    e = cfg.encode
    episodes_by = None
    if e.backend == "ray":
        from pipeline.scale.ray_encode import ray_episodes

        episodes_by = ray_episodes(store.path, family, options, e.batch_size, e.threads,
                                   e.workers, e.ray_address)  # fmt: skip
    summary = encode_store(store, built, options, out, e.batch_size, e.threads, overwrite,
                           progress, episodes_by)  # fmt: skip
    typer.echo(f"{encoder} ({built.kind}, tokens {built.token_shape}): {summary.frames} frames "
               f"at {summary.as_dict()['frames_per_second']} frames/s -> {out}")  # fmt: skip
    write_metrics(metrics, summary.as_dict())


def with_policy(cfg: Params, policy_type: str | None) -> Params:
    """`cfg` with `train.policy` set to `policy_type` (checked as the params file's would be), for
    a command that trains or evaluates that one network (so the act_encoders of `sweep` and of
    `sweep.slice` are left out)."""
    if policy_type is None:
        return cfg
    from pipeline.config import TrainConfig, from_mapping, to_mapping

    section = {**to_mapping(cfg.train), "policy": policy_type}
    train = from_mapping(TrainConfig, section, where="--policy-type")
    no_act = replace(cfg.sweep.slice, act_encoders=(), act_suites=())
    return replace(cfg, train=train, sweep=replace(cfg.sweep, act_encoders=(), slice=no_act))


@app.command()
@clear_errors
def train(
    encoder: Annotated[str, typer.Option(help="An encoder of `sweep.encoders`, or `blind`.")],
    seed: Annotated[int, typer.Option(help="Training seed (one of `sweep.seeds`).")] = 0,
    params: ParamsOption = Path("params.yaml"),
    suite: SuiteOption = None,
    demos: DemosOption = None,
    features: Annotated[
        Path | None,
        typer.Option(help="Feature store [default: data/features/<suite>/<encoder>.zarr]."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder [default: data/models/policy/<suite>/<row>/<seed>]."),
    ] = None,
    policy_type: PolicyTypeOption = None,
    metrics: MetricsOption = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing trained policy.")] = False,
    progress: ProgressOption = True,
) -> None:
    """Train a policy (BAKU, or LeRobot's ACT) from cached features (resumes an interrupted run).

    With `train.launcher: torchrun` this command starts itself again under torchrun with
    `train.nproc` data-parallel processes; rank 0 writes the policy, log and metrics."""
    from pipeline.config import load_params
    from pipeline.policies.fit import fit_policy
    from pipeline.scale.distributed import check_world, init_from_env, relaunch, under_torchrun

    cfg = with_policy(load_params(params).for_suite(suite), policy_type)
    if cfg.train.launcher == "torchrun" and not under_torchrun():
        check_world(cfg.train.nproc, cfg.train.batch_size)
        raise typer.Exit(relaunch(cfg.train.nproc, sys.argv))
    dist = init_from_env()
    result = fit_policy(cfg, encoder, seed, demos, features, out, overwrite, progress, dist)
    if not dist.main:
        return
    typer.echo(f"{encoder} ({result['policy']}) seed {seed}: "
               f"train loss {result['train_loss']:.4f}, val loss {result['val_loss']:.4f}, "
               f"{result['samples_per_second']:.0f} samples/s")  # fmt: skip
    write_metrics(metrics, result)


@app.command()
@clear_errors
def evaluate(
    encoder: Annotated[
        str, typer.Option(help="An encoder under `sweep.encoders`, `blind`, or `expert`.")
    ],
    seed: Annotated[int, typer.Option(help="The policy's training seed.")] = 0,
    params: ParamsOption = Path("params.yaml"),
    suite: SuiteOption = None,
    demos: DemosOption = None,
    policy: Annotated[
        Path | None, typer.Option(help="Policy checkpoint folder [default: the train stage's].")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder [default: data/eval/<suite>/<row>/<seed>]."),
    ] = None,
    policy_type: PolicyTypeOption = None,
    metrics: MetricsOption = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing evaluation.")] = False,
    progress: ProgressOption = True,
) -> None:
    """Roll a trained policy out in the live simulator under every condition of `evaluate`."""
    from pipeline.config import load_params
    from pipeline.eval.evaluate import evaluate as run_evaluation
    from pipeline.policies.fit import row_label

    cfg = with_policy(load_params(params).for_suite(suite), policy_type)
    row = row_label(encoder, cfg.train.policy)
    out = out or Path("data/eval") / cfg.evaluate.suite / row / str(seed)
    summary = run_evaluation(cfg, encoder, seed, out, demos, policy, overwrite, progress)
    for condition, entry in summary["conditions"].items():
        lo, hi = entry["ci95"]
        typer.echo(f"{summary['encoder']} seed {seed} {condition:26s} "
                   f"success {entry['success']:.2f} "
                   f"[{lo:.2f}, {hi:.2f}] over {entry['episodes']} episodes")  # fmt: skip
    write_metrics(metrics, {k: summary[k] for k in ("encoder", "seed", "conditions", "check")})


@app.command()
@clear_errors
def gallery(
    out: Annotated[Path, typer.Option(help="The PNG to write.")] = Path("gallery.png"),
    tasks: Annotated[
        str, typer.Option(help="Comma-separated tasks (rows).")
    ] = "button-press,drawer-open,hammer",
    conditions: Annotated[
        str, typer.Option(help="Comma-separated conditions (columns); all when empty.")
    ] = "",
    camera: Annotated[str, typer.Option(help="The camera to show.")] = "corner2",
    size: Annotated[int, typer.Option(min=16, help="Image size in pixels.")] = 160,
    pool: Annotated[str, typer.Option(help="Value pool: train or eval.")] = "eval",
    suite: Annotated[str, typer.Option(help="The suite the tasks belong to.")] = "metaworld",
) -> None:
    """A PNG grid of tasks x visual conditions, as the first frame of an episode under each."""
    from pipeline.envs.base import RenderSettings
    from pipeline.envs.conditions import CONDITIONS
    from pipeline.report.gallery import condition_gallery

    names = [c for c in conditions.split(",") if c] or list(CONDITIONS.names())
    settings = RenderSettings((camera,), size, size, "fast")
    typer.echo(condition_gallery(tasks.split(","), names, settings, camera, out, pool, suite=suite))


@app.command()
@clear_errors
def report(
    params: ParamsOption = Path("params.yaml"),
    evals: Annotated[
        Path, typer.Option(help="Evaluations: one <suite>/<encoder>/<seed> folder per policy.")
    ] = Path("data/eval"),
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("data/report"),
    slot_galleries: Annotated[
        Path, typer.Option(help="Folder of the slot models: their mask galleries (*/masks.png) "
                           "and held-out scores (*/segmentation.json).")
    ] = Path("data/models/slots"),
    metrics: MetricsOption = None,
) -> None:
    """Tables in the paper's layout for every swept suite (`sweep.suites`, `sweep.slice.suites`),
    bar charts and galleries,
    as Markdown and offline HTML."""
    from pipeline.config import load_params
    from pipeline.envs import SUITES
    from pipeline.envs.base import RenderSettings
    from pipeline.report.build import build_report
    from pipeline.report.gallery import condition_gallery
    from pipeline.report.slot_models import load_slot_scores

    cfg = load_params(params)
    out.mkdir(parents=True, exist_ok=True)
    galleries = []
    for suite in cfg.sweep.all_suites:
        source, conditions = cfg.demo_source(suite), cfg.evaluate.in_suite(suite).conditions
        tasks = source.tasks or SUITES.get(suite).tasks()[:3]  # an ingest of every file: 3 shown
        settings = RenderSettings((source.cameras[0],), 128, 128, "fast")
        picture = out / f"{suite}-conditions.png"
        galleries.append(condition_gallery(tasks, conditions, settings, source.cameras[0],
                                           picture, suite=suite))  # fmt: skip
    images = [*galleries, *sorted(slot_galleries.glob("*/masks.png"))]
    suites = [*cfg.sweep.all_suites, *cfg.report.scored]
    title = "manirep: " + ", ".join(suites)
    scores = load_slot_scores(slot_galleries)
    result = build_report({s: evals / s for s in suites}, out, images, title, cfg.report, scores)
    typer.echo(f"report -> {out / 'report.html'}")
    write_metrics(metrics, result)


@app.command("readme-results")
@clear_errors
def readme_results(
    report_dir: Annotated[
        Path, typer.Option("--report", help="A report folder (its summary.md).")
    ] = Path("data/report"),
    readme: Annotated[Path, typer.Option(help="The file whose results block is replaced.")] = Path(
        "README.md"
    ),
) -> None:
    """Replace the README's results block (between `<!-- results:begin -->` and
    `<!-- results:end -->`) with the report's summary.md, so its numbers come from a run."""
    from pipeline.errors import MissingInputError
    from pipeline.report.summary import splice
    from pipeline.storage import atomic_write_text

    summary = report_dir / "summary.md"
    if not summary.is_file():
        raise MissingInputError(f"{summary} does not exist; run the report stage first")
    atomic_write_text(readme, splice(readme.read_text(), summary.read_text()))
    typer.echo(f"{summary} -> {readme}")


@app.command()
@clear_errors
def deploy(
    policy: Annotated[
        Path,
        typer.Option(help="A trained policy's checkpoint folder (the train stage's, or the "
                     "pretrained_model folder of lerobot-train --policy.type=manirep_act)."),
    ],
    encoder: Annotated[
        str, typer.Option(help="Its encoder: a name under `encoders:` or `pretrain:`, or blind.")
    ],
    instruction: Annotated[
        str | None,
        typer.Option(help="The task to do [default: the policy's only task, or the replayed "
                     "episode's]."),
    ] = None,
    params: ParamsOption = Path("params.yaml"),
    robot: Annotated[str, typer.Option(help="A LeRobot robot type.")] = "so100_follower",
    port: Annotated[str, typer.Option(help="The robot's serial port.")] = "",
    robot_id: Annotated[
        str, typer.Option(help="The robot's LeRobot id (its calibration).")
    ] = "follower",
    camera: Annotated[
        list[str] | None,
        typer.Option(help="NAME=INDEX_OR_PATH of an OpenCV camera (repeat for more)."),
    ] = None,
    height: Annotated[int, typer.Option(min=1, help="Camera frame height.")] = 480,
    width: Annotated[int, typer.Option(min=1, help="Camera frame width.")] = 640,
    replay: Annotated[
        Path | None,
        typer.Option(help="Drive a replay of this demo store's episode instead of an arm."),
    ] = None,
    episode: Annotated[int, typer.Option(min=0, help="The episode --replay serves.")] = 0,
    camera_key: Annotated[
        list[str] | None,
        typer.Option(help="The robot cameras the policy reads, in its token order [default: "
                     "those it was trained on]."),
    ] = None,
    steps: Annotated[int, typer.Option(min=1, help="Control steps to run.")] = 300,
    fps: Annotated[float, typer.Option(min=1, help="Control rate (Hz).")] = 30.0,
    dry_run: Annotated[
        bool, typer.Option(help="Capture, encode and act, but send nothing to the robot.")
    ] = False,
    max_step: Annotated[
        float,
        typer.Option(min=0, help="Largest change of a joint target per step, from its present "
                     "position (robot units; 0: none)."),
    ] = 0.0,
    limits_from: Annotated[
        Path | None,
        typer.Option(help="Joint limits from this demo store's actions [default: the training "
                     "actions' mean +/- 4 std]."),
    ] = None,
    margin: Annotated[
        float, typer.Option(min=0, help="Widen --limits-from's ranges by this share of each.")
    ] = 0.1,
    log: Annotated[
        Path | None, typer.Option(help="A CSV of every step's latencies and target.")
    ] = None,
    metrics: MetricsOption = None,
) -> None:
    """Run a trained policy on a LeRobot robot with the same frozen encoder as in training, at the
    control rate, clamping joint targets; prints latency per part against the step budget."""
    from pipeline.config import load_params
    from pipeline.deploy.build import build_deployment, make_robot

    cfg = load_params(params)
    if replay is not None:
        from pipeline.deploy.replay import ReplayRobot, ReplayRobotConfig

        arm = ReplayRobot(ReplayRobotConfig(store=str(replay), episode=episode))
    else:
        if not port:
            raise InputError("pass --port for the robot, or --replay STORE to run without one")
        sources = dict(c.split("=", 1) for c in camera or [] if "=" in c)
        if len(sources) != len(camera or []):
            raise InputError(f"--camera takes NAME=INDEX_OR_PATH, got {camera}")
        arm = make_robot(robot, port, sources, (height, width), int(fps), robot_id)
    try:
        arm.connect()
    except (ConnectionError, OSError) as error:
        raise RunFailed(f"could not connect to {robot} on {port!r}: {error}") from error
    try:
        run = build_deployment(cfg, encoder, policy, arm, tuple(camera_key or ()), limits_from,
                               margin, max_step)  # fmt: skip
        known = run.runner.instructions  # None: a LeRobot policy, any instruction
        only = known[0] if known and len(known) == 1 else None
        task = instruction or getattr(arm, "instruction", None) or only
        if task is None:
            raise InputError(f"pass --instruction: the policy knows {known or 'any text'}")
        report = run.run(task, steps, fps, dry_run, log)
    finally:
        arm.disconnect()
    summary = report.summary()
    for part in ("capture", "encode", "policy", "send", "total"):
        ms = summary[f"{part}_ms"]
        typer.echo(f"{part:8s} median {ms['median']:7.2f} ms  p95 {ms['p95']:7.2f} ms")
    dry = " (dry run: nothing sent)" if dry_run else ""
    typer.echo(f"{summary['steps']} steps at {fps:g} Hz (budget {summary['budget_ms']:.1f} ms), "
               f"{summary['over_budget_fraction']:.0%} over budget, clamp acted on "
               f"{summary['clamped_steps']}{dry}")  # fmt: skip
    write_metrics(metrics, summary)


@app.command()
@clear_errors
def score(
    sheet: Annotated[
        Path, typer.Argument(help="A CSV: task, condition, rollout, success[, steps, notes].")
    ],
    encoder: Annotated[str, typer.Option(help="The encoder of the policy that ran the rollouts.")],
    seed: Annotated[int, typer.Option(help="The policy's training seed.")] = 0,
    suite: Annotated[
        str, typer.Option(help="The name the report gives this testbed.")
    ] = "so100_real",
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder [default: data/eval/<suite>/<encoder>/<seed>]."),
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing evaluation.")] = False,
) -> None:
    """Hand-scored rollouts of a real arm as an evaluation (the evaluate stage's episode table and
    summary); list the suite in `report.scored` and the report shows it beside the simulations.
    The same `rollout` index under a task and condition must be the same start for every encoder:
    the report pairs episodes on it."""
    from pipeline.eval.score_sheet import write_scored

    out = out or Path("data/eval") / suite / encoder / str(seed)
    summary = write_scored(sheet, encoder, seed, out, overwrite)
    for condition, entry in summary["conditions"].items():
        lo, hi = entry["ci95"]
        typer.echo(f"{encoder} seed {seed} {condition:26s} success {entry['success']:.2f} "
                   f"[{lo:.2f}, {hi:.2f}] over {entry['episodes']} rollouts")  # fmt: skip
    typer.echo(f"-> {out}")


@app.command("plots-template")
@clear_errors
def plots_template(
    out: Annotated[Path, typer.Option(help="Where to write the template.")] = Path(
        "data/plots/template.html"
    ),
) -> None:
    """Write the offline HTML template that `dvc plots show` uses (see `.dvc/config`)."""
    from pipeline.report.plots_template import write_plots_template

    typer.echo(f"DVC plots template -> {write_plots_template(out)}")


@app.command()
@clear_errors
def profile(
    name: Annotated[
        str,
        typer.Argument(
            help="A packaged profile: tiny, libero, so100, three-suites, paper or pretraining-data."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Where to write it.")] = Path("params.yaml"),
    force: Annotated[bool, typer.Option(help="Replace an existing file.")] = False,
) -> None:
    """Write a packaged parameter profile (checked) as the params file."""
    import shutil

    from pipeline.config import load_params
    from pipeline.profiles import profile_path

    source = profile_path(name)
    load_params(source)
    if out.exists() and not force:
        raise OutputExistsError(
            f"{out} exists; pass --force to replace it (commit it first to keep it)"
        )
    shutil.copyfile(source, out)
    typer.echo(f"{name} profile -> {out}")


@app.command()
def conditions() -> None:
    """List the visual conditions of the generalization suite."""
    from pipeline.envs.conditions import CONDITIONS

    for name in CONDITIONS.names():
        typer.echo(name)


@app.command()
def encoders() -> None:
    """List the registered encoders with their kind and token shape (random init, no download)."""
    from pipeline.encoders.base import ENCODERS
    from pipeline.zoo import encoder_names

    for name in encoder_names():
        typer.echo(f"{name:28s} {(ENCODERS.get(name).__doc__ or '').strip().splitlines()[0]}")


@app.command()
@clear_errors
def preview(
    store: Annotated[Path, typer.Argument(help="A demo store.")],
    out: Annotated[Path, typer.Option(help="Folder for the PNGs.")] = Path("previews"),
    episodes: Annotated[int, typer.Option(min=1, help="Episodes (rows) per task.")] = 4,
    steps: Annotated[int, typer.Option(min=2, help="Steps (columns) per episode.")] = 8,
) -> None:
    """Write one contact sheet PNG per task of a demo store."""
    from pipeline.demos.preview import write_contact_sheets
    from pipeline.demos.reader import DemoStore

    for path in write_contact_sheets(DemoStore(store), out, episodes, steps):
        typer.echo(path)


@app.command()
@clear_errors
def info(store: Annotated[Path, typer.Argument(help="A demo store.")]) -> None:
    """Describe a demo store: what made it, its episodes per task, its arrays."""
    from pipeline.demos.reader import DemoStore

    demos = DemoStore(store)
    request = demos.request
    typer.echo(
        f"{store}: {demos.n_episodes} episodes, {demos.n_frames} steps, "
        f"schema {demos.attrs['schema']}"
    )
    typer.echo(f"suite {request['suite']}, cameras {request['cameras']}, "
               f"{request['resolution']} px, "
               f"quality {request['quality']}, condition {request['condition']}")  # fmt: skip
    for task in demos.tasks:
        picks = demos.episodes_of(task)
        lengths = demos.episodes["length"][picks]
        typer.echo(f"  {task:24s} {len(picks):4d} episodes, mean length {lengths.mean():6.1f}")
    for name in demos.array_names():
        array = demos.array(name)
        typer.echo(f"  {name:24s} {array.dtype} {array.shape}")
    typer.echo(f"fingerprint {demos.fingerprint}")


@app.command()
@clear_errors
def verify(
    stores: Annotated[list[Path], typer.Argument(help="Demo or feature stores to check.")],
    progress: ProgressOption = True,
) -> None:
    """Read every chunk of each store and check its checksum; name what is damaged (exit 2)."""
    from pipeline.errors import StoreIntegrityError
    from pipeline.integrity import verify_store
    from pipeline.storage import read_any_attrs

    damaged = []
    for store in stores:
        read_any_attrs(store)
        report = verify_store(store, progress)
        damaged += report.damaged
        verdict = "ok" if report.ok else f"{len(report.damaged)} damaged range(s)"
        typer.echo(f"{store}: {report.arrays} arrays, {report.chunks} chunks checked: {verdict}")
    if damaged:
        raise StoreIntegrityError("\n".join(damaged))


@app.command()
@clear_errors
def tasks(suite: Annotated[str, typer.Option(help="A registered suite.")] = "metaworld") -> None:
    """List the tasks and cameras of a suite; `*` marks the tasks with a scripted expert (the
    ones the render stage can make demonstrations of), and a short alias follows where the suite
    has them."""
    from pipeline.envs import SUITES

    found = SUITES.get(suite)
    if found.experts is None and found.aliases is None:
        typer.echo("tasks: " + " ".join(found.tasks()))
    else:
        typer.echo("tasks (* has a scripted expert):")
        for task in found.tasks():
            mark = "*" if found.has_expert(task) else " "
            short = f"  ({found.aliases(task)})" if found.aliases else ""
            typer.echo(f"  {mark} {task}{short}")
    typer.echo("cameras: " + " ".join(found.cameras))


@app.command()
@clear_errors
def pretrain(
    name: Annotated[str, typer.Option(help="A section under `pretrain:` in the params file.")],
    params: ParamsOption = Path("params.yaml"),
    demos: Annotated[
        Path | None,
        typer.Option(help="Demo store used when the section lists no sources "
                     "[default: data/demos/<pretrain.<name>.suite>]."),
    ] = None,
    views: Annotated[
        Path | None,
        typer.Option(help="Store of extra video mixed in beside the demos, one source per camera "
                     "[default: data/demos/<pretrain.<name>.views>, none when it is unset or "
                     "the suite].")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Checkpoint folder [default: data/models/slots/<name>].")
    ] = None,
    metrics: MetricsOption = None,
    cache: Annotated[Path, typer.Option(help="Folder of backbone feature caches.")] = Path(
        "data/cache/slots"
    ),
    progress: ProgressOption = True,
) -> None:
    """Pretrain a slot model (DINOSAUR / VIDEOSAUR) on backbone features of robot video.

    With `launcher: torchrun` in the section this command starts itself again under torchrun with
    `nproc` data-parallel processes; rank 0 writes the checkpoint, curves and metrics."""
    from pipeline.config import pretrain_section
    from pipeline.scale.distributed import check_world, init_from_env, relaunch, under_torchrun
    from pipeline.slots.pretrain import pretrain as run

    cfg = pretrain_section(params, name)
    if cfg.launcher == "torchrun" and not under_torchrun():
        check_world(cfg.nproc, cfg.batch_size)
        raise typer.Exit(relaunch(cfg.nproc, sys.argv))
    dist = init_from_env()
    if demos is None and not cfg.sources:
        if not cfg.suite:
            raise InputError(f"pretrain.{name} has no `sources` and no `suite`: set one, or "
                             "pass --demos")  # fmt: skip
        demos = Path("data/demos") / cfg.suite
    if views is None and not cfg.sources and cfg.views not in ("", cfg.suite):
        views = Path("data/demos") / cfg.views
    result = run(cfg, out or Path("data/models/slots") / name, demos, cache, progress, dist, views)
    if not dist.main:
        return
    learned, kmeans = result.get("learned", {}), result.get("kmeans", {})
    typer.echo(
        f"{name}: {result['steps']} steps at {result['steps_per_second']} steps/s "
        f"({result['precision']} on {result['hardware']}), loss "
        f"{result['final_loss']:.4f}; FG-ARI {learned.get('fg_ari')} "
        f"(k-means {kmeans.get('fg_ari')}), "
        f"mBO {learned.get('mbo')} (k-means {kmeans.get('mbo')})"
    )
    write_metrics(metrics, result)


export_app = typer.Typer(
    help="Write a demo store in another format (LeRobot).", no_args_is_help=True
)
ingest_app = typer.Typer(
    help="Read a dataset of another format (LeRobot, LIBERO HDF5) into a demo store.",
    no_args_is_help=True,
)
app.add_typer(export_app, name="export")
app.add_typer(ingest_app, name="ingest")


@export_app.command("lerobot")
@clear_errors
def export_lerobot_command(
    store: Annotated[Path, typer.Argument(help="A demo store.")],
    out: Annotated[Path, typer.Option(help="The LeRobot dataset root to write.")],
    videos: Annotated[
        bool, typer.Option("--videos", help="Store cameras as MP4 videos (lossy), not PNG images.")
    ] = False,
    features: Annotated[
        Path | None,
        typer.Option(help="A feature store of STORE; its tokens become observation.features.*."),
    ] = None,
    fps: Annotated[
        int | None,
        typer.Option(min=1, help="Frames per second [default: the store's own control rate]."),
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing dataset at --out.")] = False,
) -> None:
    """Write a demo store as a LeRobotDataset v3: observation.images.<camera>,
    observation.state (proprio), action, the instruction as task, one episode per demo."""
    from pipeline.lerobot.export import export_lerobot

    path = export_lerobot(store, out, videos, features, fps, overwrite)
    typer.echo(f"{store} -> LeRobot dataset {path}")


@ingest_app.command("lerobot")
@clear_errors
def ingest_lerobot_command(
    src: Annotated[Path, typer.Argument(help="A local LeRobot v3 dataset root (meta/info.json).")],
    out: Annotated[Path, typer.Option(help="The demo store to write.")],
    camera: Annotated[
        list[str] | None,
        typer.Option(help="A camera to keep (repeat for more), e.g. laptop; all by default."),
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing store at --out.")] = False,
) -> None:
    """Read a LeRobot dataset (an SO-100 recording, or one made by `export lerobot`) into a demo
    store: frames per camera, proprio from observation.state, action, task per episode."""
    from pipeline.demos.reader import DemoStore
    from pipeline.lerobot.ingest import ingest_lerobot

    path = ingest_lerobot(src, out, camera or None, overwrite)
    demos = DemoStore(path)
    typer.echo(f"{src} -> {path}: {demos.n_episodes} episodes, {demos.n_frames} steps, "
               f"cameras {list(demos.cameras)}")  # fmt: skip


@ingest_app.command("libero")
@clear_errors
def ingest_libero_command(
    src: Annotated[
        Path | None,
        typer.Option(help="A folder of LIBERO <task>_demo.hdf5 files, or one [default: the "
                     "`ingest.libero` section of --params, which then gives every setting]."),
    ] = None,
    params: ParamsOption = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="The demo store to write.")] = Path("data/demos/libero"),
    camera: Annotated[
        list[str] | None,
        typer.Option(help="A camera to render (repeat for more) [default: agentview]."),
    ] = None,
    size: Annotated[int, typer.Option(min=16, help="Image height and width in pixels.")] = 128,
    quality: Annotated[
        str, typer.Option(help="Render quality: light, fast, balanced or default.")
    ] = "fast",
    segmentation: Annotated[bool, typer.Option(help="Also store entity-id maps.")] = True,
    demos: Annotated[
        int | None, typer.Option(min=1, help="Keep the first N demos of each file [default: all].")
    ] = None,
    check_replay: Annotated[
        bool, typer.Option(help="Replay each demo's actions and report the drift per task.")
    ] = True,
    previews: Annotated[
        Path | None, typer.Option(help="Folder for one contact sheet per task [default: none].")
    ] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing store at --out.")] = False,
    metrics: MetricsOption = None,
    progress: ProgressOption = True,
) -> None:
    """Read LIBERO-90's released demonstrations into a demo store, re-rendering every recorded
    state in its recorded scene (any camera, size, quality, with segmentation). Without --src it
    is the `ingest@libero` stage: every setting comes from `ingest.libero` in --params."""
    from pipeline.config import IngestConfig, load_params
    from pipeline.demos.ingest_libero import ingest_libero
    from pipeline.demos.preview import write_contact_sheets
    from pipeline.demos.reader import DemoStore
    from pipeline.envs.base import RenderSettings

    if src is None:
        section = load_params(params).ingest.get("libero")
        if section is None:
            raise InputError(f"pass --src, or add an `ingest.libero` section to {params}")
    else:
        section = IngestConfig(
            src=str(src), demos_per_task=demos or 0, cameras=tuple(camera or ("agentview",)),
            resolution=(size, size), quality=quality, segmentation=segmentation,  # type: ignore[arg-type]
            check_replay=check_replay,
        )
    settings = RenderSettings(section.cameras, *section.resolution, section.quality,
                              section.segmentation)  # fmt: skip
    report = ingest_libero(
        Path(section.src), out, settings, overwrite, section.demos_per_task or None,
        section.check_replay, section.chunk_frames, section.shard_frames, progress, section.tasks,
    )  # fmt: skip
    for task in report.tasks:
        row = task.as_dict()
        drift = "" if row["worst_max_qpos_error"] is None else (
            f"; replay drift (max |qpos error|) median {row['median_max_qpos_error']:.3g}, "
            f"worst {row['worst_max_qpos_error']:.3g}")  # fmt: skip
        typer.echo(f"{task.task}: {row['demos']} demos, {row['steps']} steps{drift}")
    if previews is not None:
        write_contact_sheets(DemoStore(out), previews)
    typer.echo(f"-> {out}")
    write_metrics(metrics, report.as_dict())


def main() -> None:
    """Entry point for `python -m pipeline.cli`."""
    app(prog_name="manirep")


if __name__ == "__main__":
    sys.exit(main())
