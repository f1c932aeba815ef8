# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 4 — self-supervised monocular depth: the Monodepth2-style baseline
#
# The shared depth core of chapters 4–6, trained end to end on the (synthetic) KITTI Eigen–Zhou
# split and evaluated on the Eigen-style test split with the full protocol of DESIGN §5: all
# points, static and dynamic points, their per-category mean, and distance ranges. The
# instance-aware method of the chapter and its ablations join these tables later.
#
# Everything here is read from the pipeline's results: `results/ch4/metrics/*.json` (stage
# `evaluate_ch4_<model>`), the per-image samples, the training curves of `runs/ch4/monodepth2`
# (stage `train_ch4_monodepth2`), and the convergence study and speed benchmark under
# `results/bench/` (run by hand: `python -m depthcast bench ch4_convergence`, `... ch4_train_step`).

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"

# %%
import csv
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from matplotlib.colors import LogNorm

from depthcast.config import load_params
from depthcast.metrics.depth import METRICS
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import MEASURED, SOURCE, THESIS, load_reference, write_table

params = load_params(params_path)
apply_style()
CHAPTER = "ch4"
OUT = Path(out_root)
RESULTS = Path("results")
COLS = [m.name for m in METRICS]
LABELS = {m.name: m.label for m in METRICS}
# the baseline and the two trivial references, as named by their evaluation stages
INIT = ("encoders pre-trained on the synthetic crops" if params.ch4.model.encoder_weights
        else "encoders from scratch")
MODELS = {"monodepth2": f"Monodepth2-style ({INIT})",
          "train_mean_scaled": "train-set mean, median-scaled (= per-image GT median)",
          "train_mean": "train-set mean (metric, no scaling)"}
metrics = {m: json.loads((RESULTS / CHAPTER / "metrics" / f"{m}.json").read_text()) for m in MODELS}


def show(fig, label: str) -> None:
    save_figure(fig, CHAPTER, label, root=OUT)
    display(fig)
    plt.close(fig)


def table(df: pd.DataFrame, label: str, caption: str) -> None:
    write_table(df, CHAPTER, label, caption, root=OUT)
    display(Markdown(f"**{label}** — {caption}"))
    display(df.style.format(precision=3, na_rep="–").hide(axis="index"))


p4 = params.ch4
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
    f"{metrics['monodepth2']['_meta']['n_images']} test images."))

# %% [markdown]
# ## tab:results — the baseline beside the thesis's Monodepth2 row
#
# Measured rows come from the synthetic world at the `cpu` preset's resolution and training
# budget; the thesis's rows are real KITTI at 640×192 with ImageNet-initialised encoders and
# 20 epochs. They are put side by side for orientation, not as a like-for-like comparison.

# %%
reference = load_reference(CHAPTER, "tab:results")
measured = pd.DataFrame([{"method": MODELS[m], "resolution": f"{params.data.width}x{params.data.height}",
                          **{k: metrics[m]["all"][k] for k in COLS}} for m in MODELS])
reported = reference[reference["method"] == "Monodepth2"][["method", "resolution", *COLS]]
rows = pd.concat([measured.assign(**{SOURCE: MEASURED}), reported.assign(**{SOURCE: THESIS})], ignore_index=True)
rows = rows[[SOURCE, "method", "resolution", *COLS]].rename(columns=LABELS)
table(rows, "tab:results", "KITTI Eigen split, all points with GT; monocular rows median-scaled per image.")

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
      f"Static share of the valid test points: {share:.2%} (thesis, real KITTI: 86.43 %).")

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
# ## Choosing the `cpu` preset: convergence from scratch
# `results/bench/ch4_convergence.json` (`benchmarks/ch4_convergence.py`): AbsRel against training
# steps for a few configurations, on the same 48 training-drive frames, beside the median-scaled
# constant (each image's GT median) that a network must beat.

# %%
conv_path = RESULTS / "bench" / "ch4_convergence.json"
if not conv_path.is_file():
    display(Markdown("_No convergence study yet (`python -m depthcast bench ch4_convergence`)._"))
else:
    conv = json.loads(conv_path.read_text())["results"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    rows = []
    for name, run in conv["configs"].items():
        steps, values = zip(*run["val_abs_rel"]) if run["val_abs_rel"] else ((), ())
        ax.plot(steps, values, marker="o", ms=3, label=name)
        rate = np.median([v for _, v in run["samples_per_s"]]) if run["samples_per_s"] else np.nan
        first = next((s for s, v in run["val_abs_rel"] if v < conv["constant_reference"]["abs_rel"]), None)
        rows.append({"configuration": name, "input": f"{run['width']}x{run['height']}", "lr": run["lr"],
                     "precision": run["precision"], "init": run["init"],
                     "warm-up steps without auto-mask": run.get("automask_warmup", 0), "AbsRel @ last step": values[-1] if values else np.nan,
                     "best AbsRel": min(values) if values else np.nan,
                     "first step below the constant": first, "samples/s (during the run)": rate})
    ax.axhline(conv["constant_reference"]["abs_rel"], color="0.3", ls="--", label="median-scaled constant")
    ax.set_xlabel("training step"), ax.set_ylabel("AbsRel (training drives)")
    ax.legend(fontsize=7)
    show(fig, "fig:ch4_convergence")
    table(pd.DataFrame(rows), "tab:ch4_convergence",
          "Convergence probes (samples/s are from runs sharing the machine: compare within a row only).")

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
    rows = [{"what": f"train step {k}", "samples/s or fps": v["samples_per_s"],
             "median s": v["median_s"], "speed-up over reference design": v.get("speedup_ours_over_reference")}
            for k, v in r["steps"].items()]
    rows += [{"what": f"depth inference {k}", "samples/s or fps": v["fps"], "median s": v["median_s"]}
             for k, v in r["inference"].items()]
    table(pd.DataFrame(rows), "tab:ch4_speed",
          f"batch {r['batch_size']}, {bench['machine']['cpu']}, {bench['machine']['torch_threads']} threads.")
else:
    display(Markdown("_No speed benchmark yet (`python -m depthcast bench ch4_train_step`)._"))
