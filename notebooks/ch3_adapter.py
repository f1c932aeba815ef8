# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 3 — Improving generalization using cGANs: the day→night adapter
#
# The thesis's pipeline (`fig:PipelineAdaption`): a segmentation model **M** (DeepLabV3+) is
# trained on day images and frozen; a **CycleGAN** learns day→night translation from unpaired day
# and night traversals; the synthetic nights G(I_day) are labelled by M on the day originals, and
# an **adapter A** (`fig:ch3_architecture`) is trained so that M(A(G(I_day))) matches M(I_day)
# (`eq:adpt_eq`). The thesis's improvement trains CycleGAN and adapter **end to end** on
# L = L_adpt + L_CycleGAN. At inference, day images go to M directly and night images through A.
#
# Every number here was measured by the pipeline (`dvc repro`): stages `ch3_adapter_segmenter`,
# `ch3_adapter_cyclegan`, `ch3_adapter_two_phase`, `ch3_adapter_end_to_end` train, and
# `ch3_adapter_evaluate` scores the rendered night test traversal of the RobotCar stand-in
# (`results/ch3/metrics/adapter.json`, per-image files in `results/ch3/per_image/`). This
# notebook only reads and renders. The night test traversal is the day test drive rendered at
# night, frame for frame, so two label sources exist: the **renderer's exact labels**, and the
# **thesis's protocol**, labels predicted by M on the paired day image.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"  # where tables and figures go (the runner stages them, then publishes)
metrics_path = "results/ch3/metrics/adapter.json"
samples_path = "results/ch3/samples/adapter.npz"
results_root = "results"

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from matplotlib.patches import Patch

from depthcast.claims import REGISTRY
import depthcast.claims.ledger  # noqa: F401  (registers the ledger's claims)
from depthcast.config import load_params
from depthcast.data.formats.cityscapes import TRAIN_CLASS_NAMES, train_ids_to_color
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import load_reference, with_sources, write_table

params = load_params(params_path)
cfg = params.ch3_adapter
res = json.loads(Path(metrics_path).read_text())
samples = dict(np.load(samples_path, allow_pickle=False))
apply_style()
CHAPTER = "ch3_adapter"
OUT = Path(out_root)
SYSTEMS = {"no_adapter": "DeepLabV3+ without adaptation", "two_phase": "DeepLabV3+ with adapter",
           "end_to_end": "Adapter with end-to-end training"}
PROTOCOLS = {"exact": "renderer's exact night labels", "m_day": "M on the paired day images (thesis protocol)"}
meta = res["_meta"]
display(Markdown(
    f"Test traversals: day `{meta['day_test']}`, night `{meta['night_test']}`, {meta['frames']} paired frames at "
    f"{meta['size'][0]}×{meta['size'][1]}; {meta['classes']} Cityscapes classes (mIoU over the classes present in "
    f"the labels or the prediction). Adapter loss target: M's **{meta['adapter_target']}** on both sides of "
    f"eq:adpt_eq (L1 of softmax class probabilities; the day side carries no gradient)."))

# %% [markdown]
# ## Is the night hard for M?
# M never saw a night image. If it segmented night as well as day, the experiment would be
# meaningless; the rows below are M alone (no adapter) on the day test traversal and on the
# same drive rendered at night, both against the renderer's labels.

# %%
def score_row(s: dict) -> dict:
    return {"mIoU": s["miou"], "pixel acc.": s["pixel_acc"], "mean acc.": s["mean_acc"], "fwIoU": s["fw_iou"]}


hard = pd.DataFrame([
    {"M (DeepLabV3+) on": "day test traversal", **score_row(res["day"]["exact"])},
    {"M (DeepLabV3+) on": "night test traversal (same drive)", **score_row(res["night"]["no_adapter"]["exact"])},
])
paths = write_table(hard, CHAPTER, "tab:ch3_day_vs_night", caption="M on day and night, renderer's labels", root=OUT)
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## `tab:results_adaptation`
# mIoU on the night test traversal: M without adaptation, with the two-phase adapter
# (Porav et al. 2019, reproduced by the thesis) and with the end-to-end adapter. Measured rows
# under both label sources; the thesis row (real RobotCar, labels from M on day images) as
# reported.

# %%
measured = pd.DataFrame([
    {"Evaluated on": "mIoU on the RobotCar stand-in (rendered night)", "Labels": PROTOCOLS[proto],
     **{SYSTEMS[s]: res["night"][s][proto]["miou"] for s in SYSTEMS}}
    for proto in ("m_day", "exact")
])
table = with_sources(measured, load_reference("ch3", "tab:results_adaptation"))
paths = write_table(table, CHAPTER, "tab:results_adaptation",
                    caption="Semantic segmentation of night images without and with the adapter", root=OUT)
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# All four scores of each system, and the IoU of every class present (renderer's labels):

# %%
full = pd.DataFrame([{"system": SYSTEMS[s], "labels": PROTOCOLS[p], **score_row(res["night"][s][p])}
                     for p in PROTOCOLS for s in SYSTEMS])
paths = write_table(full, CHAPTER, "tab:ch3_adapter_scores", caption="Night test traversal: all scores", root=OUT)
display(Markdown(paths["md"].read_text()))
per_class = pd.DataFrame({"M on day": res["day"]["exact"]["per_class_iou"],
                          **{SYSTEMS[s]: res["night"][s]["exact"]["per_class_iou"] for s in SYSTEMS}})
per_class = per_class.dropna(how="all").reset_index(names="class")
paths = write_table(per_class.astype(object).where(per_class.notna(), ""), CHAPTER, "tab:ch3_adapter_per_class",
                    caption="Per-class IoU, renderer's labels (blank: class in neither labels nor prediction)",
                    root=OUT)
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## Claim C3.7 (claims ledger)
# *The adapter improves night segmentation; end-to-end training improves it further.* The
# ledger's test (`depthcast.claims.ledger`): paired bootstrap over the test frames of the
# per-image mIoU, no adapter → two-phase and two-phase → end-to-end, under both label sources;
# reproduced only if every part is. The interval covers the variation over test frames of one
# trained pipeline (one seed), not the variation between training runs, which for the small
# cpu-preset networks can be of the size of the end-to-end vs two-phase difference. The
# distribution of the per-frame differences:

# %%
c37 = REGISTRY["C3.7"]
verdict = c37.evaluate(Path(results_root))
display(Markdown(f"**C3.7 — {verdict.verdict}.** {c37.statement}\n\nEvidence: {verdict.detail}"))

per_image = {(s, p): pd.read_csv(Path(results_root) / "ch3" / "per_image" /
                                 f"night_{s}{'' if p == 'exact' else '_' + p}.csv").set_index("item")
             for s in SYSTEMS for p in PROTOCOLS}
fig, axes = plt.subplots(1, 2, figsize=(9, 2.6), sharey=True, constrained_layout=True)
for ax, p in zip(axes, PROTOCOLS):
    diffs = {"two-phase − none": per_image[("two_phase", p)]["miou"] - per_image[("no_adapter", p)]["miou"],
             "end-to-end − two-phase": per_image[("end_to_end", p)]["miou"] - per_image[("two_phase", p)]["miou"]}
    for k, (name, d) in enumerate(diffs.items()):
        jitter = np.linspace(-0.15, 0.15, len(d))
        ax.scatter(d.to_numpy(), k + jitter, s=6, alpha=0.7)
        ax.plot([d.mean()] * 2, [k - 0.3, k + 0.3], color="k", lw=1.5)
    ax.axvline(0, color="tab:gray", lw=0.8)
    ax.set_yticks(range(len(diffs)), list(diffs))
    ax.set(xlabel="per-frame mIoU difference", title=f"labels: {PROTOCOLS[p]}")
save_figure(fig, CHAPTER, "fig:ch3_adapter_paired_differences", root=OUT)
plt.show()

# %% [markdown]
# ## `fig:Day-to-night`
# Day test frames (never seen in training) translated by the two generators, beside the real
# night render of the same scene — a comparison only a rendered world allows. The last column
# is where the two-phase translation departs most from the real night (per-pixel L1, smoothed):
# bright patches mark structure the generator invented or lost, such as façades turned into
# vegetation or lights in the wrong place (the thesis's hallucinated poles and objects). The
# row marked *worst* is the frame whose two-phase translation is farthest from the real night.

# %%
def smooth(err: np.ndarray, k: int = 5) -> np.ndarray:
    pad = np.pad(err, k // 2, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, (k, k))
    return win.mean(axis=(-1, -2))


def panel(ax, image, title="", **kw):
    ax.imshow(image, interpolation="nearest", **kw)
    ax.set_xticks([]), ax.set_yticks([])
    if title:
        ax.set_title(title)


rows = len(samples["index"])
fig, axes = plt.subplots(rows, 5, figsize=(10, 1.6 * rows), constrained_layout=True)
for r in range(rows):
    err = np.abs(samples["fake_night_two_phase"][r].astype(float) - samples["night"][r].astype(float)).mean(-1) / 255
    tag = " (worst)" if samples["worst_translated"][r] else ""
    titles = ["day input", "G two-phase (day)", "G end-to-end (day)", "real night render",
              "|G two-phase − real night|"]
    images = [samples["day"][r], samples["fake_night_two_phase"][r], samples["fake_night_end_to_end"][r],
              samples["night"][r]]
    for c, img in enumerate(images):
        panel(axes[r, c], img, titles[c] if r == 0 else "")
    panel(axes[r, 4], smooth(err), titles[4] if r == 0 else "", cmap="magma", vmin=0, vmax=0.5)
    axes[r, 0].set_ylabel(f"frame {samples['index'][r]}{tag}", fontsize=8)
save_figure(fig, CHAPTER, "fig:Day-to-night", root=OUT)
plt.show()

# %% [markdown]
# How close the translations come to the real night (mean over the day test frames), and how
# hard they are for M compared with real night:

# %%
tr = res["translation"]
L1, BRIGHT, MIOU = "L1 to the real night render", "mean brightness", "mIoU of M (renderer's labels)"
fidelity = pd.DataFrame([
    {"images": "day test frames (no translation)", L1: tr["identity_day_vs_night"], BRIGHT: tr["day_mean_brightness"],
     MIOU: res["day"]["exact"]["miou"]},
    *[{"images": f"G {name.replace('_', '-')} (day test frames)", L1: tr[name]["l1_to_real_night"],
       BRIGHT: tr[name]["mean_brightness"], MIOU: tr[name]["m_on_fake_night_exact"]}
      for name in ("two_phase", "end_to_end")],
    {"images": "real night render", L1: 0.0, BRIGHT: tr["real_night_mean_brightness"],
     MIOU: res["night"]["no_adapter"]["exact"]["miou"]},
])
paths = write_table(fidelity, CHAPTER, "tab:ch3_translation",
                    caption="Day-to-night translations against the real night", root=OUT)
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## `fig:qualitative_performance`
# Night test frames segmented by M without adapter, through the two-phase adapter and through the
# end-to-end adapter (routing: night → A → M), beside the renderer's labels and the thesis's
# labels (M on the paired day frame). The second column is what the two-phase adapter hands M.

# %%
present = sorted(set(np.unique(samples["labels"])) - {255})
legend = [Patch(color=train_ids_to_color(np.array([[c]]))[0, 0] / 255, label=TRAIN_CLASS_NAMES[c]) for c in present]
cols = [("night", "night input"), ("adapted_two_phase", "A two-phase (night)"), ("labels", "renderer's labels"),
        ("pred_day", "M on paired day"), ("pred_no_adapter", "M, no adapter"), ("pred_two_phase", "two-phase adapter"),
        ("pred_end_to_end", "end-to-end adapter")]
fig, axes = plt.subplots(rows, len(cols), figsize=(14, 1.6 * rows), constrained_layout=True)
for r in range(rows):
    for c, (key, title) in enumerate(cols):
        img = samples[key][r]
        if img.ndim == 2:  # a label map
            img = train_ids_to_color(img)
        panel(axes[r, c], img, title if r == 0 else "")
    axes[r, 0].set_ylabel(f"frame {samples['index'][r]}", fontsize=8)
fig.legend(handles=legend, loc="lower center", ncol=min(len(legend), 8), bbox_to_anchor=(0.5, -0.04), fontsize=8)
save_figure(fig, CHAPTER, "fig:qualitative_performance", root=OUT)
plt.show()

# %% [markdown]
# ## Training curves
# The losses the training stages logged (dvclive, `runs/ch3_adapter/*/dvclive`).

# %%
def curve(step: str, name: str) -> pd.DataFrame:
    return pd.read_csv(Path("runs/ch3_adapter") / step / "dvclive/plots/metrics/train" / f"{name}.tsv", sep="\t")


fig, axes = plt.subplots(1, 3, figsize=(12, 2.6), constrained_layout=True)
seg = curve("segmenter", "loss")
axes[0].plot(seg["step"], seg["loss"])
axes[0].set(title="M: cross-entropy (day)", xlabel="step")
for run, style in (("cyclegan", "-"), ("end_to_end", "--")):
    for name in ("cycle", "g_adv", "d_b"):
        d = curve(run, name)
        axes[1].plot(d["step"], d[name], style, label=f"{name} ({run.replace('_', '-')})")
axes[1].set(title="CycleGAN terms", xlabel="step", yscale="log")
axes[1].legend(fontsize=6, ncol=2)
tp = curve("two_phase", "loss")
e2e = curve("end_to_end", "adapter")
axes[2].plot(tp["step"], tp["loss"], label="two-phase (G frozen)")
axes[2].plot(e2e["step"], e2e["adapter"], "--", label="end-to-end (G trained with A)")
axes[2].set(title="L_adpt (eq:adpt_eq) on training fakes", xlabel="step")
axes[2].legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:ch3_adapter_training", root=OUT)
plt.show()
