# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 6 — STDepthFormer: video-to-video depth with spatio-temporal consistency
#
# STDepthFormer maps the four context frames t−3 … t to a sequence of depth states D(t), D(t+1),
# D(t+3), D(t+5): a Swin backbone shared over the frames, a multi-scale spatio-temporal block
# (Swin attention over the patches of all frames), a recursive state predictor
# F(t+m) = f(F(t+m−1)) and one depth decoder for every state. It is trained by warping, for every
# target, its two neighbours I(tgt−1) and I(tgt+1) with the target's depth and the poses of a
# triplet pose network (sec:objectivefn), summed over the targets. This notebook renders the
# chapter's study from the pipeline's measured results on the (synthetic) KITTI Eigen split:
# the error per predicted step beside the chapter-5 forecasters (tab:results-1), static and
# dynamic points beside chapter 4's models and the stereo-trained variant
# (tab:stdepth_staticVSdynamic), the ablations E1–E3 (fig:ablations-chap6), whether E2's
# samples differ, one forecast sequence (fig:qualitative_perf) and the generalisation study
# without retraining (fig:generalization_study).
#
# **How this differs from the thesis's set-up** (stated again beside each table): the world is
# synthetic, the input is the `cpu` preset's resolution, the Swin is narrower and shallower
# and trained from scratch (thesis: Swin-T from ImageNet), and the budget is a few hundred steps
# (thesis: 6 epochs). Measured and reported rows sit side by side for orientation, not as a
# like-for-like comparison.
#
# Everything is read from result files under `results_root`: `ch6/metrics/<variant>/t<n>.json`,
# `ch6/per_image/<variant>/t<n>.csv`, `ch6/samples/<variant>/t<n>.npz` (the chapter's
# evaluation stages), `ch6/metrics/e2_vae/vae_spread.json`, `ch5/{metrics,per_image,samples}/`
# (the chapter-5 forecasters at 0.5 s), `ch4/{metrics,per_image}/` (chapter 4's method and
# the ManyDepth-style model), `ch6/{metrics,per_image}/generalisation/` (the generalisation study)
# and `ch6/intervals.csv` (stage `intervals_ch6`: every bootstrap interval shown, from those
# per-image files). Training steps come from `runs/ch6/*/train_metrics.json`, training times from
# `bench/stage_times_ch6.json` (what `dvc repro` recorded per stage). A missing file is
# named where it is needed and its rows are left out.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"
results_root = "results"  # where the result files are read from
runs_root = "runs"  # training runs (train_metrics.json); optional

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import HTML, Markdown, display
from matplotlib.colors import LogNorm

from depthcast.claims.bootstrap import Interval
from depthcast.config import load_params
from depthcast.evaluation.intervals import FILE as INTERVALS_FILE
from depthcast.evaluation.intervals import Comparison, Intervals, Sample
from depthcast.metrics.depth import METRICS
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import SOURCE, label_to_name, load_reference, with_sources, write_table
from depthcast.stage_times import training_times

params = load_params(params_path)
apply_style()
CHAPTER = "ch6"
OUT = Path(out_root)
RESULTS = Path(results_root)
RUNS = Path(runs_root)
LABELS = {m.name: m.label for m in METRICS}
COLS = ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"]  # tab:results-1's column order
if set(COLS) != set(LABELS):
    raise ValueError(f"the chapter's columns {COLS} no longer match depthcast.metrics.depth.METRICS {sorted(LABELS)}")
ERRORS = COLS[:4]  # tab:stdepth_staticVSdynamic's columns
STEPS = {0: "t=0", 1: "t=1 / 0.1 s", 3: "t=3 / 0.3 s", 5: "t=5 / 0.5 s"}   # at 10 Hz
missing: list[str] = []
_cache: dict = {}


def note(text: str) -> None:
    display(Markdown(f"_{text}_"))


def find(chapter: str, kind: str, key: str, ext: str) -> Path | None:
    """``results_root/<chapter>/<kind>/<key>.<ext>``, or None (and a note naming it, once)."""
    path = RESULTS / chapter / kind / f"{key}.{ext}"
    if path.is_file():
        return path
    rel = f"{chapter}/{kind}/{key}.{ext}"
    if rel not in missing:
        missing.append(rel)
        note(f"{RESULTS / rel} is missing: the rows that need it are left out (run its pipeline stage).")
    return None


def metrics_of(key: str, chapter: str = CHAPTER) -> dict | None:
    if (chapter, "m", key) not in _cache:
        path = find(chapter, "metrics", key, "json")
        _cache[(chapter, "m", key)] = json.loads(path.read_text()) if path else None
    return _cache[(chapter, "m", key)]


def image_values(key: str, subset: str = "all", metric: str = "abs_rel", chapter: str = CHAPTER) -> pd.Series | None:
    if (chapter, "pi", key) not in _cache:
        path = find(chapter, "per_image", key, "csv")
        _cache[(chapter, "pi", key)] = pd.read_csv(path) if path else None
    df = _cache[(chapter, "pi", key)]
    return None if df is None else df[df["subset"] == subset].set_index("item")[metric]


INTERVALS = Intervals(RESULTS / CHAPTER / INTERVALS_FILE)  # stage intervals_ch6


def paired(a: tuple[str, str], b: tuple[str, str], subset: str = "all", metric: str = "abs_rel") -> Interval | None:
    """Mean per-image ``a`` − ``b`` (each ``(chapter, key)``), paired on the test frame, 95 % bootstrap."""
    return INTERVALS.interval(Comparison("difference", Sample(*a, subset, metric), Sample(*b, subset, metric)))


def mean_interval(key: str) -> Interval | None:
    """Mean per-image AbsRel of ``key`` (this chapter), 95 % bootstrap interval over the images."""
    return INTERVALS.interval(Comparison("mean", Sample(CHAPTER, key)))


def row_of(m: dict | None, subset: str = "all", cols=COLS) -> dict:
    part = (m or {}).get(subset) or {}
    return {k: part.get(k, np.nan) for k in cols}


def show(fig, label: str) -> None:
    save_figure(fig, CHAPTER, label, root=OUT)
    display(fig)
    plt.close(fig)


def table(df: pd.DataFrame, label: str, caption: str) -> None:
    write_table(df, CHAPTER, label, caption, root=OUT)
    display(Markdown(f"**{label}** — {caption}"))
    styler = df.style.format(precision=3, na_rep="–").hide(axis="index").set_uuid(label_to_name(label))
    display(HTML(styler.to_html()))


def fmt_iv(iv: Interval | None) -> str:
    return "not measured" if iv is None else f"{iv.effect:+.3f} [{iv.low:+.3f}, {iv.high:+.3f}] ({iv.n} images)"


# ----------------------------------------------------------------- the set-up, as the params say it
net = params.ch6.model
train_times = training_times(CHAPTER, RUNS, Path(results_root) / "bench")
steps_run = sorted({t["steps"] for t in train_times.values()})
BUDGET = (f"{'/'.join(map(str, steps_run))} steps of batch {params.ch6.train.batch_size} (runs/ch6/*/train_metrics.json)"
          if steps_run else f"{params.ch6.train.max_steps} steps of batch {params.ch6.train.batch_size} (params ch6)")
SETUP = (f"synthetic KITTI-like world, input {params.data.width}×{params.data.height}, Swin of embedding "
         f"{net.embed_dim} and depths {net.depths} {'from ' + net.backbone_weights if net.backbone_weights else 'from scratch'}, "
         f"ST-block / state predictor of embedding {net.st_embed} and depth {net.st_depth}, {BUDGET}"
         + (", every variant started from the single-frame model (ch6.warm_start)" if params.ch6.warm_start else ""))
THESIS_SETUP = "real KITTI (Eigen split), 640×192, Swin-T from ImageNet, 6 epochs of batch 4"
display(Markdown(f"Measured set-up: {SETUP}. Thesis: {THESIS_SETUP}."))

# %% [markdown]
# ## tab:results-1 — the error of every predicted state
#
# Each state D(t+n), predicted from the context t−3 … t, is scored against the LiDAR GT of
# frame t+n (points up to 80 m in the Garg crop, median scaling per image; the depth decoder's
# sigmoid mapped to [0.5, 100] at evaluation, as the thesis states). At t+5 the chapter-5
# forecasters at 0.5 s sit beside it (same test frames, same GT); the last columns give the
# paired per-image AbsRel difference of each row minus STDepthFormer's D(t+5) (> 0: ours lower).

# %%
rows, from_missing = [], len(missing)
for n, printed in STEPS.items():
    r = metrics_of(f"ours/t{n}")
    if r is not None:
        rows.append({"predicted": printed, "method": "Ours (STDepthFormer)", **row_of(r), "Δ Abs Rel − ours t+5": np.nan})
r = metrics_of("inference_only/t0")
if r is not None:
    rows.append({"predicted": STEPS[0], "method": "Ours, trained for D(t) only", **row_of(r),
                 "Δ Abs Rel − ours t+5": np.nan})
for key, name in (("ours_500ms", "Chapter-5 forecaster (TAM)"), ("forecast_monodepth2_500ms", "ForecastMonodepth2-style")):
    r = metrics_of(key, "ch5")
    if r is not None:
        iv = paired(("ch5", key), (CHAPTER, "ours/t5"))
        rows.append({"predicted": STEPS[5], "method": name, **row_of(r), "Δ Abs Rel − ours t+5": iv.effect if iv else np.nan})
measured = pd.DataFrame(rows, columns=["predicted", "method", *COLS, "Δ Abs Rel − ours t+5"])
results_1 = with_sources(measured, load_reference(CHAPTER, "tab:results-1"))
table(results_1.rename(columns=LABELS), "tab:results-1",
      f"KITTI Eigen split (measured: the synthetic stand-in), each state scored against the GT of its own frame. "
      f"Measured: {SETUP}; thesis: {THESIS_SETUP}. The thesis's first two rows print RMSE log before RMSE; "
      f"here they sit in their columns."
      + (f" Not measured yet: {', '.join(missing[from_missing:])}." if missing[from_missing:] else ""))

# %% [markdown]
# **Does the error grow from t to t+5?** (C6.2; the thesis: 0.110 → 0.121 → 0.146 → 0.165.)
# Paired per-image differences of consecutive states, and the figure of AbsRel per step with
# its 95 % bootstrap interval:

# %%
grow = []
for a, b in ((1, 0), (3, 1), (5, 3)):
    iv = paired((CHAPTER, f"ours/t{a}"), (CHAPTER, f"ours/t{b}"))
    grow.append(f"- D(t+{a}) − D(t+{b}): {fmt_iv(iv)}")
display(Markdown("\n".join(grow)))
fig, ax = plt.subplots(figsize=(5, 3.2))
ref = load_reference(CHAPTER, "tab:results-1")
thesis_curve = [float(ref[(ref["predicted"] == STEPS[n]) & (ref["method"] == "Ours (STDepthFormer)")]["abs_rel"].iloc[0])
                for n in STEPS]
ax.plot(list(STEPS), thesis_curve, "o--", color="0.5", label="thesis (reported)")
points = [(n, iv) for n in STEPS if (iv := mean_interval(f"ours/t{n}")) is not None]
if points:
    ns, ivs = zip(*points)
    ax.errorbar(ns, [iv.effect for iv in ivs], yerr=[[iv.effect - iv.low for iv in ivs], [iv.high - iv.effect for iv in ivs]],
                fmt="o-", capsize=3, label="measured (95 % bootstrap)")
ax.set_xlabel("predicted step n (frames at 10 Hz)")
ax.set_ylabel("Abs Rel")
ax.set_xticks(list(STEPS))
ax.legend()
ax.set_title("Error per predicted state")
show(fig, "fig:ch6_error_per_step")

# %% [markdown]
# **Why the error does or does not grow** (not in the thesis). Three checks per step n: is the
# state predictor used (how far the median-normalised map D(t+n) moves from D(t), from the
# evaluation's `horizon.json`), does each target's term reach the loss (its training loss,
# mean of the last quarter of the logged steps), and how much error the horizon adds at all:
# the model's own D(t) scored against the GT of t+n (the present depth reused as the forecast),
# paired with the forecast per test frame (< 0: the forecast beats the reused present).

# %%
horizon_path = RESULTS / CHAPTER / "metrics" / "ours" / "horizon.json"
horizon = json.loads(horizon_path.read_text()) if horizon_path.is_file() else None
if horizon is None:
    note(f"{horizon_path} is missing: the map-change column is left out (run evaluate_ch6@ours).")


def late_loss(run: str, name: str) -> float:
    """Mean of the last quarter of a logged training curve (NaN if it was not logged)."""
    path = RUNS / CHAPTER / run / "dvclive" / "plots" / "metrics" / "train" / f"{name}.tsv"
    if not path.is_file():
        return np.nan
    values = pd.read_csv(path, sep="\t")[name]
    return float(values.iloc[-max(1, len(values) // 4):].mean())


rows = []
for n in STEPS:
    forecast = row_of(metrics_of(f"ours/t{n}"))["abs_rel"]
    reused = forecast if n == 0 else row_of(metrics_of(f"ours/t0_as_t{n}"))["abs_rel"]
    iv = None if n == 0 else paired((CHAPTER, f"ours/t{n}"), (CHAPTER, f"ours/t0_as_t{n}"))
    change = 0.0 if n == 0 else (horizon or {}).get("relative_change_from_t", {}).get(str(n), np.nan)
    rows.append({"predicted": STEPS[n], "AbsRel of D(t+n)": forecast, "AbsRel of D(t) reused": reused,
                 "forecast − reused": iv.effect if iv else np.nan, "95 % low": iv.low if iv else np.nan,
                 "95 % high": iv.high if iv else np.nan, "map change from D(t) [%]": 100 * change,
                 "training loss of the target": late_loss("ours", f"target_{n}")})
horizon_table = pd.DataFrame(rows)
table(horizon_table, "tab:ch6_horizon",
      f"Each state against the GT of its frame, beside the same model's D(t) scored against that GT; the paired "
      f"per-image difference with its 95 % bootstrap interval; the mean relative change of the median-normalised map "
      f"from D(t); the target's photometric term in training (last quarter of the logged steps). Measured: {SETUP}. "
      f"Not in the thesis.")
if horizon is not None:
    steps_change = ", ".join(f"{k}: {100 * v:.1f} %" for k, v in horizon["relative_change_from_previous"].items())
    display(Markdown(f"Map change between consecutive scored states: {steps_change}."))

# %% [markdown]
# ## tab:stdepth_staticVSdynamic — static and dynamic points at t
#
# D(t) of STDepthFormer and of its stereo-trained variant (E3: each target warped from the rig's
# other camera with the known extrinsics, no pose network; scored **without** median scaling, its
# metric scale is checked below) beside chapter 4's instance-aware method and the ManyDepth-style
# cost-volume model (both evaluated by chapter 4 on the same test frames). Dynamic: the points on
# objects that move (the renderer's dynamic mask); per-category mean: (static + dynamic) / 2.

# %%
MODELS = [("ch4", "manydepth", "ManyDepth-style (chapter 4)"), ("ch4", "ours", "Boulahbal et al. (chapter 4 method)"),
          (CHAPTER, "ours/t0", "Ours"), (CHAPTER, "e3_stereo/t0", "Ours + stereo")]
SUBSETS = {"all": "All points mean", "dynamic": "Only dynamic", "static": "Only static",
           "per_category_mean": "Per category mean"}
rows, from_missing = [], len(missing)
for subset, printed in SUBSETS.items():
    for chapter, key, name in MODELS:
        r = metrics_of(key, chapter)
        if r is not None:
            rows.append({"evaluation": printed, "model": name, **row_of(r, subset, ERRORS)})
sd = with_sources(pd.DataFrame(rows, columns=["evaluation", "model", *ERRORS]),
                  load_reference(CHAPTER, "tab:stdepth_staticVSdynamic"))
table(sd.rename(columns=LABELS), "tab:stdepth_staticVSdynamic",
      f"Static and dynamic points of D(t) (measured: the synthetic stand-in; {SETUP}; chapter-4 rows as chapter 4 "
      f"trained them). Ours + stereo is metric (no median scaling). Thesis: {THESIS_SETUP}."
      + (f" Not measured yet: {', '.join(missing[from_missing:])}." if missing[from_missing:] else ""))
dyn = [f"- {name} − Ours + stereo on dynamic points: {fmt_iv(paired((ch, key), (CHAPTER, 'e3_stereo/t0'), 'dynamic'))}"
       for ch, key, name in MODELS[:3]]
display(Markdown("Paired per-image AbsRel differences on the dynamic points (> 0: the stereo variant lower; C6.3):\n"
                 + "\n".join(dyn)))
scale = image_values("e3_stereo/t0_median_scaled", "all", "scale")
stereo_info = RUNS / CHAPTER / "e3_stereo" / "model.json"
searched = json.loads(stereo_info.read_text()).get("stereo_scale") if stereo_info.is_file() else None
if scale is not None:
    display(Markdown(f"**The stereo variant's scale:** the median-scaling factor GT / prediction that the same model "
                     f"would get, per test image: median {scale.median():.3f} (5–95 %: {scale.quantile(0.05):.3f}–"
                     f"{scale.quantile(0.95):.3f}; 1 = metric). Its AbsRel with median scaling: "
                     f"{row_of(metrics_of('e3_stereo/t0_median_scaled'))['abs_rel']:.3f}, without: "
                     f"{row_of(metrics_of('e3_stereo/t0'))['abs_rel']:.3f}. Its depth is read in its training range "
                     f"[{params.ch6.model.min_depth}, {params.ch6.model.max_depth}] m, where it learned metres (the "
                     f"median-scaled models use the thesis's [{params.ch6.model.eval_min_depth}, "
                     f"{params.ch6.model.max_depth}])."
                     + (f" Warm-started from the monocular single-frame model, it was given the depth factor "
                        f"{searched['factor']:.1f} before training, the one of {len(searched['candidates'])} candidates "
                        f"with the lowest stereo photometric error on {params.ch6.stereo_scale.snippets} training "
                        f"snippets (no GT; depthkit.stdepth.fit_stereo_scale)." if searched else "")))

# %% [markdown]
# ## fig:ablations-chap6 — E1, E2, E3 against the full model at t+5
#
# E1: one state predictor per step instead of one shared; E2: a Gaussian latent in the state
# predictor (a VAE); E3: trained on stereo pairs instead of the pose network. AbsRel of D(t+5)
# with its 95 % bootstrap interval over the test frames (the thesis's figure has no numbers in
# its text; its caption's ordering is that the full model is best).

# %%
ABLATIONS = [("ours/t5", "Ours (shared)"), ("e1_unshared/t5", "E1 unshared"), ("e2_vae/t5", "E2 VAE"),
             ("e3_stereo/t5", "E3 stereo (metric)")]
bars = [(name, iv) for key, name in ABLATIONS if (iv := mean_interval(key)) is not None]
if bars:
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    names, ivs = zip(*bars)
    ax.bar(names, [iv.effect for iv in ivs], yerr=[[iv.effect - iv.low for iv in ivs], [iv.high - iv.effect for iv in ivs]],
           capsize=4, color=["C0", "C1", "C2", "C3"][:len(bars)])
    ax.set_ylabel("Abs Rel of D(t+5)")
    ax.set_title("Ablations (measured)")
    show(fig, "fig:ablations-chap6")
display(Markdown("\n".join(f"- {name} − Ours: {fmt_iv(paired((CHAPTER, key), (CHAPTER, 'ours/t5')))}"
                           for key, name in ABLATIONS[1:])))
spread_path = RESULTS / CHAPTER / "metrics" / "e2_vae" / "vae_spread.json"
if spread_path.is_file():
    s = json.loads(spread_path.read_text())
    display(Markdown(
        f"**Do E2's hypotheses differ?** Over {s['images']} test snippets, {s['samples']} samples of D(t+{s['target']}) "
        f"each: the samples' standard deviation is {100 * s['relative_std_across_samples']:.2f} % of their mean depth "
        f"per pixel, against {100 * s['relative_std_across_pixels']:.1f} % for the spread of depth over one sample's "
        f"pixels: the hypotheses differ by {s['relative_std_across_samples'] / s['relative_std_across_pixels']:.0%} of "
        f"the depth's spread within one map (the thesis saw its VAE collapse to one mode; a model that has not "
        f"learned the scene's structure says little about modes)."))
else:
    note(f"{spread_path} is missing: E2's sample spread is not reported.")

# %% [markdown]
# ## fig:qualitative_perf — one forecast sequence
#
# The first test frame that every sample set holds: the image of each predicted frame (not an
# input beyond t), STDepthFormer's states D(t) … D(t+5) (median-scaled as evaluated), the
# chapter-5 forecaster's D(t+5), and the LiDAR GT of each frame, one colour scale.

# %%
seq = {n: np.load(p) for n in STEPS if (p := find(CHAPTER, "samples", f"ours/t{n}", "npz"))}
ch5_samples = np.load(p) if (p := find("ch5", "samples", "ours_500ms", "npz")) else None
if len(seq) == len(STEPS):
    common = [str(i) for i in seq[0]["items"] if all(str(i) in {str(x) for x in s["items"]} for s in seq.values())]
    item = common[0] if common else None
else:
    item = None
if item is None:
    note("Not every state has saved samples of a shared test frame: fig:qualitative_perf is not drawn.")
else:
    idx = {n: [str(x) for x in s["items"]].index(item) for n, s in seq.items()}
    gts = [seq[n]["gt"][idx[n]].astype(np.float32) for n in STEPS]
    valid = np.concatenate([g[g > 0] for g in gts])
    norm = LogNorm(vmin=max(float(np.percentile(valid, 2)), 1.0), vmax=float(np.percentile(valid, 98)))
    has_ch5 = ch5_samples is not None and item in [str(x) for x in ch5_samples["items"]]
    fig, axes = plt.subplots(3, len(STEPS) + 1, figsize=(3.0 * (len(STEPS) + 1), 4.6))
    for j, n in enumerate(STEPS):
        s, i = seq[n], idx[n]
        axes[0, j].imshow(s["rgb"][i])
        axes[0, j].set_title(f"frame t+{n}")
        axes[1, j].imshow(s["pred"][i].astype(np.float32), cmap="magma_r", norm=norm)
        axes[1, j].set_title(f"ours D(t+{n})")
        g = gts[j]
        v, u = np.nonzero(g > 0)
        axes[2, j].scatter(u, v, c=g[v, u], s=1, cmap="magma_r", norm=norm)
        axes[2, j].set_xlim(0, g.shape[1])
        axes[2, j].set_ylim(g.shape[0], 0)
        axes[2, j].set_title(f"LiDAR GT t+{n}")
    if has_ch5:
        i = [str(x) for x in ch5_samples["items"]].index(item)
        axes[1, -1].imshow(ch5_samples["pred"][i].astype(np.float32), cmap="magma_r", norm=norm)
        axes[1, -1].set_title("chapter 5 D(t+5)")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0, -1].axis("off")
    axes[2, -1].axis("off")
    if not has_ch5:
        axes[1, -1].axis("off")
    fig.suptitle(f"test frame {item}")
    show(fig, "fig:qualitative_perf")

# %% [markdown]
# ## fig:generalization_study — depth inference off the training distribution
#
# The architecture trained for D(t) only (`inference_only`, k = 4 frames), the same network seeing
# the present frame alone (`ch6.single_frame`, k = 1: the single-frame Swin model, DepthFormer-like;
# with `ch6.warm_start` the other models' starting point)
# and chapter 4's ManyDepth-style cost-volume model (frames t−1, t and the intrinsics), all
# trained on KITTI and scored without retraining on: KITTI as trained; KITTI with every model told
# f = `focal_px` pixels and a centred principal point (only a model that reads K can be hurt);
# the Cityscapes stand-in (another city, camera height and field of view; GT from its disparity
# maps); and the RobotCar stand-in's overcast / rain / snow traversals (projected LiDAR-like GT).
# AbsRel with its 95 % bootstrap interval over the images; every model scores the same images. The
# black mark is the median-scaled constant map on each set: a model at the mark learned nothing.

# %%
GEN_MODELS = [*params.ch6.generalisation.variants, "manydepth"]
GEN_NAMES = {"inference_only": "Ours, inference only (k=4)", "single_frame": "Single-frame Swin (k=1)",
             "manydepth": "ManyDepth-style (ch. 4)", "constant": "median-scaled constant"}
gen = {m: metrics_of(f"generalisation/{m}") for m in GEN_MODELS}
if all(gen.values()):
    sets = list(gen[GEN_MODELS[0]]["sets"])
    fig, ax = plt.subplots(figsize=(10, 3.4))
    width = 0.8 / len(GEN_MODELS)
    for j, m in enumerate(GEN_MODELS):
        ivs = [mean_interval(f"generalisation/{m}/{name}") for name in sets]
        ax.bar(np.arange(len(sets)) + (j - (len(GEN_MODELS) - 1) / 2) * width, [iv.effect for iv in ivs], width,
               yerr=[[iv.effect - iv.low for iv in ivs], [iv.high - iv.effect for iv in ivs]], capsize=3,
               label=GEN_NAMES.get(m, m))
    floor = metrics_of("generalisation/constant")
    if floor:   # what a map that learned nothing scores on each set
        ax.scatter(range(len(sets)), [floor["sets"][name]["all"]["abs_rel"] for name in sets], marker="_", s=900,
                   color="k", zorder=3, label=GEN_NAMES["constant"])
    ax.set_xticks(range(len(sets)), [name.replace("_", "\n", 1) for name in sets])
    ax.set_ylabel("Abs Rel")
    ax.set_title("Generalisation without retraining (measured)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    show(fig, "fig:generalization_study")
    reported = {**gen, **({"constant": floor} if floor else {})}
    rows = [{"model": GEN_NAMES.get(m, m), "set": name, "images": v["n_images"], **row_of(v, cols=ERRORS)}
            for m, result in reported.items() for name, v in result["sets"].items()]
    table(pd.DataFrame(rows), "tab:ch6_generalisation",
          f"Generalisation study, measured ({SETUP}); the thesis gives this study as a figure without numbers.")
    display(Markdown("\n".join(
        f"- {name}: ManyDepth-style − {GEN_NAMES[v]}: "
        f"{fmt_iv(paired((CHAPTER, f'generalisation/manydepth/{name}'), (CHAPTER, f'generalisation/{v}/{name}')))}"
        for v in params.ch6.generalisation.variants for name in sets)))
else:
    note("The generalisation study's results are missing (stage generalise_ch6): fig:generalization_study is not drawn.")

# %% [markdown]
# ## Training time

# %%
if train_times:
    # the stage's wall time as dvc repro recorded it (results/bench/stage_times_ch6.json), not the run folder's
    tt = pd.DataFrame([{"variant": k, "steps": v["steps"], "stage minutes": v.get("minutes", np.nan),
                        "recorded": v.get("date", "not run by dvc repro"), "threads": params.runtime.threads}
                       for k, v in train_times.items()])
    display(HTML(tt.style.format(precision=2).hide(axis="index").set_uuid("ch6_train_time").to_html()))
else:
    note(f"No training times under {RUNS / CHAPTER}.")
if missing:
    note(f"Missing result files: {', '.join(missing)}.")
