# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 5 — video-to-depth forecasting with a temporal aggregation module
#
# Chapter 5 forecasts the depth of a future frame, D(t+n), and the ego-motion up to it from the
# context frames t−3 … t only, trained with the photometric self-supervision of chapter 4: a
# ResNet encoder per context frame, a Temporal Aggregation Module (a transformer over the
# frames' last-layer features) and a depth decoder, beside a pose network that forecasts the
# camera motion (eq:problem_formulation). This notebook renders the chapter's study from the
# pipeline's measured results on the (synthetic) KITTI Eigen split: the forecaster ("ours") at
# 0.5 s and 1 s (n = 5 and 10 frames at 10 Hz) against ForecastMonodepth2 (Monodepth2 with the
# context frames concatenated at its input), the copy of the last LiDAR scan and the train-set
# mean (tab:depth-accuracy), by distance range (tab:distance_filtred), on static and dynamic
# points, the forecast ego-motion (tab:pose), the ablations (a)–(d) (tab:ablation) and a
# qualitative figure (fig:icpr_qualitative). One reference row is not in the thesis: the depth of
# frame t from the chapter-4 Monodepth2-style model, reused unchanged as the forecast of t+n —
# what a forecaster must beat to show that it forecasts at all.
#
# **How this differs from the thesis's set-up** (stated again beside each table): the world is
# synthetic (KITTI-like drives rendered with exact depth, dynamic masks and ego poses), the input
# is the `cpu` preset's resolution, every network starts from the chapter-4 baseline (its
# encoders, its depth decoder, and its pose decoder extrapolated at constant velocity; thesis:
# ResNet-34 from ImageNet), and the budgets are a few tens of fine-tuning steps instead of 20
# epochs (the set-up line below gives the measured numbers). Measured and reported rows sit side
# by side for orientation, not as a like-for-like comparison.
#
# Everything is read from result files under `results_root` (default `results/`):
# `ch5/metrics/*.json`, `ch5/samples/*.npz` (the chapter's evaluation stages), `ch5/intervals.csv`
# (stage `intervals_ch5`: every bootstrap interval shown, from `ch5/per_image/*.csv`), `ch5/pose/*.json` (its ego-motion stage), `ch4/metrics/monodepth2.json` (the
# non-forecasting baseline), and, for the figure's context frames, the KITTI root of
# `params.data.kitti_root`. Training steps come from `runs/ch5/*/train_metrics.json`, training
# times from `bench/stage_times_ch5.json` (what `dvc repro` recorded per stage). A missing
# file is named where it is needed and its rows are left out.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"
results_root = "results"  # where the result files are read from
runs_root = "runs"  # training runs (train_metrics.json, dvclive curves); optional

# %%
import json
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from IPython.display import HTML, Markdown, display
from matplotlib.colors import LogNorm
from matplotlib.lines import Line2D

from depthcast.claims.bootstrap import Interval
from depthcast.config import load_params
from depthcast.evaluation.intervals import FILE as INTERVALS_FILE
from depthcast.evaluation.intervals import Comparison, Intervals, Sample
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.geometry import scale_intrinsics
from depthcast.metrics.depth import METRICS
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import (MEASURED, SOURCE, THESIS, label_to_name, load_reference, with_sources,
                                     write_table)
from depthcast.stage_times import training_times

params = load_params(params_path)
apply_style()
CHAPTER = "ch5"
OUT = Path(out_root)
RESULTS = Path(results_root)
RUNS = Path(runs_root)
LABELS = {m.name: m.label for m in METRICS}
COLS = ["abs_rel", "sq_rel", "rmse_log", "rmse", "a1", "a2", "a3"]  # the column order of the chapter's tables
if set(COLS) != set(LABELS):
    raise ValueError(f"the chapter's columns {COLS} no longer match depthcast.metrics.depth.METRICS {sorted(LABELS)}")
ERRORS = COLS[:4]  # the columns of tab:ablation
# horizon, as result names end (the pipeline's ch5.variants keys): (as tab:depth-accuracy prints it, the
# thesis's n in frames at 10 Hz: the fallback when a result file does not say its own target offset)
HORIZONS = {"500ms": ("0.5sec", 5), "1s": ("1sec", 10)}
SPOKEN = {"500ms": "0.5 s", "1s": "1 s"}
missing: list[str] = []


def note(text: str) -> None:
    display(Markdown(f"_{text}_"))


def find(kind: str, key: str, ext: str, chapter: str = CHAPTER) -> Path | None:
    """``results_root/<chapter>/<kind>/<key>.<ext>`` (the names of dvc.yaml and the claims ledger), or
    None (and a note naming the file, once) when it does not exist."""
    path = RESULTS / chapter / kind / f"{key}.{ext}"
    if path.is_file():
        return path
    rel = f"{chapter}/{kind}/{key}.{ext}"
    if rel not in missing:
        missing.append(rel)
        note(f"{RESULTS / rel} is missing: the rows that need it are left out (run its pipeline stage).")
    return None


_cache: dict = {}


def metrics_of(key: str, chapter: str = CHAPTER) -> dict | None:
    if (chapter, "m", key) not in _cache:
        path = find("metrics", key, "json", chapter)
        _cache[(chapter, "m", key)] = json.loads(path.read_text()) if path else None
    return _cache[(chapter, "m", key)]


INTERVALS = Intervals(RESULTS / CHAPTER / INTERVALS_FILE)  # stage intervals_ch5


def paired(key: str, other: str, subset: str = "all", metric: str = "abs_rel") -> Interval | None:
    """Mean per-image ``key`` − ``other`` (paired on the test frame's split line), 95 % bootstrap interval."""
    return INTERVALS.interval(Comparison("difference", Sample(CHAPTER, key, subset, metric),
                                         Sample(CHAPTER, other, subset, metric)))


def paired_ratio(key: str, base: str, subset: str, metric: str = "abs_rel") -> Interval | None:
    """Relative change mean(key)/mean(base) − 1 over the paired images, with a 95 % percentile
    bootstrap interval (the images resampled together)."""
    return INTERVALS.interval(Comparison("ratio", Sample(CHAPTER, key, subset, metric),
                                         Sample(CHAPTER, base, subset, metric)))


DELTA = "$\\Delta$ Abs Rel − ours"  # row minus ours, per image


def interval_cols(iv: Interval | None, prefix: str = DELTA) -> dict:
    return {prefix: iv.effect if iv else np.nan, "95 % low": iv.low if iv else np.nan,
            "95 % high": iv.high if iv else np.nan, "paired images": iv.n if iv else np.nan}


def show(fig, label: str) -> None:
    save_figure(fig, CHAPTER, label, root=OUT)
    display(fig)
    plt.close(fig)


def table(df: pd.DataFrame, label: str, caption: str) -> None:
    write_table(df, CHAPTER, label, caption, root=OUT)
    display(Markdown(f"**{label}** — {caption}"))
    # fixed element ids and an HTML object (not a Styler, whose repr holds its address): reruns give identical files
    styler = df.style.format(precision=3, na_rep="–").hide(axis="index").set_uuid(label_to_name(label))
    display(HTML(styler.to_html()))


def missing_text(files: list[str]) -> str:
    return f" Not measured yet (missing result files): {', '.join(files)}." if files else ""


# ----------------------------------------------------------------- the set-up, as the params say it
def leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from leaves(v, (*path, k))
    else:
        yield path, d


ch5_leaves = list(leaves(params.ch5.model_dump()))
ENCODERS = sorted({v for p, v in ch5_leaves if p and p[-1] in ("encoder", "pose_encoder") and isinstance(v, str)})
INITS = sorted({v for p, v in ch5_leaves if isinstance(v, str) and v.endswith(".safetensors")})
STEPS_PARAMS = sorted({v for p, v in ch5_leaves if p and p[-1] == "max_steps" and isinstance(v, int)})
train_times = training_times(CHAPTER, RUNS, Path(results_root) / "bench")
STEPS_RUN = sorted({t["steps"] for t in train_times.values()})
W_IN, H_IN = params.data.width, params.data.height
ENC_TEXT = (f"{'/'.join(ENCODERS) + ' encoders' if ENCODERS else 'encoders'} "
            + (f"started from {', '.join(INITS)}" if INITS else "(no initial weights named in params ch5)"))


def span(values) -> str:
    return f"{values[0]}" if len(values) == 1 else f"{values[0]}–{values[-1]}"


BUDGET_TEXT = (f"{span(STEPS_RUN)} training steps (runs/ch5/*/train_metrics.json)" if STEPS_RUN else
               f"{span(STEPS_PARAMS)} training steps (params ch5)" if STEPS_PARAMS else
               "training steps not recorded on this machine")
SETUP = f"synthetic KITTI-like world, input {W_IN}×{H_IN}, {ENC_TEXT}, {BUDGET_TEXT}"
THESIS_SETUP = "real KITTI (Eigen split), 640×192, ResNet-34 from ImageNet, 20 epochs of batch 8"
display(Markdown(f"Measured set-up: {SETUP}. Thesis: {THESIS_SETUP}."))

# %% [markdown]
# ## tab:depth-accuracy — forecasting 0.5 s and 1 s ahead
#
# Each forecast of frame t+n is scored against the LiDAR GT of frame t+n (DESIGN §5): all
# points up to 80 m in the Garg crop, monocular rows median-scaled per image, the copy of the
# last scan and the train-set mean metric. Measured rows: ours, ForecastMonodepth2-style, the
# last scan copied (the scan of frame t, projected as it was), the train-set mean, and D(t)
# reused as D(t+n). The last columns: the paired per-image difference of each row's AbsRel minus
# ours' at the same horizon (> 0: ours has the lower error), with its 95 % bootstrap interval.

# %%
MAIN = ("ours", "forecast_monodepth2", "copy_last", "train_mean", "depth_t")
NAMES = {"ours": "Ours (TAM forecaster)", "forecast_monodepth2": "ForecastMonodepth2-style",
         "copy_last": "Copy last LiDAR scan", "train_mean": "LiDAR train-set mean",
         "depth_t": "D(t) reused as D(t+n) (ch4 Monodepth2-style)"}
SUPERVISION = {"ours": "SS", "forecast_monodepth2": "SS", "copy_last": "-", "train_mean": "-", "depth_t": "SS"}
METRIC_MODELS = {"copy_last", "train_mean"}  # evaluated without median scaling, at the GT's own size
INTERVAL_COLS = [DELTA, "95 % low", "95 % high", "paired images"]


def row_of(m: dict | None, subset: str = "all") -> dict:
    part = (m or {}).get(subset) or {}
    return {k: part.get(k, np.nan) for k in COLS}


main_missing_from = len(missing)
acc_rows = []
for h, (printed, _) in HORIZONS.items():
    for m in MAIN:
        key = f"{m}_{h}"
        r = metrics_of(key)
        if r is None:
            continue
        iv = paired(key, f"ours_{h}") if m != "ours" else None
        acc_rows.append({"method": NAMES[m], "forecasting": printed,
                         "resolution": "GT size" if m in METRIC_MODELS else f"{W_IN} x {H_IN}",
                         "supervision": SUPERVISION[m], **row_of(r), **interval_cols(iv)})
acc_measured = pd.DataFrame(acc_rows, columns=["method", "forecasting", "resolution", "supervision", *COLS,
                                               *INTERVAL_COLS])
acc_reference = load_reference(CHAPTER, "tab:depth-accuracy")
acc = with_sources(acc_measured, acc_reference[["method", "forecasting", "resolution", "supervision", *COLS]])
acc = acc[[SOURCE, "method", "forecasting", "resolution", "supervision", *COLS, *INTERVAL_COLS]]
n_images = {key[2]: v["_meta"].get("n_images") for key, v in _cache.items() if len(key) == 3 and v}
if len(set(n_images.values())) > 1:
    display(Markdown(f"**Note:** the models were scored on different numbers of test images: {n_images}."))
table(acc.rename(columns=LABELS), "tab:depth-accuracy",
      f"KITTI Eigen split (measured: the synthetic stand-in), forecasts of t+n scored against the GT of t+n "
      f"({(metrics_of('ours_500ms') or {}).get('_meta', {}).get('gt', 'LiDAR')}), points up to 80 m. Measured: {SETUP}; thesis: {THESIS_SETUP} (its copy-last and train-mean rows at "
      f"1240x374). $\\Delta$ Abs Rel − ours: mean per-image paired difference at the same horizon (> 0: ours lower), "
      f"95 % bootstrap interval. D(t) reused as D(t+n) is not in the thesis."
      + missing_text(missing[main_missing_from:]))

# %% [markdown]
# What the measured rows say, computed from them (C5.1, C5.3; the verdicts are the claims
# stage's, `results/claims.json`):

# %%
def label_of(key: str) -> str:
    """The display name of a result name (``ours_500ms`` → "Ours (TAM forecaster), 0.5 s")."""
    for h in HORIZONS:
        if key.endswith(f"_{h}"):
            return f"{NAMES.get(key[: -len(h) - 1], key)}, {SPOKEN[h]}"
    if key.startswith("ablation_"):
        return ABLATION_NAMES.get(key[len("ablation_"):], key)
    return key


ABLATION_NAMES = {"a": "(a) without TAM", "b": "(b) shared pose/depth encoder", "c": "(c) single scale",
                  "d": "(d) no auto-masking"}


def compare(key: str, other: str, subset: str = "all") -> str:
    """One sentence: ``key`` (the first) against ``other`` on AbsRel, with the paired interval."""
    a, b = metrics_of(key), metrics_of(other)
    A, B = label_of(key), label_of(other)
    if a is None or b is None:
        return f"{A} vs {B}: not measured yet."
    va, vb = ((a.get(subset) or {}).get("abs_rel", np.nan), (b.get(subset) or {}).get("abs_rel", np.nan))
    iv = paired(other, key, subset)
    if iv is None:
        return f"{A}: AbsRel {va:.3f}, {B}: {vb:.3f} (no per-image rows to pair)."
    side = "lower" if iv.effect > 0 else "higher" if iv.effect < 0 else "same"
    where = "excludes zero" if iv.excludes_zero() else "includes zero"
    return (f"{A}: AbsRel {va:.3f}, {B}: {vb:.3f} — {A} has the {side} error, by {abs(iv.effect):.3f} per image "
            f"on average ({B} minus {A}: 95 % interval [{iv.low:.3f}, {iv.high:.3f}] over {iv.n} images, which "
            f"{where}).")


lines = []
for h in HORIZONS:
    for m in ("forecast_monodepth2", "copy_last", "train_mean", "depth_t"):
        lines.append("- " + compare(f"ours_{h}", f"{m}_{h}"))
o5, o1 = metrics_of("ours_500ms"), metrics_of("ours_1s")
if o5 and o1:
    iv = paired("ours_1s", "ours_500ms")
    grow = (f"ours' AbsRel at 1 s minus at 0.5 s: {iv.effect:+.3f} per image (95 % [{iv.low:.3f}, {iv.high:.3f}])"
            if iv else "no per-image rows to pair the horizons")
    lines.append(f"- horizon: ours AbsRel {o5['all']['abs_rel']:.3f} at 0.5 s, {o1['all']['abs_rel']:.3f} at 1 s; "
                 f"{grow}.")
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## tab:distance_filtred — by distance range
#
# The same 0.5 s forecasts scored on the GT points of [0, 10), [10, 30) and [30, 80] m, beside
# the non-forecasting chapter-4 Monodepth2-style baseline (its depth of frame t scored against
# the GT of frame t, on the chapter-4 test frames). *Share of points*: the range's share of all
# valid GT points (measured per model: the forecasts' GT is that of t+n; the thesis's shares come
# from its caption). The thesis's 30–80 m rows print RMSE and RMSE log swapped relative to the
# header; they are shown as printed, with a note.

# %%
RANGES = {"0-10m": "[00m 10m]", "10-30m": "[10m 30m]", "30-80m": "[30m 80m]"}
DIST = {"monodepth2": ("Monodepth2-style (ch4, non-forecasting)", "-"),
        "forecast_monodepth2_500ms": (NAMES["forecast_monodepth2"], "0.5s"), "ours_500ms": (NAMES["ours"], "0.5s")}
SHARE = "share of points [%]"
dist_missing_from = len(missing)
dist_metrics = {"monodepth2": metrics_of("monodepth2", chapter="ch4"),
                **{k: metrics_of(k) for k in DIST if k != "monodepth2"}}
dist_reference = load_reference(CHAPTER, "tab:distance_filtred")
dist_rows = []
for key_range, printed in RANGES.items():
    for key, (name, horizon) in DIST.items():
        m = dist_metrics[key]
        if m is None:
            continue
        part = (m.get("ranges") or {}).get(key_range) or {}
        dist_rows.append({SOURCE: MEASURED, "range": printed, "method": name, "forecasting": horizon,
                          **{k: part.get(k, np.nan) for k in COLS},
                          SHARE: 100 * part["share"] if "share" in part else np.nan, "note": ""})
    for _, r in dist_reference[dist_reference["range"] == printed].iterrows():
        dist_rows.append({SOURCE: THESIS, "range": printed, "method": r["method"], "forecasting": r["forecasting"],
                          **{k: float(r[k]) for k in COLS}, SHARE: float(r["range_share_pct"]), "note": r["note"]})
table(pd.DataFrame(dist_rows).rename(columns=LABELS), "tab:distance_filtred",
      f"By GT distance range; measured: {SETUP}; thesis: {THESIS_SETUP}. The Monodepth2-style row is the "
      f"chapter-4 baseline (D(t) vs GT(t), chapter-4 test frames); the forecasts are scored against the GT of t+n. "
      f"Thesis shares (caption): {' / '.join(f'{v:.2f}' for v in dist_reference['range_share_pct'].unique())} %."
      + missing_text(missing[dist_missing_from:]))

# %% [markdown]
# The thesis's range claim: ours lowers AbsRel against ForecastMonodepth2 at short and mid range
# by the percentages its caption states (the rows of its own table give other percentages, shown
# beside).
# Measured: the relative change mean(ours)/mean(ForecastMonodepth2) − 1 over the test images with
# points in the range, with a 95 % bootstrap interval (images resampled in pairs), and the paired
# per-image AbsRel difference.

# %%
# the caption's stated gains (data/reference/ch5/tab_distance_filtred_caption_gains.csv)
THESIS_TEXT = load_reference(CHAPTER, "tab:distance_filtred_caption_gains").set_index("range")["abs_rel_change_pct"].to_dict()
ref_by = dist_reference.set_index(["range", "method"])
rel_rows = []
for key_range, printed in RANGES.items():
    ratio = paired_ratio("ours_500ms", "forecast_monodepth2_500ms", key_range)
    iv = paired("ours_500ms", "forecast_monodepth2_500ms", key_range)
    thesis_table = 100 * (float(ref_by.loc[(printed, "Ours"), "abs_rel"])
                          / float(ref_by.loc[(printed, "ForecastMonodepth2"), "abs_rel"]) - 1)
    rel_rows.append({"range": printed,
                     "relative AbsRel change [%] (measured)": 100 * ratio.effect if ratio else np.nan,
                     "95 % low [%]": 100 * ratio.low if ratio else np.nan,
                     "95 % high [%]": 100 * ratio.high if ratio else np.nan,
                     "$\\Delta$ Abs Rel ours − ForecastMonodepth2": iv.effect if iv else np.nan,
                     "$\\Delta$ 95 % low": iv.low if iv else np.nan, "$\\Delta$ 95 % high": iv.high if iv else np.nan,
                     "paired images": ratio.n if ratio else np.nan,
                     "thesis, text [%]": THESIS_TEXT.get(key_range, np.nan),
                     "thesis, from its table [%]": thesis_table})
rel = pd.DataFrame(rel_rows)
table(rel, "tab:ch5_distance_relative",
      "Relative AbsRel change of ours against ForecastMonodepth2-style at 0.5 s per GT range (negative: ours "
      "lower), over the paired test images with points in the range; 95 % percentile bootstrap intervals. "
      f"Measured: {SETUP}.")
lines = []
for r in rel_rows:
    if np.isnan(r["relative AbsRel change [%] (measured)"]):
        lines.append(f"- {r['range']}: not measured yet.")
        continue
    excl = r["95 % high [%]"] < 0 or r["95 % low [%]"] > 0
    lines.append(f"- {r['range']}: ours {r['relative AbsRel change [%] (measured)']:+.1f} % "
                 f"(95 % [{r['95 % low [%]']:+.1f}, {r['95 % high [%]']:+.1f}] %, "
                 f"{'excludes' if excl else 'includes'} zero) against the thesis's "
                 + (f"{r['thesis, text [%]']:+.1f} % (text) / " if not np.isnan(r["thesis, text [%]"]) else "")
                 + f"{r['thesis, from its table [%]']:+.1f} % (its table).")
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## Static and dynamic points at 0.5 s
#
# The forecasts scored separately on the points of moving objects (the renderer's dynamic mask
# of frame t+n) and on the rest; the per-category mean is the mean of the two (the chapter-4
# convention). The thesis reports no such split for chapter 5 (its qualitative figure makes the
# claim about nearby dynamic objects). The paired differences to ours are per image, on the
# same points.

# %%
SUBSETS = {"all": "all points mean", "static": "only static", "dynamic": "only dynamic",
           "per_category_mean": "per category mean"}
SVD = ("ours", "forecast_monodepth2", "copy_last", "depth_t")
svd_missing_from = len(missing)
svd_rows = []
for subset, evaluation in SUBSETS.items():
    for m in SVD:
        key = f"{m}_500ms"
        r = metrics_of(key)
        if r is None:
            continue
        iv = paired(key, "ours_500ms", subset) if m != "ours" and subset != "per_category_mean" else None
        svd_rows.append({"evaluation": evaluation, "method": NAMES[m], **row_of(r, subset),
                         "static share": r.get("static_share", np.nan), **interval_cols(iv)})
svd = pd.DataFrame(svd_rows, columns=["evaluation", "method", *COLS, "static share", *INTERVAL_COLS])
shares = sorted({round(float(s), 4) for s in svd["static share"].dropna()})
table(svd.rename(columns=LABELS), "tab:ch5_staticVSdynamic",
      f"0.5 s forecasts on all / static / dynamic points of frame t+n. Measured: {SETUP}. Static share of the "
      f"valid points: {', '.join(f'{s:.2%}' for s in shares) or '–'} (thesis, KITTI, chapter 4: "
      f"{float(load_reference('ch4', 'tab:staticVSdynamic')['static_share_pct'].iloc[0]):.2f} %). "
      f"Not in the thesis's chapter 5." + missing_text(missing[svd_missing_from:]))
lines = [f"- dynamic points: " + compare("ours_500ms", f"{m}_500ms", "dynamic") for m in SVD[1:]]
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## tab:pose — forecast ego-motion
#
# ATE on 5-frame snippets with scale alignment (SfMLearner protocol) on the held-out odometry
# sequences 09 and 10 (here their synthetic analogues): ours forecasts the poses from the
# context frames only; the Monodepth2-style pose network (non-forecasting) sees the frames it
# relates; mean odometry is the training sequences' mean motion. `translation_cosine`: the cosine
# between the forecast translation of t → t+n and the true one (1 = the right direction), a
# check the ATE, which rescales each snippet, cannot make.

# %%
pose_horizon = params.ch5.pose.horizon  # frames at 10 Hz
POSE = {"ours": ("Ours (forecast pose)", f"{pose_horizon / 10:g}s"),
        "monodepth2": ("Monodepth2-style pose network", "-"), "mean_odometry": ("Mean odometry", "-")}
SEQS = ("09", "10")
pose_missing_from = len(missing)
pose = {k: (json.loads(p.read_text()) if (p := find("pose", k, "json")) else None) for k in POSE}


def pose_cols(seqs: dict, prefix_getter) -> dict:
    out = {}
    for s in SEQS:
        v = seqs.get(s) or {}
        mean, std, n = prefix_getter(v)
        out.update({f"Seq.{s} ATE mean": mean, f"Seq.{s} ATE std": std, f"Seq.{s} snippets": n})
    return out


pose_rows = []
for k, (name, horizon) in POSE.items():
    p = pose[k]
    if p is None:
        continue
    seqs = p.get("sequences") or {}
    horizon = f"{p['_meta']['horizon_s']:g}s" if "horizon_s" in p.get("_meta", {}) else horizon
    pose_rows.append({SOURCE: MEASURED, "method": name, "forecasting": horizon,
                      **pose_cols(seqs, lambda v: (v.get("ate_mean", np.nan), v.get("ate_std", np.nan),
                                                    v.get("n_snippets", np.nan)))})
    extra = sorted(set(seqs) - set(SEQS))
    if extra:
        note(f"{k}: sequences {', '.join(extra)} in its pose file are not shown (the thesis reports 09 and 10).")
pose_ref = load_reference(CHAPTER, "tab:pose")
for _, r in pose_ref.iterrows():
    pose_rows.append({SOURCE: THESIS, "method": r["method"], "forecasting": r["forecasting"],
                      **{f"Seq.{s} ATE mean": float(r[f"seq{s}_ate_mean"]) for s in SEQS},
                      **{f"Seq.{s} ATE std": float(r[f"seq{s}_ate_std"]) for s in SEQS},
                      **{f"Seq.{s} snippets": np.nan for s in SEQS}})
pose_cols_order = [SOURCE, "method", "forecasting"] + [f"Seq.{s} ATE {x}" for s in SEQS for x in ("mean", "std")] \
    + [f"Seq.{s} snippets" for s in SEQS]
table(pd.DataFrame(pose_rows, columns=pose_cols_order), "tab:pose",
      f"ATE (mean and std over snippets of 5 poses {pose_horizon} frames apart, i.e. 4 forecast steps, scale-aligned "
      f"as in the SfMLearner protocol) on odometry sequences 09 and 10; measured: the "
      f"synthetic odometry sequences, {SETUP}, both networks "
      + ("started from the chapter-4 baseline (ch5.pose.warm_start: the synthetic raw drives it was trained on are "
         "not the odometry sequences)" if params.ch5.pose.warm_start else "trained from scratch")
      + " on 00–08; thesis: KITTI odometry, trained from scratch on 00–08."
      + missing_text(missing[pose_missing_from:]))

cos_rows = []
for k, (name, _) in POSE.items():
    p = pose[k]
    if p is None:
        continue
    c = p.get("translation_cosine")
    cos_rows.append({"method": name, "mean cosine (forecast vs true t→t+n translation)": c["mean"] if c else np.nan,
                     "snippets": c["n"] if c else np.nan,
                     "note": "" if c else "not computed for this model (no forecast translation)"})
table(pd.DataFrame(cos_rows, columns=["method", "mean cosine (forecast vs true t→t+n translation)", "snippets",
                                      "note"]),
      "tab:ch5_translation_cosine",
      f"Cosine between the forecast and the true translation of t → t+n (1: the right direction). Not in the "
      f"thesis. Measured: {SETUP}.")

lines = []
pose_ref_by = pose_ref.set_index("method")
if pose["ours"] and pose["monodepth2"]:
    for s in SEQS:
        a, b = (pose["ours"]["sequences"].get(s) or {}), (pose["monodepth2"]["sequences"].get(s) or {})
        thesis_ratio = (pose_ref_by.loc["Ours", f"seq{s}_ate_mean"]
                        / pose_ref_by.loc["Monodepth2", f"seq{s}_ate_mean"])
        if "ate_mean" in a and "ate_mean" in b:
            lines.append(f"- Seq.{s}: ours ATE {a['ate_mean']:.4f} ± {a['ate_std']:.4f}, pose network "
                         f"{b['ate_mean']:.4f} ± {b['ate_std']:.4f}: ours / pose network = "
                         f"{a['ate_mean'] / b['ate_mean']:.2f} (thesis, Ours / Monodepth2: {thesis_ratio:.2f}).")
    if pose["mean_odometry"]:
        for s in SEQS:
            a, c = (pose["ours"]["sequences"].get(s) or {}), (pose["mean_odometry"]["sequences"].get(s) or {})
            if "ate_mean" in a and "ate_mean" in c:
                lines.append(f"- Seq.{s}: ours {'below' if a['ate_mean'] < c['ate_mean'] else 'not below'} mean "
                             f"odometry ({a['ate_mean']:.4f} vs {c['ate_mean']:.4f}).")
display(Markdown("\n".join(lines) or "_Pose results not measured yet._"))

# %% [markdown]
# ## Does the forecaster forecast? (evaluation-only checks, not in the thesis)
#
# For ours and ForecastMonodepth2 at 0.5 s (stage `diagnose_ch5`,
# `depthcast.experiments.ch5_diagnosis`): *still context* — the model fed the present frame in
# all four context slots, scored against the GT of t+n: if it scores as well as with the real
# context, the forecast does not use the motion the past frames show (the TAM's input); *scored
# at t* — the same forecasts scored against the GT of frame t: a forecast that fits the present
# better than the future is today's depth; *forecast pose* — the cosine between the forecast and
# the true translation of t → t+n on the test frames (the renderer's camera poses), and the
# rotation's angle error. D(t) reused as D(t+n) (tab:depth-accuracy) is the reference that a
# forecast has to beat.

# %%
diag_rows = []
for m in ("ours", "forecast_monodepth2"):
    key = f"{m}_500ms"
    d = (json.loads(p.read_text()) if (p := find("diagnosis", key, "json")) else None)
    real, still, at_t = metrics_of(key), metrics_of(f"still_context_{key}"), metrics_of(f"{key}_at_t")
    if d is None or real is None:
        continue
    iv = paired(f"still_context_{key}", key)
    diag_rows.append({
        "model": NAMES[m], "AbsRel (context t-3..t)": real["all"]["abs_rel"],
        "AbsRel (still context)": still["all"]["abs_rel"] if still else np.nan,
        "still − real, 95 % low": iv.low if iv else np.nan, "still − real, 95 % high": iv.high if iv else np.nan,
        "AbsRel vs GT of t": at_t["all"]["abs_rel"] if at_t else np.nan,
        "translation cosine": d["translation_cosine"]["mean"],
        "share cosine > 0.9": d["translation_cosine"]["share_above_0.9"],
        "rotation error (deg)": d["rotation_error_deg"]["mean"],
        "depth spread (forecast)": d["depth_spread"]["forecast"],
        "depth spread (GT of t+n)": d["depth_spread"]["gt_of_t_plus_n"]})
depth_t = metrics_of("depth_t_500ms")
table(pd.DataFrame(diag_rows), "tab:ch5_diagnosis",
      f"Evaluation-only checks of the 0.5 s forecasters (not in the thesis). AbsRel against the GT of t+n with "
      f"the real and with a still context (the present frame four times; the interval is the paired per-image "
      f"difference), against the GT of t, the forecast pose against the true t → t+n motion, and the depth maps' "
      f"spread (std / mean of each map; ~0: a collapsed, constant map). D(t) reused as "
      f"D(t+n): AbsRel {depth_t['all']['abs_rel']:.3f}. Measured: {SETUP}." if depth_t else
      f"Evaluation-only checks of the 0.5 s forecasters (not in the thesis). Measured: {SETUP}.")

# %% [markdown]
# ## tab:ablation — what each part contributes (0.5 s)
#
# (a) the TAM replaced by a concatenation of the frames' last-layer features, (b) one encoder
# shared by pose and depth, (c) the loss at a single scale, (d) no auto-masking; each trained like
# ours. The last columns: the paired per-image AbsRel difference ablation − ours (> 0: the part
# helps), with its 95 % bootstrap interval (C5.2).

# %%
ABLATIONS = ABLATION_NAMES
abl_missing_from = len(missing)
abl_ref = load_reference(CHAPTER, "tab:ablation").set_index("ablation")
abl_rows = []
for k, name in {"ours": "Ours", **ABLATIONS}.items():
    key = "ours_500ms" if k == "ours" else f"ablation_{k}"
    r = metrics_of(key)
    if r is not None:
        iv = paired(key, "ours_500ms") if k != "ours" else None
        abl_rows.append({SOURCE: MEASURED, "ablation": k, "method": name,
                         **{c: row_of(r)[c] for c in ERRORS}, **interval_cols(iv)})
    if k in abl_ref.index:
        t = abl_ref.loc[k]
        abl_rows.append({SOURCE: THESIS, "ablation": k, "method": t["method"], **{c: float(t[c]) for c in ERRORS},
                         **interval_cols(None)})
table(pd.DataFrame(abl_rows).rename(columns=LABELS), "tab:ablation",
      f"Ablations at 0.5 s, all points. Measured: {SETUP}; thesis: {THESIS_SETUP}. $\\Delta$ Abs Rel − ours: "
      f"mean per-image paired difference (> 0: ours lower), 95 % bootstrap interval."
      + missing_text(missing[abl_missing_from:]))
display(Markdown("\n".join("- " + compare("ours_500ms", f"ablation_{k}") for k in ABLATIONS)))

# %% [markdown]
# ## fig:icpr_qualitative — forecasts of the same test frames
#
# For a few test frames (those of the saved samples with the most moving-object pixels): the
# four context frames t−3 … t (the only input), the image of frame t+n (not an input, shown for
# reference), the 0.5 s forecasts of ours and of ForecastMonodepth2 (median-scaled as evaluated)
# and the LiDAR GT of t+n, one depth colour scale per row. Cyan: the moving objects (the
# renderer's dynamic mask of t+n). Yellow: the part of frame t+n that frame t did not see — the
# pixels whose 3-D point (the renderer's dense depth of t+n, or the LiDAR points where there is
# none) projects outside frame t's image under the GT ego motion from t to t+n (newly uncovered
# occluded regions are not included). Under each forecast: its AbsRel on the LiDAR points of
# the entering region / moving objects / the rest.

# %%
FIG = {"ours_500ms": "Ours", "forecast_monodepth2_500ms": "ForecastMonodepth2"}
fig_missing_from = len(missing)
samples = {k: np.load(p) for k in FIG if (p := find("samples", k, "npz"))}
kitti_root = Path(params.data.kitti_root)


def meta_of(key: str) -> dict:
    return (metrics_of(key) or {}).get("_meta", {})


target = int(meta_of("ours_500ms").get("target_offset") or meta_of("forecast_monodepth2_500ms").get("target_offset")
             or HORIZONS["500ms"][1])
offsets = [int(o) for o in (meta_of("ours_500ms").get("input_offsets") or (-3, -2, -1, 0))]
fig_notes = []
first_key = next(iter(samples), None)
first = samples.get(first_key)
item_sets = [{str(x) for x in s["items"]} for s in samples.values()]
shared = [str(it) for it in first["items"] if all(str(it) in items for items in item_sets)] if samples else []
if not samples:
    note("No forecast samples yet: fig:icpr_qualitative is not drawn.")
elif not shared:
    note("The forecasts' samples share no test frame, so fig:icpr_qualitative is not drawn: "
         + "; ".join(f"{k}: {', '.join(str(x) for x in s['items'])}" for k, s in samples.items()))
else:
    index = {k: {str(it): j for j, it in enumerate(s["items"])} for k, s in samples.items()}
    # the frames with the most moving-object pixels (stable order among ties)
    dyn_count = {it: int(first["dynamic"][index[first_key][it]].sum()) for it in shared}
    chosen = sorted(shared, key=lambda it: -dyn_count[it])[:3]

    drives: dict[str, kitti_raw.KittiRawDrive | None] = {}

    def drive_of(folder: str) -> kitti_raw.KittiRawDrive | None:
        if folder not in drives:
            try:
                drives[folder] = kitti_raw.KittiRawDrive.from_folder(kitti_root, folder)
            except Exception as err:  # a missing root or drive: the figure goes on without context frames
                drives[folder] = None
                fig_notes.append(f"no KITTI drive {folder} under {kitti_root} ({type(err).__name__}: {err})")
        return drives[folder]

    def context_frames(folder: str, frame: int, cam: int) -> list | None:
        d = drive_of(folder)
        if d is None:
            return None
        try:
            return [d.image(frame + o, cam) for o in offsets]
        except Exception as err:
            fig_notes.append(f"{folder} frame {frame}: context frames unreadable ({type(err).__name__}: {err})")
            return None

    def camera_poses(d: kitti_raw.KittiRawDrive, cam: int) -> tuple[np.ndarray, str]:
        """Per-frame T_ref_cam (4x4): the renderer's camera poses where the drive has them, else the OXTS."""
        if cam == 2 and synth_gt.has_synth_gt(d.path):
            return synth_gt.read_camera_poses(d.path), "the renderer's camera poses"
        return d.poses_cam(cam), "the OXTS poses"

    def entering_region(folder: str, t: int, cam: int, sparse_gt: np.ndarray) -> tuple[np.ndarray | None, str]:
        """(H, W) bool: pixels of frame t+n whose 3-D point projects outside frame t's image (or behind
        it) under the GT ego motion t → t+n; with no dense depth, only the LiDAR points of t+n."""
        d = drive_of(folder)
        if d is None:
            return None, "no drive"
        H, W = sparse_gt.shape
        try:
            poses, pose_src = camera_poses(d, cam)
            depth, depth_src = None, "the LiDAR points of t+n"
            if synth_gt.has_synth_gt(d.path):
                depth = synth_gt.read_dense_depth(d.path, t + target, cam)
                depth_src = "the renderer's dense depth of t+n"
            native = d.image(t + target, cam).shape[:2]
            K = scale_intrinsics(torch.from_numpy(d.K(cam)).double(), W / native[1], H / native[0]).numpy()
        except Exception as err:
            return None, f"{type(err).__name__}: {err}"
        if max(t, t + target) >= len(poses):
            return None, f"no pose for frame {t + target}"
        if depth is None:
            depth, known = sparse_gt.astype(np.float64), sparse_gt > 0
        else:
            if depth.shape != (H, W):
                depth = cv2.resize(depth, (W, H), interpolation=cv2.INTER_NEAREST)
            known = np.ones((H, W), bool)
            depth = np.where(depth > 0, depth, 1e4).astype(np.float64)  # sky: a point far away
        v, u = np.mgrid[0:H, 0:W]
        pix = np.stack([u.ravel(), v.ravel(), np.ones(H * W)]).astype(np.float64)
        X = (np.linalg.inv(K) @ pix) * depth.ravel()[None]
        T = np.linalg.inv(poses[t]) @ poses[t + target]  # points of camera t+n -> camera t
        Xt = T[:3, :3] @ X + T[:3, 3:4]
        z = Xt[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (K @ Xt)[:2] / z
        outside = (z <= 1e-3) | (uv[0] < -0.5) | (uv[0] > W - 0.5) | (uv[1] < -0.5) | (uv[1] > H - 0.5)
        return outside.reshape(H, W) & known, f"{depth_src} and {pose_src}"

    n_ctx = len(offsets)
    rows_ctx = {}
    for it in chosen:
        folder, frame, side = it.split()
        rows_ctx[it] = context_frames(folder, int(frame), kitti_raw.side_to_cam(side))
    with_ctx = all(c is not None for c in rows_ctx.values())
    if not with_ctx:
        fig_notes.append("the context frames are not drawn (the KITTI root is not readable here)")
    h, w = first["gt"].shape[1:]
    cols = (n_ctx if with_ctx else 0) + 1 + len(samples) + 1
    fig, axes = plt.subplots(len(chosen), cols, figsize=(2.3 * cols, len(chosen) * (2.3 * h / w + 0.45) + 0.9),
                             squeeze=False, layout="constrained")
    region_sources = set()
    for i, it in enumerate(chosen):
        folder, frame, side = it.split()
        t, cam = int(frame), kitti_raw.side_to_cam(side)
        j0 = index[first_key][it]
        gt = first["gt"][j0].astype(np.float32)
        dyn = first["dynamic"][j0].astype(bool)
        valid = gt > 0
        ys, xs = np.nonzero(valid)
        enter, how = entering_region(folder, t, cam, gt)
        if enter is None and how != "no drive":  # a missing drive is noted once, above
            fig_notes.append(f"{it}: entering region not marked ({how})")
        else:
            region_sources.add(how)
        lo, hi = (np.percentile(gt[valid], [2, 98]) if valid.any() else (2.0, 80.0))
        norm = LogNorm(vmin=max(float(lo), 1.0), vmax=min(max(float(hi), float(lo) + 1.0), 80.0))

        def mark(ax, region=True):
            if dyn.any():
                ax.contour(dyn.astype(np.float32), levels=[0.5], colors="cyan", linewidths=0.7)
            if region and enter is not None and enter.any():
                overlay = np.zeros((h, w, 4), np.float32)
                overlay[enter] = (1.0, 0.85, 0.0, 0.35)
                ax.imshow(overlay, interpolation="nearest")
                ax.contour(enter.astype(np.float32), levels=[0.5], colors="yellow", linewidths=0.7,
                           linestyles="dashed")

        j = 0
        if with_ctx:
            for o, image in zip(offsets, rows_ctx[it]):
                axes[i, j].imshow(image, interpolation="nearest")
                if i == 0:
                    axes[i, j].set_title("t" if o == 0 else f"t{o:+d}")
                j += 1
        axes[i, j].imshow(first["rgb"][j0], interpolation="nearest")
        mark(axes[i, j])
        if i == 0:
            axes[i, j].set_title(f"t+{target} (not an input)")
        j += 1
        for k, label in FIG.items():
            if k not in samples:
                continue
            pred = samples[k]["pred"][index[k][it]].astype(np.float32)
            ax = axes[i, j]
            ax.imshow(pred, cmap="Spectral", norm=norm, interpolation="nearest")
            mark(ax)
            rel = np.abs(pred[valid] - gt[valid]) / gt[valid]
            in_enter = enter[valid] if enter is not None else np.zeros(len(rel), bool)
            groups = {"enter": in_enter, "dyn": dyn[valid] & ~in_enter}
            groups["rest"] = ~(groups["enter"] | groups["dyn"])
            ax.set_xlabel(" / ".join(f"{g} {rel[s].mean():.3f}" for g, s in groups.items() if s.any()),
                          fontsize=7, labelpad=1)
            if i == 0:
                ax.set_title(f"{label} (forecast)")
            j += 1
        ax = axes[i, j]
        ax.imshow(np.zeros_like(gt), cmap="gray", vmin=0, vmax=1)
        ax.scatter(xs, ys, c=gt[valid], s=0.8, cmap="Spectral", norm=norm, linewidths=0)
        mark(ax)
        if i == 0:
            ax.set_title(f"LiDAR GT t+{target}")
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="Spectral"), ax=axes[i, -len(samples) - 1:],
                     location="right", label="depth [m]", shrink=0.9, aspect=12)
        drive = folder.split("_drive_")[-1].removesuffix("_sync")
        axes[i, 0].set_ylabel(f"({chr(97 + i)}) drive {drive}\nt = frame {t}", fontsize=7)
    for ax in axes.ravel():
        ax.set_xticks([]), ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_visible(False)
    handles = [Line2D([], [], color="cyan", lw=1.2, label="moving objects (dynamic mask of t+n)")]
    if region_sources:
        handles.append(Line2D([], [], color="yellow", lw=1.2, ls="--",
                              label="enters the view between t and t+n (not seen by frame t)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    show(fig, "fig:icpr_qualitative")
    text = ("Test frames: " + "; ".join(f"({chr(97 + i)}) {it}" for i, it in enumerate(chosen))
            + f". Horizon n = {target} frames; context offsets {offsets}. Measured: {SETUP}.")
    if region_sources:
        text += " Entering region from " + "; ".join(sorted(region_sources)) + "."
    else:
        text += " The entering region is not marked (no GT depth and poses readable here); only the moving objects are."
    if fig_notes:
        text += " Notes: " + "; ".join(dict.fromkeys(fig_notes)) + "."
    display(Markdown(text))
if missing[fig_missing_from:]:
    note(missing_text(missing[fig_missing_from:]).strip())

# %% [markdown]
# ## Training times and curves
#
# Steps of each chapter-5 training (`runs/ch5/<name>/train_metrics.json`) and the wall time
# `dvc repro` recorded for its stage (`results/bench/stage_times_ch5.json`: the whole command,
# data loading included; the last invocation only, so a resumed run counts what it ran), and the
# training loss logged through dvclive where the run is on this machine. Measured time is kept
# out of the run folders so that their hashes in `dvc.lock` are reproducible.

# %%
if not train_times:
    note(f"No chapter-5 training runs under {RUNS / CHAPTER} on this machine (pull them from the DVC cache or "
         "run the training stages): times and curves skipped.")
else:
    tt_rows = [{"run": name, "stage minutes": t.get("minutes", np.nan), "steps": t["steps"],
                "s/step": 60 * t["minutes"] / t["steps"] if "minutes" in t and t["steps"] else np.nan,
                "recorded": t.get("date", "not run by dvc repro"), "torch threads": params.runtime.threads}
               for name, t in train_times.items()]
    table(pd.DataFrame(tt_rows), "tab:ch5_train_times",
          f"Wall time of each chapter-5 training stage on this machine, as dvc repro recorded it ({SETUP}); "
          "steps: the run's total (a resumed run's minutes cover its last invocation only, so its s/step is a "
          "lower bound); thesis: 20 epochs on a GPU (no times reported).")
    curves = {name: RUNS / CHAPTER / name / "dvclive/plots/metrics/train/loss.tsv" for name in train_times}
    curves = {name: pd.read_csv(p, sep="\t") for name, p in curves.items() if p.is_file()}
    if curves:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        for name, c in curves.items():
            ax.plot(c["step"], c["loss"], label=name, lw=0.9)
        ax.set_xlabel("step"), ax.set_ylabel("training loss"), ax.set_title("chapter-5 objectives")
        ax.legend(fontsize=7)
        show(fig, "fig:ch5_train_curves")
    else:
        note("No dvclive loss curves in the chapter-5 runs on this machine.")

# %% [markdown]
# ## Result files this notebook could not find

# %%
display(Markdown("\n".join(f"- `{RESULTS / m}`" for m in missing) if missing
                 else "_None: every result file was read._"))
