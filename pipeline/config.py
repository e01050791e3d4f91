"""`params.yaml`, read through one frozen dataclass per section.

Every mapping is checked when it is built: an unknown or mistyped key is an error that names the key
and the allowed ones, and each section's `__post_init__` checks values and says what is allowed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import yaml

from pipeline.encoders.base import EncoderOptions
from pipeline.errors import ConfigError, InputError
from pipeline.mapping import check_positive, describe, from_mapping, to_mapping
from pipeline.policies.config import TrainConfig
from pipeline.scale.ray_cluster import check_backend
from pipeline.slots.config import PretrainConfig

__all__ = [
    "ConfigError",
    "PretrainConfig",
    "TrainConfig",
    "from_mapping",
    "load_params",
    "pretrain_section",
    "to_mapping",
]


class UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one
    silently; DVC refuses the file)."""


def _unique_mapping(loader: UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    first: dict[Any, int] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *anchor`: its keys may be overridden
            continue
        key = loader.construct_object(key_node, deep=True)
        if key in first:
            raise yaml.constructor.ConstructorError(
                "while reading a mapping", node.start_mark,
                f"key {key!r} given twice (first on line {first[key] + 1})", key_node.start_mark,
            )  # fmt: skip
        first[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping at the top; a syntax error or a key given twice
    names its place."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file {str(path)!r} does not exist")
    try:
        data = yaml.load(path.read_text(), Loader=UniqueKeyLoader) or {}
    except yaml.YAMLError as error:
        raise ConfigError(_yaml_error_message(path, error)) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top, got {describe(data)}")
    return data


def _yaml_error_message(path: Path, error: yaml.YAMLError) -> str:
    """`file:line:column: problem` for a YAML syntax error (1-based line and column)."""
    mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    context = getattr(error, "context", None)
    where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
    detail = f"{problem} ({context})" if context else problem
    return f"{where}: YAML syntax error: {detail}"


PAPER_METAWORLD_TASKS: tuple[str, ...] = (
    "assembly", "bin-picking", "button-press", "disassemble", "drawer-open",
    "hammer", "pick-place-wall", "shelf-place", "stick-pull", "stick-push",
)  # fmt: skip


def check_store_layout(section: Any) -> None:
    """A demo store section's frame size and Zarr chunking (render or ingest): positive sizes,
    shards a whole number of chunks."""
    if min(section.resolution) <= 0:
        raise InputError(f"resolution must be positive, got {list(section.resolution)}")
    if section.shard_frames % section.chunk_frames:
        raise InputError(
            f"shard_frames ({section.shard_frames}) must be a multiple of chunk_frames "
            f"({section.chunk_frames})"
        )


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """The render stage of one suite: scripted-expert demonstrations, rendered per camera."""

    tasks: tuple[str, ...] = PAPER_METAWORLD_TASKS
    """Task names of the suite (MetaWorld v3, with or without the '-v3' suffix)."""
    demos_per_task: int = 10
    """Successful demonstrations kept per task."""
    cameras: tuple[str, ...] = ("corner2",)
    """Cameras rendered at every step, one frame each."""
    resolution: tuple[int, int] = (128, 128)
    """Image height and width in pixels."""
    quality: Literal["light", "fast", "balanced", "default"] = "fast"
    """fast: no shadows, anti-aliasing or reflections; light: fast with decimated visual meshes
    and smaller textures (same physics); balanced: reflections; default: the suite's look."""
    segmentation: bool = True
    """Also store a ground-truth entity-id map per camera and step."""
    seed: int = 0
    """Base seed; (task, index) always gives the same episode for one base seed."""
    max_attempts: int = 10
    """Fresh seeds tried per demonstration before giving up on a task."""
    horizon: int = 500
    """Step cap per episode (MetaWorld's own limit is 500)."""
    post_success_steps: int = 0
    """Steps kept after the first success."""
    condition: str = "id"
    """Visual condition of the scene (see `manirep conditions`)."""
    pool: Literal["train", "eval"] = "train"
    """Which value pool of the condition demonstrations draw from."""
    chunk_frames: int = 32
    """Frames per Zarr chunk."""
    shard_frames: int = 512
    """Frames per Zarr shard (one file); a multiple of chunk_frames."""
    workers: int = 1
    """Processes rendering demonstrations at once; the store is the same for any number."""
    suite: str = ""
    """The simulator when the section's key names something else: a store of extra video for
    slot pretraining (`pretrain.<name>.views`), e.g. `metaworld_views` with `suite: metaworld`.
    Empty: the key is the suite."""

    def __post_init__(self) -> None:
        positive = ("demos_per_task", "max_attempts", "horizon", "chunk_frames", "shard_frames",
                    "workers")  # fmt: skip
        check_positive(self, positive)
        if self.post_success_steps < 0:
            raise InputError(f"post_success_steps must be >= 0, got {self.post_success_steps}")
        check_store_layout(self)
        if not self.tasks:
            raise InputError("tasks must name at least one task")
        if len(set(self.tasks)) != len(self.tasks):
            raise InputError(f"tasks repeat: {list(self.tasks)}")


@dataclasses.dataclass(frozen=True)
class IngestConfig:
    """The ingest stage of one suite: its released demonstrations, re-rendered into the suite's
    demo store in place of the render stage's scripted experts (LIBERO-90's HDF5 files)."""

    src: str
    """Folder of the released files (LIBERO: `<task>_demo.hdf5`); the stage depends on it."""
    tasks: tuple[str, ...] = ()
    """Tasks to keep, by name or alias; empty keeps every file of `src`."""
    demos_per_task: int = 0
    """The first N demos of each file; 0 keeps them all (LIBERO-90 ships 50)."""
    cameras: tuple[str, ...] = ("agentview",)
    """Cameras re-rendered at every recorded state."""
    resolution: tuple[int, int] = (128, 128)
    """Image height and width in pixels."""
    quality: Literal["light", "fast", "balanced", "default"] = "fast"
    """As `render.<suite>.quality`."""
    segmentation: bool = True
    """Also store a ground-truth entity-id map per camera and step."""
    check_replay: bool = True
    """Replay every demo's actions and record the drift from its recorded states, per task."""
    chunk_frames: int = 32
    """Frames per Zarr chunk."""
    shard_frames: int = 512
    """Frames per Zarr shard; a multiple of chunk_frames."""

    def __post_init__(self) -> None:
        if not self.src:
            raise InputError("src must name the folder of the released demonstration files")
        if self.demos_per_task < 0:
            raise InputError(f"demos_per_task must be >= 0 (0: all), got {self.demos_per_task}")
        check_positive(self, ("chunk_frames", "shard_frames"))
        check_store_layout(self)


@dataclasses.dataclass(frozen=True)
class EncodeConfig:
    """The encode stage: which demo store, batch size and threads."""

    suite: str = "metaworld"
    """Suite whose demo store (data/demos/<suite>) is encoded; set per stage by `--suite` (from
    `sweep.suites`). Written here (the older layout), it names the first of `sweep.suites`."""
    batch_size: int = 32
    """Frames per forward pass."""
    threads: int = 0
    """torch CPU threads; 0 uses every core (with `backend: ray`, threads per worker, 0 = 1)."""
    backend: str = "local"
    """`local`: this process; `ray`: episodes spread over Ray actors, one frozen encoder each."""
    workers: int = 2
    """Ray actors (`backend: ray`); each takes one GPU where the cluster has them, else one CPU."""
    ray_address: str = ""
    """Ray cluster to join; '' uses `RAY_ADDRESS`, else starts a local one."""

    def __post_init__(self) -> None:
        if self.batch_size <= 0:
            raise InputError(f"batch_size must be positive, got {self.batch_size}")
        if self.threads < 0:
            raise InputError(f"threads must be >= 0, got {self.threads}")
        check_backend(self.backend)
        check_positive(self, ("workers",))


DEFAULT_CONDITIONS = ("id", "distractors-easy", "distractors-hard", "textures", "lighting")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """The evaluate stage: live rollouts per task and condition, seeds apart from the demos'."""

    suite: str = "metaworld"
    """Suite whose demo store (cameras, size, quality) and tasks are evaluated; set per stage by
    `--suite` (from `sweep.suites`). Written here (the older layout), it names the first of
    `sweep.suites`."""
    conditions: tuple[str, ...] = DEFAULT_CONDITIONS
    """Visual conditions (`manirep conditions`); `id` is in distribution."""
    episodes_per_task: int = 10
    """Rollouts per task and condition (paper: 50)."""
    horizon: int = 300
    """Step cap per rollout (MetaWorld's limit is 500)."""
    envs: int = 2
    """Env slots stepped together: the encoder and the policy see the running ones as one batch;
    a slot whose episode ends starts the next rollout."""
    workers: int = 2
    """Processes the envs are spread over; 0 steps them all in this process."""
    videos_per_condition: int = 1
    """Rollout videos kept per condition."""
    seed: int = 0
    """Base of the evaluation seeds (split 'eval', disjoint from the demonstrations')."""
    aggregate: bool = True
    """Temporal aggregation of overlapping action chunks."""
    check_frames: int = 4
    """Frames of a replayed demonstration whose online features must equal the stored ones."""
    threads: int = 0
    """torch CPU threads of the encoder and policy; 0 keeps torch's default (with `backend: ray`,
    threads per actor, 0 = 1)."""
    backend: str = "local"
    """`local`: envs in `workers` processes, encoder and policy here; `ray`: each chunk of `envs`
    rollouts is run whole (envs, encoder, policy) by one of `workers` Ray actors."""
    ray_address: str = ""
    """Ray cluster to join; '' uses `RAY_ADDRESS`, else starts a local one."""
    repeat_starts: bool = False
    """Allow more rollouts per task than a suite's bundled start states (LIBERO: 50); each is
    used once before any repeats either way."""
    per_suite: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Settings that differ in one suite, e.g. `libero: {horizon: 300}`: any key of this section
    but `per_suite`."""

    def __post_init__(self) -> None:
        check_positive(self, ("episodes_per_task", "horizon", "envs"))
        check_backend(self.backend)
        if self.backend == "ray" and self.workers < 1:
            raise InputError("backend ray needs workers >= 1 (the number of Ray actors)")
        for name in ("workers", "videos_per_condition", "check_frames", "threads"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.conditions or len(set(self.conditions)) != len(self.conditions):
            raise InputError(
                f"conditions must be non-empty and not repeat: {list(self.conditions)}"
            )
        for suite in self.per_suite:
            self.in_suite(suite)  # a wrong key or value fails at load, naming the suite

    def in_suite(self, suite: str) -> EvalConfig:
        """This section with `per_suite.<suite>` applied (unchanged for a suite not listed)."""
        override = self.per_suite.get(suite, {})
        if "per_suite" in override or "suite" in override:
            raise InputError(f"evaluate.per_suite.{suite} may not set {sorted(override)}")
        if not override:
            return self
        base = {k: v for k, v in to_mapping(self).items() if k != "per_suite"}
        return from_mapping(EvalConfig, base | override, where=f"evaluate.per_suite.{suite}")


@dataclasses.dataclass(frozen=True)
class SliceConfig:
    """A second, smaller grid of policies over other suites than the main sweep's: suites x
    encoders x seeds (plus the blind baseline and ACT), e.g. LIBERO and SO-100 beside a full
    MetaWorld sweep. Its encoders are entries of `encoders:` (slot models pretrained here are
    swept in the main grid only)."""

    suites: tuple[str, ...] = ()
    """Suites swept at this smaller scale (none: no slice); each in one grid only."""
    encoders: tuple[str, ...] = ()
    """Encoders (names under `encoders:`) encoded and trained on in these suites."""
    seeds: tuple[int, ...] = (0,)
    """Training seeds in these suites."""
    act_encoders: tuple[str, ...] = ()
    """Encoders of `encoders` also trained with ACT here: rows `<encoder>+act`."""
    act_suites: tuple[str, ...] = ()
    """Suites of `suites` in which the `act_encoders` train with ACT (none: no ACT)."""

    def __post_init__(self) -> None:
        _check_grid(self.suites, self.encoders, self.seeds, self.act_encoders, "sweep.slice")
        outside = [s for s in self.act_suites if s not in self.suites]
        if outside or len(set(self.act_suites)) != len(self.act_suites):
            raise InputError(f"sweep.slice: act_suites must be suites of sweep.slice.suites "
                             f"{list(self.suites)}, each once; got {list(self.act_suites)}")

    @property
    def trains_act(self) -> bool:
        """Whether any ACT policy is trained in this slice."""
        return bool(self.act_encoders and self.act_suites)


def _check_grid(suites: tuple[str, ...], encoders: tuple[str, ...], seeds: tuple[int, ...],
                act_encoders: tuple[str, ...], where: str) -> None:  # fmt: skip
    """Refuse repeated names or seeds, no seed, and ACT encoders outside the grid's encoders."""
    if len(set(seeds)) != len(seeds) or len(set(encoders)) != len(encoders):
        raise InputError(f"{where}: encoders and seeds must not repeat: {list(encoders)}, "
                         f"{list(seeds)}")  # fmt: skip
    if not seeds:
        raise InputError(f"{where}: seeds must name at least one seed")
    if len(set(suites)) != len(suites):
        raise InputError(f"{where}: suites must not repeat: {list(suites)}")
    outside = [e for e in act_encoders if e not in encoders]
    if outside or len(set(act_encoders)) != len(act_encoders):
        raise InputError(f"{where}: act_encoders must be encoders of {where}.encoders "
                         f"{list(encoders)}, each once; got {list(act_encoders)}")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Which policies the pipeline trains and evaluates: suites x encoders x seeds (DVC matrix
    stages)."""

    suites: tuple[str, ...] = ("metaworld",)
    """Suites (each with a `render.<suite>` section) whose demos are encoded, trained on and
    evaluated; every stage but render takes one with `--suite`."""
    encoders: tuple[str, ...] = ()
    """Encoders (names under `encoders:`) to train policies on."""
    seeds: tuple[int, ...] = (0,)
    """Training seeds; one policy each per encoder (and for the blind baseline)."""
    act_encoders: tuple[str, ...] = ()
    """Encoders of `encoders` whose policies are also trained with ACT (`train.act`) beside
    BAKU, per suite and seed; the report's rows `<encoder>+act`, compared with `<encoder>`."""
    slice: SliceConfig = dataclasses.field(default_factory=SliceConfig)
    """A smaller grid over other suites (`sweep.slice`); empty by default."""

    def __post_init__(self) -> None:
        if not self.suites:
            raise InputError("sweep.suites must name at least one suite")
        _check_grid(self.suites, self.encoders, self.seeds, self.act_encoders, "sweep")
        both = sorted(set(self.suites) & set(self.slice.suites))
        if both:
            raise InputError(f"suites {both} are in both sweep.suites and sweep.slice.suites: "
                             "each suite is swept in one grid")  # fmt: skip

    @property
    def all_suites(self) -> tuple[str, ...]:
        """Every simulated suite: the main grid's, then the slice's."""
        return (*self.suites, *self.slice.suites)


@dataclasses.dataclass(frozen=True)
class ReportConfig:
    """The report stage: paired comparisons against a reference encoder, bootstrap intervals."""

    reference: str = "efficientnet_lite0"
    """The encoder every other one is compared with, episode by episode."""
    confidence: float = 0.95
    """Level of the bootstrap intervals (differences and chart whiskers)."""
    resamples: int = 2000
    """Bootstrap resamples of the episodes (within each task and condition)."""
    scored: tuple[str, ...] = ()
    """Suites of hand-scored rollouts (a real arm, `manirep score`) under data/eval/<suite>,
    reported beside `sweep.suites` (they have no simulator, so no condition gallery)."""

    def __post_init__(self) -> None:
        if not self.reference:
            raise InputError("reference must name an encoder")
        if not 0 < self.confidence < 1:
            raise InputError(f"confidence must be between 0 and 1, got {self.confidence}")
        if self.resamples < 100:
            raise InputError(f"resamples must be at least 100, got {self.resamples}")
        if len(set(self.scored)) != len(self.scored):
            raise InputError(f"scored suites repeat: {list(self.scored)}")


@dataclasses.dataclass(frozen=True)
class Params:
    """The whole `params.yaml`: one field per section."""

    render: dict[str, RenderConfig] = dataclasses.field(
        default_factory=lambda: {"metaworld": RenderConfig()}
    )
    """Render settings per suite (the key is the suite name, e.g. metaworld)."""
    ingest: dict[str, IngestConfig] = dataclasses.field(default_factory=dict)
    """Suites whose demo store is ingested from released demonstrations instead of rendered."""
    encoders: dict[str, EncoderOptions] = dataclasses.field(default_factory=dict)
    """The encoders the pipeline runs, by registered name, with their options."""
    encode: EncodeConfig = dataclasses.field(default_factory=EncodeConfig)
    """Settings shared by every encode stage."""
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    """Settings of the train stages."""
    sweep: SweepConfig = dataclasses.field(default_factory=SweepConfig)
    """The encoders x seeds the pipeline trains and evaluates."""
    evaluate: EvalConfig = dataclasses.field(default_factory=EvalConfig)
    """Settings of the evaluate stages."""
    pretrain: dict[str, PretrainConfig] = dataclasses.field(default_factory=dict)
    """Slot models to pretrain on robot video (`manirep pretrain --name <key>`)."""
    report: ReportConfig = dataclasses.field(default_factory=ReportConfig)
    """Settings of the report stage."""

    def __post_init__(self) -> None:
        both = set(self.encoders) & set(self.pretrain)
        if both:
            raise InputError(
                f"{sorted(both)} are both under `encoders:` and `pretrain:`; rename one"
            )
        unknown = [
            e for e in self.sweep.encoders if e not in self.encoders and e not in self.pretrain
        ]
        if unknown:
            raise InputError(
                f"sweep.encoders {unknown} are neither under `encoders:` ({sorted(self.encoders)}) "
                f"nor under `pretrain:` ({sorted(self.pretrain)})"
            )

        unnamed = sorted(name for name, c in self.pretrain.items() if not c.suite)
        if unnamed:
            raise InputError(
                f"pretrain {unnamed}: name the suite whose demos train each slot model, "
                f"e.g. `suite: {self.sweep.suites[0]}` (one of {sorted(self.render)})"
            )
        not_encoders = [e for e in self.sweep.slice.encoders if e not in self.encoders]
        if not_encoders:
            raise InputError(
                f"sweep.slice.encoders {not_encoders} are not under `encoders:` "
                f"({sorted(self.encoders)}); slot models of `pretrain:` are swept in the main grid "
                "(sweep.encoders) only"
            )
        with_act = self.sweep.act_encoders or self.sweep.slice.trains_act
        if with_act and self.train.policy != "baku":
            raise InputError(f"act_encoders train ACT beside BAKU, so train.policy must be "
                             f"baku; got {self.train.policy!r}")  # fmt: skip
        simulated = set(self.report.scored) & set(self.sweep.all_suites)
        if simulated:
            raise InputError(f"report.scored {sorted(simulated)} are swept (sweep.suites or "
                             "sweep.slice.suites): a suite is "
                             "rolled out in simulation or scored by hand, not both")  # fmt: skip
        twice = sorted(set(self.render) & set(self.ingest))
        if twice:
            raise InputError(f"suites {twice} are under both `render:` and `ingest:`; keep one")
        wanted = [*self.sweep.all_suites, *(c.suite for c in self.pretrain.values())]
        sources = {**self.render, **self.ingest}
        missing = sorted({s for s in wanted if s not in sources})
        if missing:
            raise InputError(
                f"suites {missing} (sweep.suites, sweep.slice.suites, pretrain.<name>.suite) "
                "have no render or ingest "
                f"section; render has {sorted(self.render)}, ingest {sorted(self.ingest)}"
            )
        self._check_views()

    def _check_views(self) -> None:
        """Stores of extra video (render sections with another `suite:`) train slot models only;
        each `pretrain.<name>.views` names a render section."""
        renamed = {key for key, r in self.render.items() if r.suite not in ("", key)}
        swept = sorted(renamed & set(self.sweep.all_suites))
        if swept:
            raise InputError(f"render sections {swept} set another `suite:` (extra video for slot "
                             "pretraining): they cannot be swept as policy suites")  # fmt: skip
        for name, c in self.pretrain.items():
            if c.views not in ("", c.suite) and c.views not in self.render:
                raise InputError(f"pretrain.{name}.views {c.views!r} is not a render section; "
                                 f"render has {sorted(self.render)}")  # fmt: skip

    def for_suite(self, suite: str | None = None) -> Params:
        """These params as one suite's stages see them: `suite` (default: the first of
        `sweep.suites`) set in encode, train and evaluate, with `evaluate.per_suite.<suite>`
        applied. A suite in neither grid (`sweep.suites`, `sweep.slice.suites`) is an error
        naming them."""
        suite = suite or self.sweep.suites[0]
        if suite not in self.sweep.all_suites:
            slice_note = f" or sweep.slice.suites {list(self.sweep.slice.suites)}"
            raise InputError(f"suite {suite!r} is not in sweep.suites {list(self.sweep.suites)}"
                             f"{slice_note if self.sweep.slice.suites else ''}")  # fmt: skip
        evaluate = self.evaluate.in_suite(suite)
        return dataclasses.replace(
            self,
            encode=dataclasses.replace(self.encode, suite=suite),
            train=dataclasses.replace(self.train, suite=suite),
            evaluate=dataclasses.replace(evaluate, suite=suite),
        )

    def demo_source(self, suite: str) -> RenderConfig | IngestConfig:
        """The section that makes `suite`'s demo store: `render.<suite>` or `ingest.<suite>`."""
        found = self.render.get(suite) or self.ingest.get(suite)
        if found is None:
            raise InputError(f"no render or ingest section for suite {suite!r}; render has "
                             f"{sorted(self.render)}, ingest {sorted(self.ingest)}")  # fmt: skip
        return found

    def encoder_options(self, name: str) -> tuple[str, EncoderOptions]:
        """The registered encoder and its options for `name`: an entry of `encoders:`, or a slot
        model of `pretrain:` read from its checkpoint folder data/models/slots/<name>."""
        if name in self.encoders:
            return name, self.encoders[name]
        if name in self.pretrain:
            checkpoint = str(Path("data/models/slots") / name)
            return self.pretrain[name].model, EncoderOptions(extra={"checkpoint": checkpoint})
        raise InputError(
            f"no encoder {name!r}: it is neither under `encoders:` ({sorted(self.encoders)}) nor "
            f"under `pretrain:` ({sorted(self.pretrain)})"
        )


SUITE_SECTIONS = ("encode", "train", "evaluate")


def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and check `params.yaml`."""
    data = read_yaml(path)
    _legacy_suite(data, str(path))
    return from_mapping(Params, data, where=str(path))


def _legacy_suite(data: dict[str, Any], where: str) -> None:
    """Params written before `sweep.suites` name one suite as `encode|train|evaluate.suite`.
    They still load: that suite becomes the first of `sweep.suites` (the one stages use without
    --suite; `sweep.suites` is made of it when absent), and slot models without a `suite` train on
    it. Sections naming different suites, or one outside `sweep.suites`, are errors."""
    named = {s: data[s]["suite"] for s in SUITE_SECTIONS
             if isinstance(data.get(s), dict) and "suite" in data[s]}  # fmt: skip
    if len(set(named.values())) > 1:
        raise ConfigError(f"{where}: the sections name different suites {named}; list the suites "
                          "under `sweep.suites` and run each stage with --suite")  # fmt: skip
    sweep = data.get("sweep") if isinstance(data.get("sweep"), dict) else {}
    suites = list(sweep.get("suites") or [])
    if named:
        suite = next(iter(named.values()))
        if suites and suite not in suites:
            raise ConfigError(f"{where}: {sorted(named)} name suite {suite!r}, which is not in "
                              f"sweep.suites {suites}")  # fmt: skip
        suites = [suite, *(s for s in suites if s != suite)]
        data["sweep"] = {**sweep, "suites": suites}
    for section in (data.get("pretrain") or {}).values():
        if isinstance(section, dict) and not section.get("suite") and suites:
            section["suite"] = suites[0]


def pretrain_section(params: str | Path, name: str) -> PretrainConfig:
    """The `pretrain.<name>` section of the params file, checked, without the other sections."""
    sections = read_yaml(params).get("pretrain") or {}
    if name not in sections:
        raise ConfigError(f"{params} has no pretrain.{name} section; it has {sorted(sections)}")
    return from_mapping(PretrainConfig, sections[name], where=f"{params}:pretrain.{name}")
