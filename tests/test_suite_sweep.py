"""Several suites in one params file: `sweep.suites`, `--suite` and `evaluate.per_suite`."""

from __future__ import annotations

import pytest
import yaml

from pipeline.config import ConfigError, Params, from_mapping, load_params
from pipeline.errors import InputError

RENDER = {"metaworld": {"tasks": ["button-press"]}, "libero": {"tasks": ["k3-turn-on-the-stove"]}}


def params(**sections) -> Params:
    return from_mapping(Params, {"render": RENDER, **sections})


def test_each_suite_sets_the_stage_sections():
    p = params(sweep={"suites": ["metaworld", "libero"]},
               evaluate={"horizon": 200, "per_suite": {"libero": {"horizon": 300}}})  # fmt: skip
    libero, metaworld = p.for_suite("libero"), p.for_suite()
    assert (libero.encode.suite, libero.train.suite, libero.evaluate.suite) == ("libero",) * 3
    assert libero.evaluate.horizon == 300 and metaworld.evaluate.horizon == 200
    assert metaworld.evaluate.suite == "metaworld"  # the first of sweep.suites


def test_a_suite_outside_the_sweep_is_refused():
    with pytest.raises(InputError, match=r"'libero' is not in sweep.suites \['metaworld'\]"):
        params(sweep={"suites": ["metaworld"]}).for_suite("libero")


def test_a_swept_suite_needs_a_render_section():
    expected = r"suites \['robocasa'\].*render has \['libero', 'metaworld'\]"
    with pytest.raises(ConfigError, match=expected):
        params(sweep={"suites": ["metaworld", "robocasa"]})


@pytest.mark.parametrize(
    "override,match",
    [({"horizn": 3}, "horizn"), ({"horizon": 0}, "horizon must be positive"),
     ({"suite": "metaworld"}, "may not set")],
)  # fmt: skip
def test_per_suite_overrides_are_checked_at_load(override, match):
    with pytest.raises(ConfigError, match=match):
        params(evaluate={"per_suite": {"libero": override}})


def test_params_that_name_one_suite_per_section_still_load(tmp_path):
    """The layout before `sweep.suites`: `encode|train|evaluate.suite`, slot models unnamed."""
    path = tmp_path / "params.yaml"
    libero = {"suite": "libero"}
    old = {"render": RENDER, "encode": dict(libero), "train": dict(libero),
           "evaluate": dict(libero), "pretrain": {"slots": {"model": "dinosaur"}}}  # fmt: skip
    path.write_text(yaml.safe_dump(old))
    p = load_params(path)
    assert p.sweep.suites == ("libero",) and p.pretrain["slots"].suite == "libero"
    assert p.for_suite().evaluate.suite == "libero"
    old["sweep"] = {"suites": ["metaworld", "libero"]}
    path.write_text(yaml.safe_dump(old))
    assert load_params(path).sweep.suites == ("libero", "metaworld")  # the named one first
    old["encode"]["suite"] = "metaworld"
    path.write_text(yaml.safe_dump(old))
    with pytest.raises(ConfigError, match="name different suites"):
        load_params(path)
    old["sweep"]["suites"] = ["metaworld"]
    old["encode"]["suite"] = old["train"]["suite"] = old["evaluate"]["suite"] = "libero"
    path.write_text(yaml.safe_dump(old))
    expected = r"'libero', which is not in sweep.suites \['metaworld'\]"
    with pytest.raises(ConfigError, match=expected):
        load_params(path)


def test_a_slot_model_names_its_suite():
    with pytest.raises(ConfigError, match=r"pretrain \['slots'\]: name the suite"):
        params(pretrain={"slots": {"model": "dinosaur"}})
    model = params(pretrain={"slots": {"model": "dinosaur", "suite": "libero"}}).pretrain["slots"]
    assert model.suite == "libero"


def stage_names(folder, params: dict) -> list[str]:
    """`dvc stage list` of the repo's dvc.yaml under `params`."""
    import shutil
    import subprocess
    import sys

    from tests.conftest import REPO

    shutil.copy(REPO / "dvc.yaml", folder / "dvc.yaml")
    (folder / "params.yaml").write_text(yaml.safe_dump(params))
    dvc = [sys.executable, "-m", "dvc"]
    subprocess.run([*dvc, "init", "--no-scm", "-q"], cwd=folder, check=True)
    return subprocess.run([*dvc, "stage", "list", "--name-only"], cwd=folder, check=True,
                          capture_output=True, text=True).stdout.split()  # fmt: skip


def test_dvc_fans_every_stage_out_over_the_suites(tmp_path):
    """Two suites: each stage after render once per suite."""
    from tests.conftest import REPO

    two = yaml.safe_load((REPO / "params.yaml").read_text())
    two["render"]["libero"] = {"tasks": ["k3-turn-on-the-stove"]}
    two["sweep"].update(suites=["metaworld", "libero"], encoders=["efficientnet_lite0"], seeds=[0])
    two["sweep"]["slice"]["suites"] = ["so100"]  # each suite in one grid
    listed = stage_names(tmp_path, two)
    for suite in ("metaworld", "libero"):
        assert f"render@{suite}" in listed and f"encode@{suite}-efficientnet_lite0" in listed
        assert f"train@{suite}-efficientnet_lite0-0" in listed
        assert f"train_blind@{suite}-0" in listed
        assert f"evaluate@{suite}-efficientnet_lite0-0" in listed
        assert f"encode_slots@{suite}-videosaur" in listed
    assert "pretrain@videosaur" in listed and "report" in listed
    assert not any(name.startswith(("train_act@", "evaluate_act@")) for name in listed)


def test_act_encoders_add_act_stages_beside_bakus(tmp_path):
    from tests.conftest import REPO

    both = yaml.safe_load((REPO / "params.yaml").read_text())
    both["sweep"].update(encoders=["efficientnet_lite0", "kmeans_slots"], seeds=[0, 1],
                         act_encoders=["kmeans_slots"])  # fmt: skip
    listed = stage_names(tmp_path, both)
    assert {"train_act@metaworld-kmeans_slots-1", "evaluate_act@metaworld-kmeans_slots-0",
            "train@metaworld-kmeans_slots-1"} <= set(listed)  # fmt: skip
    assert "train_act@metaworld-efficientnet_lite0-0" not in listed


@pytest.mark.parametrize("sweep,train,match", [
    ({"encoders": ["efficientnet_lite0"], "act_encoders": ["resnet50"]}, {},
     "act_encoders must be"),
    ({"encoders": ["efficientnet_lite0"], "act_encoders": ["efficientnet_lite0"]},
     {"policy": "act"}, "train.policy must be baku"),
])  # fmt: skip
def test_act_encoders_are_checked(sweep, train, match):
    with pytest.raises(ConfigError, match=match):
        params(sweep=sweep, train=train, encoders={"efficientnet_lite0": {}})


def test_the_paper_profile_ingests_libero_90(tmp_path):
    from pipeline.profiles import profile_path

    paper = yaml.safe_load(profile_path("paper").read_text())
    assert load_params(profile_path("paper")).ingest["libero"].demos_per_task == 50
    listed = stage_names(tmp_path, paper)
    assert "ingest@libero" in listed and "render@libero" not in listed
    assert "evaluate@libero-videosaur_star-2" in listed and "render@metaworld" in listed


def test_the_pretraining_data_profile_runs_each_model_in_both_suites(tmp_path):
    from pipeline.profiles import profile_path

    listed = stage_names(tmp_path, yaml.safe_load(profile_path("pretraining-data").read_text()))
    for model in ("videosaur_bridge", "videosaur_mixture"):
        assert f"pretrain@{model}" in listed and f"encode_slots@libero-{model}" in listed
        assert f"evaluate@metaworld-{model}-2" in listed
    assert "encode@libero-videosaur_dinov2" in listed  # the released model, by its encoder


def test_policy_type_on_the_command_line_overrides_train_policy(tmp_path):
    """The train_act stage's `--policy-type act` with `sweep.act_encoders` set in params.yaml."""
    from pipeline.cli import with_policy

    base = params(sweep={"encoders": ["efficientnet_lite0"],
                         "act_encoders": ["efficientnet_lite0"]},
                  encoders={"efficientnet_lite0": {}})  # fmt: skip
    assert with_policy(base, "act").train.policy == "act"
    assert with_policy(base, None) is base
    with pytest.raises(ConfigError, match="--policy-type"):
        with_policy(base, "diffusion")
    # the train_act_slice stage: ACT encoders of the slice too
    sliced = params(sweep={"slice": {"suites": ["libero"], "encoders": ["efficientnet_lite0"],
                                     "act_encoders": ["efficientnet_lite0"]}},
                    encoders={"efficientnet_lite0": {}})  # fmt: skip
    assert with_policy(sliced, "act").for_suite("libero").train.policy == "act"


def test_the_slice_fans_out_its_own_smaller_grid(tmp_path):
    """MetaWorld on the main grid, LIBERO on the slice with fewer encoders and seeds."""
    from tests.conftest import REPO

    two = yaml.safe_load((REPO / "params.yaml").read_text())
    two["render"]["libero"] = {"tasks": ["k3-turn-on-the-stove"]}
    two["sweep"].update(encoders=["efficientnet_lite0", "kmeans_slots"], seeds=[0, 1])
    two["sweep"]["slice"] = {"suites": ["libero"], "encoders": ["efficientnet_lite0"],
                             "seeds": [0], "act_encoders": ["efficientnet_lite0"],
                             "act_suites": ["libero"]}  # fmt: skip
    listed = set(stage_names(tmp_path, two))
    assert {"train@metaworld-kmeans_slots-1", "train_blind@metaworld-1"} <= listed
    assert {"render@libero", "encode_slice@libero-efficientnet_lite0",
            "train_slice@libero-efficientnet_lite0-0", "train_blind_slice@libero-0",
            "evaluate_slice@libero-efficientnet_lite0-0", "evaluate_blind_slice@libero-0",
            "train_act_slice@libero-efficientnet_lite0-0",
            "evaluate_act_slice@libero-efficientnet_lite0-0"} <= listed  # fmt: skip
    libero = {name for name in listed if "libero" in name}
    assert not {n for n in libero if "kmeans" in n or n.endswith("-1") or "slots@" in n}
    assert not any(name.startswith(("encode@libero", "train@libero")) for name in listed)


def test_act_runs_in_the_slice_suites_act_suites_names(tmp_path):
    """The default's slice: ACT beside BAKU on SO-100, BAKU alone on LIBERO."""
    from tests.conftest import REPO

    listed = set(stage_names(tmp_path, yaml.safe_load((REPO / "params.yaml").read_text())))
    assert {"train_act_slice@so100-efficientnet_lite0-0",
            "evaluate_act_slice@so100-efficientnet_lite0-0",
            "evaluate_slice@libero-efficientnet_lite0-0"} <= listed  # fmt: skip
    assert not {n for n in listed if n.startswith(("train_act_slice@libero",
                                                    "evaluate_act_slice@libero"))}  # fmt: skip


@pytest.mark.parametrize("act_suites", [["metaworld"], ["libero", "libero"]])
def test_act_suites_outside_the_slice_are_refused(act_suites):
    with pytest.raises(ConfigError, match="act_suites must be suites of sweep.slice.suites"):
        params(sweep={"slice": {"suites": ["libero"], "encoders": ["efficientnet_lite0"],
                                "act_encoders": ["efficientnet_lite0"], "act_suites": act_suites}},
               encoders={"efficientnet_lite0": {}})  # fmt: skip


def test_a_slice_suite_is_one_of_the_suites_stages_take():
    p = params(sweep={"suites": ["metaworld"], "slice": {"suites": ["libero"]}})
    assert p.for_suite("libero").evaluate.suite == "libero"
    assert p.sweep.all_suites == ("metaworld", "libero")
    expected = r"'so100' is not in sweep.suites \['metaworld'\] or sweep.slice.suites \['libero'\]"
    with pytest.raises(InputError, match=expected):
        p.for_suite("so100")


@pytest.mark.parametrize("sweep,match", [
    ({"suites": ["metaworld"], "slice": {"suites": ["metaworld"]}}, r"in both sweep.suites"),
    ({"slice": {"suites": ["libero"], "encoders": ["videosaur"]}},
     r"sweep.slice.encoders \['videosaur'\] are not under `encoders:`"),
    ({"slice": {"suites": ["libero"], "encoders": ["efficientnet_lite0"],
                "act_encoders": ["kmeans_slots"]}}, r"sweep.slice: act_encoders must be"),
    ({"slice": {"suites": ["libero"], "seeds": []}}, r"sweep.slice: seeds must name"),
    ({"slice": {"suites": ["robocasa"]}}, r"suites \['robocasa'\] .* have no render or ingest"),
    ({"slice": {"suites": ["libero"], "encoders": ["efficientnet_lite0", "efficientnet_lite0"]}},
     r"must not repeat"),
])  # fmt: skip
def test_a_bad_slice_is_refused_at_load(sweep, match):
    with pytest.raises(ConfigError, match=match):
        params(sweep=sweep, encoders={"efficientnet_lite0": {}},
               pretrain={"videosaur": {"model": "videosaur", "suite": "metaworld"}})  # fmt: skip


def test_act_in_a_slice_needs_baku_as_the_main_policy():
    with pytest.raises(ConfigError, match="train.policy must be baku"):
        params(sweep={"slice": {"suites": ["libero"], "encoders": ["efficientnet_lite0"],
                                "act_encoders": ["efficientnet_lite0"], "act_suites": ["libero"]}},
               encoders={"efficientnet_lite0": {}}, train={"policy": "act"})  # fmt: skip


def test_the_three_suites_profile_is_the_default_plus_its_slice(tmp_path):
    """The profile is the default with k-means slots added to the slice's encoders, ACT on LIBERO
    too, and LIBERO rolled out under every condition; everything else is the default's, so the
    profile cannot drift from params.yaml."""
    from pipeline.profiles import profile_path
    from tests.conftest import REPO

    default = yaml.safe_load((REPO / "params.yaml").read_text())
    three = yaml.safe_load(profile_path("three-suites").read_text())
    assert three["sweep"]["slice"]["suites"] == default["sweep"]["slice"]["suites"]
    assert "libero" in default["sweep"]["slice"]["suites"] and "libero" in default["render"]
    assert three["sweep"]["slice"].pop("encoders") == ["efficientnet_lite0", "kmeans_slots"]
    assert default["sweep"]["slice"].pop("encoders") == ["efficientnet_lite0"]
    assert three["sweep"]["slice"].pop("act_suites") == ["libero", "so100"]
    assert default["sweep"]["slice"].pop("act_suites") == ["so100"]
    assert "conditions" not in three["evaluate"]["per_suite"]["libero"]  # all of them
    assert default["evaluate"]["per_suite"]["libero"]["conditions"] != default["evaluate"][
        "conditions"]  # fmt: skip
    three["evaluate"]["per_suite"].pop("libero")
    default["evaluate"]["per_suite"].pop("libero")
    assert three == default
    listed = set(stage_names(tmp_path, yaml.safe_load(profile_path("three-suites").read_text())))
    assert {"evaluate_slice@libero-kmeans_slots-0", "evaluate_act_slice@so100-efficientnet_lite0-0",
            "evaluate@metaworld-videosaur-2"} <= listed  # fmt: skip
