"""Paired bootstrap differences against a reference, intervals, and the report's new table."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.config import ReportConfig
from pipeline.errors import InputError
from pipeline.report.build import build_report
from pipeline.report.paired import (
    AGREED_MARK,
    compare_to_reference,
    difference_markdown,
    median_width_ratio,
    pair_up,
    paired_differences,
    success_intervals,
)

CONDITIONS = ("id", "distractors-easy", "textures", "lighting")


def rows(encoder, success, tasks=("a", "b"), conditions=CONDITIONS, seeds=(0, 1), n=10):
    """Episode rows in the evaluate stage's layout; success(task, condition, seed, i) -> bool."""
    return [
        {"task": t, "index": i, "seed": 100 + i, "condition": c, "condition_value": f"{c}-{i}",
         "success": bool(success(t, c, s, i)), "steps": 5, "seconds": 0.1,
         "encoder": encoder, "policy_seed": s}
        for t in tasks for c in conditions for s in seeds for i in range(n)
    ]  # fmt: skip


def test_paired_bootstrap_covers_a_known_difference():
    rng = np.random.default_rng(1234)
    hits = 0
    for _ in range(200):
        # the reference succeeds with p=0.5, the encoder with p=0.65: a difference of 0.15
        u = {key: rng.random() for key in [(t, c, s, i) for t in "ab" for c in CONDITIONS
                                            for s in (0, 1) for i in range(15)]}  # fmt: skip
        ref = rows("ref", lambda *k, u=u: u[k] < 0.5, n=15)
        enc = rows("enc", lambda *k, u=u: u[k] < 0.65, n=15)
        found = paired_differences(
            pair_up("enc", enc, "ref", ref), 0.95, 400, seed=int(rng.integers(1 << 30))
        )
        interval = found["ID"].difference
        hits += interval.lo <= 0.15 <= interval.hi
    assert 0.88 <= hits / 200 <= 0.99


def test_paired_intervals_are_narrower_on_correlated_outcomes():
    latent = np.random.default_rng(0).random((2, 100))  # a scene's difficulty, shared
    ref = rows("ref", lambda t, c, s, i: latent[s, i] < 0.5, tasks=("a",), conditions=("id",),
               n=100)  # fmt: skip
    enc = rows("enc", lambda t, c, s, i: latent[s, i] < 0.6, tasks=("a",), conditions=("id",),
               n=100)  # fmt: skip
    found = paired_differences(pair_up("enc", enc, "ref", ref), 0.95, 2000)["ID"]
    assert found.difference.value == pytest.approx(0.1, abs=0.05)
    assert found.width_ratio < 0.6


def test_columns_weight_conditions_and_tasks_as_the_tables_do():
    ref = rows("ref", lambda t, c, s, i: False)
    enc = rows("enc", lambda t, c, s, i: c == "textures" or (c == "id" and t == "a"))
    found = paired_differences(pair_up("enc", enc, "ref", ref), 0.95, 200)
    assert found["ID"].difference.value == pytest.approx(0.5)
    assert found["Textures"].difference.value == pytest.approx(1.0)
    assert found["Overall"].difference.value == pytest.approx(1 / 3)
    assert found["Textures"].p_improvement == pytest.approx(1.0)
    assert found["Distractors"].p_improvement == pytest.approx(0.5)  # all ties
    assert found["Textures"].excludes_zero and not found["Distractors"].excludes_zero


def test_unpaired_episodes_are_refused():
    ref = rows("ref", lambda *k: True, seeds=(0,))
    enc = rows("enc", lambda *k: True, seeds=(0, 1))
    with pytest.raises(InputError, match=r"80 of enc's 160 episodes have no ref episode.*e\.g\."):
        compare_to_reference({"ref": ref, "enc": enc}, "ref", 0.95, 200)
    redrawn = [{**r, "condition_value": "other"} for r in rows("enc", lambda *k: True, seeds=(0,))]
    with pytest.raises(InputError, match="another scene"):
        pair_up("enc", redrawn, "ref", ref)
    assert compare_to_reference({"enc": enc}, "ref", 0.95, 200) is None


def test_report_config_is_checked():
    with pytest.raises(InputError, match="confidence"):
        ReportConfig(confidence=1.5)
    with pytest.raises(InputError, match="resamples"):
        ReportConfig(resamples=10)


def write_eval(root, encoder, seed, episodes):
    folder = root / encoder / str(seed)
    folder.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episodes), folder / "episodes.parquet")
    conditions = {}
    for c in CONDITIONS:
        picked = [r for r in episodes if r["condition"] == c]
        per_task = {
            t: float(np.mean([r["success"] for r in picked if r["task"] == t])) for t in "ab"
        }
        conditions[c] = {"success": float(np.mean(list(per_task.values()))), "per_task": per_task,
                         "episodes": len(picked), "ci95": [0, 1]}  # fmt: skip
    (folder / "summary.json").write_text(json.dumps({"encoder": encoder, "seed": seed,
                                                     "conditions": conditions}))  # fmt: skip


def two_encoder_report(tmp_path):
    """A report of `global` (3 of 10 succeed) and `slots` (9 of 10), 2 seeds; its metrics."""
    root = tmp_path / "eval"
    for seed in (0, 1):
        write_eval(root, "global", seed, rows("global", lambda t, c, s, i: i < 3, seeds=(seed,)))
        write_eval(root, "slots", seed, rows("slots", lambda t, c, s, i: i < 9, seeds=(seed,)))
    settings = ReportConfig(reference="global", resamples=200)
    return build_report({"metaworld": root}, tmp_path / "report", [], "test", settings=settings)


def test_report_builds_the_difference_table(tmp_path):
    metrics = two_encoder_report(tmp_path)
    root = tmp_path / "eval"
    slots = metrics["metaworld"]["difference_vs_reference"]["encoders"]["slots"]
    assert slots["ID"]["difference"] == pytest.approx(0.6) and slots["ID"]["lo"] > 0
    assert slots["ID"]["p_improvement"] == pytest.approx(0.8)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## MetaWorld: difference vs global on paired episodes" in md
    assert "| slots | **+0.60 [" in md and "P=0.80**" in md
    assert "## MetaWorld: generalization (mean ± std over seeds)" in md  # the paper's table stays
    assert "![metaworld-difference](metaworld-difference.png)" in md
    assert (tmp_path / "report" / "metaworld-generalization.png").is_file()
    html = (tmp_path / "report" / "report.html").read_text()
    assert "<b>+0.60 [" in html
    skipped = build_report({"metaworld": root}, tmp_path / "r2", [], "test",
                           settings=ReportConfig("blind"))  # fmt: skip
    assert skipped["metaworld"]["difference_vs_reference"]["skipped"]
    assert (
        "No episodes of the reference encoder blind" in (tmp_path / "r2" / "report.md").read_text()
    )


def test_the_report_compares_act_with_baku_on_each_representation(tmp_path):
    """Rows `<encoder>+act` get their own table: ACT minus BAKU on the same features, paired."""
    root = tmp_path / "eval"
    for row, cutoff in [("global", 3), ("global+act", 8), ("slots", 9), ("slots+act", 9)]:
        write_eval(root, row, 0, rows(row, lambda t, c, s, i, k=cutoff: i < k, seeds=(0,)))
    settings = ReportConfig(reference="global", resamples=200)
    metrics = build_report({"metaworld": root}, tmp_path / "report", [], "test", settings=settings)
    act = metrics["metaworld"]["difference_vs_baku"]["act"]
    assert set(act) == {"global", "slots"}
    assert act["global"]["ID"]["difference"] == pytest.approx(0.5) and act["global"]["ID"]["lo"] > 0
    assert act["slots"]["Overall"]["difference"] == 0.0
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## MetaWorld: ACT minus BAKU on the same representation" in md
    assert "| global | **+0.50 [" in md
    assert (tmp_path / "report" / "metaworld-act-vs-baku.png").is_file()
    assert "global+act" in metrics["metaworld"]  # also a row of the tables, against the reference


def test_the_unpaired_interval_of_correlated_outcomes_is_wider():
    latent = np.random.default_rng(0).random((2, 2, 2, 40))  # task, condition, seed, rollout
    index = {(t, c, s, i): latent[ti, ci, s, i] for ti, t in enumerate("ab")
             for ci, c in enumerate(CONDITIONS[:2]) for s in (0, 1) for i in range(40)}  # fmt: skip
    ref = rows("ref", lambda *k: index.get(k, 0.0) < 0.4, n=40)
    enc = rows("enc", lambda *k: index.get(k, 0.0) < 0.6, n=40)
    found = paired_differences(pair_up("enc", enc, "ref", ref), 0.95, 1000)
    cell = found["ID"]
    assert cell.unpaired.value == pytest.approx(cell.difference.value)
    assert cell.width_ratio < 0.8
    assert median_width_ratio({"enc": found}) < 0.8


def test_cells_without_any_spread_are_left_out_of_the_width_ratio():
    ref = rows("ref", lambda *k: True)
    enc = rows("enc", lambda *k: True)  # every episode alike: no interval has width
    found = paired_differences(pair_up("enc", enc, "ref", ref), 0.95, 200)
    assert median_width_ratio({"enc": found}) is None


def wilson_upper_of_none(n: int, z: float = 1.959964) -> float:
    """The 95% Wilson score upper bound of 0 successes in n: z^2 / (n + z^2)."""
    return z * z / (n + z * z)


def test_a_row_that_never_succeeds_gets_a_wilson_bound_not_a_point():
    """0 of 20 in every stratum: resampling has no spread, so the interval is [0, u], u the
    Wilson bound of 0 in 10 (each stratum: 2 seeds x the same 10 scenes; a scene is the unit);
    a row with spread keeps its bootstrap interval."""
    columns, tasks = success_intervals(rows("never", lambda *k: False), 0.95, 200)
    for interval in [*columns.values(), *tasks.values()]:
        assert interval.agreed and interval.value == 0.0 and interval.lo == 0.0
        assert interval.hi == pytest.approx(wilson_upper_of_none(10))
    always, _ = success_intervals(rows("always", lambda *k: True), 0.95, 200)
    assert always["ID"].lo == pytest.approx(1 - wilson_upper_of_none(10)) and always["ID"].hi == 1
    mixed, _ = success_intervals(rows("mixed", lambda t, c, s, i: i < 5), 0.95, 200)
    assert not mixed["ID"].agreed and 0 < mixed["ID"].lo < 0.5 < mixed["ID"].hi < 1


def test_ties_on_every_pair_bound_the_difference_by_the_share_of_unseen_discordant_pairs():
    """Both rows alike on every pair (successes and failures mixed): the paired difference is 0
    with no bootstrap spread; it gets [-u, +u], is marked in the table, and counts as no width
    against the unpaired interval, which does have spread."""
    same = rows("ref", lambda t, c, s, i: i % 2 == 0)
    found = paired_differences(pair_up("enc", rows("enc", lambda t, c, s, i: i % 2 == 0),
                                       "ref", same), 0.95, 400)  # fmt: skip
    cell = found["ID"].difference
    u = wilson_upper_of_none(10)
    assert cell.agreed and cell.value == 0.0
    assert (cell.lo, cell.hi) == (pytest.approx(-u), pytest.approx(u))
    assert not found["ID"].excludes_zero and found["ID"].width_ratio == 0.0
    assert found["ID"].unpaired.hi > found["ID"].unpaired.lo
    md = difference_markdown({"enc": found}, ["ID"])
    assert f"+0.00 [{-u:+.2f}, {u:+.2f}]{AGREED_MARK}; P=0.50" in md


def test_a_difference_won_on_every_pair_keeps_a_lower_bound_below_one():
    ref = rows("ref", lambda *k: False)
    enc = rows("enc", lambda t, c, s, i: c == "textures")
    found = paired_differences(pair_up("enc", enc, "ref", ref), 0.95, 200)
    u = wilson_upper_of_none(10)
    textures = found["Textures"].difference
    assert textures.agreed and textures.value == 1.0 and textures.hi == 1.0
    assert textures.lo == pytest.approx(1 - 2 * u) and found["Textures"].excludes_zero
    assert found["Overall"].difference.agreed  # its strata: all tied or all won
    assert found["Overall"].difference.lo == pytest.approx((1 - 2 * u - u - u) / 3)


def test_the_report_marks_cells_where_every_pair_agreed(tmp_path):
    root = tmp_path / "eval"
    write_eval(root, "global", 0, rows("global", lambda *k: False, seeds=(0,)))
    write_eval(root, "slots", 0, rows("slots", lambda t, c, s, i: c == "id" and i < 4, seeds=(0,)))
    settings = ReportConfig(reference="global", resamples=200)
    metrics = build_report({"metaworld": root}, tmp_path / "report", [], "test", settings=settings)
    cells = metrics["metaworld"]["difference_vs_reference"]["encoders"]["slots"]
    assert cells["Textures"]["agreed"] and not cells["ID"]["agreed"]
    assert cells["Textures"]["hi"] == pytest.approx(wilson_upper_of_none(10), abs=1e-4)
    md = (tmp_path / "report" / "report.md").read_text()
    assert f"]{AGREED_MARK}; P=0.50" in md and "Wilson score bound" in md


def test_the_readme_block_comes_from_the_report(tmp_path):
    from pipeline.report.summary import BEGIN, END, splice

    two_encoder_report(tmp_path)
    block = (tmp_path / "report" / "summary.md").read_text()
    assert block.startswith("MetaWorld, ") and "| slots | **+0.60 [" in block
    assert "Intervals resample the 2 policy seeds" in block
    readme = f"# title\n\n{BEGIN}\nold numbers\n{END}\nafter\n"
    spliced = splice(readme, block)
    assert "old numbers" not in spliced and block in spliced and spliced.endswith(f"{END}\nafter\n")
    with pytest.raises(InputError, match="results:begin"):
        splice("# no markers\n", block)
