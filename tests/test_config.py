from __future__ import annotations

import dataclasses

import pytest
import yaml

from pipeline.config import (
    ConfigError,
    Params,
    RenderConfig,
    TrainConfig,
    from_mapping,
    load_params,
    to_mapping,
)
from pipeline.profiles import profile_names
from tests.conftest import REPO


@pytest.mark.parametrize("name", profile_names())
def test_packaged_profiles_load(name):
    from pipeline.profiles import profile_path

    params = load_params(profile_path(name))
    assert params.sweep.encoders
    assert set(params.sweep.encoders) <= set(params.encoders) | set(params.pretrain)


def test_every_configured_encoder_is_registered():
    from pipeline.profiles import profile_path
    from pipeline.zoo import encoder_names

    profiles = [profile_path(name) for name in profile_names()]
    for path in (REPO / "params.yaml", *profiles):
        assert set(load_params(path).encoders) <= set(encoder_names()), path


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


def test_train_section_stays_flat_with_the_keys_of_params_yaml():
    keys = set(yaml.safe_load((REPO / "params.yaml").read_text())["train"])
    assert {f.name for f in dataclasses.fields(TrainConfig)} - {"suite"} == keys  # suite: --suite


def test_train_section_hands_its_fields_to_the_policy_and_the_trainer():
    from pipeline.mapping import from_fields
    from pipeline.policies.config import BakuArch, BakuConfig, TrainSettings

    train = TrainConfig(history=3, width=64, heads=2, dropout=0.0, steps=7, lr=1e-3)
    shapes = dict(kind="global", views=1, tokens=1, token_dim=8, proprio_dim=4, text_dim=8,
                  action_dim=4)  # fmt: skip
    arch = from_fields(BakuConfig, train, **shapes)
    assert [getattr(arch, f.name) for f in dataclasses.fields(BakuArch)] == [
        getattr(train, f.name) for f in dataclasses.fields(BakuArch)
    ]
    assert BakuConfig(**arch.as_dict()) == arch  # a checkpoint's `policy` reads back
    settings = from_fields(TrainSettings, train)
    assert dataclasses.asdict(settings) == {
        f.name: getattr(train, f.name) for f in dataclasses.fields(TrainSettings)
    }
    with pytest.raises(TypeError, match="kind"):
        from_fields(BakuConfig, train)


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("width", 30, "multiple of heads"),
        ("dropout", 1.0, "dropout"),
        ("steps", 0, "steps must be positive"),
        ("val_fraction", 1.0, "val_fraction"),
        ("threads", -1, "threads"),
    ],
)
def test_train_section_checks_every_part(key, value, match):
    with pytest.raises(ConfigError, match=match):
        from_mapping(TrainConfig, {key: value})
