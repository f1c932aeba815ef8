# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Chapter 3 — Image-to-X with conditional GANs: the *a contrario* cGAN
#
# A conditional discriminator D(x, y) sees four pairings: **real-conditional** (x, y),
# **generated-conditional** (x, G(x)), **real-a-contrario** (x̃, y) and **generated-a-contrario**
# (x̃, G(x)), with x̃ another sample's condition (a derangement of the batch). The classic cGAN
# trains D on the first two; the *a contrario* term (eq:ac_loss) also trains D to call both a
# contrario pairings fake (eq:overall_loss; hinge form eq:HingleLoss). That term is the only
# difference between each baseline and its twin here: same seed (same initial weights and
# batches), networks, losses and steps (`depthcast.losses.acontrario`,
# `depthcast.experiments.ch3`).
#
# Every number below was measured by the pipeline (`dvc repro`, stages `ch3_*`) on the
# synthetic stand-ins (NYUv2, Cityscapes, CIFAR-10), with the preset's small networks and
# short training; the thesis's rows are shown beside them, labelled, and are not comparable in
# absolute value (other data, resolution, training length and feature extractors).

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"
results_root = "results"
runs_root = "runs/ch3"
claims_path = "results/claims.json"  # the ledger's verdicts, written by the claims stage

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from depthcast.config import load_params
from depthcast.data.formats.cifar10 import LABEL_NAMES
from depthcast.data.formats.cityscapes import train_ids_to_color
from depthcast.losses.acontrario import PAIRINGS
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import load_reference, with_sources, write_table

params = load_params(params_path)
cfg = params.ch3
apply_style()
CHAPTER = "ch3"
OUT = Path(out_root)
RES = Path(results_root) / "ch3"
RUNS = Path(runs_root)


def metrics(name):
    return json.loads((RES / "metrics" / f"{name}.json").read_text())


def samples(name):
    return dict(np.load(RES / "samples" / f"{name}.npz", allow_pickle=False))


def show(df, label, caption):
    paths = write_table(df, CHAPTER, label, caption=caption, root=OUT)
    display(Markdown(paths["md"].read_text()))


LEDGER = json.loads(Path(claims_path).read_text())


def claim(cid):
    c = LEDGER[cid]
    display(Markdown(f"**{cid} — {c['verdict']}.** {c['statement']}\n\nEvidence: {c['detail']}"))


def curve(run, name):
    path = RUNS / run / "dvclive/plots/metrics/train" / f"{name}.tsv"
    return pd.read_csv(path, sep="\t")


def panel(ax, image, title="", **kw):
    ax.imshow(image, interpolation="nearest", **kw)
    ax.set_xticks([]), ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


COLOURS = {"generated_conditional": "tab:blue", "generated_acontrario": "tab:green",
           "real_acontrario": "tab:red", "real_conditional": "gold"}
NAMES = {"real_conditional": "real-conditional", "generated_conditional": "generated-conditional",
         "real_acontrario": "real-a-contrario", "generated_acontrario": "generated-a-contrario"}
MODEL = {"baseline": "pix2pix baseline", "strategy1": "a contrario pix2pix"}
pm = lambda m, s, k, f="{:.4f}": f"{f.format(m[k])} ± {f.format(s[k])}"  # noqa: E731

# %% [markdown]
# ## The conditionality test (`fig:pipeline`, `fig:dist`)
# Label→image pix2pix on the Cityscapes stand-in. At each training length, the trained D and
# an **optimal** D (generator frozen, D trained on for `optimal_steps` more updates on the
# model's own objective, eq:optimaldiscrim — the baseline's has no a contrario term) score the
# validation set's four pairings; x̃ is one fixed derangement of the validation labels. The
# histograms are of the last layer's patch logits f(x, y) (eq:discriminator, before the
# sigmoid); a patch is judged real when its logit is above 0. A D that calls *everything* fake
# also "rejects" a contrario pairs, so the table adds what that cannot fake: the AUC between a
# pair's scores with its own condition and with x̃ (0.5: D ignores x; 1: fully conditional), and
# the share of images scored higher with their own condition. The test is checked on cases with
# a known answer in `tests/test_ch3.py` (a D that ignores x accepts a contrario pairs, one
# trained on them rejects them).

# %%
cond = metrics("conditionality")
lengths = cond["_meta"]["lengths"]
fig, axes = plt.subplots(2, 2 * len(lengths), figsize=(3.0 * 2 * len(lengths), 4.6), constrained_layout=True)
for r, model in enumerate(("baseline", "strategy1")):
    for j, entry in enumerate(cond["models"][model]["lengths"]):
        for k, which in enumerate(("trained", "optimal")):
            ax = axes[r, 2 * j + k]
            h = entry[which]["histogram"]
            edges = np.asarray(h["edges"])
            centres = (edges[1:] + edges[:-1]) / 2
            for p in PAIRINGS:
                ax.plot(centres, h[p], color=COLOURS[p], label=NAMES[p], lw=1.2)
            ax.axvline(0, color="k", lw=0.6, ls=":")
            rej = entry[which]["share_real_acontrario_rejected"]
            ax.set_title(f"{MODEL[model]}, {which} D\nstep {entry['step']}: real-a-contrario rejected {rej:.1%}",
                         fontsize=7)
            ax.set_xlabel("patch logit f(x, y)", fontsize=7)
axes[0, 0].legend(fontsize=6)
save_figure(fig, CHAPTER, "fig:dist", root=OUT)
plt.show()

# %% [markdown]
# ### `fig:pipeline` — the optimal discriminators at the end of training
# The thesis's summary figure: the classic cGAN's optimal D accepts real-a-contrario pairs
# (red right of 0), the a contrario cGAN's rejects them.

# %%
fig, axes = plt.subplots(1, 2, figsize=(9, 2.8), constrained_layout=True, sharey=True)
for ax, model in zip(axes, ("baseline", "strategy1")):
    last = cond["models"][model]["lengths"][-1]
    h = last["optimal"]["histogram"]
    edges = np.asarray(h["edges"])
    for p in PAIRINGS:
        ax.stairs(h[p], edges, color=COLOURS[p], label=NAMES[p], lw=1.2)
    ax.axvline(0, color="k", lw=0.6, ls=":")
    ax.set(title=f"{MODEL[model]}: optimal D (step {last['step']})", xlabel="patch logit f(x, y)")
axes[1].legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:pipeline", root=OUT)
plt.show()

# %%
rows = []
for model in ("baseline", "strategy1"):
    for entry in cond["models"][model]["lengths"]:
        for which in ("trained", "optimal"):
            s = entry[which]["summary"]
            rows.append({"Model": MODEL[model], "Discriminator": which, "Training": f"step {entry['step']}",
                         "Real a contrario patches rejected (%)": 100 * entry[which]["share_real_acontrario_rejected"],
                         "AUC (x, y) vs (x̃, y)": entry[which]["separation"]["auc_real"],
                         "AUC (x, G(x)) vs (x̃, G(x))": entry[which]["separation"]["auc_generated"],
                         "images preferring own condition (%)": 100 * entry[which]["separation"]["paired_preference"],
                         **{f"{NAMES[p]} judged real (%)": 100 * s[p]["patches_judged_real"] for p in PAIRINGS}})
table = with_sources(pd.DataFrame(rows), load_reference("ch3", "fig:dist"))
show(table.astype(object).fillna(""), "tab:ch3_conditionality",
     "Share of validation patches judged real by the trained and the optimal D, per pairing")
claim("C3.1")

# %% [markdown]
# ## Image→depth (`tab:Depth_stat`)
# pix2pix (ResNet generator with a 1-channel ReLU output, 70×70 PatchGAN, L1 100) on the NYUv2
# stand-in, baseline and a contrario, one run per seed; metrics per test image (no median
# scaling: pix2pix predicts metric depth), averaged over the test images, then mean ± std
# (ddof 1) over the seeds.

# %%
dep = metrics("depth")
mods = {"depth_pix2pix": "baseline", "depth_pix2pix_acontrario": "a contrario"}
measured = pd.DataFrame([{"Method": lab, "RMSE log": pm(dep["models"][k]["mean"], dep["models"][k]["std"], "rmse_log"),
                          "si-log": pm(dep["models"][k]["mean"], dep["models"][k]["std"], "si_log", "{:.2f}"),
                          "log10": pm(dep["models"][k]["mean"], dep["models"][k]["std"], "log10"),
                          "AbsRel": pm(dep["models"][k]["mean"], dep["models"][k]["std"], "abs_rel")}
                         for k, lab in mods.items()])
meta = dep["_meta"]
show(with_sources(measured, load_reference("ch3", "tab:Depth_stat")), "tab:Depth_stat",
     f"Image-to-depth, {meta['seeds']} seeds per model, mean ± std ({meta['size'][0]}×{meta['size'][1]}, "
     f"{meta['steps']} steps)")
per_seed = pd.concat([pd.read_csv(RES / "per_seed" / f"{k}.csv").assign(model=lab) for k, lab in mods.items()])
show(per_seed[["model", "seed", "rmse_log", "si_log", "log10", "abs_rel", "rmse", "ndb_k"]], "tab:ch3_depth_per_seed",
     "Image-to-depth, every seed")
claim("C3.2")

# %% [markdown]
# ### `fig:depth_qualitative`
# Test images, ground truth and the best seed (by RMSE log) of each model.

# %%
ds = samples("depth")
n = len(ds["image"])
vmax = float(ds["gt"].max())
fig, axes = plt.subplots(n, 4, figsize=(8, 1.6 * n), constrained_layout=True)
for r in range(n):
    for c, (key, title) in enumerate((("image", "input"), ("gt", "ground truth"),
                                      ("pred_depth_pix2pix", "pix2pix baseline"),
                                      ("pred_depth_pix2pix_acontrario", "a contrario"))):
        kw = {} if key == "image" else {"vmin": 0, "vmax": vmax, "cmap": "magma_r"}
        panel(axes[r, c], ds[key][r], title if r == 0 else "", **kw)
save_figure(fig, CHAPTER, "fig:depth_qualitative", root=OUT)
plt.show()

# %% [markdown]
# ### `fig:collapse` — NDB/K over training
# K-means bins on non-overlapping patches of the training depth maps; NDB/K of the generated
# test depth maps (two-proportion z-test per bin, α = 0.05), mean ± std over seeds. The dotted
# line is the real test maps' NDB/K, the value of a perfect generator on these test images.

# %%
fig, ax = plt.subplots(figsize=(5, 2.8), constrained_layout=True)
for k, lab in mods.items():
    curves = dep["models"][k]["ndb_curves"]
    steps = [h["step"] for h in curves[0]]
    vals = np.array([[h["ndb_k"] for h in c] for c in curves])
    ax.plot(steps, vals.mean(0), label=lab)
    ax.fill_between(steps, vals.mean(0) - vals.std(0), vals.mean(0) + vals.std(0), alpha=0.2)
ax.axhline(dep["real_test_ndb_k"], ls=":", color="k", label="real test maps")
ax.set(xlabel="step", ylabel=f"NDB/K (K = {meta['ndb_bins']})", title="Mode collapse (lower is better)")
ax.legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:collapse", root=OUT)
plt.show()
ndb_rows = pd.DataFrame([{"Model": lab, "NDB/K (end of training)":
                          f"{dep['models'][k]['mean']['ndb_k']:.3f} ± {dep['models'][k]['std']['ndb_k']:.3f}",
                          "setting": f"K = {meta['ndb_bins']}; {meta['ndb_patch']}×{meta['ndb_patch']} patches"}
                         for k, lab in mods.items()])
show(with_sources(ndb_rows, load_reference("ch3", "fig:collapse")), "tab:ch3_ndb",
     f"NDB/K at the end of training (measured: K = {meta['ndb_bins']}, {meta['ndb_patch']}×{meta['ndb_patch']} patches, "
     "mean ± std over seeds)")
claim("C3.6")

# %% [markdown]
# ## Label→image (`fig:mIoU`, `fig:lambda_choice`, `fig:dynamics`)
# mIoU and pixel accuracy of generated validation images come from a DeepLabV3+ trained on the
# real rendered training images and then frozen (stage `ch3_segmenter`); FID uses that
# segmenter's pooled encoder features (no Inception weights offline).

# %%
l2i = metrics("label2image")
fig, axes = plt.subplots(1, 3, figsize=(13, 3), constrained_layout=True)
for ax, model in zip(axes[:2], ("baseline", "strategy1")):
    for p in PAIRINGS:
        d = curve(f"label2image/{model}", f"d_{p}")
        ax.plot(d["step"], d[f"d_{p}"].rolling(5, min_periods=1).mean(), color=COLOURS[p], label=NAMES[p])
    ax.set(title=f"D loss per pairing: {MODEL[model]}" + (" (a contrario: evaluation only)" if model == "baseline" else ""),
           xlabel="step")
    ax.title.set_fontsize(8)
axes[0].legend(fontsize=6)
for model in ("baseline", "strategy1"):
    h = pd.DataFrame(l2i["models"][model]["history"])
    axes[2].plot(h["step"], 100 * h["miou"], marker="o", ms=3, label=MODEL[model])
axes[2].axhline(100 * l2i["real_val"]["miou"], ls=":", color="k", label="real images")
axes[2].set(title="validation mIoU of generated images", xlabel="step", ylabel="mIoU (%)")
axes[2].legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:mIoU", root=OUT)
plt.show()

final = pd.DataFrame([{"Model": MODEL.get(s, s), "λ": ", ".join(f"{w:.2g}" for w in m["weights"]),
                       "mIoU (%)": 100 * m["final"]["miou"], "PA (%)": 100 * m["final"]["pixel_acc"],
                       "FID (segmenter features)": m["final"]["fid"]}
                      for s, m in l2i["models"].items()] +
                     [{"Model": "real validation images", "λ": "", "mIoU (%)": 100 * l2i["real_val"]["miou"],
                       "PA (%)": 100 * l2i["real_val"]["pixel_acc"], "FID (segmenter features)": 0.0}])
show(final, "tab:ch3_label2image", f"Label-to-image pix2pix at the end of training ({l2i['_meta']['steps']} steps)")
ref = load_reference("ch3", "fig:mIoU")
display(Markdown("Thesis (reported, Cityscapes 256², text of sec:lb-to-im):\n\n" + ref.to_markdown(index=False)))
claim("C3.3")

# %% [markdown]
# ### `fig:lambda_choice` — λ strategies
# Strategy 1: λ₁ = λ₂ = λ₃ = λ₄ = 1; strategy 2: λ₁ = 1, λ₂ = λ₃ = λ₄ = 1/3; strategy 3:
# λ₁ = λ₂ = λ₃ = 0.5, λ₄ = 0 (appendix, "Loss function analysis").

# %%
fig, ax = plt.subplots(figsize=(5, 2.8), constrained_layout=True)
for s, m in l2i["models"].items():
    h = pd.DataFrame(m["history"])
    ax.plot(h["step"], 100 * h["miou"], marker="o", ms=3, label=MODEL.get(s, s) + ("" if s == "baseline" else f" ({s})"))
ax.set(xlabel="step", ylabel="mIoU (%)", title="mIoU per λ strategy")
ax.legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:lambda_choice", root=OUT)
plt.show()

# %% [markdown]
# ### `fig:dynamics` — gradients and the optimal D's loss
# (a) mean absolute gradient of G's and D's parameters at each logged step; (b) the loss of
# the optimal D (generator frozen at the end of training) over its updates.

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 2.8), constrained_layout=True)
for model, ls in (("baseline", "-"), ("strategy1", "--")):
    for net in ("g", "d"):
        d = curve(f"label2image/{model}", f"grad_{net}")
        axes[0].plot(d["step"], d[f"grad_{net}"], ls, label=f"{net.upper()} ({MODEL[model]})")
    last = cond["models"][model]["lengths"][-1]
    axes[1].plot(np.arange(1, len(last["optimal_loss"]) + 1), last["optimal_loss"], ls, label=MODEL[model])
axes[0].set(yscale="log", xlabel="step", title="mean |gradient|")
axes[0].legend(fontsize=6)
axes[1].set(xlabel="optimal-D update", title="optimal D loss (G frozen at the end)")
axes[1].legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:dynamics", root=OUT)
plt.show()

# %% [markdown]
# ### `fig:cityscapes_qualitative`

# %%
ls_ = samples("label2image")
n = len(ls_["labels"])
fig, axes = plt.subplots(n, 4, figsize=(9, 1.3 * n), constrained_layout=True)
for r in range(n):
    for c, (img, title) in enumerate(((train_ids_to_color(ls_["labels"][r]), "labels"), (ls_["real"][r], "real"),
                                      (ls_["fake_baseline"][r], "pix2pix baseline"),
                                      (ls_["fake_strategy1"][r], "a contrario"))):
        panel(axes[r, c], img, title if r == 0 else "")
save_figure(fig, CHAPTER, "fig:cityscapes_qualitative", root=OUT)
plt.show()

# %% [markdown]
# ## `tab:high_resolution` — architectures ± a contrario
# pix2pixHD-style (global ResNet generator, multi-scale PatchGAN, LSGAN + feature matching),
# SPADE-style (spatially-adaptive normalisation generator, multi-scale PatchGAN, hinge + feature
# matching), CC-FPSE-style (SPADE generator, feature-pyramid semantics-embedding D, hinge +
# feature matching); no perceptual loss. FID in the segmenter's feature space.

# %%
hr = metrics("high_resolution")
arch_names = {"pix2pixhd": "pix2PixHD", "spade": "SPADE", "cc_fpse": "CC-FPSE"}
res = f"{cfg.city_height}×{cfg.city_width}"
rows = []
for key, m in hr["models"].items():
    name = ("a contrario " if m["acontrario"] else "") + arch_names[m["arch"]]
    rows.append({"Method": name, "Resolution": res, "FID": m["fid"], "mIoU": 100 * m["miou"],
                 "Pixel accuracy (PA)": 100 * m["pixel_acc"]})
hr_df = pd.DataFrame(rows)
show(with_sources(hr_df, load_reference("ch3", "tab:high_resolution")), "tab:high_resolution",
     f"Label-to-image architectures with and without a contrario ({hr['_meta']['steps']} steps, batch "
     f"{hr['_meta']['batch']}; measured FID: segmenter features)")
deltas = []
for arch in {m["arch"] for m in hr["models"].values()}:
    b, a = hr["models"][arch], hr["models"][f"{arch}_acontrario"]
    deltas.append({"architecture": arch_names[arch], "ΔmIoU": 100 * (a["miou"] - b["miou"]),
                   "ΔPA": 100 * (a["pixel_acc"] - b["pixel_acc"]), "ΔFID": a["fid"] - b["fid"]})
deltas = pd.DataFrame(deltas).sort_values("architecture")
show(deltas, "tab:ch3_high_resolution_deltas", "A contrario minus baseline, per architecture "
     "(thesis mean: ΔmIoU +2.3, ΔPA +0.56, ΔFID −3.8)")

hs = samples("high_resolution")
keys = [k for k in hs if k.startswith("fake_")]
n = len(hs["labels"])
fig, axes = plt.subplots(n, len(keys) + 1, figsize=(1.9 * (len(keys) + 1), 1.1 * n), constrained_layout=True)
for r in range(n):
    panel(axes[r, 0], train_ids_to_color(hs["labels"][r]), "labels" if r == 0 else "")
    for c, k in enumerate(keys):
        panel(axes[r, c + 1], hs[k][r], k.removeprefix("fake_").replace("_", " ") if r == 0 else "")
save_figure(fig, CHAPTER, "fig:state_of_art_comparison", root=OUT)
plt.show()

# %% [markdown]
# ## `tab:biggan_table` — single-label→image
# BigGAN-style class-conditional GAN (conditional batch norm, projection discriminator, hinge
# loss) on the CIFAR-10 stand-in. A classifier trained here on the real images gives the
# accuracy on generated images of each class, the IS (10 splits) and, with its features, the FID
# and the KID (not in the thesis's table; the field reports it beside FID) against the real
# test images. The last row scores the real test images themselves.

# %%
sl = metrics("single_label")
rows = [{"Method": "BigGAN" if s == "baseline" else "a contrario BigGAN",
         "IS score": f"{m['is_mean']:.3f} ± {m['is_std']:.3f}", "FID score": m["fid"],
         "KID": m["kid_mean"], "Acc": 100 * m["accuracy"]}
        for s, m in sl["models"].items()]
rows.append({"Method": "real test images", "IS score": f"{sl['real_test']['is_mean']:.3f} ± {sl['real_test']['is_std']:.3f}",
             "FID score": sl["real_test"]["fid_train_vs_test"], "KID": sl["real_test"]["kid_train_vs_test"],
             "Acc": 100 * sl["real_test"]["accuracy"]})
show(with_sources(pd.DataFrame(rows), load_reference("ch3", "tab:biggan_table")), "tab:biggan_table",
     f"Class-conditional generation, {sl['_meta']['n_per_class']} images per class (measured IS/FID/KID/Acc: "
     "classifier trained here; real-row FID and KID: real train vs test)")
comp = sl["comparison"]
display(Markdown("Set-level differences, a contrario vs baseline (paired bootstrap over the generated images, 95 %): "
                 + "; ".join(f"{k.replace('_', ' ')} {v['effect']:+.3f} [{v['low']:+.3f}, {v['high']:+.3f}]"
                             for k, v in comp.items()) + " (> 0: a contrario better)."))
claim("C3.4")

ss = samples("single_label")
labels = ss["labels"]
per = int((labels == 0).sum())
fig, axes = plt.subplots(2, 1, figsize=(10, 4.4), constrained_layout=True)
for ax, s in zip(axes, ("baseline", "strategy1")):
    imgs = ss[f"fake_{s}"]
    grid = np.concatenate([np.concatenate(list(imgs[labels == c]), axis=0) for c in range(10)], axis=1)
    ax.imshow(grid, interpolation="nearest")
    ax.set_xticks(np.arange(10) * 32 + 16, LABEL_NAMES, fontsize=7)
    ax.set_yticks([])
    ax.set_title("BigGAN" if s == "baseline" else "a contrario BigGAN")
save_figure(fig, CHAPTER, "fig:ch3_biggan_samples", root=OUT)
plt.show()

# %% [markdown]
# ## `tab:seg_table` — image→label
# pix2pix's U-Net with 19 output channels and a softmax (L1 100 between probabilities and the
# one-hot labels), baseline vs a contrario; validation scores of the argmax.

# %%
il = metrics("image2label")
rows = [{"Method": "Baseline" if s == "baseline" else "a contrario", "Pixel accuracy (PA)": 100 * m["final"]["pixel_acc"],
         "Mean Acc": 100 * m["final"]["mean_acc"], "FreqW Acc": 100 * m["final"]["fw_iou"], "mIoU": 100 * m["final"]["miou"]}
        for s, m in il["models"].items()]
show(with_sources(pd.DataFrame(rows), load_reference("ch3", "tab:seg_table")), "tab:seg_table",
     f"Image-to-label on the validation set ({il['_meta']['steps']} steps; FreqW Acc is the frequency-weighted IoU)")
claim("C3.5")

fig, ax = plt.subplots(figsize=(5, 2.8), constrained_layout=True)
for s, m in il["models"].items():
    h = pd.DataFrame(m["history"])
    ax.plot(h["step"], 100 * h["miou"], marker="o", ms=3, label=MODEL[s])
ax.set(xlabel="step", ylabel="mIoU (%)", title="Image-to-label: validation mIoU")
ax.legend(fontsize=7)
save_figure(fig, CHAPTER, "fig:city", root=OUT)
plt.show()

si = samples("image2label")
n = len(si["image"])
fig, axes = plt.subplots(n, 4, figsize=(9, 1.3 * n), constrained_layout=True)
for r in range(n):
    for c, (img, title) in enumerate(((si["image"][r], "input"), (train_ids_to_color(si["labels"][r]), "labels"),
                                      (train_ids_to_color(si["pred_baseline"][r]), "pix2pix baseline"),
                                      (train_ids_to_color(si["pred_strategy1"][r]), "a contrario"))):
        panel(axes[r, c], img, title if r == 0 else "")
save_figure(fig, CHAPTER, "fig:seg_qualitative", root=OUT)
plt.show()
