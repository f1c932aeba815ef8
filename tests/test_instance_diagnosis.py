"""Chapter 4's diagnosis probes (evaluation/instance_diagnosis.py) on cases with known answers."""

import math

import numpy as np
import pandas as pd
import torch

from depthcast.evaluation.instance_diagnosis import centroid_errors, mask_flow_epe, scale_translation, summarise

H, W = 12, 16
K = torch.tensor([[10.0, 0, 7.5], [0, 10.0, 5.5], [0, 0, 1]], dtype=torch.float64)


def _translation(x=0.0, y=0.0, z=0.0):
    T = torch.eye(4, dtype=torch.float64)
    T[:3, 3] = torch.tensor([x, y, z], dtype=torch.float64)
    return T


def _plane(z):
    return torch.full((1, 1, H, W), float(z), dtype=torch.float64)


def _mask():
    m = torch.zeros(H, W, dtype=torch.bool)
    m[3:8, 4:10] = True
    return m


def test_right_depth_and_motion_give_no_flow_error():
    ego, obj = _translation(z=-1.0), _translation(x=0.5)
    assert mask_flow_epe(_plane(10), K, ego, _mask(), obj, _plane(10), ego, obj) == (0.0, 0.0)


def test_the_scale_ambiguity_warps_the_object_exactly_with_the_wrong_depth():
    """Depth x lambda about the camera with translations x lambda induces the same flow: no flow
    error, lambda = 2 (what the probe separates)."""
    lam, ego_gt, obj_gt = 2.0, _translation(x=0.3, z=-1.0), _translation(x=0.4, z=0.2)
    epe, behind = mask_flow_epe(_plane(10 * lam), K, scale_translation(ego_gt, lam), _mask(),
                                scale_translation(obj_gt, lam), _plane(10), ego_gt, obj_gt)
    assert epe < 1e-9 and behind == 0.0


def test_a_missing_object_motion_costs_the_flow_of_that_motion():
    """A fronto-parallel plane at 10 m moving 1 m sideways: fx * 1 / 10 = 1 pixel of flow everywhere."""
    ego, obj = torch.eye(4, dtype=torch.float64), _translation(x=1.0)
    rigid, _ = mask_flow_epe(_plane(10), K, ego, _mask(), None, _plane(10), ego, obj)
    assert math.isclose(rigid, 1.0, rel_tol=1e-9)


def test_points_moved_behind_the_source_camera_are_counted_not_scored():
    """An object 'translated' 20 m towards a camera 10 m away lands behind it: all of the mask."""
    ego = torch.eye(4, dtype=torch.float64)
    epe, behind = mask_flow_epe(_plane(10), K, ego, _mask(), _translation(z=-20.0), _plane(10), ego, ego)
    assert math.isnan(epe) and behind == 1.0


def test_centroid_errors_include_rotation():
    """The object turns 90 degrees about the camera's y axis: its centroid (10 m ahead, moved 1 m
    back by the ego) goes from (0, 0, 9) to (9, 0, 0); predicting no motion misses by 9 * sqrt(2)."""
    mask = torch.zeros(H, W, dtype=torch.bool)
    mask[5:7, 7:9] = True   # symmetric about the principal point (7.5, 5.5): centroid on the axis
    turn = torch.tensor([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], dtype=torch.float64)
    ego = _translation(z=-1.0)
    err, zero = centroid_errors(_plane(10), K, mask, ego, turn, turn)
    assert err < 1e-9
    assert math.isclose(zero, 9 * math.sqrt(2), rel_tol=1e-9)
    err, _ = centroid_errors(_plane(10), K, mask, ego, torch.eye(4, dtype=torch.float64), turn)
    assert math.isclose(err, 9 * math.sqrt(2), rel_tol=1e-9)


def test_summary_splits_moving_and_parked():
    table = pd.DataFrame({"moving": [True, True, False], "lambda": [2.0, 0.5, 1.0], "abs_rel": [1.0, 0.5, 0.0],
                          **{c: [1.0, 3.0, 5.0] for c in ("epe_px", "behind_share", "epe_rigid_px", "centroid_error_m",
                                                           "centroid_zero_error_m", "translation_m",
                                                           "still_translation_m", "true_translation_m")}})
    s = summarise(table)
    assert s["moving"]["n"] == 2 and s["parked"]["n"] == 1
    assert math.isclose(s["moving"]["lambda_mean_abs_log"], np.log(2))
    assert math.isclose(s["moving"]["epe_px"], 2.0) and s["parked"]["epe_px"] == 5.0
    assert s["moving"]["lambda_median"] == 1.25
