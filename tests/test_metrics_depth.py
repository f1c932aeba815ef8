"""Depth metrics against values computed by hand, and the KITTI protocol on constructed cases."""

import math

import numpy as np
import pytest
import torch

from depthcast.metrics.depth import (
    METRICS,
    EvalProtocol,
    EvaluationError,
    compute_depth_errors,
    crop_mask,
    docstring_field,
    evaluate_image,
    evaluate_images,
)

GT = torch.tensor([2.0, 4.0, 8.0, 10.0])
PRED = torch.tensor([1.0, 4.0, 10.0, 5.0])
# By hand: errors -1, 0, 2, -5; ratios max(d/p, p/d) = 2, 1, 1.25, 2.
HAND = {
    "abs_rel": (0.5 + 0 + 0.25 + 0.5) / 4,
    "sq_rel": (1 / 2 + 0 + 4 / 8 + 25 / 10) / 4,
    "rmse": math.sqrt((1 + 0 + 4 + 25) / 4),
    "rmse_log": math.sqrt((math.log(2) ** 2 + 0 + math.log(0.8) ** 2 + math.log(2) ** 2) / 4),
    "a1": 0.25,  # 1.25 itself is not < 1.25
    "a2": 0.5,
    "a3": 0.5,  # 2 > 1.25**3 = 1.953125
}
NO_CROP = EvalProtocol(crop="none", median_scaling=False)


def test_metrics_match_hand_computed_values():
    got = compute_depth_errors(GT, PRED)
    assert got.keys() == HAND.keys()
    for k, v in HAND.items():
        assert got[k] == pytest.approx(v, rel=1e-12), k


def test_perfect_prediction_scores_zero_error_and_full_accuracy():
    got = compute_depth_errors(GT, GT.clone())
    assert got["abs_rel"] == got["sq_rel"] == got["rmse"] == got["rmse_log"] == 0.0
    assert got["a1"] == got["a2"] == got["a3"] == 1.0


def test_every_metric_docstring_has_formula_and_range():
    for m in METRICS:
        assert docstring_field(m.doc_source, "Formula").startswith("$")
        assert docstring_field(m.doc_source, "Range").startswith("$[")


def test_invalid_points_are_ignored():
    gt = torch.zeros(2, 3)
    gt[0, :] = torch.tensor([2.0, 4.0, 8.0])
    gt[1, 0] = 10.0
    gt[1, 1] = 85.0  # beyond max_depth: not a valid measurement
    pred = torch.full((2, 3), 123.0)
    pred[0, :] = torch.tensor([1.0, 4.0, 10.0])
    pred[1, 0] = 5.0
    got = evaluate_image(gt, pred, NO_CROP)
    assert got["_info"]["n_valid"] == 4
    assert got["all"]["abs_rel"] == pytest.approx(HAND["abs_rel"])


def test_median_scaling_removes_a_global_scale():
    rng = np.random.default_rng(0)
    gt = torch.from_numpy(rng.uniform(1, 70, size=(20, 30)))
    got = evaluate_image(gt, gt / 7.5, EvalProtocol(crop="none", median_scaling=True))
    assert got["_info"]["scale"] == pytest.approx(7.5)
    assert got["all"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    unscaled = evaluate_image(gt, gt / 7.5, NO_CROP)
    assert unscaled["all"]["abs_rel"] == pytest.approx(1 - 1 / 7.5)


def test_median_scale_is_taken_over_all_points_not_per_subset():
    gt = torch.tensor([[10.0, 10.0, 10.0, 20.0]])
    pred = torch.tensor([[5.0, 5.0, 5.0, 5.0]])  # median ratio 2 -> scaled [10, 10, 10, 10]
    dyn = torch.tensor([[False, False, False, True]])
    got = evaluate_image(gt, pred, EvalProtocol(crop="none"), subsets={"dynamic": dyn, "static": ~dyn})
    assert got["static"]["abs_rel"] == pytest.approx(0.0)
    assert got["dynamic"]["abs_rel"] == pytest.approx(0.5)
    assert got["all"]["abs_rel"] == pytest.approx(0.5 / 4)


def test_prediction_is_clamped_to_the_valid_range():
    gt = torch.tensor([[40.0]])
    pred = torch.tensor([[1000.0]])
    got = evaluate_image(gt, pred, NO_CROP)
    assert got["all"]["abs_rel"] == pytest.approx((80 - 40) / 40)
    got = evaluate_image(gt, torch.tensor([[0.0]]), NO_CROP)
    assert got["all"]["abs_rel"] == pytest.approx((40 - 1e-3) / 40)


def _extent(mask):
    """(first row, end row, first col, end col) of a rectangular mask."""
    rows = mask.any(dim=1).nonzero().squeeze(1)
    cols = mask.any(dim=0).nonzero().squeeze(1)
    return rows.min().item(), rows.max().item() + 1, cols.min().item(), cols.max().item() + 1


def test_garg_crop_on_kitti_resolution():
    # int(0.40810811*375)=153, int(0.99189189*375)=371, int(0.03594771*1242)=44, int(0.96405229*1242)=1197
    assert _extent(crop_mask(375, 1242, "garg")) == (153, 371, 44, 1197)
    gt = torch.full((375, 1242), 10.0)
    pred = torch.full((375, 1242), 10.0)
    pred[:153] = 1.0  # wrong only above the crop: must not count
    assert evaluate_image(gt, pred, EvalProtocol(median_scaling=False))["all"]["abs_rel"] == 0.0


def test_metrics_are_averaged_per_image_not_per_point():
    gt_a = torch.tensor([[2.0, 4.0, 8.0, 10.0]])
    pred_a = torch.tensor([[1.0, 4.0, 10.0, 5.0]])
    gt_b = torch.full((1, 4), 5.0)
    gt_b[0, 0] = 0.0  # one invalid point; the image still counts once
    per_image, mean = evaluate_images([gt_a, gt_b], [pred_a, gt_b.clone()], NO_CROP)
    assert per_image[1]["abs_rel"] == 0.0
    assert mean["abs_rel"] == pytest.approx(HAND["abs_rel"] / 2)


def test_median_of_an_even_count_is_the_mean_of_the_middle_values():
    # medians: GT (4+8)/2 = 6, pred (2+3)/2 = 2.5 -> s = 2.4 (np.median's convention, as KITTI's code)
    gt = torch.tensor([[2.0, 4.0, 8.0, 10.0]])
    pred = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    got = evaluate_image(gt, pred, EvalProtocol(crop="none"))
    assert got["_info"]["scale"] == pytest.approx(2.4)
    scaled = np.array([2.4, 4.8, 7.2, 9.6])
    assert got["all"]["abs_rel"] == pytest.approx(np.mean(np.abs(np.array([2, 4, 8, 10]) - scaled) / [2, 4, 8, 10]))


def test_eigen_crop_on_kitti_resolution():
    # int(0.3324324*375)=124, int(0.91351351*375)=342, int(0.0359477*1242)=44, int(0.96405229*1242)=1197
    assert _extent(crop_mask(375, 1242, "eigen")) == (124, 342, 44, 1197)


def test_no_valid_point_is_a_clear_error():
    with pytest.raises(EvaluationError, match="no valid"):
        evaluate_image(torch.zeros(4, 4), torch.ones(4, 4), NO_CROP)


def test_bad_predictions_are_rejected():
    gt = torch.full((2, 2), 10.0)
    with pytest.raises(EvaluationError, match="NaN or infinite"):
        evaluate_image(gt, torch.tensor([[1.0, float("nan")], [1.0, 1.0]]), NO_CROP)
    with pytest.raises(EvaluationError, match="cannot median-scale"):
        evaluate_image(gt, torch.zeros(2, 2), EvalProtocol(crop="none"))
