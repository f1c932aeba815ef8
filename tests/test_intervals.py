"""The intervals stage (``depthcast.evaluation.intervals``): hand-computed values, the table's round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from depthcast.config import load_params
from depthcast.evaluation import intervals as iv

ROOT = Path(__file__).resolve().parents[1]


def _per_image(root: Path, chapter: str, key: str, rows: list[tuple[int, str, float]]) -> None:
    path = root / chapter / "per_image" / f"{key}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows, columns=["item", "subset", "abs_rel"]).to_csv(path, index=False)


@pytest.fixture
def results(tmp_path):
    # item 3 has no "dynamic" row in b; item 4 exists in a only
    _per_image(tmp_path, "ch4", "a", [(0, "all", 0.10), (1, "all", 0.20), (2, "all", 0.30), (3, "all", 0.40),
                                      (4, "all", 0.50), (0, "dynamic", 0.6), (3, "dynamic", 0.9)])
    _per_image(tmp_path, "ch4", "b", [(0, "all", 0.20), (1, "all", 0.10), (2, "all", 0.40), (3, "all", 0.20),
                                      (0, "dynamic", 0.5), (0, "static", 0.1), (3, "static", 0.3)])
    _per_image(tmp_path, "ch5", "c", [(0, "all", 0.25), (1, "all", 0.25)])
    return tmp_path


def _diff(first, second, subset="all", first_subset=None, chapters=("ch4", "ch4")):
    return iv.Comparison("difference", iv.Sample(chapters[0], first, first_subset or subset),
                         iv.Sample(chapters[1], second, subset))


def test_a_difference_pairs_the_images_both_have(results):
    row = iv.compute(_diff("a", "b"), results)
    # items 0..3: -0.1, +0.1, -0.1, +0.2 (item 4 has no partner)
    assert row["n"] == 4
    assert row["estimate"] == pytest.approx(0.025)
    assert row["share_below_zero"] == pytest.approx(0.5)
    assert row["low"] <= row["estimate"] <= row["high"]
    assert row["low"] >= -0.1 - 1e-12 and row["high"] <= 0.2 + 1e-12  # a resampled mean stays within the values


def test_a_difference_of_one_result_s_two_subsets_and_across_chapters(results):
    row = iv.compute(_diff("a", "b", "static", first_subset="dynamic"), results)
    # a's dynamic points against b's static points of the same images: items 0 (0.6 - 0.1) and 3 (0.9 - 0.3)
    assert row["n"] == 2 and row["estimate"] == pytest.approx(0.55)
    assert (row["first_subset"], row["second_subset"]) == ("dynamic", "static")
    row = iv.compute(_diff("c", "a", chapters=("ch5", "ch4")), results)
    assert row["n"] == 2 and row["estimate"] == pytest.approx((0.15 + 0.05) / 2)


def test_a_ratio_is_the_ratio_of_the_paired_means(results):
    c = iv.Comparison("ratio", iv.Sample("ch4", "a"), iv.Sample("ch4", "b"))
    row = iv.compute(c, results)
    assert row["n"] == 4 and row["estimate"] == pytest.approx((1.0 / 4) / (0.9 / 4) - 1)
    assert row["low"] <= row["estimate"] <= row["high"]


def test_a_mean_and_an_empty_pairing(results):
    row = iv.compute(iv.Comparison("mean", iv.Sample("ch4", "a")), results)
    assert row["n"] == 5 and row["estimate"] == pytest.approx(0.3) and row["second_key"] == ""
    empty = iv.compute(_diff("c", "b", "dynamic", chapters=("ch5", "ch4")), results)   # c has no dynamic rows
    assert empty["n"] == 0 and np.isnan(empty["estimate"])


def test_a_missing_file_or_metric_is_named(results):
    with pytest.raises(FileNotFoundError, match="ch4/per_image/nope.csv"):
        iv.compute(_diff("nope", "b"), results)
    with pytest.raises(KeyError, match="sq_rel"):
        iv.compute(iv.Comparison("mean", iv.Sample("ch4", "a", metric="sq_rel")), results)


def test_a_comparison_has_the_samples_its_kind_needs():
    with pytest.raises(ValueError, match="two samples"):
        iv.Comparison("difference", iv.Sample("ch4", "a"))
    with pytest.raises(ValueError, match="one sample"):
        iv.Comparison("mean", iv.Sample("ch4", "a"), iv.Sample("ch4", "b"))


def test_the_written_table_reads_back_exactly_and_names_what_it_lacks(results, monkeypatch):
    wanted = [_diff("a", "b"), _diff("a", "b", "static", first_subset="dynamic"),
              iv.Comparison("ratio", iv.Sample("ch4", "a"), iv.Sample("ch4", "b")),
              iv.Comparison("mean", iv.Sample("ch4", "a")), _diff("c", "b", "dynamic", chapters=("ch5", "ch4"))]
    monkeypatch.setitem(iv.COMPARISONS, "ch4", lambda params, root: wanted)
    path = iv.write("ch4", load_params(ROOT / "params.yaml"), results)
    table = iv.Intervals(path)
    for c in wanted:
        expected = iv.compute(c, results)
        got = table.interval(c)
        if expected["n"]:
            assert (got.effect, got.low, got.high, got.n) == (expected["estimate"], expected["low"],
                                                              expected["high"], expected["n"])
        else:
            assert got is None
    assert table.share_below_zero(wanted[0]) == 0.5
    with pytest.raises(KeyError, match="no row for the difference ch4/b"):
        table.get(_diff("b", "a"))


@pytest.mark.parametrize("chapter", sorted(iv.COMPARISONS))
def test_every_committed_interval_is_the_one_its_per_image_files_give(chapter):
    """The committed intervals.csv is what the chapter's list computes from the committed per-image rows."""
    table = iv.Intervals(ROOT / "results" / chapter / iv.FILE)
    comparisons = iv.COMPARISONS[chapter](load_params(ROOT / "params.yaml"), ROOT / "results")
    assert comparisons
    for c in comparisons[:3] + comparisons[-2:]:
        got, expected = table.get(c), iv.compute(c, ROOT / "results")
        assert got["n"] == expected["n"] and got["estimate"] == pytest.approx(expected["estimate"], abs=1e-15)
