# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Data — the datasets every chapter reads
#
# What the six datasets look like, each **read back through the project's format readers**
# (`depthcast.data.formats`), i.e. along exactly the path real data takes: KITTI raw (Eigen test
# and Eigen–Zhou train splits), KITTI odometry, Cityscapes, NYU Depth V2, CIFAR-10 and Oxford
# RobotCar. Where a root points into `data/synth`, the `prepare_<name>` stage rendered a
# synthetic stand-in there in the original layout; otherwise the root is the real dataset and the
# stage only checked it; either way it left `data/synth/<name>/MANIFEST.json`. Nothing here
# renders: this notebook only reads.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"  # where tables and figures go (the runner stages them, then publishes)
results_root = "results"  # where the lidar_points stage wrote the test split's LiDAR statistics

# %%
import csv
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from matplotlib.colors import ListedColormap, LogNorm, Normalize
from matplotlib.patches import Patch

from depthcast.config import SYNTH_ROOT, load_params
from depthcast.data.formats import cifar10, cityscapes, kitti_odometry, kitti_raw, nyu_v2, robotcar, synth_gt
from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import MEASURED, SOURCE, THESIS, load_reference, write_table

params = load_params(params_path)
apply_style()
CHAPTER = "data"
OUT = Path(out_root)
DATASETS = ("kitti", "kitti_odometry", "cityscapes", "nyu_v2", "cifar10", "robotcar")
ROOT = {name: params.data.root(name) for name in DATASETS}

# The depth evaluation protocol (params `eval`, thesis sec:depth-eval): the statistics of the
# test split below are those of the points the depth chapters evaluate on.
MIN_DEPTH, MAX_DEPTH, CROP = params.eval.min_depth, params.eval.max_depth, params.eval.crop
DEPTH_CMAP = plt.get_cmap("Spectral").with_extremes(bad="black")  # no black in it: black = no depth
DEPTH_NORM = LogNorm(vmin=2.0, vmax=100.0)
DEPTH_TICKS = (2, 5, 10, 20, 50, 100)


def manifest(name: str) -> dict | None:
    """What the prepare stage wrote (always ``data/synth/<name>/MANIFEST.json``, also for a real
    dataset), or None where it has not run for the root read here."""
    path = SYNTH_ROOT / name / "MANIFEST.json"
    if not path.is_file():
        return None
    m = json.loads(path.read_text(encoding="utf-8"))
    if m.get("dataset", name) != name:
        raise ValueError(f"{path}: written for dataset {m['dataset']!r}, not {name!r}")
    return m if Path(m.get("root", "")).resolve() == ROOT[name].resolve() else None


def show(fig, label: str) -> None:
    """Save as results/data/figures/<label>.png, show inline, close."""
    save_figure(fig, CHAPTER, label, root=OUT)
    display(fig)
    plt.close(fig)


def image_axis(ax, image, title: str, **kw) -> None:
    ax.imshow(image, interpolation="nearest", **kw)
    ax.set_title(title)
    ax.set_xticks([]), ax.set_yticks([])
    for side in ("left", "bottom"):
        ax.spines[side].set_visible(False)


def no_data(ax, title: str, why: str) -> None:
    ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_title(title)
    ax.set_axis_off()


def masked_depth(depth: np.ndarray) -> np.ma.MaskedArray:
    return np.ma.masked_less_equal(depth, 0)


def size_of(image: np.ndarray) -> str:
    return f"{image.shape[1]}×{image.shape[0]}"


def middle(items):
    return items[len(items) // 2]


# %% [markdown]
# ## Reading every dataset
# Splits and indices first (small), images only where a figure needs them.

# %%
# KITTI raw: the Eigen test split and the Eigen-Zhou training split; one reader per drive.
kitti_test = kitti_raw.read_split(ROOT["kitti"] / "splits" / "eigen" / "test_files.txt", ROOT["kitti"])
kitti_train = kitti_raw.read_split(ROOT["kitti"] / "splits" / "eigen_zhou" / "train_files.txt", ROOT["kitti"])
test_folders = sorted({e.folder for e in kitti_test})
train_folders = sorted({e.folder for e in kitti_train} - set(test_folders))
drives = {f: kitti_raw.KittiRawDrive.from_folder(ROOT["kitti"], f) for f in train_folders + test_folders}
has_gt = {f: synth_gt.has_synth_gt(d.path) for f, d in drives.items()}

# KITTI odometry: every sequence folder; 00-08 train, 09-10 test (as in the thesis).
odo_names = sorted(p.name for p in (ROOT["kitti_odometry"] / "sequences").iterdir() if p.name.isdigit())
odometry = {s: kitti_odometry.KittiOdometrySequence(ROOT["kitti_odometry"], s) for s in odo_names}
odo_frames = {s: len(seq.frame_ids()) for s, seq in odometry.items()}
ODO_TRAIN, ODO_TEST = [f"{i:02d}" for i in range(9)], ["09", "10"]

# Cityscapes: the annotated train and val samples.
city = {split: cityscapes.CityscapesReader(ROOT["cityscapes"], split) for split in ("train", "val")}

# NYU Depth V2: the labeled .mat file's official splits; frames read where needed.
nyu_mat = ROOT["nyu_v2"] / "nyu_depth_v2_labeled.mat"
nyu_train, nyu_test = nyu_v2.read_nyu_splits(ROOT["nyu_v2"] / "splits.mat")

# CIFAR-10 (python version).
cifar_train_x, cifar_train_y = cifar10.read_cifar10(ROOT["cifar10"], train=True)
cifar_test_x, cifar_test_y = cifar10.read_cifar10(ROOT["cifar10"], train=False)
cifar_names = cifar10.read_label_names(ROOT["cifar10"])

# RobotCar: traversals.csv gives each traversal's condition, role and day/night partner.
with open(ROOT["robotcar"] / "traversals.csv", newline="", encoding="utf-8") as f:
    rc_table = list(csv.DictReader(f))
traversals = {r["traversal"]: robotcar.RobotCarTraversal(ROOT["robotcar"] / r["traversal"]) for r in rc_table}
rc_frames = {name: len(t.timestamps()) for name, t in traversals.items()}

# %% [markdown]
# ## `tab:data_summary`
# One row per dataset: what it stands in for and whether it is a synthetic stand-in or the real
# dataset (from the `MANIFEST.json` of its prepare stage; "not prepared" where that stage has not
# run for this root), where it is read from, and its size as the readers see it. A manifest that
# records how long the stage took adds a column with those seconds.

# %%
e0 = kitti_test[0]
rc_first = traversals[rc_table[0]["traversal"]]
nyu_first = nyu_v2.read_nyu_labeled(nyu_mat, [int(nyu_test[0])])
STANDS_IN_FOR = {  # where a manifest gives its own wording, that is shown
    "kitti": "KITTI raw (Eigen test, Eigen–Zhou train)",
    "kitti_odometry": "KITTI odometry (00–08 train, 09–10 test)",
    "cityscapes": "Cityscapes (gtFine train / val)",
    "nyu_v2": "NYU Depth V2 (labeled, official splits)",
    "cifar10": "CIFAR-10 (python version)",
    "robotcar": "Oxford RobotCar (day/night, weather)",
}
n_kitti_frames = sum(len(d.frame_ids()) for d in drives.values())
sizes = {
    "kitti": dict(items=f"{len(drives)} drives, {n_kitti_frames} frames (cam 2)",
                  train=len(kitti_train), test=len(kitti_test),
                  resolution=size_of(drives[e0.folder].image(e0.frame, e0.cam))),
    "kitti_odometry": dict(items=f"{len(odometry)} sequences, {sum(odo_frames.values())} frames",
                           train=sum(odo_frames.get(s, 0) for s in ODO_TRAIN),
                           test=sum(odo_frames.get(s, 0) for s in ODO_TEST),
                           resolution=size_of(odometry[odo_names[0]].image(odometry[odo_names[0]].frame_ids()[0]))),
    "cityscapes": dict(items=f"{len(city['train']) + len(city['val'])} annotated frames",
                       train=len(city["train"]), test=len(city["val"]), resolution=size_of(city["train"].image(0))),
    "nyu_v2": dict(items=f"{nyu_v2.nyu_labeled_count(nyu_mat)} labeled frames", train=len(nyu_train),
                   test=len(nyu_test), resolution=size_of(nyu_first["images"][0])),
    "cifar10": dict(items=f"{len(cifar_names)} classes", train=len(cifar_train_x), test=len(cifar_test_x),
                    resolution=size_of(cifar_train_x[0])),
    "robotcar": dict(items=f"{len(traversals)} traversals ({', '.join(sorted({r['condition'] for r in rc_table}))})",
                     train=sum(rc_frames[r["traversal"]] for r in rc_table if r["role"] == "train"),
                     test=sum(rc_frames[r["traversal"]] for r in rc_table if r["role"] == "test"),
                     resolution=size_of(rc_first.image(rc_first.timestamps()[0]))),
}
manifests = {name: manifest(name) for name in DATASETS}
timed = any(m is not None and "seconds" in m for m in manifests.values())
rows = []
for name, m in manifests.items():
    row = {
        "dataset": name, "stands in for": (m or {}).get("stands_in_for", STANDS_IN_FOR[name]),
        "source": m["source"] if m else "not prepared",
        "root": str(ROOT[name]), "content": sizes[name]["items"],
        "train": sizes[name]["train"], "test / val": sizes[name]["test"],
        "resolution (W×H)": sizes[name]["resolution"],
    }
    if timed:
        row["prepare [s]"] = float(m["seconds"]) if m and "seconds" in m else "not recorded"
    rows.append(row)
summary = pd.DataFrame(rows)
paths = write_table(summary, CHAPTER, "tab:data_summary", root=OUT, float_format="{:.1f}",
                    caption="The datasets as read back through the format readers (train/test: "
                            "KITTI split entries, odometry frames, annotated Cityscapes frames, "
                            "NYU and CIFAR images, RobotCar frames)")
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## LiDAR points of the Eigen test split
# For every test frame: the scan projected into its camera (`KittiRawDrive.lidar_depth`), valid
# where $10^{-3} < d < 80$ m inside the Garg crop (`depthcast.metrics.depth.crop_mask`), as the
# evaluation sees it; on the synthetic drives, each valid point is also looked up in the frame's
# dynamic mask (`synth_gt/dynamic`: pixels of objects that move in this drive). The stage
# `lidar_points` (`depthcast.evaluation.lidar_points`) counted them into
# `results/data/lidar_points.{csv,json}`; the same pass checks how the scan relates to the dense
# depth (last section).

# %%
per_frame = pd.read_csv(Path(results_root) / CHAPTER / "lidar_points.csv", dtype={"dynamic": "Int64"})
lidar_summary = json.loads((Path(results_root) / CHAPTER / "lidar_points.json").read_text())
if len(per_frame) != len(kitti_test) or lidar_summary["protocol"] != {"min_depth": MIN_DEPTH, "max_depth": MAX_DEPTH,
                                                                      "crop": CROP}:
    raise ValueError("results/data/lidar_points.* are not of this test split and protocol: rerun stage lidar_points")
have_dynamic = per_frame["dynamic"].notna().all()
display(Markdown(f"{len(kitti_test)} test frames, {lidar_summary['points']:,} valid LiDAR points "
                 f"({per_frame['points'].min()}–{per_frame['points'].max()} per frame)."))

# %% [markdown]
# ## `fig:data_kitti_sample`
# One Eigen test frame (the one whose share of LiDAR points on moving objects is closest to the
# split's): the stereo pair, the dense depth of the synthetic world (sky, with no depth, black),
# the projected LiDAR scan over the image, the Cityscapes-coloured semantic labels, the instance
# ids (a random colour per object), the dynamic mask, and the improved depth GT
# (`proj_depth/groundtruth`: the dense depth up to 80 m) that the depth evaluation reads.

# %%
if have_dynamic:  # the frame whose dynamic share is closest to the split's (the first of ties)
    frame_share = per_frame["dynamic"].astype(int).to_numpy() / np.maximum(per_frame["points"].to_numpy(), 1)
    split_share = per_frame["dynamic"].astype(int).sum() / max(per_frame["points"].sum(), 1)
    pick = int(np.abs(frame_share - split_share).argmin())
else:
    pick = len(kitti_test) // 2
e = kitti_test[pick]
drive = drives[e.folder]
rgb_l, rgb_r = drive.image(e.frame, 2), drive.image(e.frame, 3)
lidar = drive.lidar_depth(e.frame, 2)
fig, axes = plt.subplots(4, 2, figsize=(10, 7.6), constrained_layout=True)
fig.suptitle(f"KITTI raw {e.folder}, frame {e.frame} (Eigen test)")
image_axis(axes[0, 0], rgb_l, "left colour camera (image_02)")
image_axis(axes[0, 1], rgb_r, "right colour camera (image_03)")
v, u = np.nonzero(lidar)
image_axis(axes[1, 1], np.repeat(rgb_l.mean(axis=2, keepdims=True) * 0.5, 3, axis=2).astype(np.uint8),
           f"LiDAR projected: {len(u)} points ({len(u) / lidar.size:.0%} of pixels)")
axes[1, 1].scatter(u, v, c=lidar[v, u], s=2.5, linewidths=0, cmap=DEPTH_CMAP, norm=DEPTH_NORM, rasterized=True)
axes[1, 1].set(xlim=(-0.5, lidar.shape[1] - 0.5), ylim=(lidar.shape[0] - 0.5, -0.5))
if has_gt[e.folder]:
    dense = synth_gt.read_dense_depth(drive.path, e.frame, 2)
    semantic = synth_gt.read_semantic(drive.path, e.frame)
    instance = synth_gt.read_instance(drive.path, e.frame)
    dynamic = synth_gt.read_dynamic(drive.path, e.frame)
    objects = synth_gt.read_objects(drive.path).get(e.frame, {})
    image_axis(axes[1, 0], masked_depth(dense), f"dense depth (synth_gt), max {dense.max():.0f} m",
                    cmap=DEPTH_CMAP, norm=DEPTH_NORM)
    image_axis(axes[2, 0], cityscapes.train_ids_to_color(semantic), "semantic labels (Cityscapes trainIds)")
    ids = np.unique(instance)
    things = ids[ids >= 1000]  # labelId * 1000 + track; smaller ids are stuff classes
    palette = np.zeros((len(ids), 3), np.uint8) + 40
    palette[np.isin(ids, things)] = np.random.default_rng(0).integers(60, 256, (len(things), 3), dtype=np.uint8)
    image_axis(axes[2, 1], palette[np.searchsorted(ids, instance)], f"instance ids: {len(things)} objects")
    overlay = (rgb_l * 0.45).astype(np.float64)
    overlay[dynamic] = 0.35 * overlay[dynamic] + 0.65 * np.array([255.0, 40.0, 40.0])
    moving = sum(o["moving"] for o in objects.values())
    image_axis(axes[3, 0], overlay.astype(np.uint8),
               f"dynamic mask: {dynamic.mean():.1%} of pixels ({moving} of the drive's {len(objects)} actors move)")
    present = [i for i in range(cityscapes.NUM_TRAIN_CLASSES) if (semantic == i).any()]
    handles = [Patch(color=np.array(cityscapes.TRAIN_LABELS[i].color) / 255, label=cityscapes.TRAIN_CLASS_NAMES[i])
               for i in present]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 8), fontsize=7, frameon=False)
else:
    for ax, title in ((axes[1, 0], "dense depth"), (axes[2, 0], "semantic labels"), (axes[2, 1], "instance ids"),
                      (axes[3, 0], "dynamic mask")):
        no_data(ax, title, "real KITTI: no synthetic ground truth")
if drive.has_depth_gt(e.frame, 2):
    image_axis(axes[3, 1], masked_depth(drive.depth_gt(e.frame, 2)), "improved depth GT (proj_depth)",
               cmap=DEPTH_CMAP, norm=DEPTH_NORM)
else:
    no_data(axes[3, 1], "improved depth GT (proj_depth)", "none for this frame")
cbar = fig.colorbar(plt.cm.ScalarMappable(DEPTH_NORM, DEPTH_CMAP), ax=axes[:, 1], label="depth [m]", shrink=0.5)
cbar.set_ticks(DEPTH_TICKS, labels=[f"{t:g}" for t in DEPTH_TICKS])
cbar.minorticks_off()
show(fig, "fig:data_kitti_sample")

# %% [markdown]
# ## `tab:data_dynamic_share`
# Of the valid LiDAR points of the Eigen test split: the share on moving objects (dynamic) and
# elsewhere (static), and the share in each distance range, beside the shares the thesis reports
# on real KITTI (the static share in chapter 4's text, the ranges in chapter 5's
# tab:distance_filtred caption; `data/reference/`).

# %%
n_points = lidar_summary["points"]
ranges = {"[0, 10) m": "0-10m", "[10, 30) m": "10-30m", "[30, 80] m": "30-80m"}  # printed: lidar_points column
measured = {"split": "synthetic Eigen test" if have_dynamic else "Eigen test", "frames": len(kitti_test),
            "valid points": n_points}
if have_dynamic:
    n_dynamic = int(per_frame["dynamic"].astype(int).sum())
    measured["static %"] = 100 * (n_points - n_dynamic) / n_points
    measured["dynamic %"] = 100 * n_dynamic / n_points
else:
    measured["static %"] = measured["dynamic %"] = "n/a (no dynamic masks)"
for key, column in ranges.items():
    measured[key + " %"] = 100 * float(int(per_frame[column].sum()) / n_points)
range_shares = load_reference("ch5", "tab:distance_filtred").drop_duplicates("range")["range_share_pct"].tolist()
thesis = {"split": "KITTI Eigen test",
          "static %": float(load_reference("ch4", "tab:staticVSdynamic")["static_share_pct"].iloc[0]),
          **{f"{key} %": float(v) for key, v in zip(ranges, range_shares, strict=True)}}
share = pd.DataFrame([{SOURCE: MEASURED, **measured}, {SOURCE: THESIS, **{k: thesis.get(k, "") for k in measured}}],
                     dtype=object)
paths = write_table(share, CHAPTER, "tab:data_dynamic_share", root=OUT, float_format="{:.2f}",
                    caption="Static and dynamic share, and distance ranges, of the valid LiDAR points "
                            f"of the Eigen test split (depth between {MIN_DEPTH:g} and {MAX_DEPTH:g} m, {CROP} crop)")
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## `fig:data_trajectories`
# Top view (x right, z forward, metres) of the camera path of every odometry sequence (`poses/NN.txt`)
# and of every KITTI raw drive of the two splits (from the OXTS packets, `poses_cam()`): the
# streets curve and turn, so the pose networks see rotations, not only forward motion.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
colors = plt.get_cmap("tab20").colors
for k, (s, seq) in enumerate(odometry.items()):
    if not seq.has_poses():
        continue
    xz = seq.poses()[:, [0, 2], 3]
    test = s in ODO_TEST
    axes[0].plot(*xz.T, color=colors[k % 20], ls="--" if test else "-", lw=1.2, label=f"{s}{' (test)' if test else ''}")
    axes[0].plot(*xz[0], "o", color=colors[k % 20], ms=3)
axes[0].set(title="KITTI odometry: camera 0 per sequence", xlabel="x [m]", ylabel="z [m]")
for k, folder in enumerate(train_folders + test_folders):
    xz = drives[folder].poses_cam(2)[:, [0, 2], 3]
    test = folder in test_folders
    label = kitti_raw.parse_drive_folder(folder)[1]
    axes[1].plot(*xz.T, color=colors[k % 20], ls="--" if test else "-", lw=1.2,
                 label=f"drive {label:04d}{' (test)' if test else ''}")
    axes[1].plot(*xz[0], "o", color=colors[k % 20], ms=3)
axes[1].set(title="KITTI raw: camera 2 per drive (from OXTS)", xlabel="x [m]", ylabel="z [m]")
for ax in axes:
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(lw=0.3, color="0.85")
    ax.legend(fontsize=7, ncol=1 + len(ax.lines) // 24, loc="upper left", bbox_to_anchor=(1.01, 1), frameon=False)
show(fig, "fig:data_trajectories")

# %% [markdown]
# ## `fig:data_variants`
# The street under each condition the chapters test: KITTI by day; the RobotCar test drive by day
# and the same drive at night (the paired frame, same timestamp); the overcast, rain, snow and fog
# test traversals; and the Cityscapes stand-in, a second world (other rig, palette and city style)
# for the domain-adaptation chapter, with its labels.

# %%
by_condition = {}
for r in rc_table:
    if r["role"] == "test":
        by_condition.setdefault(r["condition"], r)
day_row = next((r for r in rc_table if r["role"] == "test" and r["condition"] == "day" and r["paired_with"]), None)
panels = [("KITTI raw, day (Eigen test)", rgb_l, {})]
if day_row is not None:
    day, night = traversals[day_row["traversal"]], traversals[day_row["paired_with"]]
    ts_day, ts_night = middle(robotcar.paired_frames(day, night))
    panels += [(f"RobotCar day test ({day.name})", day.image(ts_day), {}),
               (f"RobotCar night test, same timestamp ({night.name})", night.image(ts_night), {})]
for condition in ("overcast", "rain", "snow", "fog"):
    if condition in by_condition:
        t = traversals[by_condition[condition]["traversal"]]
        panels.append((f"RobotCar {condition} test ({t.name})", t.image(middle(t.timestamps())), {}))
i_city = len(city["val"]) // 2
sample = city["val"].samples[i_city]
panels += [(f"Cityscapes stand-in ({sample.city}, val)", city["val"].image(i_city), {}),
           ("its labels (trainIds)", cityscapes.train_ids_to_color(city["val"].train_ids(i_city)), {})]
ncols = 3
nrows = -(-len(panels) // ncols)
fig, axes = plt.subplots(nrows, ncols, figsize=(12, 2.5 * nrows), constrained_layout=True, squeeze=False)
for ax, (title, image, kw) in zip(axes.ravel(), panels):
    image_axis(ax, image, title, **kw)
for ax in axes.ravel()[len(panels):]:
    ax.set_axis_off()
fig.suptitle("Street conditions and the second (domain) world")
show(fig, "fig:data_variants")

# %% [markdown]
# ## `fig:data_indoor_objects`
# NYU Depth V2 stand-in rooms (image, depth in metres, class labels) from the test split, and the
# CIFAR-10 stand-in: the first training crops of each class (32×32), one row per class.

# %%
nyu_pick = np.unique(nyu_test[np.linspace(0, len(nyu_test) - 1, 3).round().astype(int)])
nyu = nyu_v2.read_nyu_labeled(nyu_mat, nyu_pick)
per_class = min(8, int(np.bincount(cifar_train_y, minlength=10).min()))
tile = 32 + 2
montage = np.full((10 * tile, per_class * tile, 3), 255, np.uint8)
for c in range(10):
    for j, idx in enumerate(np.flatnonzero(cifar_train_y == c)[:per_class]):
        montage[c * tile + 1:c * tile + 33, j * tile + 1:j * tile + 33] = cifar_train_x[idx]

fig = plt.figure(figsize=(12, 0.5 + 2.0 * len(nyu_pick)), constrained_layout=True)
left, right = fig.subfigures(1, 2, width_ratios=[3, 1.3])
ax = left.subplots(len(nyu_pick), 3, squeeze=False)
label_cmap = ListedColormap(plt.get_cmap("tab20").colors + plt.get_cmap("tab20b").colors)
nyu_norm = Normalize(0, 10)
for r, idx in enumerate(nyu_pick):
    image_axis(ax[r, 0], nyu["images"][r], f"NYU test frame {idx}: image")
    image_axis(ax[r, 1], nyu["depths"][r], f"depth {nyu['depths'][r].min():.1f}–{nyu['depths'][r].max():.1f} m",
               cmap=DEPTH_CMAP, norm=nyu_norm)
    if "labels" in nyu:
        labels = np.ma.masked_equal(nyu["labels"][r], 0)
        image_axis(ax[r, 2], labels, f"labels ({len(np.unique(nyu['labels'][r][nyu['labels'][r] > 0]))} classes)",
                   cmap=label_cmap, vmin=0, vmax=label_cmap.N - 1)
    else:
        no_data(ax[r, 2], "labels", "none in the file")
left.colorbar(plt.cm.ScalarMappable(nyu_norm, DEPTH_CMAP), ax=ax, label="depth [m]", shrink=0.8)
left.suptitle("NYU Depth V2 stand-in (test split)")
axc = right.subplots()
axc.imshow(montage, interpolation="nearest")
axc.set_yticks(np.arange(10) * tile + tile / 2, cifar_names)
axc.set_xticks([])
axc.tick_params(length=0)
for side in ("left", "bottom"):
    axc.spines[side].set_visible(False)
right.suptitle(f"CIFAR-10 stand-in: first {per_class} training crops per class")
show(fig, "fig:data_indoor_objects")

# %% [markdown]
# ## `fig:data_depth_hist`
# Distribution of the ground-truth depths each benchmark evaluates on (share of points per
# logarithmic bin): the valid LiDAR points of the KITTI Eigen test split (as above), every pixel
# of the NYU test split (in-painted, dense), the valid disparity-derived depths of the Cityscapes
# val split, and the projected LiDAR of the RobotCar day test traversal.

# %%
MAX_FRAMES = 100  # at most this many frames per dataset (evenly spaced), so real data stays quick
nyu_hist_idx = nyu_test[np.unique(np.linspace(0, len(nyu_test) - 1, min(MAX_FRAMES, len(nyu_test))).astype(int))]
city_idx = np.unique(np.linspace(0, len(city["val"]) - 1, min(MAX_FRAMES, len(city["val"]))).astype(int))
depths = {
    "NYU test": nyu_v2.read_nyu_labeled(nyu_mat, nyu_hist_idx)["depths"].ravel(),
    "Cityscapes val": np.concatenate([city["val"].depth(int(i)).ravel() for i in city_idx]),
}
if day_row is not None:
    ts_all = day.timestamps()
    ts_pick = [ts_all[i] for i in np.unique(np.linspace(0, len(ts_all) - 1, min(MAX_FRAMES, len(ts_all))).astype(int))]
    depths["RobotCar day test LiDAR"] = np.concatenate([day.depth(ts).ravel() for ts in ts_pick])
bins = np.array(lidar_summary["histogram"]["bins_m"])  # the KITTI points come counted on these bins
pct = lidar_summary["percentiles_m"]
histograms = {f"KITTI Eigen test LiDAR ({CROP} crop, < {MAX_DEPTH:g} m)":
              (np.array(lidar_summary["histogram"]["counts"]), n_points, pct["1"], pct["99"])}
for name, d in depths.items():
    d = d[d > 0]
    histograms[name] = (np.histogram(d, bins)[0], len(d), np.percentile(d, 1), np.percentile(d, 99))
fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
for name, (counts, n, low, high) in histograms.items():
    ax.stairs(100 * counts / n, bins, lw=1.4, label=f"{name}: {n:,} points, {low:.1f}–{high:.0f} m (1–99 %)")
for x in (10, 30, 80):
    ax.axvline(x, color="0.7", lw=0.8, ls=":", zorder=0)
ax.set(xscale="log", xlabel="ground-truth depth [m]", ylabel="share of points per bin [%]",
       title="Ground-truth depth ranges (dotted: 10, 30, 80 m)")
ticks = (0.5, 1, 2, 5, 10, 20, 50, 100, 200)
ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
ax.minorticks_off()
fig.legend(fontsize=7, loc="outside lower center", ncol=2, frameon=False)
show(fig, "fig:data_depth_hist")

# %% [markdown]
# ## LiDAR and dense depth agree by construction
# The synthetic scan (`depthcast.data.synth.render.lidar_scan`) casts the 64 HDL-64 beams, then
# **snaps every return to the centre of the camera pixel it projects to**, taking the depth the
# camera sees there, and keeps it only if the Velodyne sees that same point. The projected LiDAR
# (`lidar_depth`, rounding to the nearest pixel as monodepth2's `generate_depth_map` does) therefore
# lands on exactly the pixel whose dense depth it came from: in the synthetic data, sparse and
# dense ground truth agree exactly, up to the 1/256 m steps of the depth PNGs. Real KITTI scans are
# not so aligned (rounding, motion during the sweep, occlusion between the two viewpoints), so
# real sparse GT is noisier than this.

# %%
if have_dynamic:
    display(Markdown(
        f"Measured over the {len(kitti_test)} Eigen test frames: the scan's points project at most "
        f"**{lidar_summary['synthetic_alignment']['max_offcentre_px']:.1e} px** from a pixel centre, and the "
        f"projected LiDAR depth differs from the dense depth PNG at its pixel by at most "
        f"**{lidar_summary['synthetic_alignment']['max_depth_difference_m']:.4f} m** "
        f"(half a 1/256 m step is {1 / 512:.4f} m)."))
else:
    display(Markdown("These drives have no synthetic ground truth (real KITTI): nothing to compare."))
