# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 4 — self-supervised monocular depth: the baseline and the instance-aware method
#
# Chapter 4 relaxes the rigid-scene assumption of self-supervised depth: the source frames are
# warped with the ego pose *and* one piece-wise rigid pose per dynamic instance
# (eq:iros_warping). This notebook renders the chapter's study from the pipeline's measured
# results on the (synthetic) KITTI Eigen split: the Monodepth2-style baseline, the
# instance-aware model ("ours", = ablation A7), its ablations A1–A6, and Insta-DM- and
# ManyDepth-style re-implementations, all scored with the full protocol of DESIGN §5 (all,
# static and dynamic points, their per-category mean, distance ranges); then the instance poses
# against the renderer's true object motion, the frozen instance segmenter's mask quality and
# the depth network's test-time speed.
#
# **How this differs from the thesis's set-up** (stated again beside each table): the world is
# synthetic (KITTI-like drives rendered with exact depth, instance ids and object motion), the
# input is the `cpu` preset's resolution, backbones are small (a ResNet-18 pre-trained on the
# synthetic crops, under a BiFPN, instead of EfficientNet-b5/b6 from ImageNet and Cityscapes),
# and the budgets are a few hundred steps instead of 20–40 epochs. The instance-study models are
# trained on the left camera only (the renderer's instance labels exist for camera 2), on a
# smaller budget than the baseline. The instance masks are named by `ch4.instance.masks`.
#
# Everything is read from result files under `results_root` (default `results/`):
# `ch4/metrics/*.json`, `ch4/per_image/*.csv`, `ch4/samples/*.npz` (stages `evaluate_ch4_*`),
# `ch4/intervals.csv` (stage `intervals_ch4`: the bootstrap intervals shown),
# `ch4/object_poses/*` (stage `object_poses_ch4`), `ch4/diagnosis/*` (stage `diagnose_ch4`),
# `ch4/segmenter/mask_quality.json` (stage
# `train_ch4_segmenter`), and the benchmarks under `bench/` (run by hand; each may be missing).
# The baseline's training curves come from `runs/ch4/monodepth2`.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"
results_root = "results"  # where the result files are read from

# %%
import json
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import HTML, Markdown, display
from matplotlib.colors import LogNorm

from depthcast.config import load_params
from depthcast.evaluation.intervals import FILE as INTERVALS_FILE
from depthcast.evaluation.intervals import Comparison, Intervals, Sample
from depthcast.metrics.depth import METRICS
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import (MEASURED, SOURCE, THESIS, label_to_name, load_reference, with_sources,
                                     write_table)

with warnings.catch_warnings():  # tqdm.auto's notice (through timm) that the kernel has no widgets
    warnings.simplefilter("ignore")
    from depthcast.experiments.ch4_instance import OURS_VARIANT, ours_options

params = load_params(params_path)
apply_style()
CHAPTER = "ch4"
OUT = Path(out_root)
RESULTS = Path(results_root)
COLS = [m.name for m in METRICS]
LABELS = {m.name: m.label for m in METRICS}
ERRORS = ["abs_rel", "sq_rel", "rmse", "rmse_log"]   # the columns of tab:staticVSdynamic / tab:ablations


def result(rel: str) -> Path:
    """A result file under ``results_root``; a clear error names the stage that writes it."""
    path = RESULTS / rel
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing — run its pipeline stage first (see the notebook's intro)")
    return path


def read_json(rel: str) -> dict:
    return json.loads(result(rel).read_text())


# the baseline and the two trivial references, as named by their evaluation stages
INIT = ("encoders pre-trained on the synthetic crops" if params.ch4.model.encoder_weights
        else "encoders from scratch")
MODELS = {"monodepth2": f"Monodepth2-style ({INIT})",
          "train_mean_scaled": "train-set mean, median-scaled (= per-image GT median)",
          "train_mean": "train-set mean (metric, no scaling)"}
# the instance study (A7 is the same run as ours, evaluated under both names)
INSTANCE = {"ours": f"Ours (= {OURS_VARIANT})", "insta_dm": "Insta-DM-style", "manydepth": "ManyDepth-style"}
# the ablations: the instance_depth entries of ch4.variants, ours last under its ablation name
ABLATIONS = (*(k for k, v in params.ch4.variants.items() if v.family == "instance_depth" and k != "ours"),
             OURS_VARIANT)
NAMES = {**INSTANCE, "monodepth2": "Monodepth2-style", **{a: a for a in ABLATIONS}}
metrics = {m: read_json(f"{CHAPTER}/metrics/{m}.json") for m in (*MODELS, *INSTANCE, *ABLATIONS)}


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


p4 = params.ch4
inst = p4.instance
MASKS = {"gt": "the renderer's instance masks (ground truth)",
         "segmenter": "the frozen instance segmenter's masks"}[inst.masks]
MASKS_SHORT = {"gt": "renderer (GT)", "segmenter": "segmenter"}[inst.masks]
# training budgets (steps × batch, cameras): the baseline trains on both cameras' snippets, the
# instance study on the left camera only (experiments/ch4_instance.py)
BUDGET = {"monodepth2": f"{p4.train.max_steps}×{p4.train.batch_size}, both cameras",
          **{m: f"{inst.train.max_steps}×{inst.train.batch_size}, left camera" for m in (*INSTANCE, *ABLATIONS)}}
RESOLUTION = f"{params.data.width}x{params.data.height}"
n_images = {m: metrics[m]["_meta"]["n_images"] for m in metrics}
if len(set(n_images.values())) > 1:
    display(Markdown(f"**Note:** the models were scored on different numbers of test images: {n_images}."))


def describe(name: str) -> dict[str, str]:
    """The descriptive columns of tab:ablations for ``name`` (A1..A7, ours), from the params."""
    o = ours_options(p4, name)
    f = o.fpn
    backbone = f"{f.backbone} ({'crops-pretrained' if f.weights else 'from scratch'}) + BiFPN {f.channels}×{f.repeats}"
    pose = o.pose_fpn or f
    return {"backbone": backbone,
            "ego-pose input": f"P{o.ego_level}" + (" (last stage)" if o.ego_level == 32 else ""),
            "shared backbone": "yes" if o.shared_backbone else f"no ({pose.backbone} + BiFPN {pose.channels}×{pose.repeats})",
            "piece-wise rigid pose": "yes" if o.piecewise else "no"}


ours_desc = describe("ours")
display(Markdown(
    f"Configuration (params `ch4`): encoder **{p4.model.encoder}** (weights: "
    f"{p4.model.encoder_weights or 'none, trained from scratch'}), separate pose encoder {p4.model.pose_encoder}, "
    f"input {params.data.height}×{params.data.width}, batch {p4.train.batch_size}, lr {p4.train.lr:g} "
    f"(×0.1 after {p4.lr_decay_at:.0%} of {p4.train.max_steps} steps), precision {p4.precision}; objective: "
    f"SSIM/L1 α={p4.loss.ssim_alpha}, smoothness {p4.loss.smoothness:g}, {p4.loss.scales} scales "
    f"({'upsampled to full resolution' if p4.loss.upsample else 'at their own resolution'}), "
    f"{'minimum' if p4.loss.min_reprojection else 'mean'} reprojection over the sources t−1, t+1, auto-mask "
    f"{'on' if p4.loss.automask else 'off'}"
    f"{f' after {p4.automask_warmup} warm-up steps without it' if p4.loss.automask and p4.automask_warmup else ''}. Depth D = 1/(aσ+b) in [{p4.model.min_depth}, {p4.model.max_depth}]. "
    f"Evaluation: {metrics['monodepth2']['_meta']['gt']} GT, crop {params.eval.crop}, "
    f"{metrics['monodepth2']['_meta']['n_images']} test images.\n\n"
    f"Instance study (params `ch4.instance`): instance masks **{inst.masks}** ({MASKS}), at most "
    f"{inst.max_instances} instances per image of at least {inst.min_instance_pixels} pixels; "
    f"{inst.train.max_steps} steps of batch {inst.train.batch_size} on the left camera, lr {inst.train.lr:g} "
    f"(×0.1 after {inst.lr_decay_at:.0%}), weight EMA {inst.ema_decay:g}"
    f"{f', {inst.automask_warmup} warm-up steps without the auto-mask' if inst.automask_warmup else ''}. "
    f"Ours (= {OURS_VARIANT}): {ours_desc['backbone']}, ego pose from {ours_desc['ego-pose input']}, "
    f"shared backbone: {ours_desc['shared backbone']}, piece-wise rigid instance poses: "
    f"{ours_desc['piece-wise rigid pose']} (transformer d={inst.ours['instance']['d_model']}, "
    f"{inst.ours['instance']['encoder_layers']}+{inst.ours['instance']['decoder_layers']} layers). "
    f"Thesis: EfficientNet-b6 + BiFPN 256, 40 epochs of batch 2 (ablations 20 epochs), EfficientPS masks."))

# %% [markdown]
# ## tab:results — all methods, all points
#
# Every measured method beside the thesis's table. Measured rows come from the synthetic world
# at the `cpu` preset's resolution and budgets (column *training*: steps × batch); the thesis's
# rows are real KITTI (ours: 640×192, ImageNet-initialised encoders, 40 epochs). They are
# side by side for orientation, not as a like-for-like comparison. *Supervision* follows the
# thesis: M raw images, S semantic/instance masks, TS teacher-student; the *instance masks*
# column says which masks the measured M+S rows were trained with. The ManyDepth-style network
# sees (t−1, t) at test time, the others t only.

# %%
SUPERVISION = {"monodepth2": "M", "manydepth": "M+TS", "insta_dm": "M+S", "ours": "M+S"}
measured = pd.DataFrame([
    {"method": NAMES.get(m) or MODELS[m], "supervision": SUPERVISION.get(m, "–"),
     "instance masks": MASKS_SHORT if SUPERVISION.get(m) == "M+S" else "–", "training": BUDGET.get(m, "–"),
     "resolution": RESOLUTION, **{k: metrics[m]["all"][k] for k in COLS}}
    for m in ("ours", "insta_dm", "manydepth", "monodepth2", "train_mean_scaled", "train_mean")])
reference = load_reference(CHAPTER, "tab:results")
rows = with_sources(measured, reference[["method", "supervision", "resolution", *COLS]])
rows = rows.fillna({"instance masks": "–", "training": "–"})
rows = rows[[SOURCE, "method", "supervision", "instance masks", "training", "resolution", *COLS]].rename(columns=LABELS)
offsets = metrics["manydepth"]["_meta"].get("input_offsets")
table(rows, "tab:results",
      f"KITTI Eigen split (measured: the synthetic stand-in), all points with GT; monocular rows median-scaled "
      f"per image. Measured instance-study rows: {inst.train.max_steps}×{inst.train.batch_size} steps on the left "
      f"camera with {MASKS}; Monodepth2-style: {p4.train.max_steps}×{p4.train.batch_size} on both cameras. "
      f"ManyDepth-style test input offsets {offsets}. Thesis rows: real KITTI at their own resolutions.")

# %% [markdown]
# ## tab:staticVSdynamic — static and dynamic points
#
# The same test images, scored separately on dynamic points (*only dynamic*) and on the rest
# (*only static*); the *per category mean* is the mean of the two rows, so that the dominant static
# points do not decide the ranking alone. Two definitions of dynamic points, each its own block
# (column *dynamic points*): the renderer's *moving objects*, and the thesis's, every instance of a
# *movable class* (parked cars included, as its Mask R-CNN marks them). The thesis's rows sit
# below the class-definition block, the definition they were measured with. Measured:
# ManyDepth-, Insta-DM-style, ours and the Monodepth2-style baseline (on its own, larger budget).

# %%
SUBSETS = {"all": "all points mean", "dynamic": "only dynamic", "static": "only static",
           "per_category_mean": "per category mean"}
# each motion subset under the thesis's definition (evaluation/depth.py: every movable-class instance)
CLASS_SUBSET = {"dynamic": "dynamic_class", "static": "static_class", "per_category_mean": "per_category_mean_class"}
MOVING, MOVABLE = "moving objects (renderer)", "movable classes (thesis)"
SVD = ("manydepth", "insta_dm", "ours", "monodepth2")
svd_reference = load_reference(CHAPTER, "tab:staticVSdynamic")
THESIS_STATIC_PCT = float(svd_reference["static_share_pct"].iloc[0])   # stated beside the table
svd_rows = []
for subset, evaluation in SUBSETS.items():
    definitions = (((MOVING, subset, "static_share"), (MOVABLE, CLASS_SUBSET[subset], "static_class_share"))
                   if subset in CLASS_SUBSET else (("–", subset, None),))
    for definition, key, share in definitions:
        for m in SVD:
            row = metrics[m].get(key) or {}
            svd_rows.append({SOURCE: MEASURED, "evaluation": evaluation, "dynamic points": definition,
                             "method": NAMES[m], "training": BUDGET[m], **{k: row.get(k, np.nan) for k in ERRORS},
                             "static share": (metrics[m].get(share) if share else None) or np.nan})
    for _, r in svd_reference[svd_reference["evaluation"] == evaluation].iterrows():
        svd_rows.append({SOURCE: THESIS, "evaluation": evaluation,
                         "dynamic points": MOVABLE if subset in CLASS_SUBSET else "–", "method": r["method"],
                         "training": "–", **{k: float(r[k]) for k in ERRORS}, "static share": np.nan})
svd = pd.DataFrame(svd_rows)
shares = {d: sorted({round(metrics[m][k], 4) for m in SVD if metrics[m].get(k) is not None})
          for d, k in ((MOVING, "static_share"), (MOVABLE, "static_class_share"))}
table(svd.rename(columns=LABELS), "tab:staticVSdynamic",
      "All / dynamic / static points and their per-category mean, under both definitions of dynamic points. "
      "Static share of the valid test points (measured): "
      + "; ".join(f"{d}: {', '.join(f'{v:.2%}' for v in vs) or 'not scored'}" for d, vs in shares.items())
      + f"; thesis, real KITTI: {THESIS_STATIC_PCT:.2f} %. Instance masks in training: {MASKS}.")

# %% [markdown]
# The thesis's headline numbers are differences between rows: ours against ManyDepth on dynamic
# points, static points and the per-category mean, and against Insta-DM. The same differences,
# measured and reported (the thesis column is computed from its rows; negative: ours has the
# lower error):

# %%
THESIS_SVD = {"manydepth": "ManyDepth", "insta_dm": "Insta-DM", "ours": "Ours"}
delta_rows = []
for subset, evaluation in SUBSETS.items():
    keys = ((MOVING, subset), (MOVABLE, CLASS_SUBSET[subset])) if subset in CLASS_SUBSET else (("–", subset),)
    ref = svd_reference[svd_reference["evaluation"] == evaluation].set_index("method")
    for definition, key in keys:
        for other in ("manydepth", "insta_dm"):
            row = {"evaluation": evaluation, "dynamic points": definition, "difference": f"ours − {NAMES[other]}"}
            for k in ("abs_rel", "sq_rel"):
                ours_v, other_v = ((metrics[m].get(key) or {}).get(k, np.nan) for m in ("ours", other))
                row[f"$\\Delta$ {LABELS[k]} measured"] = ours_v - other_v
                row[f"$\\Delta$ {LABELS[k]} thesis"] = float(ref.loc[THESIS_SVD["ours"], k] - ref.loc[THESIS_SVD[other], k])
            delta_rows.append(row)
table(pd.DataFrame(delta_rows), "tab:ch4_staticVSdynamic_deltas",
      "Differences of tab:staticVSdynamic's rows: ours minus ManyDepth-/Insta-DM-style (negative = ours better).")

# %% [markdown]
# ## tab:ablations — what each part contributes
#
# A1–A7 are the entries of `ch4.variants` (A7 is `ours`) on the preset's base model; the
# descriptive columns are derived from the params (`ch4.variants`, `ch4.instance.ours`,
# `resnet_fpn`, `larger_fpn`). In the `cpu` preset the base backbone is the crops-pretrained ResNet-18 (the
# only pre-trained encoder here), so A1 differs from A2–A4 only in reading the ego pose from the
# last stage (P32, the thesis's "Layer5"), and A7's "larger backbone" is the same ResNet-18 under
# a wider, deeper BiFPN, where the thesis uses EfficientNet-b5 (A2–A6) and -b6 (A7). A1–A4 have a
# separate pose backbone of the same architecture. The thesis trained the ablations for 20
# epochs; here they have the budget of the other instance-study models. The last column, AbsRel
# on dynamic points, is not in the thesis's table (it has no value there).

# %%
abl_reference = load_reference(CHAPTER, "tab:ablations").set_index("ablation")
DYN = f"{LABELS['abs_rel']} (dynamic points)"
abl_rows = []
for a in ABLATIONS:
    abl_rows.append({SOURCE: MEASURED, "ablation": a, **describe(a), **{k: metrics[a]["all"][k] for k in ERRORS},
                     DYN: (metrics[a]["dynamic"] or {}).get("abs_rel", np.nan)})
    if a in abl_reference.index:
        r = abl_reference.loc[a]
        abl_rows.append({SOURCE: THESIS, "ablation": a, "backbone": r["backbone"], "ego-pose input": r["ego_pose_input"],
                         "shared backbone": r["shared_backbone"], "piece-wise rigid pose": r["piecewise_rigid_pose"],
                         **{k: float(r[k]) for k in ERRORS}, DYN: np.nan})
table(pd.DataFrame(abl_rows).rename(columns=LABELS), "tab:ablations",
      f"Ablations, all points (and AbsRel on dynamic points). Measured: {inst.train.max_steps}×"
      f"{inst.train.batch_size} steps on the left camera, {RESOLUTION}, {MASKS}; thesis: KITTI, 20 epochs, "
      f"640x192. {OURS_VARIANT} is the same run as ours.")

# %% [markdown]
# ## Paired differences behind the chapter's claims
#
# C4.1 (A5 vs A6 on dynamic points, AbsRel and Sq Rel), C4.2 (dynamic vs static points of
# rigid-scene models, and whether the per-category mean ranks tab:staticVSdynamic's methods
# differently from the all-points mean), C4.3 (ego-pose input level: A4 from P4 against A3 P8, A2
# P16 and A1 the backbone's last stage), C4.4 (ours = A7 vs A6) and C4.5 (ours vs ManyDepth on
# dynamic points and in the per-category mean) are decided by the claims stage (`python -m
# depthcast claims` → `results/claims.json`, notebook `claims`), each under both definitions of
# dynamic points (the renderer's moving objects; every movable-class instance). Shown here: the
# per-image paired differences of the main runs (the top-level seed), with 95 % bootstrap
# intervals over the test images (difference = first − second; negative = the first has the lower
# error), as the stage `intervals_ch4` computed them (`ch4/intervals.csv`). The claims pair the
# arms seed by seed over `ch4.replicates.seeds` as well and resample seeds and images, so their
# intervals (notebook `claims`) are wider than these; tab:ch4_seeds below shows each arm per seed.

# %%
INTERVALS = Intervals(result(f"{CHAPTER}/{INTERVALS_FILE}"))  # stage intervals_ch4


def paired_row(claim: str, first: str, second: str, subset: str, metric: str,
               first_subset: str | None = None, thesis: float = np.nan) -> dict:
    """``first`` minus ``second`` per image (same model when ``first_subset`` differs from ``subset``)."""
    c = Comparison("difference", Sample(CHAPTER, first, first_subset or subset, metric),
                   Sample(CHAPTER, second, subset, metric))
    iv = INTERVALS.interval(c)
    what = (f"{NAMES[first]}: {first_subset} − {subset}" if first_subset else f"{NAMES[first]} − {NAMES[second]}")
    return {"claim": claim, "difference": what, "points": subset if not first_subset else "(paired per image)",
            "metric": LABELS[metric], "mean": iv.effect if iv else np.nan, "95% low": iv.low if iv else np.nan,
            "95% high": iv.high if iv else np.nan, "share < 0": INTERVALS.share_below_zero(c) if iv else np.nan,
            "images": iv.n if iv else 0, "thesis difference": thesis}


# the thesis's differences of the same rows, where its tables have both (means over images, so the
# mean paired difference is comparable); its ablation table has all points only
svd_ref = svd_reference.set_index(["evaluation", "method"])


def abl(first: str, second: str, k: str) -> float:
    return float(abl_reference.loc[first, k] - abl_reference.loc[second, k])


def svd_ref_diff(a: tuple[str, str], b: tuple[str, str], k: str) -> float:
    return float(svd_ref.loc[a, k] - svd_ref.loc[b, k])


paired = [paired_row("C4.1", "A6", "A5", "dynamic", k) for k in ERRORS]
paired += [paired_row("C4.1", "A6", "A5", "dynamic_class", k) for k in ("abs_rel", "sq_rel")]
paired += [paired_row("C4.1", "A6", "A5", "static", "abs_rel"), paired_row("C4.1", "A6", "A5", "static_class", "abs_rel"),
           paired_row("C4.1", "A6", "A5", "all", "abs_rel", thesis=abl("A6", "A5", "abs_rel"))]
paired += [paired_row("C4.2", m, m, static, "abs_rel", first_subset=dynamic,
                      thesis=(svd_ref_diff(("only dynamic", THESIS_SVD[m]), ("only static", THESIS_SVD[m]), "abs_rel")
                              if m in THESIS_SVD and dynamic == "dynamic_class" else np.nan))
           for dynamic, static in (("dynamic", "static"), ("dynamic_class", "static_class")) for m in SVD]
paired += [paired_row("C4.3", "A4", "A3", "all", k, thesis=abl("A4", "A3", k)) for k in ("abs_rel", "sq_rel")]
paired += [paired_row("C4.3", "A4", other, "all", "abs_rel", thesis=abl("A4", other, "abs_rel")) for other in ("A2", "A1")]
paired += [paired_row("tab:staticVSdynamic", "ours", o, subset, "sq_rel",
                      thesis=svd_ref_diff(("only dynamic", "Ours"), ("only dynamic", THESIS_SVD[o]), "sq_rel"))
           for subset in ("dynamic", "dynamic_class") for o in ("manydepth", "insta_dm")]
table(pd.DataFrame(paired), "tab:ch4_paired",
      "Per-image paired differences (first − second, mean over images, 95 % bootstrap interval); "
      "share < 0: share of images where the first has the lower error; thesis difference: the same rows' "
      "difference in tab:ablations / tab:staticVSdynamic (KITTI). Points: dynamic / static are the renderer's "
      "moving objects and the rest; dynamic_class / static_class the thesis's definition, every instance of a "
      "movable class (parked ones included) and the rest. Verdicts: results/claims.json.")

# %% [markdown]
# ## tab:ch4_seeds — how much one training run moves
#
# The study's models are single 150-step runs, and reruns move them by several hundredths. The
# arms of the paired claims (params `ch4.replicates`) are trained again under other seeds (stages
# `train_ch4_replicate`, `evaluate_ch4_replicate`: `replicates/ch4/per_image/`), and the ledger
# pairs two arms seed by seed, its interval resampling seeds as well as test images
# (`claims/evidence.paired_improvement_over_seeds`). Here: each arm's AbsRel per seed, and the
# spread between seeds beside the differences between arms that the claims test.

# %%
REPLICATE_SEEDS = [params.seed, *params.ch4.replicates.seeds]
SEED_SUBSETS = {"all": "all points", "dynamic": "moving objects", "dynamic_class": "movable classes"}


def seed_scores(name: str) -> dict[int, pd.Series]:
    """AbsRel per subset of ``name``'s run under each seed it was trained with (the main run's file,
    then its replicates)."""
    files = {params.seed: f"{CHAPTER}/per_image/{name}.csv",
             **{s: f"replicates/{CHAPTER}/per_image/{name}_seed{s}.csv" for s in params.ch4.replicates.seeds}}
    return {s: pd.read_csv(result(rel)).groupby("subset")["abs_rel"].mean() for s, rel in files.items()}


seed_rows, seed_points = [], {}
for name in params.ch4.replicates.variants:
    scores = seed_scores(name)
    seed_points[name] = scores
    for subset, label in SEED_SUBSETS.items():
        values = np.array([scores[s][subset] for s in REPLICATE_SEEDS])
        seed_rows.append({"model": NAMES.get(name, name), "points": label,
                          **{f"seed {s}": v for s, v in zip(REPLICATE_SEEDS, values)},
                          "mean": values.mean(), "sd": values.std(ddof=1) if len(values) > 1 else np.nan,
                          "max − min": np.ptp(values)})
if seed_rows:
    table(pd.DataFrame(seed_rows), "tab:ch4_seeds",
          f"AbsRel of each arm of the paired claims under {len(REPLICATE_SEEDS)} training seeds "
          f"({', '.join(map(str, REPLICATE_SEEDS))}; seed {params.seed} is the run every other table shows), with "
          "the mean, the standard deviation and the range over seeds.")
    fig, axes = plt.subplots(1, len(SEED_SUBSETS), figsize=(4.2 * len(SEED_SUBSETS), 3.4), sharey=False)
    names = list(seed_points)
    for ax, (subset, label) in zip(np.atleast_1d(axes), SEED_SUBSETS.items()):
        for i, name in enumerate(names):
            values = [seed_points[name][s][subset] for s in REPLICATE_SEEDS]
            ax.scatter(np.full(len(values), i), values, s=18, color="tab:blue", alpha=0.8, linewidths=0)
            ax.hlines(np.mean(values), i - 0.3, i + 0.3, color="black", linewidth=1)
        ax.set_xticks(range(len(names)), [NAMES.get(n, n) for n in names], rotation=45, ha="right")
        ax.set_title(label)
        ax.set_ylabel("AbsRel")
    fig.suptitle("One dot per training seed; the bar is their mean")
    fig.tight_layout()
    show(fig, "fig:ch4_seeds")
else:
    display(Markdown("One run per arm (`ch4.replicates.seeds` is empty): training noise is not measured."))

# %% [markdown]
# ## Object motion: the instance poses against the renderer's true motion
#
# Self-supervision never sees object motion; the renderer knows it. For every left test image
# with both neighbours, each instance's predicted translation (per source frame, in the source
# camera after the ego pose, multiplied by the image's depth median ratio so that it is in
# metres) is compared with the true one (`evaluation/object_poses.py`). The reference is
# predicting no object motion, whose error is the true motion's length: a model that learned
# object motion beats it on moving instances and stays near zero on parked ones. Ours and A6
# predict poses with a transformer over box features; the Insta-DM-style object network sees the
# masked, matched instances (here the renderer's masks) — an advantage the thesis notes too.
# The thesis reports no such numbers (KITTI has no object-motion GT). In the figure, one axis range
# per component for all models (the 99th percentile of |t|): the few larger motions lie outside.

# %%
POSE_MODELS = {m: NAMES.get(m, m) for m in params.ch4.object_pose_variants}
pose_summary = {m: read_json(f"{CHAPTER}/object_poses/{m}.json") for m in POSE_MODELS}
pose_table = {m: pd.read_csv(result(f"{CHAPTER}/object_poses/{m}.csv")) for m in POSE_MODELS}
pose_rows = []
for m, label in POSE_MODELS.items():
    s, t = pose_summary[m], pose_table[m]
    for kind in ("moving", "parked"):
        part = s.get(kind)
        if not part:
            pose_rows.append({"model": label, "instances": kind, "pairs": 0})
            continue
        sel = t[t["moving"].astype(bool) == (kind == "moving")]
        ci = part.get("difference_ci95_m") or [np.nan, np.nan]
        pose_rows.append({
            "model": label, "instances": kind, "objects": int(sel[["item", "track"]].drop_duplicates().shape[0]),
            "pairs": part["n"], "error mean [m]": part["mean_error_m"], "error median [m]": part["median_error_m"],
            "zero-motion error mean [m]": part["mean_zero_motion_error_m"],
            "zero-motion error median [m]": part["median_zero_motion_error_m"],
            "difference mean [m]": part["mean_difference_m"], "95% low": ci[0], "95% high": ci[1],
            "share better than zero motion": part["share_better_than_zero"]})
images = {pose_summary[m]["n_images"] for m in POSE_MODELS}
table(pd.DataFrame(pose_rows), "tab:ch4_object_motion",
      f"Translation error |s t_pred − t_gt| of the instance poses vs predicting no motion (|t_gt|), per "
      f"(instance, source frame) pair, on {', '.join(map(str, sorted(images)))} test images; difference = error − "
      f"zero-motion error (negative: better than no motion; 95 % bootstrap interval).")

# %%
COMPONENTS = (("z", "forward"), ("x", "lateral"))
# one range per component for all models (99th percentile of |t|, true and predicted), so panels compare
lims = {}
for c, _ in COMPONENTS:
    values = np.concatenate([np.abs(pose_table[m][[f"gt_t{c}", f"pred_t{c}"]].to_numpy()).ravel() for m in POSE_MODELS])
    lims[c] = float(np.nanpercentile(values, 99)) * 1.1 if values.size else 1.0
    lims[c] = lims[c] if np.isfinite(lims[c]) and lims[c] > 0 else 1.0
fig, axes = plt.subplots(2, len(POSE_MODELS), figsize=(4.0 * len(POSE_MODELS), 7.4), squeeze=False)
for j, (m, label) in enumerate(POSE_MODELS.items()):
    t = pose_table[m]
    moving = t["moving"].astype(bool)
    for i, (c, axis_name) in enumerate(COMPONENTS):
        ax = axes[i, j]
        gt, pred = t[f"gt_t{c}"], t[f"pred_t{c}"]
        ax.scatter(gt[~moving], pred[~moving], s=6, c="0.55", alpha=0.6, linewidths=0, label="parked")
        ax.scatter(gt[moving], pred[moving], s=8, c="tab:orange", alpha=0.8, linewidths=0, label="moving")
        lim = lims[c]
        ax.plot([-lim, lim], [-lim, lim], color="0.2", lw=0.8, ls="--")
        ax.axhline(0, color="0.8", lw=0.5), ax.axvline(0, color="0.8", lw=0.5)
        ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel(f"true t_{c} ({axis_name}) [m]")
        ax.set_ylabel(f"predicted t_{c} [m]")
        if i == 0:
            ax.set_title(label)
        if i == 0 and j == 0:
            ax.legend(fontsize=7, loc="upper left")
fig.suptitle("Object translation per (instance, source frame): prediction (median-scaled) vs renderer", y=1.0)
fig.tight_layout()
show(fig, "fig:ch4_object_motion")

# %% [markdown]
# ## tab:ch4_diagnosis — why the instance poses hurt moving objects
#
# Evaluation-only probes on the test split (`evaluation/instance_diagnosis.py`, stage
# `diagnose_ch4`), per (instance, source frame) pair, with the renderer's masks, depth, camera and
# object poses:
# - λ = median(median-scaled predicted depth / GT) inside the mask (1 is right) and AbsRel there;
# - the median end-point error of the flow the model induces on the mask (its depth, ego pose
#   and object pose, in metres by the image's median ratio) against the true flow, and the same
#   without the object pose (rigid); the share of the mask the predicted motion puts behind the
#   source camera;
# - the object's motion scored on its GT centroid (rotation included) against predicting none;
# - the predicted object translation from the real sources and from still inputs (every source
#   the target itself): a head that reads the images predicts about zero for still inputs.
#
# A low flow error with λ far from 1 would be the depth / object-motion scale ambiguity at work.
# The training rows (`benchmarks/ch4_diagnosis.py` → `bench/ch4_diagnosis.json`, run by hand) each
# train ours with one change; their effect is on dynamic-point AbsRel and Sq Rel against the
# study's ours.

# %%
DIAG_COLUMNS = {"lambda_median": "λ median", "lambda_mean_abs_log": "mean |log λ|", "abs_rel": "AbsRel in mask",
                "epe_px": "flow EPE [px]", "epe_rigid_px": "flow EPE, rigid [px]",
                "behind_share": "share behind the source camera", "centroid_error_m": "centroid error [m]",
                "centroid_zero_error_m": "no-motion centroid error [m]", "translation_m": "‖t‖ predicted [m]",
                "still_translation_m": "‖t‖ from still inputs [m]", "true_translation_m": "‖t‖ true [m]"}


def diagnosis_rows(row: str, kind: str, probes: dict, scores: dict, reference: dict | None) -> list[dict]:
    out = []
    for instances in ("moving", "parked"):
        part = probes.get(instances) or {}
        dyn = scores["dynamic"]
        effect = ({"Δ AbsRel dynamic": dyn["abs_rel"] - reference["dynamic"]["abs_rel"],
                   "Δ Sq Rel dynamic": dyn["sq_rel"] - reference["dynamic"]["sq_rel"]} if reference else
                  {"Δ AbsRel dynamic": np.nan, "Δ Sq Rel dynamic": np.nan})
        out.append({"row": row, "kind": kind, "instances": instances, "pairs": part.get("n", 0),
                    "AbsRel dynamic": dyn["abs_rel"], "Sq Rel dynamic": dyn["sq_rel"], **effect,
                    **{label: part.get(key, np.nan) for key, label in DIAG_COLUMNS.items()}})
    return out


diag_rows = []
DIAG_MODELS = {m: NAMES.get(m, m) for m in params.ch4.diagnosis_variants}
if "A5" in DIAG_MODELS:
    DIAG_MODELS["A5"] = "A5 (A6 without instance poses: the rigid control)"
for m, label in DIAG_MODELS.items():
    diag_rows += diagnosis_rows(label, "probe (evaluation only)", read_json(f"{CHAPTER}/diagnosis/{m}.json"),
                                metrics[m], None)
diag_bench = RESULTS / "bench" / "ch4_diagnosis.json"
if diag_bench.is_file():
    arms = json.loads(diag_bench.read_text())["results"]["arms"]
    reference = metrics["ours"]
    for name, arm in arms.items():
        if name.startswith("study"):
            continue
        diag_rows += diagnosis_rows(f"ours, {name}", "training (one change)", arm["probes"], arm["scores"], reference)
else:
    display(Markdown("_No diagnosis trainings yet (`python -m depthcast bench ch4_diagnosis`)._"))
diag_df = pd.DataFrame(diag_rows)
table(diag_df, "tab:ch4_diagnosis",
      "Chapter 4's diagnosis: per (instance, source frame) pair on the test split, moving and parked objects apart; "
      "training rows change one thing in ours (effect = its dynamic-point AbsRel / Sq Rel minus the study's ours).")

# %% [markdown]
# Which hypothesis the rows support, read off them: a head that reads the images predicts a
# different motion from still inputs than from real ones; the scale ambiguity shows as a flow
# error with the object pose no larger than the rigid one while λ is far from 1.

# %%
with_pose = diag_df[(diag_df.instances == "moving") & (diag_df["‖t‖ predicted [m]"] > 0)]
still_ratio = with_pose["‖t‖ from still inputs [m]"] / with_pose["‖t‖ predicted [m]"]
blind = int((abs(still_ratio - 1) < 0.02).sum())
ambiguous = int(((with_pose["flow EPE [px]"] <= with_pose["flow EPE, rigid [px]"])
                 & (abs(np.log(with_pose["λ median"])) > np.log(1.2))).sum())
display(Markdown(
    f"Of the {len(with_pose)} rows with object poses, **{blind}** predict a translation from still inputs within 2 % "
    f"of the one from the real sources (ratio {still_ratio.min():.3f}–{still_ratio.max():.3f}): the instance head "
    f"does not read the temporal evidence. In **{ambiguous}** of them the object pose warps the moving objects at "
    f"least as well as the rigid warp with λ more than 20 % from 1, the signature of the depth / object-motion "
    f"scale ambiguity."))

# %% [markdown]
# ## tab:ch4_instance_head — can the instance pose head read object motion at all?
#
# A supervised probe (`benchmarks/ch4_instance_head.py` → `bench/ch4_instance_head.json`, run by
# hand): the study's trained ours is frozen, every (instance, frame) ROI of the test images is
# pooled once, and only the head's learned layers are regressed on the renderer's true object
# motion (translation in the model's units), fitted on half of the test drives and scored on the
# other half (or fitted on every training drive and scored on every test drive). Beside it: no
# motion, the fit half's mean motion, and the self-supervised head itself. A head that reads the
# temporal evidence beats "no motion" on held-out drives and predicts something else for still
# inputs (every source the target). The control target is a fixed linear function of the
# sources' channel-mean ROI features minus the target's: the inputs determine it exactly.

# %%
head_bench = RESULTS / "bench" / "ch4_instance_head.json"
if head_bench.is_file():
    head_probe = json.loads(head_bench.read_text())["results"]["by_input_size"]
    head_rows = []
    for setting, entry in head_probe.items():
        for target, arms in (("true object motion", entry["arms"]), ("control (inputs determine it)",
                                                                      entry.get("control_target", {}))):
            for name, arm in arms.items():
                held = arm.get("held_out", arm)
                still = arm.get("still_inputs_held_out", {})
                for instances in ("moving", "parked"):
                    if instances not in held:
                        continue
                    head_rows.append({
                        "setting": setting, "target": target, "predictor": name, "instances": instances,
                        "pairs": held[instances]["n"],
                        "held-out ‖t‖ error [m]": held[instances]["translation_error_m"],
                        "‖t‖ predicted [m]": held[instances]["translation_m"],
                        "‖t‖ from still inputs [m]": still.get(instances, {}).get("translation_m", np.nan),
                        "fit ‖t‖ error [m]": arm.get("fit", {}).get(instances, {}).get("translation_error_m", np.nan)})
    table(pd.DataFrame(head_rows), "tab:ch4_instance_head",
          "The instance pose head regressed on the true object motion (frozen features, held-out drives): "
          "translation error against predicting no motion, and what it predicts for still inputs.")
    sens = head_probe.get(f"{params.data.height}x{params.data.width}", {}).get("arms", {}).get(
        "self_supervised", {}).get("sensitivity")
    if sens:
        display(Markdown(
            f"The trained head's output gradient w.r.t. the target's pooled features is "
            f"{sens['grad_norm_target'] / sens['grad_norm_sources']:.0f}x that w.r.t. a source's; the sources' "
            f"projected tokens differ from the target's by {100 * sens['source_token_relative_difference']:.0f} %; "
            f"the tokens' norm is {sens['token_norm']:.0f}, the frame embedding's {sens['frame_embedding_norm']:.2f}, "
            f"the box embedding's {sens['box_embedding_norm']:.1f}."))
    # held-out error on moving objects per predictor and setting, and the prediction for real vs still inputs
    moving = pd.DataFrame([r for r in head_rows if r["instances"] == "moving" and r["target"] == "true object motion"])
    settings = list(dict.fromkeys(moving["setting"]))
    predictors = [p for p in dict.fromkeys(moving["predictor"]) if p != "self_supervised"]
    fig, (ax_err, ax_still) = plt.subplots(1, 2, figsize=(11, 3.6))
    width = 0.8 / len(settings)
    for k, setting in enumerate(settings):
        rows = moving[moving.setting == setting].set_index("predictor")
        x = np.arange(len(predictors)) + k * width
        ax_err.bar(x, [rows["held-out ‖t‖ error [m]"].get(p, np.nan) for p in predictors], width, label=setting)
    ax_err.set_xticks(np.arange(len(predictors)) + 0.4 - width / 2,
                      [p.replace("supervised_", "") for p in predictors], rotation=30, ha="right", fontsize=7)
    ax_err.set_ylabel("held-out translation error [m]")
    ax_err.set_title("moving objects (the self-supervised head: > 8 m, off the axis)", fontsize=8)
    ax_err.legend(fontsize=7, loc="lower left")
    heads = moving[moving.predictor.str.startswith("supervised_")]
    ax_still.scatter(heads["‖t‖ predicted [m]"], heads["‖t‖ from still inputs [m]"], s=18)
    top = float(np.nanmax(heads[["‖t‖ predicted [m]", "‖t‖ from still inputs [m]"]].to_numpy())) * 1.1
    ax_still.plot([0, top], [0, top], color="grey", lw=0.8, ls="--", label="ignores the sources")
    ax_still.set_xlabel("‖t‖ predicted from the real sources [m]")
    ax_still.set_ylabel("‖t‖ from still inputs [m]")
    ax_still.set_title("regressed heads, held-out moving objects", fontsize=8)
    ax_still.legend(fontsize=7)
    fig.tight_layout()
    show(fig, "fig:ch4_instance_head")
else:
    display(Markdown("_No instance-head probe yet (`python -m depthcast bench ch4_instance_head`)._"))

# %% [markdown]
# ## fig:qualitative_2 — depth and error of each method on the same test images
#
# The first test images (the same for every model): input and LiDAR GT, then each method's
# depth (median-scaled as evaluated) and its error |pred − GT| / GT at the LiDAR points. The
# cyan contour marks the renderer's dynamic objects; the numbers under each error map are that
# image's AbsRel on dynamic / static LiDAR points (all points of the image, no crop).

# %%
QUALITATIVE = {"monodepth2": "Monodepth2", "manydepth": "ManyDepth", "insta_dm": "Insta-DM", "ours": "Ours"}
qs = {m: np.load(result(f"{CHAPTER}/samples/{m}.npz")) for m in QUALITATIVE}
first = qs["monodepth2"]
# the images every model's samples hold, in monodepth2's order (the evaluations keep the same first images)
shared = [it for it in first["items"] if all(it in set(s["items"]) for s in qs.values())]
if not shared:
    raise ValueError("the models' samples share no test image: " + str({m: list(s["items"]) for m, s in qs.items()}))
if len(shared) < len(first["items"]):
    display(Markdown(f"_Only {len(shared)} of {len(first['items'])} sample images are shared by every model._"))
index = {m: {it: k for k, it in enumerate(s["items"])} for m, s in qs.items()}
n = len(shared)
cols = 1 + len(QUALITATIVE)
h, w = first["gt"].shape[1:]
norm = LogNorm(vmin=2.0, vmax=80.0)
fig, axes = plt.subplots(2 * n, cols, figsize=(3.0 * cols, 2 * n * (3.0 * h / w + 0.2) + 1.2), squeeze=False,
                         layout="constrained")


def dynamic_contour(ax, dyn):
    if dyn.any():
        ax.contour(dyn.astype(np.float32), levels=[0.5], colors="cyan", linewidths=0.6)


for i in range(n):
    f = index["monodepth2"][shared[i]]
    gt = first["gt"][f].astype(np.float32)
    dyn = first["dynamic"][f].astype(bool)
    valid = gt > 0
    ys, xs = np.nonzero(valid)
    top, bottom = axes[2 * i], axes[2 * i + 1]
    top[0].imshow(first["rgb"][f], interpolation="nearest")
    dynamic_contour(top[0], dyn)
    bottom[0].imshow(np.zeros_like(gt), cmap="gray", vmin=0, vmax=1)
    bottom[0].scatter(xs, ys, c=gt[valid], s=0.6, cmap="Spectral", norm=norm, linewidths=0)
    for j, (m, label) in enumerate(QUALITATIVE.items(), start=1):
        pred = qs[m]["pred"][index[m][shared[i]]].astype(np.float32)
        rel = np.abs(pred[valid] - gt[valid]) / gt[valid]
        top[j].imshow(pred, cmap="Spectral", norm=norm, interpolation="nearest")
        dynamic_contour(top[j], dyn)
        bottom[j].imshow(np.zeros_like(gt), cmap="gray", vmin=0, vmax=1)
        bottom[j].scatter(xs, ys, c=rel, s=0.6, cmap="magma", vmin=0, vmax=0.5, linewidths=0)
        dynamic_contour(bottom[j], dyn)
        d, st = dyn[valid], ~dyn[valid]
        bottom[j].set_xlabel(f"dyn {rel[d].mean():.3f} / static {rel[st].mean():.3f}" if d.any()
                             else f"static {rel[st].mean():.3f}", fontsize=7, labelpad=1)
        if i == 0:
            top[j].set_title(label)
    if i == 0:
        top[0].set_title("input / LiDAR GT")
    top[0].set_ylabel(f"({chr(97 + i)}) depth", fontsize=8)
    bottom[0].set_ylabel(f"({chr(97 + i)}) error", fontsize=8)
for ax in axes.ravel():
    ax.set_xticks([]), ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_visible(False)
fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="Spectral"), ax=axes, location="right", label="depth [m]",
             shrink=0.5, aspect=30)
fig.colorbar(plt.cm.ScalarMappable(norm=plt.Normalize(0, 0.5), cmap="magma"), ax=axes, location="bottom",
             label="|pred − GT| / GT (error rows)", shrink=0.4, aspect=40)
show(fig, "fig:qualitative_2")
display(Markdown("Images: " + "; ".join(f"({chr(97 + i)}) {it}" for i, it in enumerate(shared))))

# %% [markdown]
# ## The frozen instance segmenter
#
# The thesis takes its instance masks from a frozen EfficientPS pre-trained on Cityscapes
# (PQ 50.2, SQ 76.8 on the Cityscapes test set, panoptic, stuff classes included). The stand-in
# is a Mask R-CNN trained from scratch on the renderer's labels (stage `train_ch4_segmenter`),
# scored on the left test images against the renderer's instances: AP at IoU 0.5 and
# panoptic quality PQ = SQ × RQ over the thing classes. The two rows measure different data and
# classes: they are not comparable beyond their order of magnitude.

# %%
seg = read_json(f"{CHAPTER}/segmenter/mask_quality.json")
PCT = ("AP@0.5 [%]", "PQ [%]", "SQ [%]", "RQ [%]")


def pct(v) -> float:
    return np.nan if v is None else 100.0 * float(v)


seg_rows = [{"class": c, **dict(zip(PCT, (pct(q["ap50"]), pct(q["pq"]), pct(q["sq"]), pct(q["rq"])))),
             "GT instances": q["n_gt"], "predicted instances": q["n_pred"]} for c, q in seg["per_class"].items()]
seg_rows.append({"class": "all (mean over classes)",
                 **dict(zip(PCT, (pct(seg["map50"]), pct(seg["pq"]), pct(seg["sq"]), pct(seg["rq"])))),
                 "GT instances": sum(q["n_gt"] for q in seg["per_class"].values()),
                 "predicted instances": sum(q["n_pred"] for q in seg["per_class"].values())})
seg_measured = pd.DataFrame(seg_rows).assign(segmenter="Mask R-CNN (from scratch)", data="synthetic KITTI test")
seg_ref = load_reference(CHAPTER, "tab:ch4_segmenter")
seg_thesis = pd.DataFrame({"segmenter": seg_ref["model"], "data": seg_ref["dataset"], "class": "all",
                           "PQ [%]": seg_ref["pq"].astype(float), "SQ [%]": seg_ref["sq"].astype(float)})
seg_all = with_sources(seg_measured, seg_thesis)
seg_all = seg_all[[SOURCE, "segmenter", "data", "class", *PCT, "GT instances", "predicted instances"]]
used = ("these masks feed the instance-study trainings" if inst.masks == "segmenter" else
        "the trainings here use the renderer's masks (ch4.instance.masks = gt), so this segmenter does not feed them")
table(seg_all, "tab:ch4_segmenter",
      f"Instance mask quality on {seg.get('images', '?')} test images (trained {seg.get('steps', '?')} steps on "
      f"{seg.get('train_images', '?')} images); {used}.")

# %% [markdown]
# ## Test-time speed of the depth networks
#
# At test time only the depth network runs (one pass of I_t; ManyDepth-style: its multi-frame
# network). `results/bench/ch4_fps.json` (run by hand). The thesis reports 34 FPS for A7 and
# 38 FPS for A6 on one RTX 3090 at 640×192; the measured numbers are CPU numbers of much smaller
# networks at a smaller input: only their ratios are comparable.

# %%
fps_path = RESULTS / "bench" / "ch4_fps.json"
if fps_path.is_file():
    fps = json.loads(fps_path.read_text())
    # written by depthcast.bench (machine: a dict, rows under results) or flat (machine: a string)
    fps_rows = fps["rows"] if "rows" in fps else fps["results"]["rows"]
    machine = fps["machine"]
    threads = machine.get("torch_threads") if isinstance(machine, dict) else fps.get("threads")
    machine = machine.get("cpu", "?") if isinstance(machine, dict) else machine
    fps_measured = pd.DataFrame([{"model": NAMES.get(r["model"], r["model"]), "input": f"{r['width']}x{r['height']}",
                                  "device": f"{machine} ({threads} threads)", "FPS": r["fps"],
                                  "parameters [M]": r["params_m"]} for r in fps_rows])
    fps_ref = load_reference(CHAPTER, "tab:ch4_fps").assign(input="640x192")
    fps_thesis = fps_ref.rename(columns={"fps": "FPS"})[["model", "input", "device", "FPS"]]
    table(with_sources(fps_measured, fps_thesis), "tab:ch4_fps",
          f"Depth-network inference, frames per second (batch 1, fp32). Measured: {machine}, {threads} "
          f"threads (CPU numbers); thesis: one RTX 3090.")
else:
    display(Markdown("_Test-time speed not measured yet (`results/bench/ch4_fps.json` is missing)._"))

# %% [markdown]
# # The Monodepth2-style baseline in detail
#
# The shared depth core of chapters 4–6 (params `ch4.model`, `ch4.train`), trained on both
# cameras' snippets of the Eigen–Zhou split.

# %% [markdown]
# ## All, static and dynamic points, and distance ranges
#
# Dynamic points are those of objects that move (the renderer's dynamic mask); the per-category
# mean is the mean of the static and dynamic rows (the thesis's convention). Range shares are
# the shares of all valid test points.

# %%
subset_rows = []
for m in MODELS:
    for subset in ("all", "static", "dynamic", "per_category_mean"):
        row = metrics[m][subset]
        subset_rows.append({"model": MODELS[m], "points": subset, **({k: row[k] for k in COLS} if row else {})})
subsets = pd.DataFrame(subset_rows).rename(columns=LABELS)
share = metrics["monodepth2"]["static_share"]
table(subsets, "tab:ch4_baseline_subsets",
      f"Static share of the valid test points: {share:.2%} (thesis, real KITTI: {THESIS_STATIC_PCT:.2f} %).")

range_rows = []
for m in MODELS:
    for name, row in metrics[m]["ranges"].items():
        range_rows.append({"model": MODELS[m], "range": name, "share": row["share"], **{k: row[k] for k in COLS}})
table(pd.DataFrame(range_rows).rename(columns=LABELS), "tab:ch4_baseline_ranges",
      "Distance ranges by GT depth; share = the range's share of all valid test points.")

# %% [markdown]
# ## A depth-map figure: input, prediction, GT, error, dynamic mask
# Predictions are median-scaled as evaluated; the error is |pred − GT| / GT at the LiDAR points.

# %%
samples = np.load(RESULTS / CHAPTER / "samples" / "monodepth2.npz")
n = min(3, len(samples["rgb"]))
norm = LogNorm(vmin=2.0, vmax=80.0)
fig, axes = plt.subplots(n, 5, figsize=(16, 1.35 * n * 320 / max(samples["rgb"].shape[2], 1) * 1.0 + 0.8),
                         squeeze=False)
for i in range(n):
    gt = samples["gt"][i].astype(np.float32)
    pred = samples["pred"][i].astype(np.float32)
    valid = gt > 0
    err = np.full(gt.shape, np.nan, np.float32)
    err[valid] = np.abs(pred[valid] - gt[valid]) / gt[valid]
    ys, xs = np.nonzero(valid)
    panels = [("input", samples["rgb"][i], {}), ("prediction (median-scaled)", pred, dict(cmap="Spectral", norm=norm)),
              ("LiDAR GT", None, {}), ("abs. rel. error at GT points", None, {}),
              ("dynamic mask", samples["dynamic"][i], dict(cmap="gray", vmin=0, vmax=1))]
    for j, (title, image, kw) in enumerate(panels):
        ax = axes[i, j]
        if j == 2:
            ax.imshow(np.zeros_like(gt), cmap="gray", vmin=0, vmax=1)
            ax.scatter(xs, ys, c=gt[valid], s=1.0, cmap="Spectral", norm=norm, linewidths=0)
        elif j == 3:
            ax.imshow(np.zeros_like(gt), cmap="gray", vmin=0, vmax=1)
            ax.scatter(xs, ys, c=err[valid], s=1.0, cmap="magma", vmin=0, vmax=0.5, linewidths=0)
        else:
            ax.imshow(image, interpolation="nearest", **kw)
        ax.set_xticks([]), ax.set_yticks([])
        if i == 0:
            ax.set_title(title)
    folder, frame, side = str(samples["items"][i]).split()
    drive = folder.split("_drive_")[-1].removesuffix("_sync")
    axes[i, 0].set_ylabel(f"drive {drive}\nframe {int(frame)} ({side})", fontsize=7)  # short: rows stay apart
fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="Spectral"), ax=axes[:, 1:3], label="depth [m]", shrink=0.8)
show(fig, "fig:ch4_baseline_depth")

# %% [markdown]
# ## Training curves of the baseline
# Loss per step and AbsRel on 48 frames of the training drives (dense synthetic GT; the loss
# never sees depth), logged by the shared training loop through dvclive.

# %%
def tsv(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path, sep="\t") if path.is_file() else None


live = Path("runs/ch4/monodepth2/dvclive/plots/metrics")
loss_curve, val_curve = tsv(live / "train/loss.tsv"), tsv(live / "val/abs_rel.tsv")
if loss_curve is None:
    display(Markdown("_`runs/ch4/monodepth2` is not on this machine (pull it from the DVC cache or run "
                     "`dvc repro train_ch4_monodepth2`); curves skipped._"))
else:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3))
    a.plot(loss_curve["step"], loss_curve["loss"])
    a.set_xlabel("step"), a.set_ylabel("training loss"), a.set_title("objective")
    if val_curve is not None:
        b.plot(val_curve["step"], val_curve["abs_rel"], marker="o", label="Monodepth2-style")
    b.set_xlabel("step"), b.set_ylabel("AbsRel (training drives)"), b.set_title("validation")
    b.legend()
    show(fig, "fig:ch4_baseline_curves")

# %% [markdown]
# ## Choosing the `cpu` preset: what makes the depth model learn the street
# `results/bench/ch4_convergence.json` (`benchmarks/ch4_convergence.py`): AbsRel against training
# steps and against minutes for each configuration of the study, on the same 48 training-drive
# frames (dense synthetic GT; the choice is made here, never on the test split), beside the
# median-scaled constant (each image's GT median) that a network must beat. Minutes are those of
# the run itself, two runs sharing the two cores (one thread each): compare within this study only.

# %%
conv_path = RESULTS / "bench" / "ch4_convergence.json"
if not conv_path.is_file():
    display(Markdown("_No convergence study yet (`python -m depthcast bench ch4_convergence`)._"))
else:
    conv = json.loads(conv_path.read_text())["results"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    rows = []
    for name, run in conv["configs"].items():
        steps, values = zip(*run["val_abs_rel"]) if run["val_abs_rel"] else ((), ())
        per_step = run.get("s_per_step", np.nan)
        axes[0].plot(steps, values, marker="o", ms=3, label=name)
        axes[1].plot(np.asarray(steps) * per_step / 60, values, marker="o", ms=3, label=name)
        first = next((s for s, v in run["val_abs_rel"] if v < conv["constant_reference"]["abs_rel"]), None)
        test = (run.get("test") or {}).get("all") or {}
        rows.append({"configuration": name, "world": run["data"], "input": f"{run['width']}x{run['height']}",
                     "init": run["init"], "initial sigmoid": run["initial_sigmoid"] or "default (~0.5)",
                     "depth floor": run.get("min_depth", 0.1),
                     "lr": run["lr"], "batch": run["batch_size"], "steps": run["steps"],
                     "stereo": run["stereo"], "last step": steps[-1] if steps else np.nan,
                     "AbsRel @ last step (train drives)": values[-1] if values else np.nan,
                     "best AbsRel": min(values) if values else np.nan,
                     "first step below the constant": first, "s/step": per_step,
                     "minutes to the last step": (steps[-1] * per_step / 60) if steps else np.nan,
                     "test AbsRel (recorded, not used to choose)": test.get("abs_rel", np.nan),
                     "note": run.get("note", "")})
    for ax in axes:
        ax.axhline(conv["constant_reference"]["abs_rel"], color="0.3", ls="--", label="median-scaled constant")
        ax.set_ylim(0, 0.8)
    axes[0].set_xlabel("training step"), axes[1].set_xlabel("minutes (one thread, two runs side by side)")
    axes[0].set_ylabel("AbsRel (training drives)")
    axes[1].legend(fontsize=7)
    show(fig, "fig:ch4_convergence")
    table(pd.DataFrame(rows), "tab:ch4_convergence",
          "The depth-kit study: one lever per row against the row it is compared with (benchmarks/ch4_convergence.py).")

# %% [markdown]
# ## The baseline's levers on the test split: AbsRel against training minutes
# `results/bench/ch4_objective_levers.json` (`benchmarks/ch4_objective_levers.py`): the baseline
# stage's training with one lever changed per arm, scored by the pipeline's test evaluation, against
# its measured training minutes (an arm's note says when it shared the cores: its minutes are then
# an upper bound). The `host` column names the machine each arm ran on: minutes compare only between
# rows of one host, and an equal-time arm got the steps that fit in the baseline's minutes on its
# own. Beside them, `results/bench/ch4_depth_bounds.json`: the same training with the true poses,
# and the same network supervised by the true depth. The bar is AbsRel 0.15
# within 10 minutes of training.

# %%
levers_path, bounds_path = RESULTS / "bench" / "ch4_objective_levers.json", RESULTS / "bench" / "ch4_depth_bounds.json"
if not levers_path.is_file():
    display(Markdown("_No lever study yet (`python -m depthcast bench ch4_objective_levers`)._"))
else:
    levers_record = json.loads(levers_path.read_text())
    levers, levers_machine = levers_record["results"]["arms"], levers_record["machine"]
    bounds = json.loads(bounds_path.read_text())["results"] if bounds_path.is_file() else {}
    fig, ax = plt.subplots(figsize=(10, 4))
    rows = []
    for i, (name, arm) in enumerate(levers.items()):
        ax.scatter(arm["train_minutes"], arm["all"]["abs_rel"], marker="osD^vP*Xph"[i % 10], s=40, label=name)
        rows.append({"arm": name, "change": arm["doc"], "encoder": arm.get("encoder", "resnet18"),
                     "input": "x".join(map(str, arm["net_size"])), "steps": arm["steps"],
                     "training minutes": arm["train_minutes"], "s/step": arm["s_per_step"],
                     **{f"AbsRel {part}": arm[part]["abs_rel"] for part in ("all", "static", "dynamic")},
                     "timing note": arm.get("timing_note", ""),
                     "host": (arm.get("machine") or levers_machine).get("platform", "")})
    for key, label, style in (("supervised_bound", "supervised by the true depth", ":"),
                              ("true_pose_bound", "self-supervised, true poses", "-.")):
        if key in bounds:
            ax.axhline(bounds[key]["all"]["abs_rel"], color="0.4", ls=style, label=f"{label} ({bounds[key]['train_minutes']} min)")
    ax.axhline(0.15, color="tab:red", ls="--", label="the issue's bar (0.15)")
    ax.axvline(10, color="tab:red", ls=":", lw=0.8)
    ax.set_xlabel("training minutes (measured)"), ax.set_ylabel("test AbsRel (all points)")
    ax.set_ylim(0, 0.5), ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    show(fig, "fig:ch4_levers")
    table(pd.DataFrame(rows), "tab:ch4_levers",
          "The baseline's levers (benchmarks/ch4_objective_levers.py): one change per arm, test split, median-scaled.")

# %% [markdown]
# ## Speed: one training step and depth inference
# `results/bench/ch4_train_step.json` (`benchmarks/ch4_train_step.py`): samples/s of a full
# training step and inference fps, and the ratio to the same computation organised as the
# widely used public reference implementation does it.

# %%
bench_path = RESULTS / "bench" / "ch4_train_step.json"
if bench_path.is_file():
    bench = json.loads(bench_path.read_text())
    r = bench["results"]
    rows = [{"what": f"train step {k}", "precision": v.get("precision"), "threads": v.get("threads"),
             "channels-last": v.get("channels_last"), "samples/s or fps": v["samples_per_s"],
             "median s": v["median_s"], "speed-up over the cpu preset before": v.get("speedup_over_before"),
             "same loss": v.get("same_loss"), "speed-up over reference design": v.get("speedup_ours_over_reference")}
            for k, v in r["steps"].items()]
    rows += [{"what": f"depth inference {k}", "samples/s or fps": v["fps"], "median s": v["median_s"]}
             for k, v in r["inference"].items()]
    table(pd.DataFrame(rows), "tab:ch4_speed",
          f"batch {r['batch_size']}, {bench['machine']['cpu']} ({bench['machine']['cpu_count']} cores). "
          "'before': the cpu preset's bf16 step as `dvc repro` ran it; 'chosen': the preset now.")
else:
    display(Markdown("_No speed benchmark yet (`python -m depthcast bench ch4_train_step`)._"))
