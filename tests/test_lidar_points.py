"""The lidar_points stage (``depthcast.evaluation.lidar_points``) against a direct count on a rendered drive."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from depthcast.config import preset
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.evaluation import lidar_points
from depthcast.metrics.depth import crop_mask


def test_the_counts_are_those_of_the_evaluated_points(smoke_root, tmp_path):
    smoke = preset("smoke")
    params = smoke.model_copy(update={"data": smoke.data.model_copy(update={"kitti_root": str(smoke_root)})})
    csv_path, json_path = lidar_points.write(params, tmp_path)
    table, summary = pd.read_csv(csv_path), json.loads(json_path.read_text())
    entries = kitti_raw.read_split(smoke_root / "splits/eigen/test_files.txt", smoke_root)
    assert len(table) == summary["frames"] == len(entries)

    e = entries[0]  # one frame counted by hand: the evaluation's validity rule, the dynamic mask
    drive = kitti_raw.KittiRawDrive.from_folder(smoke_root, e.folder)
    lidar = drive.lidar_depth(e.frame, e.cam)
    cfg = params.eval
    valid = (lidar > cfg.min_depth) & (lidar < cfg.max_depth) & crop_mask(*lidar.shape, cfg.crop).numpy()
    row = table.iloc[0]
    assert (row["folder"], row["frame"], row["points"]) == (e.folder, e.frame, int(valid.sum())) and row["points"] > 0
    assert row["dynamic"] == int(synth_gt.read_dynamic(drive.path, e.frame)[valid].sum())
    assert row["0-10m"] == int(((lidar[valid] >= 0) & (lidar[valid] < 10)).sum())

    ranges = table[list(lidar_points.RANGES_M)].to_numpy()
    assert (ranges.sum(axis=1) == table["points"]).all()          # the ranges cover every valid point once
    assert sum(summary["histogram"]["counts"]) == summary["points"] == table["points"].sum()
    assert np.allclose(summary["histogram"]["bins_m"], lidar_points.HIST_BINS_M)
    low, high = summary["percentiles_m"]["1"], summary["percentiles_m"]["99"]
    assert 0 < low < high < cfg.max_depth
    # the renderer snaps each return to a pixel centre and takes the dense depth there
    alignment = summary["synthetic_alignment"]
    assert alignment["max_offcentre_px"] < 1e-3 and alignment["max_depth_difference_m"] <= 1 / 256
