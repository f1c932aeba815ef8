"""The generalisation study's shifted test sets (depthcast.evaluation.generalisation): each sample's
frames, intrinsics and GT are the dataset's, the cost volume is told each set's K, and an oracle
scores zero error on every set."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from depthcast.data.formats import cityscapes
from depthcast.data.formats.robotcar import RobotCarWriter
from depthcast.depthkit.manydepth import multi_frame_predictor
from depthcast.errors import UserError
from depthcast.evaluation.generalisation import CityscapesSet, KittiIntrinsicsSet, RobotCarSet, score_set
from depthcast.metrics.depth import EvalProtocol
from depthcast.models.registry import DepthModel

H, W = 32, 96   # the network input of these tests


def _frame(value: int, size=(24, 40)) -> np.ndarray:
    return np.full((*size, 3), value, np.uint8)


def _robotcar(root: Path, condition: str = "rain", frames: int = 6) -> list[int]:
    stamps = [1_000_000 + f * 62_500 for f in range(frames)]
    name = {"rain": "2014-11-21-16-07-03", "snow": "2015-02-03-08-45-10"}[condition]
    with RobotCarWriter(root, name, condition=condition) as w:
        for f, ts in enumerate(stamps):
            depth = np.zeros((24, 40), np.float32)
            depth[12:, :] = 5.0 + f          # a known depth per frame
            w.add_frame(ts, _frame(20 * (f + 1)), depth=depth)
    return stamps


def _oracle(family: str = "oracle") -> DepthModel:
    """Predicts each sample's GT (and 1 where it has none): zero error by construction."""
    def predict(frames, entries):
        return torch.stack([torch.from_numpy(np.where(s.gt > 0, s.gt, 1.0).astype(np.float32))[None]
                            for s in entries])
    return DepthModel(family=family, predict=predict, input_offsets=(-1, 0))


# ---------------------------------------------------------------------------------------- RobotCar
def test_robotcar_samples_are_the_frames_before_each_scored_one_and_its_gt(tmp_path):
    stamps = _robotcar(tmp_path)
    _robotcar(tmp_path, "snow")
    shifted = RobotCarSet(tmp_path, "rain", [0.768, 1.024, 0.5, 0.5], history=3)
    assert shifted.name == "robotcar_rain" and len(shifted) == len(stamps) - 3
    samples = list(shifted.samples((-3, -2, -1, 0), H, W))
    assert [s.item for s in samples] == [f"robotcar/{shifted.traversal.name}/{ts}" for ts in stamps[3:]]
    for j, s in zip(range(3, len(stamps)), samples):
        # demosaicing a flat grey frame gives it back: frame f has the value 20 (f + 1)
        assert s.frames.shape == (4, 3, H, W)
        np.testing.assert_allclose(s.frames[:, :, 0, 0], np.repeat(20 * np.arange(j - 2, j + 2)[:, None], 3, 1) / 255,
                                   atol=1 / 255)
        assert s.gt.shape == (24, 40) and float(s.gt[-1, 0]) == pytest.approx(5.0 + j, abs=1 / 256)
        assert float(s.gt[0, 0]) == 0.0
    K = samples[0].K
    assert float(K[0, 0]) == pytest.approx(0.768 * W) and float(K[1, 1]) == pytest.approx(1.024 * H)
    assert float(K[0, 2]) == pytest.approx((W - 1) / 2) and float(K[1, 2]) == pytest.approx((H - 1) / 2)


def test_robotcar_condition_must_name_one_traversal(tmp_path):
    _robotcar(tmp_path, "rain")
    with pytest.raises(UserError, match="'fog', found 0"):
        RobotCarSet(tmp_path, "fog", [0.768, 1.024, 0.5, 0.5], history=1)
    with pytest.raises(UserError, match="past frames"):
        list(RobotCarSet(tmp_path, "rain", [0.768, 1.024, 0.5, 0.5], history=1).samples((-3, -2, -1, 0), H, W))


# -------------------------------------------------------------------------------------- Cityscapes
def test_cityscapes_gt_is_the_disparity_depth_and_k_is_scaled_to_the_network(tmp_path):
    camera = cityscapes.make_camera(fx=100.0, fy=101.0, u0=19.5, v0=11.5, baseline=0.2)
    disparity = np.zeros((24, 40), np.float32)
    disparity[12:] = 4.0                           # 0.2 m * 100 px / 4 px = 5 m
    for seq in range(2):
        cityscapes.write_sample(tmp_path, "val", "synthcity", seq, 19, _frame(200), np.zeros((24, 40), np.uint8),
                                disparity=disparity, camera=camera)
        for f in (16, 17, 18):
            cityscapes.write_sequence_frame(tmp_path, "val", "synthcity", seq, f, _frame(10 * f - 150))
    shifted = CityscapesSet(tmp_path, "val", history=3)
    samples = list(shifted.samples((-3, -2, -1, 0), H, W))
    assert [s.item for s in samples] == ["cityscapes/val/synthcity_000000_000019", "cityscapes/val/synthcity_000001_000019"]
    np.testing.assert_allclose(samples[0].frames[:, 0, 0, 0], np.array([10, 20, 30, 200]) / 255, atol=1e-6)
    assert float(samples[0].gt[-1, 0]) == pytest.approx(5.0) and float(samples[0].gt[0, 0]) == 0.0
    K = samples[0].K
    assert float(K[0, 0]) == pytest.approx(100.0 * W / 40) and float(K[1, 1]) == pytest.approx(101.0 * H / 24)
    assert float(K[0, 2]) == pytest.approx((W - 1) / 2) and float(K[1, 2]) == pytest.approx((H - 1) / 2)


# ------------------------------------------------------------------------------------------- KITTI
def test_the_wrong_intrinsics_set_keeps_frames_and_gt_and_tells_f_and_a_centred_point(smoke_root):
    right = list(KittiIntrinsicsSet(smoke_root, "lidar", None, history=1).samples((-1, 0), H, W))
    wrong_set = KittiIntrinsicsSet(smoke_root, "lidar", 1.0, history=1)
    wrong = list(wrong_set.samples((-1, 0), H, W))
    assert wrong_set.name == "kitti_f1" and wrong_set.crop == "garg" and len(wrong) == len(right) > 0
    for a, b in zip(right, wrong):
        assert a.item == b.item
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_array_equal(a.gt, b.gt)
    torch.testing.assert_close(wrong[0].K, torch.tensor([[1.0, 0.0, (W - 1) / 2], [0.0, 1.0, (H - 1) / 2],
                                                         [0.0, 0.0, 1.0]]))
    assert float(right[0].K[0, 0]) == pytest.approx(0.58 * W, rel=0.05)   # the drives' own KITTI-like camera


class _FocalAsDepth(nn.Module):
    """Stands in for the cost-volume network: its multi-frame "depth" is the focal length it is told."""

    def __init__(self):
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(1))

    def forward(self, target, sources, K, use_sources):
        return SimpleNamespace(multi_disps=[K[:, 0, 0].view(-1, 1, 1, 1).expand(-1, 1, *target.shape[-2:])])

    def to_depth(self, sigma):
        return sigma


def test_the_cost_volume_is_told_each_sets_intrinsics(smoke_root):
    predict, offsets = multi_frame_predictor(_FocalAsDepth(), lambda samples: torch.stack([s.K for s in samples]))
    told = {}
    for focal in (None, 1.0):
        samples = list(KittiIntrinsicsSet(smoke_root, "lidar", focal, history=1).samples(offsets, H, W))[:3]
        frames = torch.from_numpy(np.stack([s.frames for s in samples]))
        told[focal] = predict(frames, samples)[:, 0, 0, 0]
    torch.testing.assert_close(told[1.0], torch.ones(3))
    assert float(told[None].min()) == pytest.approx(0.58 * W, rel=0.05)   # the drives' own camera at W


def test_an_oracle_scores_zero_on_every_set_and_median_scaling_undoes_a_scale(smoke_root, tmp_path):
    _robotcar(tmp_path / "robotcar")
    camera = cityscapes.make_camera(fx=100.0, fy=101.0, u0=19.5, v0=11.5, baseline=0.2)
    disparity = np.full((24, 40), 2.0, np.float32)
    cityscapes.write_sample(tmp_path / "cs", "val", "synthcity", 0, 19, _frame(200), np.zeros((24, 40), np.uint8),
                            disparity=disparity, camera=camera)
    cityscapes.write_sequence_frame(tmp_path / "cs", "val", "synthcity", 0, 18, _frame(100))
    sets = [KittiIntrinsicsSet(smoke_root, "lidar", 1.0, history=1), CityscapesSet(tmp_path / "cs", "val", history=1),
            RobotCarSet(tmp_path / "robotcar", "rain", [0.768, 1.024, 0.5, 0.5], history=1)]
    protocol = EvalProtocol()
    oracle = _oracle()
    doubled = DepthModel(family="doubled", predict=lambda f, entries: 2 * oracle.predict(f, entries), input_offsets=(-1, 0))
    for shifted in sets:
        for model in (oracle, doubled):
            scores = score_set(model, shifted, protocol, H, W, "cpu", batch_size=3)
            assert len(scores) == len(shifted) and {s.item for s in scores} == {s.item for s in shifted.samples(
                (-1, 0), H, W)}
            assert max(s.metrics["all"]["abs_rel"] for s in scores) < 1e-6, (shifted.name, model.family)
        assert scores[0].scale == pytest.approx(0.5)
