"""Every suite's control rate, recorded in each demo store and used by the LeRobot export."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from pipeline.config import RenderConfig
from pipeline.demos.render import render_request
from pipeline.envs import SUITES
from pipeline.errors import InputError
from pipeline.lerobot.export import store_fps

KNOWN = {"metaworld": 80, "libero": 20, "so100": 50}  # from each simulator's step and substeps


@pytest.mark.parametrize("suite", SUITES.names())
def test_each_suite_records_its_own_control_rate(suite):
    found = SUITES.get(suite)
    assert found.fps > 0
    if suite in KNOWN:
        assert found.fps == KNOWN[suite]
    tasks = found.tasks()[:1]
    request = render_request(suite, RenderConfig(tasks=tasks, cameras=found.cameras[:1]), tasks)
    assert request["fps"] == found.fps
    assert store_fps(SimpleNamespace(request=request, path="s")) == found.fps


def test_a_store_without_a_rate_takes_its_suites_or_is_refused():
    assert store_fps(SimpleNamespace(request={"suite": "so100"}, path="s")) == 50
    with pytest.raises(InputError, match="records no control rate.*'lerobot'.*--fps"):
        store_fps(SimpleNamespace(request={"suite": "lerobot"}, path="s"))
