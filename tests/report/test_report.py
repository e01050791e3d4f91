"""Report tables on hand-made summaries, and the report files."""

from __future__ import annotations

import json

import pytest

from pipeline.report.build import build_report
from pipeline.report.tables import (
    environment_table,
    generalization_table,
    markdown,
    per_task_table,
    seed_scores,
)


def summary(encoder, seed, ids, easy, hard, tex, light):
    def entry(v):
        return {"success": v, "per_task": {"a": v, "b": v}, "episodes": 4, "ci95": [0, 1]}

    return {"encoder": encoder, "seed": seed, "conditions": {
        "id": entry(ids), "distractors-easy": entry(easy), "distractors-hard": entry(hard),
        "textures": entry(tex), "lighting": entry(light)}}  # fmt: skip


def write_summaries(root, runs):
    """One `<encoder>/<seed>/summary.json` per (encoder, seed, success in every condition)."""
    for encoder, seed, v in runs:
        folder = root / encoder / str(seed)
        folder.mkdir(parents=True)
        (folder / "summary.json").write_text(json.dumps(summary(encoder, seed, v, v, v, v, v)))


def test_columns_follow_the_paper():
    scores = seed_scores(summary("x", 0, 1.0, 0.8, 0.4, 0.5, 0.9))
    assert scores["Distractors"] == pytest.approx(0.6)
    assert scores["Overall"] == pytest.approx((0.6 + 0.5 + 0.9) / 3)
    assert scores["ID"] == 1.0


def test_mean_and_std_over_seeds_and_markdown():
    runs = {"slots": [summary("slots", 0, 1.0, 1, 1, 1, 1), summary("slots", 1, 0.5, 1, 1, 1, 1)],
            "blind": [summary("blind", 0, 0.2, 0, 0, 0, 0)]}  # fmt: skip
    table = generalization_table(runs)
    assert table["slots"]["ID"] == pytest.approx((0.75, 0.25))
    md = markdown(table, ["ID"])
    assert "**0.75 ± 0.25**" in md and "0.20 ± 0.00" in md
    assert per_task_table(runs)["blind"]["a"] == (0.2, 0.0)


def test_environment_table_averages_suites():
    metaworld = {"slots": {"ID": (1.0, 0.0)}, "blind": {"ID": (0.2, 0.1)}}
    libero = {"slots": {"ID": (0.6, 0.1)}}
    table = environment_table({"metaworld": metaworld, "libero": libero})
    assert table["slots"]["MetaWorld"] == (1.0, 0.0) and table["slots"]["LIBERO-90"] == (0.6, 0.1)
    assert table["slots"]["Average"][0] == pytest.approx(0.8)
    assert "Average" not in table["blind"]  # not run on every suite: no average
    assert "Average" not in environment_table({"metaworld": metaworld})["slots"]


def test_report_files(tmp_path):
    root = tmp_path / "eval"
    write_summaries(root, [("global", 0, 1.0), ("global", 1, 0.9), ("blind", 0, 0.4)])
    galleries = []
    for model in ("dinosaur", "videosaur"):
        (tmp_path / "slots" / model).mkdir(parents=True)
        galleries.append(tmp_path / "slots" / model / "masks.png")
        some_bytes = (tmp_path / "eval" / "global" / "0" / "summary.json").read_bytes()
        galleries[-1].write_bytes(some_bytes)
    metrics = build_report({"metaworld": root}, tmp_path / "report", galleries, "test")
    assert metrics["metaworld"]["global"]["ID"] == pytest.approx(0.95)
    html = (tmp_path / "report" / "report.html").read_text()
    assert "data:image/png;base64," in html and "<table>" in html and "://" not in html
    md = (tmp_path / "report" / "report.md").read_text()
    for model in ("dinosaur", "videosaur"):  # galleries of the same file name keep both
        assert f"![{model}-masks]({model}-masks.png)" in md
    assert "| global |" in md and "| encoder | MetaWorld |" in md


def _segmentation(model, learned, kmeans):
    return {"model": model, "seed": 1, "n_slots": 8, "precision": "float32",
            "learned": {"fg_ari": learned[0], "mbo": learned[1]},
            "kmeans": {"fg_ari": kmeans[0], "mbo": kmeans[1]},
            "oracle": {"fg_ari": 0.9, "mbo": 0.8}}  # fmt: skip


def test_slot_models_table_beside_their_policies(tmp_path):
    from pipeline.report.slot_models import load_slot_scores

    root = tmp_path / "eval"
    write_summaries(root, [("global", 0, 1.0), ("videosaur", 0, 0.5), ("videosaur", 1, 0.7)])
    models = tmp_path / "slots"
    for name, record in [
        ("videosaur", _segmentation("videosaur", (0.357, 0.25), (0.229, 0.282))),
        ("dinosaur", _segmentation("dinosaur", (0.1, 0.3), (0.2, 0.2))),
        ("unscored", {"note": "no held-out frames with segmentation"}),
    ]:
        (models / name).mkdir(parents=True)
        (models / name / "segmentation.json").write_text(json.dumps(record))
    scores = load_slot_scores(models)
    assert sorted(scores) == ["dinosaur", "videosaur"]  # a run that scored nothing has no row
    build_report({"metaworld": root}, tmp_path / "report", [], "test", slot_scores=scores)
    md = (tmp_path / "report" / "report.md").read_text()
    section = md.split("## Slot models")[1].split("\n## ")[0]
    rows = {line.split(" | ")[0].strip("| "): line for line in section.splitlines()
            if line.startswith(("| videosaur", "| dinosaur"))}  # fmt: skip
    assert "| slot model | run | FG-ARI | mBO |" in md and "MetaWorld Overall" in md
    # bold where the model beats k-means; its policies' success beside it; none where not run
    assert "| **0.357** | 0.250 | 0.229 / 0.282 |" in rows["videosaur"]
    assert rows["videosaur"].endswith("| 0.60 ± 0.10 | 0.60 ± 0.10 |")
    assert "| 0.100 | **0.300** |" in rows["dinosaur"] and rows["dinosaur"].endswith("| – | – |")
    assert "seed 1, 8 slots, float32" in rows["videosaur"]
    html = (tmp_path / "report" / "report.html").read_text()
    assert "Slot models: held-out segmentation" in html and "<b>0.357</b>" in html


def test_a_damaged_segmentation_file_is_named(tmp_path):
    from pipeline.errors import InputError
    from pipeline.report.slot_models import load_slot_scores

    (tmp_path / "videosaur").mkdir()
    (tmp_path / "videosaur" / "segmentation.json").write_text('{"learned": {"fg_ari": 0.3')
    with pytest.raises(InputError, match="videosaur/segmentation.json is not a JSON object"):
        load_slot_scores(tmp_path)


def test_no_slot_models_no_table(tmp_path):
    write_summaries(tmp_path / "eval", [("global", 0, 1.0)])
    build_report({"metaworld": tmp_path / "eval"}, tmp_path / "report", [], "test")
    assert "Slot models" not in (tmp_path / "report" / "report.md").read_text()


def test_no_evaluations_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="run the evaluate stages"):
        build_report({"metaworld": tmp_path}, tmp_path / "r", [], "x")


def test_one_report_covers_every_suite(tmp_path):
    values = {"metaworld": {"global": 1.0, "blind": 0.5}, "libero": {"global": 0.6, "blind": 0.4}}
    roots = {}
    for suite, by_encoder in values.items():
        roots[suite] = tmp_path / "eval" / suite
        write_summaries(roots[suite], [(e, 0, v) for e, v in by_encoder.items()])
    metrics = build_report(roots, tmp_path / "report", [], "two suites")
    assert metrics["libero"]["global"]["ID"] == pytest.approx(0.6)
    assert metrics["metaworld"]["blind"]["Overall"] == pytest.approx(0.5)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| encoder | MetaWorld | LIBERO-90 | Average |" in md
    assert "| global | **1.00 ± 0.00** | **0.60 ± 0.00** | **0.80** |" in md
    for title in ("MetaWorld", "LIBERO-90"):
        assert f"## {title}: generalization" in md and f"## {title}: in-distribution" in md
    assert (tmp_path / "report" / "libero-generalization.png").is_file()


def test_the_header_gives_each_suite_its_own_seed_count(tmp_path):
    """A slice suite sweeps fewer seeds than the main grid; the header must not claim the
    main grid's count for it."""
    roots = {"metaworld": tmp_path / "eval" / "metaworld", "so100": tmp_path / "eval" / "so100"}
    write_summaries(roots["metaworld"], [("global", 0, 1.0), ("global", 1, 0.5)])
    write_summaries(roots["so100"], [("global", 0, 0.2)])
    build_report(roots, tmp_path / "report", [], "main grid and slice")
    header = (tmp_path / "report" / "report.md").read_text().splitlines()[2]
    assert "metaworld: up to 2 seed(s) per encoder, 4 in-distribution episodes per seed" in header
    assert "so100: up to 1 seed(s) per encoder, 4 in-distribution episodes per seed" in header


def test_a_suite_without_evaluations_is_named(tmp_path):
    (tmp_path / "metaworld" / "global" / "0").mkdir(parents=True)
    (tmp_path / "metaworld" / "global" / "0" / "summary.json").write_text(
        json.dumps(summary("global", 0, 1, 1, 1, 1, 1))
    )
    roots = {"metaworld": tmp_path / "metaworld", "libero": tmp_path / "libero"}
    with pytest.raises(FileNotFoundError, match="libero"):
        build_report(roots, tmp_path / "r", [], "x")
