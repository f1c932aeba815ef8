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
# `ch3_adapter_cyclegan`, `ch3_adapter_two_phase`, `ch3_adapter_end_to_end` and
# `ch3_adapter_test_generator` train, and `ch3_adapter_evaluate` scores two night test sets of the
# RobotCar stand-in (`results/ch3/metrics/adapter.json`, per-image files in
# `results/ch3/per_image/`). This notebook only reads and renders.
#
# * **Generated night (the thesis's protocol):** the day test frames translated to night by a
#   CycleGAN, as the thesis (after Porav et al. 2019) builds its night test sequences. The
#   generator is a *test generator*, trained like phase one's from another seed, so that no
#   adapter is scored on its own training images.
# * **Rendered night:** the day test drive rendered at night, frame for frame — a real domain
#   shift, which only a rendered world pairs with the day frames.
#
# Each is scored against two label sources: the **renderer's labels** (of the night frame; of
# the day frame for a generated night, exact as far as G keeps the scene) and the thesis's ground
# truth, **M on the paired day image**.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"  # where tables and figures go (the runner stages them, then publishes)
metrics_path = "results/ch3/metrics/adapter.json"
samples_path = "results/ch3/samples/adapter.npz"
results_root = "results"
claims_path = "results/claims.json"  # the ledger's verdicts, written by the claims stage

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from matplotlib.patches import Patch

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
PROTOCOLS = {"exact": "renderer's labels", "m_day": "M on the paired day images"}
TEST_SETS = {"generated_night": "day test frames translated by the test generator (thesis protocol)",
             "night": "rendered night test traversal"}
FILE_INFIX = {"night": "", "generated_night": "_generated"}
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
# mIoU at night: M without adaptation, with the two-phase adapter (Porav et al. 2019, reproduced
# by the thesis) and with the end-to-end adapter. Measured rows for both night test sets under
# both label sources — the first row is the thesis's protocol — and the thesis row (real
# RobotCar) as reported.

# %%
measured = pd.DataFrame([
    {"Evaluated on": "mIoU on the RobotCar stand-in", "Night test images": TEST_SETS[test_set],
     "Labels": PROTOCOLS[proto], **{SYSTEMS[s]: res[test_set][s][proto]["miou"] for s in SYSTEMS}}
    for test_set in TEST_SETS for proto in ("m_day", "exact")
])
table = with_sources(measured, load_reference("ch3", "tab:results_adaptation"))
paths = write_table(table, CHAPTER, "tab:results_adaptation",
                    caption="Semantic segmentation of night images without and with the adapter", root=OUT)
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# All four scores of each system, and the IoU of every class present (renderer's labels):

# %%
full = pd.DataFrame([{"night test images": TEST_SETS[t], "system": SYSTEMS[s], "labels": PROTOCOLS[p],
                      **score_row(res[t][s][p])} for t in TEST_SETS for p in PROTOCOLS for s in SYSTEMS])
paths = write_table(full, CHAPTER, "tab:ch3_adapter_scores", caption="Both night test sets: all scores", root=OUT)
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
# per-image mIoU, no adapter → two-phase and two-phase → end-to-end, on both night test sets
# under both label sources; reproduced only if every part is. The interval covers the variation over test frames of one
# trained pipeline (one seed), not the variation between training runs, which for the small
# cpu-preset networks can be of the size of the end-to-end vs two-phase difference. The
# distribution of the per-frame differences:

# %%
c37 = json.loads(Path(claims_path).read_text())["C3.7"]
display(Markdown(f"**C3.7 — {c37['verdict']}.** {c37['statement']}\n\nEvidence: {c37['detail']}"))

per_image = {(t, s, p): pd.read_csv(Path(results_root) / "ch3" / "per_image" /
                                    f"night_{s}{FILE_INFIX[t]}{'' if p == 'exact' else '_' + p}.csv").set_index("item")
             for t in TEST_SETS for s in SYSTEMS for p in PROTOCOLS}
fig, axes = plt.subplots(2, 2, figsize=(9, 4.6), sharey=True, sharex=True, constrained_layout=True)
for row, t in zip(axes, TEST_SETS):
    for ax, p in zip(row, PROTOCOLS):
        d_tp = per_image[(t, "two_phase", p)]["miou"] - per_image[(t, "no_adapter", p)]["miou"]
        d_e2e = per_image[(t, "end_to_end", p)]["miou"] - per_image[(t, "two_phase", p)]["miou"]
        diffs = {"two-phase − none": d_tp, "end-to-end − two-phase": d_e2e}
        for k, (name, d) in enumerate(diffs.items()):
            jitter = np.linspace(-0.15, 0.15, len(d))
            ax.scatter(d.to_numpy(), k + jitter, s=6, alpha=0.7)
            ax.plot([d.mean()] * 2, [k - 0.3, k + 0.3], color="k", lw=1.5)
        ax.axvline(0, color="tab:gray", lw=0.8)
        ax.set_yticks(range(len(diffs)), list(diffs))
        ax.set_title(f"{'generated' if t == 'generated_night' else 'rendered'} night; labels: {PROTOCOLS[p]}",
                     fontsize=8)
    row[0].figure.supxlabel("per-frame mIoU difference", fontsize=9)
save_figure(fig, CHAPTER, "fig:ch3_adapter_paired_differences", root=OUT)
plt.show()

# %% [markdown]
# ## `fig:DomainAdaptation`
# M, trained on day images only, on a day test frame and on the same scene at night — rendered,
# and generated by the test generator — without and with the end-to-end adapter (the thesis's
# proposed system; night → A → M).

# %%
def panel(ax, image, title="", **kw):
    ax.imshow(image, interpolation="nearest", **kw)
    ax.set_xticks([]), ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


rows = len(samples["index"])
present = sorted(set(np.unique(samples["labels"])) - {255})
legend = [Patch(color=train_ids_to_color(np.array([[c]]))[0, 0] / 255, label=TRAIN_CLASS_NAMES[c]) for c in present]
shown = [r for r in range(rows) if not samples["worst_translated"][r]][:2]
cols = [("day", "day image"), ("pred_day", "M on day"),
        ("fake_night_test", "generated night"), ("pred_generated_no_adapter", "M, no adapter"),
        ("pred_generated_end_to_end", "M with adapter"),
        ("night", "rendered night"), ("pred_no_adapter", "M, no adapter"), ("pred_end_to_end", "M with adapter")]
fig, axes = plt.subplots(len(shown), len(cols), figsize=(15, 1.7 * len(shown)), constrained_layout=True, squeeze=False)
for i, r in enumerate(shown):
    for c, (key, title) in enumerate(cols):
        img = samples[key][r]
        panel(axes[i, c], train_ids_to_color(img) if img.ndim == 2 else img, title if i == 0 else "")
    axes[i, 0].set_ylabel(f"frame {samples['index'][r]}", fontsize=8)
fig.legend(handles=legend, loc="lower center", ncol=min(len(legend), 8), bbox_to_anchor=(0.5, -0.16), fontsize=8)
save_figure(fig, CHAPTER, "fig:DomainAdaptation", root=OUT)
plt.show()
miou = {t: {s: res[t][s]["exact"]["miou"] for s in ("no_adapter", "end_to_end")} for t in TEST_SETS}
display(Markdown(
    f"mIoU (renderer's labels): M on day {res['day']['exact']['miou']:.3f}; generated night "
    f"{miou['generated_night']['no_adapter']:.3f} without, {miou['generated_night']['end_to_end']:.3f} with the "
    f"end-to-end adapter; rendered night {miou['night']['no_adapter']:.3f} without, "
    f"{miou['night']['end_to_end']:.3f} with."))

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
GENERATORS = {"two_phase": "G two-phase", "end_to_end": "G end-to-end", "test": "test generator"}
L1, BRIGHT, MIOU = "L1 to the real night render", "mean brightness", "mIoU of M (renderer's labels)"
fidelity = pd.DataFrame([
    {"images": "day test frames (no translation)", L1: tr["identity_day_vs_night"], BRIGHT: tr["day_mean_brightness"],
     MIOU: res["day"]["exact"]["miou"]},
    *[{"images": f"{GENERATORS[name]} (day test frames)", L1: tr[name]["l1_to_real_night"],
       BRIGHT: tr[name]["mean_brightness"], MIOU: tr[name]["m_on_fake_night_exact"]}
      for name in ("two_phase", "end_to_end", "test")],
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
# ## Checkerboard artefacts in the adapted images
# The adapter's output is what M sees at night. L_adpt asks only M's *prediction* to match, so
# nothing in the objective keeps the image itself clean, and the adapter's ×2 upsampling decides
# whether it paints a grid: a 2×2 transposed convolution of stride 2 gives each pixel of a 2×2
# block its own kernel tap (`models.adapter`). The measure is the share of the adapted images'
# energy at the finest (2×2 Haar) scale over that share in their inputs (`metrics.image`): 1 =
# the input's balance of fine detail, however much the adapter brightens.

# %%
upsample = meta["adapter_upsample"]
by_stage_name = {"generated": "generated_night", "rendered": "night"}   # the stage's test-set names
detail = pd.DataFrame([{"night test images": TEST_SETS[by_stage_name[t]], **{SYSTEMS[s]: v for s, v in ratios.items()}}
                       for t, ratios in res["adapted_detail_share"].items()])
paths = write_table(detail, CHAPTER, "tab:ch3_adapter_detail_share",
                    caption=f"Finest-detail share of the adapted images over their inputs' (upsampling: "
                            f"{upsample})", root=OUT)
display(Markdown(paths["md"].read_text()))
zoom = (slice(16, 48), slice(32, 80))          # a 32×48 window of the first sample, shown pixel for pixel
fig, axes = plt.subplots(1, 3, figsize=(9, 2.2), constrained_layout=True)
for ax, (key, title) in zip(axes, [("night", "night input"), ("adapted_two_phase", "A two-phase"),
                                   ("adapted_end_to_end", "A end-to-end")]):
    panel(ax, samples[key][0][zoom], title)
save_figure(fig, CHAPTER, "fig:ch3_adapter_zoom", root=OUT)
plt.show()

# %% [markdown]
# Which upsampling removes the grid, and what it does to mIoU: each of the three trained both ways
# as the pipeline trains them, from the pipeline's M and phase-one CycleGAN
# (`benchmarks/ch3_adapter_upsampling.py`, `results/bench/ch3_adapter_upsampling.json`;
# renderer's labels):

# %%
bench_path = Path("results/bench/ch3_adapter_upsampling.json")
if bench_path.is_file():
    bench = json.loads(bench_path.read_text())["results"]
    rows_b = [{"upsampling": kind + (" (pipeline)" if kind == upsample else ""),
               "system": SYSTEMS[s], "mIoU rendered night": r["night"]["rendered"][s]["miou"],
               "mIoU generated night": r["night"]["generated"][s]["miou"],
               "detail share ratio (rendered)": r["night"]["rendered"][s]["detail_share_ratio"]}
              for kind, r in bench["upsample"].items() for s in ("two_phase", "end_to_end")]
    paths = write_table(pd.DataFrame(rows_b), CHAPTER, "tab:ch3_adapter_upsampling",
                        caption="Adapter upsampling: checkerboard and night mIoU (one training each)", root=OUT)
    display(Markdown(paths["md"].read_text()))
else:
    display(Markdown(f"`{bench_path}` not measured yet: `python -m depthcast bench ch3_adapter_upsampling`."))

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
