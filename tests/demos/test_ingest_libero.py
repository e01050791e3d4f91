"""`manirep ingest libero`: LIBERO's HDF5 layout in, a demo store out, and bad files refused.

The released files cannot be downloaded here; the tests write files in exactly their layout from
real LIBERO rollouts (the scripted expert), with the recorded scene's asset paths rewritten to
another machine's, as the released files have them.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from pipeline.demos.ingest_libero import ingest_libero, map_assets
from pipeline.demos.reader import DemoStore
from pipeline.envs.base import RenderSettings
from pipeline.envs.libero import LiberoEnv
from pipeline.errors import InputError

TASK = "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet"
SETTINGS = RenderSettings(("agentview",), 32, 32, "fast", segmentation=True)
ELSEWHERE = "recorded-elsewhere/LIBERO/libero/libero/assets/"  # as another checkout spells them


def recorded_xml(env: LiberoEnv) -> str:
    """The scene's MJCF as recorded: the fixtures where this episode's reset put them (LIBERO
    saves the live model), LIBERO's assets under another machine's path."""
    import xml.etree.ElementTree as ET

    from pipeline.envs.libero_tasks import libero_path

    root = ET.fromstring(env.raw.model.get_xml())
    for body in root.find("worldbody").findall("body"):
        if body.get("name", "").endswith("_main"):
            pos = env.model.body(body.get("name")).pos
            body.set("pos", " ".join(repr(float(v)) for v in pos))
    return ET.tostring(root, encoding="unicode").replace(
        str(libero_path("assets")) + "/", ELSEWHERE
    )


def write_demo_file(path, episodes: int = 2, steps: int = 30) -> list[np.ndarray]:
    """A `<task>_demo.hdf5` in LIBERO's layout, from expert rollouts; returns the states."""
    env = LiberoEnv(TASK, SETTINGS)
    recorded = []
    try:
        with h5py.File(path, "w") as f:
            data = f.create_group("data")
            data.attrs["problem_info"] = json.dumps(
                {"problem_name": "libero_kitchen_tabletop_manipulation",
                 "language_instruction": "close the top drawer of the cabinet"})  # fmt: skip
            data.attrs["env_args"] = json.dumps({"env_name": "LIBERO", "type": 1})
            data.attrs["bddl_file_content"] = "(define ...)"
            for i in range(episodes):
                state = env.reset(i)
                gripper = env.raw.robots[0].gripper
                gripper.current_action = np.zeros(gripper.dof)  # a recording starts after a reset
                nq, nv = env.raw.manirep_base_dofs
                flat = lambda nq=nq, nv=nv: np.concatenate(  # noqa: E731
                    [[env.data.time], env.data.qpos[:nq], env.data.qvel[:nv]])  # fmt: skip
                states, actions = [], []
                for _ in range(steps):
                    action = env.expert_action(state)
                    states.append(flat())
                    actions.append(action)
                    state = env.step(action).state
                demo = data.create_group(f"demo_{i}")
                demo.attrs["model_file"] = recorded_xml(env)
                demo.attrs["init_state"] = states[0]
                demo.create_dataset("states", data=np.array(states))
                demo.create_dataset("actions", data=np.array(actions))
                demo.create_dataset("rewards", data=np.zeros(steps))
                demo.create_dataset("dones", data=np.arange(steps) == steps - 1)
                recorded.append(np.array(states))
    finally:
        env.close()
    return recorded


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("libero_hdf5")
    states = write_demo_file(folder / f"{TASK}_demo.hdf5")
    return folder, states


def test_assets_are_mapped_onto_the_installed_packages():
    from pipeline.envs.libero_tasks import libero_path

    xml = f'<mesh file="{ELSEWHERE}stable_scanned_objects/x.msh"/>'
    assert map_assets(xml) == f'<mesh file="{libero_path("assets")}/stable_scanned_objects/x.msh"/>'


def test_ingest_re_renders_every_recorded_state(demo_dir, tmp_path):
    folder, states = demo_dir
    report = ingest_libero(folder, tmp_path / "store", SETTINGS, progress=False)
    store = DemoStore(tmp_path / "store")
    assert store.suite == "libero" and store.tasks == (TASK,)
    assert store.n_episodes == 2 and store.n_frames == sum(len(s) for s in states)
    assert store.array("frames/agentview")[0].shape == (32, 32, 3)
    assert store.array("seg/agentview")[:].max() > 2
    stored = store.array("state")[: len(states[0])]
    np.testing.assert_array_equal(stored[:, : states[0].shape[1]], states[0])
    assert store.episodes["instruction"][0] == "close the top drawer of the cabinet"
    (drift,) = report.tasks
    assert drift.demos == 2 and drift.steps == 60
    # the recording was made here, so replaying its actions in the recorded scene reproduces it
    assert max(drift.max_qpos_error) < 1e-6


def test_a_truncated_file_is_refused_before_any_work(demo_dir, tmp_path):
    folder, _ = demo_dir
    source = (folder / f"{TASK}_demo.hdf5").read_bytes()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / f"{TASK}_demo.hdf5").write_bytes(source[: len(source) // 3])
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        ingest_libero(bad, tmp_path / "store", SETTINGS, progress=False)
    assert not (tmp_path / "store").exists()


def test_another_layout_and_unknown_tasks_are_refused(tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    with h5py.File(other / f"{TASK}_demo.hdf5", "w") as f:
        f.create_dataset("observations", data=np.zeros(3))
    with pytest.raises(InputError, match=r"no /data group .*\['observations'\]"):
        ingest_libero(other, tmp_path / "s1", SETTINGS, progress=False)
    with h5py.File(other / f"{TASK}_demo.hdf5", "w") as f:
        f.create_group("data/demo_0").create_dataset("actions", data=np.zeros((3, 7)))
    with pytest.raises(InputError, match=r"demo_0 has no \['states'\]"):
        ingest_libero(other, tmp_path / "s2", SETTINGS, progress=False)
    unknown = tmp_path / "unknown"
    unknown.mkdir()
    (unknown / "KITCHEN_SCENE99_fly_demo.hdf5").write_bytes(b"")
    with pytest.raises(InputError, match="unknown LIBERO-90 task"):
        ingest_libero(unknown, tmp_path / "s3", SETTINGS, progress=False)
    with pytest.raises(InputError, match="unknown LIBERO camera"):
        ingest_libero(
            unknown, tmp_path / "s4", RenderSettings(("corner2",), 32, 32), progress=False
        )


def test_the_ingest_stage_reads_its_section(demo_dir, tmp_path, monkeypatch):
    """`ingest@libero` (no --src): every setting from `ingest.libero`, tasks by alias."""
    import yaml
    from typer.testing import CliRunner

    from pipeline.cli import app

    folder, _ = demo_dir
    monkeypatch.chdir(tmp_path)
    section = {"src": str(folder), "tasks": ["k10-close-the-top-drawer-of-the-cabinet"],
               "demos_per_task": 1, "resolution": [24, 24], "check_replay": False}  # fmt: skip
    params = {"render": {"metaworld": {"tasks": ["button-press"]}}, "ingest": {"libero": section},
              "sweep": {"suites": ["metaworld", "libero"]}}  # fmt: skip
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    runner = CliRunner()
    args = ["ingest", "libero", "--out", "data/demos/libero", "--previews", "previews"]
    result = runner.invoke(app, [*args, "--no-progress"])
    assert result.exit_code == 0, result.output
    store = DemoStore(tmp_path / "data/demos/libero")
    assert store.tasks == (TASK,) and store.n_episodes == 1
    assert store.array("frames/agentview")[0].shape == (24, 24, 3)
    assert list((tmp_path / "previews").glob("*.png"))
    section["tasks"] = ["k3-turn-on-the-stove"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    result = runner.invoke(app, ["ingest", "libero", "--out", "other", "--no-progress"])
    assert result.exit_code == 2
    assert "no demonstration file for ['KITCHEN_SCENE3_turn_on_the_stove']" in result.output
    assert TASK in result.output and not (tmp_path / "other").exists()


def test_a_suite_is_rendered_or_ingested_not_both():
    from pipeline.config import ConfigError, Params, from_mapping

    both = {"render": {"libero": {"tasks": ["k3-turn-on-the-stove"]}},
            "ingest": {"libero": {"src": "data/sources/libero_90"}}}  # fmt: skip
    with pytest.raises(ConfigError, match=r"\['libero'\] are under both `render:` and `ingest:`"):
        from_mapping(Params, both)
    with pytest.raises(ConfigError, match="src must name the folder"):
        from_mapping(Params, {"ingest": {"libero": {"src": ""}}})
