from __future__ import annotations

import dataclasses

import pytest
import yaml

from pipeline.config import ConfigError, Params, RenderConfig, from_mapping, load_params, to_mapping
from tests.conftest import REPO


@pytest.mark.parametrize("name", ["tiny", "paper"])
def test_packaged_profiles_load(name):
    from pipeline.profiles import profile_path

    params = load_params(profile_path(name))
    assert params.sweep.encoders
    assert set(params.sweep.encoders) <= set(params.encoders) | set(params.pretrain)


def test_every_configured_encoder_is_registered():
    import pipeline.encoders.families  # noqa: F401
    from pipeline.encoders.base import ENCODERS
    from pipeline.profiles import profile_path

    for path in (REPO / "params.yaml", profile_path("paper"), profile_path("tiny")):
        assert set(load_params(path).encoders) <= set(ENCODERS.names()), path


def test_repo_params_load():
    params = load_params(REPO / "params.yaml")
    assert "metaworld" in params.render
    assert all(isinstance(c, RenderConfig) for c in params.render.values())


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(Params)])
def test_every_section_round_trips(field):
    default = Params()
    again = from_mapping(Params, yaml.safe_load(yaml.safe_dump(to_mapping(default))))
    assert getattr(again, field) == getattr(default, field)


def test_unknown_key_names_key_and_allowed():
    with pytest.raises(ConfigError) as info:
        from_mapping(Params, {"render": {"metaworld": {"demo_per_task": 3}}})
    message = str(info.value)
    assert "demo_per_task" in message and "demos_per_task" in message


def test_unknown_section_is_error():
    with pytest.raises(ConfigError, match="rendr"):
        from_mapping(Params, {"rendr": {}})


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("demos_per_task", 0, "demos_per_task must be positive"),
        ("demos_per_task", "ten", "expected an integer"),
        ("resolution", [0, 64], "resolution must be positive"),
        ("resolution", [64], "expected 2 items"),
        ("quality", "ultra", "not one of"),
        ("shard_frames", 100, "multiple of chunk_frames"),
        ("tasks", [], "at least one task"),
        ("segmentation", "yes", "expected bool"),
    ],
)
def test_bad_values_say_what_came_in(key, value, match):
    with pytest.raises(ConfigError, match=match):
        from_mapping(RenderConfig, {key: value})


def test_missing_file_is_clear(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_params(tmp_path / "nope.yaml")


def test_sections_are_frozen():
    cfg = RenderConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3  # type: ignore[misc]
