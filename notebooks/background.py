# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Background — depth evaluation metrics (thesis `tab:depth_metrics`)
#
# The metrics every depth chapter reports, with the formulas **as implemented** (read from the
# docstrings of `depthcast.metrics.depth`, so the table cannot drift from the code) beside the
# formulas **as printed in the thesis** (`data/reference/background/`). Each metric is computed
# on two worked examples by the pipeline stage `background`
# (`results/background/metrics/depth_metrics.json`); this notebook only renders.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"  # where tables and figures go (the runner stages them, then publishes)

# %%
import dataclasses
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from depthcast.config import load_params
from depthcast.experiments.background import OUT, sparse_example
from depthcast.metrics.depth import EvalProtocol, evaluate_image
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import load_reference, with_sources, write_table

params = load_params(params_path)
res = json.loads(OUT.read_text())
apply_style()
LABEL = "tab:depth_metrics"

# %% [markdown]
# ## Protocol
# GT valid where `min_depth < d < max_depth`, inside the crop; monocular predictions are scaled
# per image by `median(GT) / median(pred)` over the valid points, then clamped to the valid
# range; metrics are computed per image, then averaged over images.

# %%
display(pd.Series(res["protocol"], name="value").to_frame())

# %% [markdown]
# ## `tab:depth_metrics`
# Measured rows carry the implemented formula and the values on the two worked examples; the
# thesis rows are transcribed verbatim. Note the thesis prints **Sq Rel** as
# $\frac{1}{N}\sum \sqrt{(d-\hat d)^2}/d$, which equals Abs Rel; the community's (and this
# code's) Sq Rel is $\frac{1}{N}\sum (d-\hat d)^2/d$.

# %%
sparse = res["sparse_example"]
labels = {d["metric"]: d["label"] for d in res["definitions"]}
measured = pd.DataFrame([
    {
        "Metric": d["label"], "Formula": d["formula"], "Range": d["range"], "Description": d["description"],
        "Hand example": res["hand_example"]["metrics"][d["metric"]],
        "Sparse example (median-scaled)": sparse["median_scaled"][d["metric"]],
        "Sparse example (unscaled)": sparse["unscaled"][d["metric"]],
    }
    for d in res["definitions"]
])
table = with_sources(measured, load_reference("background", LABEL)).astype(object).fillna("")
paths = write_table(table, "background", LABEL, caption="Depth benchmark evaluation metrics", root=Path(out_root))
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## Worked example 1: four points, by hand
# Each metric on each point alone, computed by the same functions: the Abs Rel, Sq Rel and δ
# columns average to the values in the table above; RMSE and RMSE log are the root mean square
# of their columns. `tests/test_metrics_depth.py` checks these values against hand computation.

# %%
hand = res["hand_example"]
terms = pd.DataFrame(hand["per_point"]).rename(columns=labels)
terms.insert(0, "d̂ (pred)", hand["pred"])
terms.insert(0, "d (GT)", hand["gt"])
display(terms)

# %% [markdown]
# ## Worked example 2: a sparse KITTI-sized map
# A ground plane seen from 1.65 m with façades behind, sampled by a LiDAR-like 5 % mask; the
# prediction is right up to 12 % log-normal noise (on 16×16 cells) and a global scale of 1/3.2, as a monocular
# network's would be. Median scaling recovers the scale; without it, every metric is dominated
# by the scale error.

# %%
gt_map, pred_map = sparse_example(params.background)
v, u = np.nonzero(gt_map)
fig, axes = plt.subplots(1, 3, figsize=(13, 2.4), constrained_layout=True, gridspec_kw={"width_ratios": [1, 1, 0.55]})
axes[0].scatter(u, v, c=gt_map[v, u], s=0.2, cmap="magma_r", vmin=0, vmax=50, rasterized=True)
axes[0].set(title=f"GT: {len(u)} LiDAR-like points", xlim=(0, gt_map.shape[1]), ylim=(gt_map.shape[0], 0), aspect="equal")
im = axes[1].imshow(pred_map * sparse["median_scale"], cmap="magma_r", vmin=0, vmax=50)
axes[1].set_title(f"prediction × median scale {sparse['median_scale']:.3f} (true {sparse['true_scale']:.2f})")
fig.colorbar(im, ax=axes[:2], label="depth [m]", shrink=0.9)
for ax in axes[:2]:
    ax.set_xticks([]), ax.set_yticks([])

# How the protocol reacts to a wrong global scale k of the prediction
protocol = EvalProtocol.from_config(params.eval)
no_median = dataclasses.replace(protocol, median_scaling=False)
k = np.geomspace(0.25, 4, 17)
true_scaled = pred_map * sparse["true_scale"]
with_ms = [evaluate_image(gt_map, true_scaled * s, protocol)["all"]["abs_rel"] for s in k]
without_ms = [evaluate_image(gt_map, true_scaled * s, no_median)["all"]["abs_rel"] for s in k]
axes[2].plot(k, without_ms, label="no median scaling")
axes[2].plot(k, with_ms, label="median scaling")
axes[2].set(xscale="log", xlabel="global scale k of the prediction", ylabel="Abs Rel", title="scale ambiguity")
axes[2].set_xticks(k[::4], [f"{x:g}" for x in k[::4]], minor=False)
axes[2].minorticks_off()
axes[2].legend()
save_figure(fig, "background", "fig:depth_metrics_example", root=Path(out_root))
plt.show()
