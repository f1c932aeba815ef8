"""Stage ``lidar_points``: the LiDAR points of the Eigen test split, as the depth evaluation sees them.

For every test frame the scan is projected into its camera (``KittiRawDrive.lidar_depth``) and
kept where ``eval.min_depth < d < eval.max_depth`` inside the ``eval.crop`` (the depth chapters'
valid points). Written for the data notebook, which only renders them:

- ``results/data/lidar_points.csv``, one row per test frame: its valid points, how many lie on
  moving objects (the synthetic drives' dynamic mask; empty on real KITTI), and how many in each
  distance range of ``RANGES_M`` (thesis ch5, tab:distance_filtred);
- ``results/data/lidar_points.json``: the histogram of all valid depths on ``HIST_BINS_M`` (the
  data notebook's fig:data_depth_hist), their 1st and 99th percentiles, and, on the synthetic
  drives, how far the scan's points project from a pixel centre and how much the projected depth
  differs from the dense depth PNG there (both ~0 by construction of the renderer's scan).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from depthcast.config import Params
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.io import atomic_write_json, write_csv
from depthcast.layout import result_dir
from depthcast.metrics.depth import crop_mask

OUT = result_dir("data")
RANGES_M = {"0-10m": (0.0, 10.0), "10-30m": (10.0, 30.0), "30-80m": (30.0, np.inf)}  # [lo, hi) m
HIST_BINS_M = np.geomspace(0.1, 300, 71)  # logarithmic: ranges from NYU's metres to KITTI's 80 m


def _frame_points(drive: kitti_raw.KittiRawDrive, frame: int, cam: int, params: Params,
                  with_gt: bool) -> tuple[dict, np.ndarray, float, float]:
    """(row, valid depths, max off-centre px, max |LiDAR - dense| m) of one test frame."""
    cfg = params.eval
    lidar = drive.lidar_depth(frame, cam)
    height, width = lidar.shape
    valid = (lidar > cfg.min_depth) & (lidar < cfg.max_depth) & crop_mask(height, width, cfg.crop).numpy()
    depths = lidar[valid]
    row = {"folder": drive.folder, "frame": frame, "cam": cam, "points": int(valid.sum()), "dynamic": None,
           **{name: int(((depths >= lo) & (depths < hi)).sum()) for name, (lo, hi) in RANGES_M.items()}}
    offcentre = depth_diff = 0.0
    if with_gt and cam == 2:  # the renderer's masks and dense depth exist for the left camera
        row["dynamic"] = int(synth_gt.read_dynamic(drive.path, frame)[valid].sum())
        xyz = drive.velodyne(frame)[:, :3].astype(np.float64)
        uvz = np.c_[xyz, np.ones(len(xyz))] @ drive.calib.P_velo_to_image(cam).T
        uv = uvz[uvz[:, 2] > 0, :2] / uvz[uvz[:, 2] > 0, 2:]
        offcentre = float(np.abs(uv - np.round(uv)).max(initial=0.0))
        dense = synth_gt.read_dense_depth(drive.path, frame, cam)
        hit = lidar > 0
        depth_diff = float(np.abs(lidar[hit] - dense[hit]).max(initial=0.0))
    return row, depths, offcentre, depth_diff


def write(params: Params, out: Path = OUT) -> tuple[Path, Path]:
    """Scan every test frame of ``data.kitti_root``; write the CSV and the JSON (module doc)."""
    root = params.data.root("kitti")
    entries = kitti_raw.read_split(root / "splits" / "eigen" / "test_files.txt", root)
    drives: dict[str, kitti_raw.KittiRawDrive] = {}
    rows, depths = [], []
    offcentre = depth_diff = 0.0
    for e in tqdm(entries, desc="LiDAR points of the test split", unit="frame"):
        if e.folder not in drives:
            drives[e.folder] = kitti_raw.KittiRawDrive.from_folder(root, e.folder)
        drive = drives[e.folder]
        row, d, off, diff = _frame_points(drive, e.frame, e.cam, params, synth_gt.has_synth_gt(drive.path))
        rows.append(row)
        depths.append(d)
        offcentre, depth_diff = max(offcentre, off), max(depth_diff, diff)
    points = np.concatenate(depths) if depths else np.zeros(0, np.float32)
    has_dynamic = all(r["dynamic"] is not None for r in rows)
    csv_path = write_csv(out / "lidar_points.csv", pd.DataFrame(rows))
    counts, _ = np.histogram(points, HIST_BINS_M)
    summary = {
        "frames": len(rows), "points": int(len(points)),
        "protocol": {"min_depth": params.eval.min_depth, "max_depth": params.eval.max_depth,
                     "crop": params.eval.crop},
        "histogram": {"bins_m": HIST_BINS_M.tolist(), "counts": counts.tolist()},
        "percentiles_m": {"1": float(np.percentile(points, 1)), "99": float(np.percentile(points, 99))}
        if len(points) else None,
        "synthetic_alignment": {"max_offcentre_px": offcentre, "max_depth_difference_m": depth_diff}
        if has_dynamic else None,
    }
    json_path = atomic_write_json(out / "lidar_points.json", summary)
    print(f"{len(rows)} test frames, {len(points):,} valid LiDAR points: wrote {csv_path} and {json_path}")
    return csv_path, json_path
