"""Chapter 4's instance-aware study wiring: instances from the renderer's ids, the piece-wise rigid
objective, ManyDepth's excluded pixels, the true object motion, and every model's loss.

Known answers: a source built by warping with a known object motion is reconstructed exactly by
the instance warp with that motion (and not by the rigid one); excluded pixels contribute
nothing; a parked object's true motion is the identity and a moving one's maps its points.
"""

import numpy as np
import pytest
import torch

from depthcast.config import preset, validate
from depthcast.evaluation.instance_snippets import true_object_motion
from depthcast.experiments import ch4_instance as ci
from depthcast.geometry import instance_warp
from depthcast.losses.reprojection import ObjectiveOptions, reprojection_term, self_supervised_loss
from depthcast.models.depth_decoder import sigmoid_to_depth

torch.set_num_threads(1)
H, W = 32, 96
K = torch.tensor([[50.0, 0.0, (W - 1) / 2], [0.0, 50.0, (H - 1) / 2], [0.0, 0.0, 1.0]])


def translation(x=0.0, y=0.0, z=0.0) -> torch.Tensor:
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([x, y, z])
    return T


# ------------------------------------------------------------------------------ instances
def test_instances_from_ids_picks_the_large_instances_and_matches_them_by_id():
    target = torch.zeros(1, H, W, dtype=torch.long)
    target[0, 2:12, 10:30] = 26_001         # car, track 1: 200 px
    target[0, 20:24, 50:60] = 24_002        # person, track 2: 40 px
    target[0, 0:2, 0:2] = 26_003            # 4 px: below min_pixels
    target[0, 25:30, 80:90] = 21            # vegetation: a labelId, no instance
    sources = torch.zeros(1, 2, H, W, dtype=torch.long)
    sources[0, 0, 3:13, 12:32] = 26_001     # the car moved; the person is out of view in t-1
    sources[0, 1, 20:24, 52:62] = 24_002
    sources[0, 1, 2:12, 10:30] = 26_001
    inst = ci.instances_from_ids(target, sources, n_max=4, min_pixels=16)
    assert inst.ids.tolist() == [[26_001, 24_002]]                     # largest first
    assert inst.valid.tolist() == [[True, True]]
    assert inst.masks[0, 0].sum() == 200 and inst.masks[0, 1].sum() == 40
    assert inst.boxes[0, 0].tolist() == [10.0, 2.0, 30.0, 12.0]
    assert inst.source_valid.tolist() == [[[True, False], [True, True]]]
    assert inst.source_masks[0, 0, 0].sum() == 200 and bool(inst.source_masks[0, 0, 0, 3, 12])
    capped = ci.instances_from_ids(target, sources, n_max=1, min_pixels=16)
    assert capped.ids.tolist() == [[26_001]]


def test_instances_from_ids_pads_images_with_fewer_instances():
    target = torch.zeros(2, H, W, dtype=torch.long)
    target[0, 0:8, 0:8] = 26_001
    target[0, 10:18, 10:18] = 26_002
    target[1, 0:8, 0:8] = 26_007
    inst = ci.instances_from_ids(target, target[:, None].repeat(1, 2, 1, 1), n_max=8, min_pixels=16)
    assert inst.valid.tolist() == [[True, True], [True, False]]
    assert inst.ids[1, 1] == -1 and not inst.masks[1, 1].any() and inst.boxes[1, 1].abs().sum() == 0
    none = ci.instances_from_ids(torch.zeros(1, H, W, dtype=torch.long), torch.zeros(1, 2, H, W, dtype=torch.long),
                                 n_max=8, min_pixels=16)
    assert none.masks.shape == (1, 0, H, W) and none.boxes.shape == (1, 0, 4)


# ------------------------------------------------------------------------------ objective
def _scene(seed=0):
    """A textured source, a plane at 10 m, one moving block: the target is the source warped with
    the ego motion and, inside the block, the block's own motion."""
    g = torch.Generator().manual_seed(seed)
    source = torch.nn.functional.interpolate(torch.rand(1, 3, H // 4, W // 4, generator=g), size=(H, W),
                                             mode="bilinear", align_corners=False)
    depth = torch.full((1, 1, H, W), 10.0)
    mask = torch.zeros(1, 1, H, W)
    mask[..., 8:24, 30:60] = 1.0
    ego, obj = translation(z=0.3)[None], translation(x=0.8)[None, None]
    target, _ = instance_warp(source, depth, ego, K[None], mask, obj, padding="border")
    return target, source, depth, mask, ego, obj


def _disps_for(depth: torch.Tensor, lo=0.1, hi=100.0):
    """The sigmoid output that sigmoid_to_depth maps to ``depth`` (its inverse)."""
    sigma = (1 / depth - 1 / hi) / (1 / lo - 1 / hi)
    return [sigma]


def test_piecewise_rigid_objective_reconstructs_a_moving_object_the_rigid_one_does_not():
    target, source, depth, mask, ego, obj = _scene()
    opts = ObjectiveOptions(scales=1, automask=False, smoothness=0.0)
    to_depth = lambda s: sigmoid_to_depth(s, 0.1, 100.0)  # noqa: E731
    args = (target, source[:, None], _disps_for(depth), ego[:, None], K[None], to_depth, opts)
    rigid, _ = self_supervised_loss(*args)
    piecewise, _ = self_supervised_loss(*args, instance_masks=mask[:, 0:1], instance_poses=obj[:, None])
    identity, _ = self_supervised_loss(*args, instance_masks=mask[:, 0:1],
                                       instance_poses=torch.eye(4).expand(1, 1, 1, 4, 4))
    assert piecewise < 1e-4 < rigid
    assert torch.allclose(identity, rigid)          # identity instance poses = the rigid warp


def test_self_supervised_loss_refuses_masks_without_poses():
    target, source, depth, mask, ego, obj = _scene()
    with pytest.raises(ValueError, match="go together"):
        self_supervised_loss(target, source[:, None], _disps_for(depth), ego[:, None], K[None], lambda s: s,
                             ObjectiveOptions(scales=1), instance_masks=mask)


def test_excluded_pixels_do_not_count():
    g = torch.Generator().manual_seed(1)
    reprojection, identity = torch.rand(2, 2, 4, 5, generator=g), torch.rand(2, 2, 4, 5, generator=g)
    keep = torch.zeros(2, 1, 4, 5)
    keep[..., :2] = 1.0
    for min_over in (True, False):
        full, mu = reprojection_term(reprojection, identity, min_over)
        kept, mu_kept = reprojection_term(reprojection, identity, min_over, keep)
        none, _ = reprojection_term(reprojection, identity, min_over, torch.zeros_like(keep))
        assert none == 0 and torch.equal(mu_kept, mu * keep)
        # by hand: the same per-pixel terms, the dropped columns zeroed, the mean over all pixels
        if min_over:
            by_hand = (mu * reprojection.min(1, keepdim=True).values * keep).mean()
        else:
            by_hand = ((reprojection < identity).float() * reprojection * keep).mean()
        assert torch.allclose(kept, by_hand) and kept < full


# ------------------------------------------------------------------------------ true object motion
def _pose(yaw: float, t) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = t
    return T


def test_true_object_motion_is_the_identity_for_a_parked_object():
    T_wo = _pose(0.3, [5.0, 0.0, 20.0])
    assert np.allclose(true_object_motion(_pose(0.1, [0, 0, 1.0]), T_wo, T_wo), np.eye(4))


def test_true_object_motion_maps_the_ego_moved_point_onto_where_the_object_is():
    T_wc_t, T_wc_s = _pose(0.05, [0.0, 0.0, 0.0]), _pose(-0.02, [0.1, 0.0, -0.9])
    T_wo_t, T_wo_s = _pose(0.4, [3.0, 0.0, 15.0]), _pose(0.45, [3.5, 0.0, 16.2])
    X_obj = np.array([0.7, -0.4, 1.1, 1.0])                       # a point on the object
    X_t = np.linalg.inv(T_wc_t) @ T_wo_t @ X_obj                   # seen from the target camera
    X_s = np.linalg.inv(T_wc_s) @ T_wo_s @ X_obj                   # and from the source camera
    T_s_t = np.linalg.inv(T_wc_s) @ T_wc_t
    assert np.allclose(true_object_motion(T_wc_s, T_wo_t, T_wo_s) @ T_s_t @ X_t, X_s)
    # a pure world translation d of the object is R_wc_s^T d in the source camera frame
    T_o = true_object_motion(T_wc_s, _pose(0.0, [0, 0, 10.0]), _pose(0.0, [1.0, 0, 10.0]))
    assert np.allclose(T_o[:3, :3], np.eye(3)) and np.allclose(T_o[:3, 3], T_wc_s[:3, :3].T @ [1.0, 0, 0])


# ------------------------------------------------------------------------------ every model's loss
@pytest.fixture(scope="module")
def tiny_cfg():
    raw = preset("smoke").model_dump()
    inst = raw["ch4"]["instance"]
    inst["ours"] = dict(fpn=dict(backbone="resnet18", weights=None, channels=16), ego_width=16,
                        decoder_channels=[8, 8, 16, 16, 32],
                        instance=dict(d_model=32, heads=4, encoder_layers=1, decoder_layers=1, ffn=64))
    inst["larger_fpn"] = dict(channels=24)
    nets = dict(encoder="resnet18", encoder_weights=None, pose_encoder="resnet18", pose_weights=None)
    inst["insta_dm"] = dict(nets, object_encoder="resnet18", object_weights=None)
    inst["manydepth"] = dict(nets, num_bins=8)
    return validate(raw).ch4


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    image = torch.rand(1, 3, 3, 64, 96, generator=g)
    ids = torch.zeros(1, 3, 1, 64, 96, dtype=torch.long)
    for k, dx in enumerate((0, 2, 4)):
        ids[0, k, 0, 20:40, 30 + dx:60 + dx] = 26_001
    Kb = torch.tensor([[[60.0, 0, 47.5], [0, 60.0, 31.5], [0, 0, 1]]])
    return {"image": image, "image_aug": image, "K": Kb, "instance": ids}


@pytest.mark.parametrize("name", ["ours", "A1", "A5", "insta_dm", "manydepth"])
def test_every_study_model_trains_on_a_batch(tiny_cfg, name):
    torch.manual_seed(0)
    model = ci.build_model(tiny_cfg, name)
    loss_fn = ci.make_loss(model, tiny_cfg)
    loss_fn.at_step(10)                   # past the smoke preset's warm-ups
    loss, logs = loss_fn(model, _batch())
    assert torch.isfinite(loss) and loss > 0
    loss.backward()
    if name == "ours":        # the piece-wise rigid poses are trained by the photometric loss
        grads = [p.grad for p in model.instance_head.parameters() if p.grad is not None]
        assert grads and any(g.abs().sum() > 0 for g in grads)
        assert logs["instances"] == 1
    if name == "A5":
        assert model.instance_head is None
    if name == "manydepth":
        assert 0 <= logs["inconsistent"] <= 1


def test_ours_is_ablation_a7_and_a1_uses_the_resnet_pyramid(tiny_cfg):
    ours, a7, a6 = (ci.ours_options(tiny_cfg, n) for n in ("ours", "A7", "A6"))
    assert ours == a7 and ours.fpn.channels == 24 and a6.fpn.channels == 16
    assert ours.piecewise and ours.shared_backbone
    a1 = ci.ours_options(tiny_cfg, "A1")
    assert a1.ego_level == 32 and not a1.shared_backbone and not a1.piecewise
    with pytest.raises(ci.ConfigurationError, match="unknown"):
        ci.build_model(tiny_cfg, "A9")


def test_the_warmup_trains_the_first_steps_without_the_automask(tiny_cfg):
    torch.manual_seed(0)
    model = ci.build_model(tiny_cfg, "A5")
    loss_fn = ci.make_loss(model, tiny_cfg)
    assert tiny_cfg.instance.automask_warmup == 1
    loss_fn.at_step(0)
    _, warm = loss_fn(model, _batch())
    loss_fn.at_step(1)
    _, masked = loss_fn(model, _batch())
    assert warm["automask_kept"] == 1.0 and masked["automask_kept"] < 1.0


def test_instance_poses_enter_after_their_warmup(tiny_cfg):
    torch.manual_seed(0)
    model = ci.build_model(tiny_cfg, "ours")
    loss_fn = ci.make_loss(model, tiny_cfg)
    assert tiny_cfg.instance.instance_warmup == 1

    def head_gets_gradient(step: int) -> bool:
        model.zero_grad()
        loss_fn.at_step(step)
        loss, logs = loss_fn(model, _batch())
        loss.backward()
        return any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.instance_head.parameters())

    assert not head_gets_gradient(0)      # rigid warp: the instance poses are not used yet
    assert head_gets_gradient(1)


# ------------------------------------------------------------------------------ segmenter masks
def test_segmenter_detections_are_matched_to_the_target_instances_by_iou():
    from depthcast.experiments.ch4_masks import instances_from_masks

    def box(y0, y1, x0, x1):
        m = torch.zeros(H, W, dtype=torch.bool)
        m[y0:y1, x0:x1] = True
        return m

    car, person = box(2, 12, 10, 30), box(20, 30, 60, 66)
    target = [(torch.stack([person, car]), torch.tensor([0.6, 0.9]))]
    # source t-1: the car moved 2 px and a false detection elsewhere; source t+1: only the person
    earlier = [(torch.stack([box(0, 6, 80, 90), box(2, 12, 12, 32)]), torch.tensor([0.8, 0.7]))]
    later = [(torch.stack([box(20, 30, 61, 67)]), torch.tensor([0.5]))]
    inst = instances_from_masks(target, [earlier, later], n_max=4)
    assert inst.valid.tolist() == [[True, True]]
    assert torch.equal(inst.masks[0, 0], car) and torch.equal(inst.masks[0, 1], person)   # by score
    assert inst.source_valid.tolist() == [[[True, False], [False, True]]]
    assert torch.equal(inst.source_masks[0, 0, 0], box(2, 12, 12, 32))
    assert torch.equal(inst.source_masks[0, 1, 1], box(20, 30, 61, 67)) and not inst.source_masks[0, 0, 1].any()
    empty = instances_from_masks([(torch.zeros(0, H, W, dtype=torch.bool), torch.zeros(0))],
                                 [earlier], n_max=4)
    assert empty.masks.shape == (1, 0, H, W) and empty.source_masks.shape == (1, 1, 0, H, W)
