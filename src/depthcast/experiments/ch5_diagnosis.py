"""Chapter 5 diagnosis: does a trained forecaster forecast? Three evaluation-only checks.

``python -m depthcast ch5-diagnose NAME`` on a trained entry of ``ch5.variants``:

- **still context** — the forecaster fed the present frame k times instead of t-3 .. t, scored
  against the GT of t+n (``results/ch5/{metrics,per_image}/still_context_NAME.*``): if it
  scores as well as with the real context, the forecast does not use the motion the context
  shows (the TAM's input);
- **scored at t** — its forecast of t+n scored against the GT of frame t instead
  (``.../NAME_at_t.*``): a forecast that fits the present better than the future is today's
  depth, not tomorrow's;
- **forecast pose** — the direction of the forecast translation of t -> t+n against the true one
  on the test frames (the renderer's camera poses), and the rotation's angle error; with the
  forecast depth's spatial spread (coefficient of variation of each map, against the renderer's
  dense depth of t+n: a collapsed, constant map has ~0) (``results/ch5/diagnosis/NAME.json``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from depthcast.config import Params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import KittiFrames, sequence_name
from depthcast.errors import UserError
from depthcast.evaluation.depth import evaluate, read_test_split
from depthcast.evaluation.kitti_gt import Drives
from depthcast.experiments.ch5 import RUNS, build_model, load_forecaster, variant_config
from depthcast.geometry import pose_vec_to_matrix
from depthcast.io import atomic_write_json
from depthcast.layout import RESULTS, result_dir
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME


def still_context(model: DepthModel) -> DepthModel:
    """``model`` fed its last input frame (the present) in every context slot."""
    def predict(frames: torch.Tensor) -> torch.Tensor:
        return model.predict(frames[:, -1:].expand_as(frames).contiguous())

    return dataclasses.replace(model, family=f"{model.family}_still_context", predict=predict)


def forecast_pose_errors(params: Params, name: str, run_dir: Path | None = None, batch: int = 16) -> dict:
    """Cosine of forecast vs true translation of t -> t+n, and the rotation angle error (degrees),
    over the left-camera test frames with the renderer's camera poses."""
    from safetensors.torch import load_file

    variant = variant_config(params.ch5, name)
    model = build_model(params, variant, weights=False)
    model.load_state_dict(load_file(Path(run_dir or RUNS / name) / WEIGHTS_NAME))
    model.eval()
    root, n, k = params.data.root("kitti"), variant.horizon, params.ch5.context
    frames = KittiFrames(root, params.data.height, params.data.width)
    drives = Drives(root)
    entries = [e for e in read_test_split(root) if e.cam == 2 and synth_gt.has_synth_gt(drives(e.folder).path)]
    if not entries:
        raise UserError(f"{root}: no left-camera test frame with the renderer's camera poses (synthetic KITTI only)")
    cosines, angles, spread, gt_spread = [], [], [], []
    for i in range(0, len(entries), batch):
        chunk = entries[i:i + batch]
        context = torch.stack([torch.stack([
            torch.from_numpy(frames(sequence_name(e.folder, 2), e.frame + o)["image"]).permute(2, 0, 1)
            for o in range(-(k - 1), 1)]) for e in chunk]).float() / 255
        with torch.no_grad():
            disps, (axis_angle, translation) = model(context)
        depth = model.to_depth(disps[0]).flatten(1)
        spread += (depth.std(dim=1) / depth.mean(dim=1)).tolist()
        pred = pose_vec_to_matrix(axis_angle.double(), translation.double(), invert=True).numpy()   # T_{t, t+n}
        for e, P in zip(chunk, pred):
            dense = synth_gt.read_dense_depth(drives(e.folder).path, e.frame + n, 2)
            dense = dense[(dense > 0) & (dense < params.eval.max_depth)]
            gt_spread.append(float(dense.std() / dense.mean()))
            world = synth_gt.read_camera_poses(drives(e.folder).path)
            true = np.linalg.inv(world[e.frame]) @ world[e.frame + n]
            a, b = P[:3, 3], true[:3, 3]
            cosines.append(float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)))
            R = P[:3, :3].T @ true[:3, :3]
            angles.append(float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))))
    cos = np.asarray(cosines)
    return {"translation_cosine": {"mean": float(cos.mean()), "min": float(cos.min()),
                                   "share_above_0.9": float((cos > 0.9).mean()), "n": int(cos.size)},
            "rotation_error_deg": {"mean": float(np.mean(angles)), "max": float(np.max(angles))},
            "depth_spread": {"forecast": float(np.mean(spread)), "gt_of_t_plus_n": float(np.mean(gt_spread))},
            "_meta": {"model": name, "horizon": n, "frames": "left-camera test frames, synth_gt camera poses"}}


def diagnose(params: Params, name: str, run_dir: Path | None = None, results: Path = RESULTS) -> dict:
    """Run the three checks of the module doc on variant ``name``; returns the diagnosis JSON."""
    run_dir = Path(run_dir or RUNS / name)
    model = load_forecaster(run_dir, params)
    still = evaluate(still_context(model), params, chapter="ch5", name=f"still_context_{name}", results=results)
    at_t = evaluate(dataclasses.replace(model, target_offset=0), params, chapter="ch5", name=f"{name}_at_t",
                    results=results)
    out = forecast_pose_errors(params, name, run_dir)
    out["abs_rel"] = {"still_context": still["all"]["abs_rel"], "scored_at_t": at_t["all"]["abs_rel"]}
    atomic_write_json(result_dir("ch5", "diagnosis", results) / f"{name}.json", out)
    return out
