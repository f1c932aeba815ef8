"""Chapter 4's diagnosis: why the per-object poses hurt moving objects (evaluation-only probes).

The committed study shows the piece-wise rigid models pushing moving objects too far, with object
translations that do not follow the truth. The suspected cause is the depth / object-motion scale
ambiguity: scaling an object's depth by lambda about the camera and giving it the translation
``~ (lambda - 1) t_ego`` warps it just as well, and nothing in the objective pins lambda. These
probes measure that on the test split, per instance of the target image and per source
(t-1, t+1), with the renderer's masks, depth, camera and object poses:

- ``lambda``: median of (median-scaled predicted depth / GT depth) inside the mask; 1 is right;
- ``abs_rel``: AbsRel inside the mask, for moving and for parked objects apart;
- ``epe_px``: median end-point error (pixels) of the flow the model induces on the mask — its
  depth, its ego pose and its object pose, translations in metres by the image's median ratio —
  against the true flow (GT depth, true ego and object motion), ``behind_share`` the share of the
  mask the predicted motion puts behind the source camera; ``epe_rigid_px`` the same without the
  object pose. A low flow error with lambda far from 1 is the ambiguity at work: the warp is right and
  the depth wrong;
- ``centroid_error_m``: the object's motion scored on its GT centroid ``c`` (in the source camera,
  moved there by the true ego pose): ``|T_pred c - T_true c|``, rotation included, against the
  error of predicting no motion ``|T_true c - c|`` (``centroid_zero_error_m``);
- ``still_translation_m``: the object translation predicted when every source is the target
  itself (zero motion in the images), beside ``translation_m``, the one predicted from the real
  sources. A head that reads the temporal evidence predicts ~0 for still inputs.

Written to ``results/ch4/diagnosis/<model>.{csv,json}`` for the variants of
``ch4.diagnosis_variants``: the models with instance poses and A5, A6 without them (its object
motion is the identity: its flow error is the rigid one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from depthcast.depthkit.instances import Instances, instances_from_ids
from depthcast.errors import UserError
from depthcast.evaluation.depth import item_id
from depthcast.evaluation.instance_snippets import TestSnippets
from depthcast.evaluation.object_poses import load_study_model
from depthcast.experiments import ch4_instance as ci
from depthcast.geometry import backproject, invert_intrinsics, source_pixel_coords
from depthcast.geometry.projection import EPS_DEPTH
from depthcast.io import atomic_write_json, write_csv
from depthcast.layout import RESULTS, result_dir



def scale_translation(T: torch.Tensor, scale: float) -> torch.Tensor:
    """``T`` with its translation multiplied by ``scale`` (a self-supervised pose put into metres)."""
    out = T.clone()
    out[..., :3, 3] *= scale
    return out


def mask_flow_epe(depth: torch.Tensor, K: torch.Tensor, T_ego: torch.Tensor, mask: torch.Tensor,
                  T_obj: torch.Tensor | None, gt_depth: torch.Tensor, T_ego_gt: torch.Tensor,
                  T_obj_gt: torch.Tensor) -> tuple[float, float]:
    """``(median end-point error in pixels, share of pixels behind the source camera)`` over ``mask``
    of the flow induced by (``depth``, ``T_ego``, ``T_obj``; None: no object motion) against the one
    of (``gt_depth``, ``T_ego_gt``, ``T_obj_gt``).

    depth, gt_depth ``(1, 1, H, W)``; K ``(3, 3)``; poses ``(4, 4)``; mask ``(H, W)`` bool (pixels
    with GT). The object poses act in the source frame (:func:`~depthcast.geometry.source_pixel_coords`).
    A predicted point behind the source camera has no flow: it is counted in the share, not in the
    error (the median, since a point just in front of the camera projects arbitrarily far).
    """
    m = mask[None, None].to(depth.dtype)    # (B = 1, N = 1, H, W)
    true_px, _ = source_pixel_coords(gt_depth, K, T_ego_gt[None], m, T_obj_gt[None, None])
    if T_obj is None:
        pred_px, z = source_pixel_coords(depth, K, T_ego[None])
    else:
        pred_px, z = source_pixel_coords(depth, K, T_ego[None], m, T_obj[None, None])
    in_front = (z[0, 0] > EPS_DEPTH)[mask]
    errors = (pred_px - true_px)[0][mask].norm(dim=-1)[in_front]
    median = float(errors.median()) if len(errors) else float("nan")
    return median, float((~in_front).float().mean())


def centroid_errors(gt_depth: torch.Tensor, K: torch.Tensor, mask: torch.Tensor, T_ego_gt: torch.Tensor,
                    T_obj_pred: torch.Tensor, T_obj_gt: torch.Tensor) -> tuple[float, float]:
    """``(|T_pred c - T_true c|, |T_true c - c|)`` in metres, ``c`` the GT centroid of the mask's
    points moved into the source camera by the true ego pose (poses ``(4, 4)``, float64)."""
    points = backproject(gt_depth, invert_intrinsics(K)[None])[0]          # (3, H, W), target camera
    c = torch.cat([points[:, mask].mean(dim=1), points.new_ones(1)])
    c = T_ego_gt @ c
    moved_true, moved_pred = T_obj_gt @ c, T_obj_pred @ c
    return float((moved_pred - moved_true)[:3].norm()), float((moved_true - c)[:3].norm())


def _forward(model, batch: dict[str, torch.Tensor], inst: Instances, params):
    family = ci.make_loss(model, params.ch4)
    with torch.no_grad():
        return family.forward(model, batch["image"], batch["K"], 1, [0, 2], ci.SOURCE_IS_EARLIER, inst)


def _median_ratio(gt: torch.Tensor, pred: torch.Tensor, valid: torch.Tensor) -> float:
    return float(gt[valid].median() / pred[valid].median()) if valid.any() else float("nan")


def diagnose(name: str, params, results: Path = RESULTS, progress: bool = True,
             model: torch.nn.Module | None = None) -> dict[str, Any]:
    """Run the probes on ``name``'s test predictions (``model``: that trained model, by default the
    study's ``runs/ch4/<name>``); writes ``results/ch4/diagnosis/<name>.*`` and returns the summary."""
    if model is None:
        names = params.ch4.diagnosis_variants
        if name not in names:
            raise UserError(f"ch4 diagnosis: {name!r} is not in ch4.diagnosis_variants; choose one of {', '.join(names)}")
        model = load_study_model(name, params)
    model.eval()
    snippets = TestSnippets(params, "ch4 diagnosis")
    H, W = snippets.height, snippets.width
    inst_cfg = params.ch4.instance
    max_depth = params.eval.max_depth
    rows: list[dict[str, Any]] = []
    for batch in snippets.batches(f"ch4 diagnosis {name}", progress):
        inst, Ks, ids = batch.instances, batch.K.float(), batch.ids
        out = _forward(model, {"image": batch.images, "K": Ks}, inst, params)
        # the probe: every source is the target itself, its instances too
        still_images = batch.images[:, [1, 1, 1]]
        still_inst = instances_from_ids(ids[:, 1], ids[:, [1, 1]], inst_cfg.max_instances, inst_cfg.min_instance_pixels)
        still = _forward(model, {"image": still_images, "K": Ks}, still_inst, params)
        for b, e in enumerate(batch.entries):
            gt_full = torch.from_numpy(snippets.gt_depth(e)).float()
            gt = torch.nn.functional.interpolate(gt_full[None, None], size=(H, W), mode="nearest")[0, 0]
            pred = out.depths[0][b, 0].float()
            has_gt = (gt > 0) & (gt < max_depth)
            scale = _median_ratio(gt, pred, has_gt)
            pred_m = pred * scale
            for pair in snippets.pairs(batch, b):
                mask = inst.masks[b, pair.n] & has_gt
                if not mask.any():
                    continue
                ratio = pred_m[mask] / gt[mask]
                T_obj_gt, T_ego_gt = torch.from_numpy(pair.T_obj), torch.from_numpy(pair.T_ego)
                T_obj = scale_translation(out.instance_poses[b, pair.n, pair.j].double(), scale)
                T_ego = scale_translation(out.ego_poses[b, pair.j].double(), scale)
                T_still = scale_translation(still.instance_poses[b, pair.n, pair.j].double(), scale)
                depth_args = (pred_m[None, None].double(), Ks[b].double(), T_ego, mask)
                gt_args = (gt[None, None].double(), T_ego_gt, T_obj_gt)
                err, zero_err = centroid_errors(gt[None, None].double(), Ks[b].double(), mask, T_ego_gt,
                                                T_obj, T_obj_gt)
                epe, behind = mask_flow_epe(*depth_args, T_obj, *gt_args)
                epe_rigid, _ = mask_flow_epe(*depth_args, None, *gt_args)
                rows.append({
                    "item": item_id(e), "track": pair.track, "pixels": int(mask.sum()), "scale": scale,
                    "lambda": float(ratio.median()), "abs_rel": float((ratio - 1).abs().mean()),
                    "class": pair.obj["class"], "moving": bool(pair.obj["moving"]), "source_offset": pair.offset,
                    "epe_px": epe, "behind_share": behind, "epe_rigid_px": epe_rigid,
                    "centroid_error_m": err, "centroid_zero_error_m": zero_err,
                    "translation_m": float(T_obj[:3, 3].norm()),
                    "still_translation_m": float(T_still[:3, 3].norm()),
                    "true_translation_m": float(T_obj_gt[:3, 3].norm()),
                })
    table = pd.DataFrame(rows)
    summary = summarise(table)
    summary.update(model=name, n_images=len(snippets.entries))
    folder = result_dir("ch4", "diagnosis", results)
    write_csv(folder / f"{name}.csv", table)
    atomic_write_json(folder / f"{name}.json", summary)
    return summary


#: per-instance-and-source columns averaged in the summary (``lambda`` by its median and its mean |log|)
MEANS = ("abs_rel", "epe_px", "behind_share", "epe_rigid_px", "centroid_error_m", "centroid_zero_error_m", "translation_m",
         "still_translation_m", "true_translation_m")


def summarise(table: pd.DataFrame) -> dict[str, Any]:
    """Moving and parked instances apart: the means of :data:`MEANS`, lambda's median and mean |log|."""
    summary: dict[str, Any] = {"n_rows": int(len(table))}
    for label, moving in (("moving", True), ("parked", False)):
        part = table[table.moving == moving] if len(table) else table
        if not len(part):
            summary[label] = None
            continue
        summary[label] = {"n": int(len(part)), "lambda_median": float(part["lambda"].median()),
                          "lambda_mean_abs_log": float(np.log(part["lambda"]).abs().mean()),
                          **{c: float(part[c].mean()) for c in MEANS}}
    return summary
