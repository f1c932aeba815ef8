"""Stage ``intervals_<chapter>``: the bootstrap intervals a chapter's tables and figures show.

The notebooks only render: every interval they print is computed here, from the evaluation's
per-image rows (``results/<chapter>/per_image/<key>.csv``, one row per test image and point
subset), and written to ``results/<chapter>/intervals.csv``. Three kinds of row:

- ``mean``: the mean of one result's per-image values, with its 95 % percentile bootstrap
  interval over the images (:func:`depthcast.claims.bootstrap.bootstrap_mean`, seed 0);
- ``difference``: the mean per-image difference *first − second* over the images both have
  (aligned on the item id; an image without points of a subset drops out), its interval, and the
  share of images where it is below zero (where *first* has the lower error);
- ``ratio``: mean(first) / mean(second) − 1 over the same paired images, the images resampled in
  pairs (:func:`~depthcast.claims.bootstrap.bootstrap_items`, seed 0).

A side can name another chapter's result (chapter 6 compares with chapter 5's forecasters) and
another subset of the same result (chapter 4 compares a model's dynamic with its static points).
``COMPARISONS`` lists, per chapter, what its notebook reports; a notebook asking for a row that is
not there fails naming it (:meth:`Intervals.get`), so the list and the notebook cannot drift apart
silently. The claims ledger computes its own verdicts from the same per-image files.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from depthcast.claims.bootstrap import Interval, bootstrap_items, bootstrap_mean
from depthcast.config import GENERALISATION, Params
from depthcast.io import write_csv
from depthcast.layout import METRICS, RESULTS, per_image_path, result_dir

Kind = Literal["mean", "difference", "ratio"]
FILE = "intervals.csv"


@dataclass(frozen=True)
class Sample:
    """The per-image values of ``metric`` on the ``subset`` points of one evaluated result."""

    chapter: str
    key: str  # the result's name under results/<chapter>/per_image/ (without .csv)
    subset: str = "all"
    metric: str = "abs_rel"

    def path(self, results_root: Path) -> Path:
        return per_image_path(self.chapter, self.key, results_root)


@dataclass(frozen=True)
class Comparison:
    kind: Kind
    first: Sample
    second: Sample | None = None  # None for a mean

    def __post_init__(self) -> None:
        if (self.second is None) != (self.kind == "mean"):
            raise ValueError(f"a {self.kind} row needs {'one sample' if self.kind == 'mean' else 'two samples'}")

    def __str__(self) -> str:
        first = f"{self.first.chapter}/{self.first.key} [{self.first.subset}, {self.first.metric}]"
        if self.second is None:
            return f"mean of {first}"
        s = self.second
        return f"{self.kind} {first} vs {s.chapter}/{s.key} [{s.subset}, {s.metric}]"


SIDE_COLUMNS = ("chapter", "key", "subset", "metric")
COLUMNS = ("kind", *(f"first_{c}" for c in SIDE_COLUMNS), *(f"second_{c}" for c in SIDE_COLUMNS),
           "estimate", "low", "high", "n", "share_below_zero")


# --------------------------------------------------------------------------------------------
# the statistics


def _values(sample: Sample, results_root: Path, cache: dict) -> pd.Series:
    path = sample.path(results_root)
    if path not in cache:
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing (its evaluate stage writes it)")
        cache[path] = pd.read_csv(path)
    df = cache[path]
    if sample.metric not in df.columns:
        raise KeyError(f"{path}: no column {sample.metric!r}")
    return df[df["subset"] == sample.subset].set_index("item")[sample.metric]


def compute(c: Comparison, results_root: Path, cache: dict | None = None) -> dict:
    """One row of ``COLUMNS``; estimate and interval NaN (n = 0) when no image has both values."""
    cache = {} if cache is None else cache
    row = {"kind": c.kind, **{f"first_{k}": getattr(c.first, k) for k in SIDE_COLUMNS},
           **{f"second_{k}": (getattr(c.second, k) if c.second else "") for k in SIDE_COLUMNS}}
    first = _values(c.first, results_root, cache)
    nothing = {"estimate": np.nan, "low": np.nan, "high": np.nan, "n": 0, "share_below_zero": np.nan}
    if c.second is None:
        x = first.dropna().to_numpy(np.float64)
        if not len(x):
            return {**row, **nothing}
        iv = bootstrap_mean(x)
        return {**row, "estimate": iv.effect, "low": iv.low, "high": iv.high, "n": iv.n, "share_below_zero": np.nan}
    second = _values(c.second, results_root, cache)
    if c.kind == "difference":
        d = (first - second).dropna()
        if not len(d):
            return {**row, **nothing}
        iv = bootstrap_mean(d.to_numpy())
        return {**row, "estimate": iv.effect, "low": iv.low, "high": iv.high, "n": iv.n,
                "share_below_zero": float((d < 0).mean())}
    both = pd.concat([first.rename("a"), second.rename("b")], axis=1, join="inner").dropna()
    if both.empty:
        return {**row, **nothing}
    a, b = both["a"].to_numpy(np.float64), both["b"].to_numpy(np.float64)
    iv = bootstrap_items(lambda idx: float(a[idx].mean() / b[idx].mean() - 1), len(a))
    return {**row, "estimate": iv.effect, "low": iv.low, "high": iv.high, "n": iv.n, "share_below_zero": np.nan}


# --------------------------------------------------------------------------------------------
# what each chapter reports


def _difference(chapter: str, first: str, second: str, subset: str = "all", metric: str = "abs_rel", *,
                first_subset: str | None = None, first_chapter: str | None = None) -> Comparison:
    return Comparison("difference", Sample(first_chapter or chapter, first, first_subset or subset, metric),
                      Sample(chapter, second, subset, metric))


CH4_ERRORS = ("abs_rel", "sq_rel", "rmse", "rmse_log")
CH4_STATIC_VS_DYNAMIC = ("manydepth", "insta_dm", "ours", "monodepth2")


def _ch4(params: Params, results_root: Path) -> list[Comparison]:
    """tab:ch4_paired: the differences C4.1–C4.5 rest on."""
    d = lambda *a, **k: _difference("ch4", *a, **k)  # noqa: E731
    rows = [d("A6", "A5", "dynamic", k) for k in CH4_ERRORS]
    rows += [d("A6", "A5", "static"), d("A6", "A5", "all")]
    # the thesis's definition of dynamic points: every instance of a movable class (evaluation/depth.py)
    rows += [d("A6", "A5", "dynamic_class", k) for k in ("abs_rel", "sq_rel")] + [d("A6", "A5", "static_class")]
    rows += [d(m, m, "static", first_subset="dynamic") for m in CH4_STATIC_VS_DYNAMIC]
    rows += [d(m, m, "static_class", first_subset="dynamic_class") for m in CH4_STATIC_VS_DYNAMIC]
    rows += [d("A4", "A3", "all", k) for k in ("abs_rel", "sq_rel")] + [d("A4", "A2", "all"), d("A4", "A1", "all")]
    rows += [d("ours", other, subset, "sq_rel") for other in ("manydepth", "insta_dm")
             for subset in ("dynamic", "dynamic_class")]
    return rows


CH5_HORIZONS = ("500ms", "1s")
CH5_RANGES = ("0-10m", "10-30m", "30-80m")
CH5_ABLATIONS = ("a", "b", "c", "d")


def _ch5(params: Params, results_root: Path) -> list[Comparison]:
    """Every row minus ours at its horizon (tab:depth-accuracy, tab:ch5_staticVSdynamic,
    tab:ablation), the horizons against each other, the ranges (tab:ch5_distance_relative) and the
    still context (tab:ch5_diagnosis)."""
    d = lambda *a, **k: _difference("ch5", *a, **k)  # noqa: E731
    rows = [d(f"{m}_{h}", f"ours_{h}") for h in CH5_HORIZONS
            for m in ("forecast_monodepth2", "copy_last", "train_mean", "depth_t")]
    rows.append(d("ours_1s", "ours_500ms"))
    for r in CH5_RANGES:
        pair = (Sample("ch5", "ours_500ms", r), Sample("ch5", "forecast_monodepth2_500ms", r))
        rows += [Comparison("ratio", *pair), Comparison("difference", *pair)]
    rows += [d(f"{m}_500ms", "ours_500ms", subset) for subset in ("static", "dynamic")
             for m in ("forecast_monodepth2", "copy_last", "depth_t")]
    rows += [d(f"still_context_{m}_500ms", f"{m}_500ms") for m in ("ours", "forecast_monodepth2")]
    rows += [d(f"ablation_{k}", "ours_500ms") for k in CH5_ABLATIONS]
    return rows


CH6_STEPS = (0, 1, 3, 5)
CH6_ABLATIONS = ("ours/t5", "e1_unshared/t5", "e2_vae/t5", "e3_stereo/t5")
CH6_STATIC_VS_DYNAMIC = (("ch4", "manydepth"), ("ch4", "ours"), ("ch6", "ours/t0"))


def _generalisation_sets(results_root: Path, model: str) -> list[str]:
    path = result_dir("ch6", METRICS, results_root) / GENERALISATION / f"{model}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing (stage generalise_ch6 writes it)")
    return list(json.loads(path.read_text())["sets"])


def _ch6(params: Params, results_root: Path) -> list[Comparison]:
    """tab:results-1 (chapter 5 against ours at t+5), the error per step and its growth, the
    horizon check, tab:stdepth_staticVSdynamic's dynamic points, the ablations and the
    generalisation study."""
    d = lambda *a, **k: _difference("ch6", *a, **k)  # noqa: E731
    mean = lambda key: Comparison("mean", Sample("ch6", key))  # noqa: E731
    rows = [d(key, "ours/t5", first_chapter="ch5") for key in ("ours_500ms", "forecast_monodepth2_500ms")]
    rows += [mean(f"ours/t{n}") for n in CH6_STEPS]
    rows += [d(f"ours/t{a}", f"ours/t{b}") for a, b in zip(CH6_STEPS[1:], CH6_STEPS[:-1])]
    rows += [d(f"ours/t{n}", f"ours/t0_as_t{n}") for n in CH6_STEPS[1:]]
    rows += [d(key, "e3_stereo/t0", "dynamic", first_chapter=ch) for ch, key in CH6_STATIC_VS_DYNAMIC]
    rows += [mean(key) for key in CH6_ABLATIONS]
    rows += [d(key, "ours/t5") for key in CH6_ABLATIONS[1:]]
    variants = list(params.ch6.generalisation.variants)
    sets = _generalisation_sets(results_root, "manydepth")
    rows += [mean(f"generalisation/{m}/{s}") for m in (*variants, "manydepth") for s in sets]
    rows += [d(f"generalisation/manydepth/{s}", f"generalisation/{v}/{s}") for v in variants for s in sets]
    return rows


COMPARISONS: dict[str, Callable[[Params, Path], list[Comparison]]] = {"ch4": _ch4, "ch5": _ch5, "ch6": _ch6}


def write(chapter: str, params: Params, results_root: str | Path = RESULTS) -> Path:
    """Compute every interval ``chapter`` reports into ``results/<chapter>/intervals.csv``."""
    if chapter not in COMPARISONS:
        raise ValueError(f"no intervals for chapter {chapter!r}; choose one of {', '.join(COMPARISONS)}")
    root = Path(results_root)
    cache: dict = {}
    rows = [compute(c, root, cache) for c in COMPARISONS[chapter](params, root)]
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    path = write_csv(result_dir(chapter, root=root) / FILE, table)
    print(f"{chapter}: {len(table)} intervals written to {path}")
    return path


# --------------------------------------------------------------------------------------------
# what the notebooks read


class Intervals:
    """The rows of an ``intervals.csv``, looked up as the notebooks ask for them."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: missing (run its intervals stage)")
        table = pd.read_csv(self.path, keep_default_na=False, na_values=[""], dtype={f"first_{c}": str for c in
                                                                                    SIDE_COLUMNS}
                            | {f"second_{c}": str for c in SIDE_COLUMNS})
        self._rows = {}
        for r in table.to_dict("records"):
            first = Sample(*(r[f"first_{c}"] for c in SIDE_COLUMNS))
            second = Sample(*(r[f"second_{c}"] for c in SIDE_COLUMNS)) if r["kind"] != "mean" else None
            self._rows[Comparison(r["kind"], first, second)] = r

    def get(self, c: Comparison) -> dict:
        if c not in self._rows:
            raise KeyError(f"{self.path} has no row for the {c}: add it to "
                           f"depthcast.evaluation.intervals.COMPARISONS['{c.first.chapter}'] or fix the notebook")
        return self._rows[c]

    def interval(self, c: Comparison) -> Interval | None:
        """The row as an :class:`Interval`; None where no image had both values."""
        r = self.get(c)
        return None if not r["n"] else Interval(float(r["estimate"]), float(r["low"]), float(r["high"]), int(r["n"]))

    def share_below_zero(self, c: Comparison) -> float:
        return float(self.get(c)["share_below_zero"])
