"""Ego-motion: the Absolute Trajectory Error on 5-frame snippets (SfMLearner / Monodepth2 protocol).

Thesis ch5 (sec:icpr-exp "Evaluation metrics", tab:pose: ATE of Sturm et al. on KITTI odometry
09 / 10, mean ± std) and DESIGN §5. The community's protocol (Zhou et al. 2017's
``kitti_eval/pose_evaluation_utils.py``, kept by Monodepth2's ``evaluate_pose.py``):

- each snippet of ``track_length`` (5) frames is expressed in its first frame's camera: the
  ground-truth positions from the GT relative poses, the predicted ones by chaining the
  predicted frame-to-frame transforms (:func:`snippet_positions`);
- :func:`compute_ate`: the first positions are aligned (a translation), one scale
  ``s = sum(gt * pred) / sum(pred^2)`` fits the prediction to the ground truth, and the error is
  ``sqrt(sum ||s pred - gt||^2) / n`` with ``n`` the snippet's frames — the protocol's own
  normalisation (the root of the *summed* squares divided by n, not the root of their mean),
  kept so that numbers compare with the published ones;
- :func:`snippet_ates`: one ATE per snippet start, mean and std over them (Monodepth2 starts a
  snippet at every frame, the last ones shorter; ``full_snippets_only`` keeps only the full ones).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

TRACK_LENGTH = 5


def compute_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> float:
    """ATE of one snippet: ``(n, 3)`` ground-truth and predicted positions, first frames aligned,
    scale ``sum(gt * pred) / sum(pred^2)``, ``sqrt(sum ||s pred - gt||^2) / n`` (module doc)."""
    gt = np.asarray(gt_xyz, dtype=np.float64)
    pred = np.asarray(pred_xyz, dtype=np.float64)
    if gt.shape != pred.shape or gt.ndim != 2 or gt.shape[1] != 3 or len(gt) < 1:
        raise ValueError(f"gt and pred must both be (n, 3) positions, got {gt.shape} and {pred.shape}")
    pred = pred + (gt[0] - pred[0])[None, :]
    denominator = np.sum(pred ** 2)
    scale = np.sum(gt * pred) / denominator if denominator > 0 else 1.0
    error = pred * scale - gt
    return float(np.sqrt(np.sum(error ** 2)) / gt.shape[0])


def snippet_positions(relative_poses: Sequence[np.ndarray]) -> np.ndarray:
    """``(n + 1, 3)`` camera positions in the first camera's frame from ``n`` transforms
    ``T_{i, i+1}`` (frame i+1's camera -> frame i's; SfMLearner's ``dump_xyz``: ``C_{k+1} = C_k T``)."""
    pose = np.eye(4)
    xyz = [pose[:3, 3].copy()]
    for T in relative_poses:
        pose = pose @ np.asarray(T, dtype=np.float64)
        xyz.append(pose[:3, 3].copy())
    return np.stack(xyz)


def relative_poses(global_poses: np.ndarray) -> np.ndarray:
    """``(N - 1, 4, 4)`` ``T_{i, i+1} = T_w_i^-1 T_w_{i+1}`` from ``(N, 4, 4)`` camera-to-world poses
    (e.g. KITTI odometry's ``poses/NN.txt``), the inputs :func:`snippet_positions` chains."""
    P = np.asarray(global_poses, dtype=np.float64)
    return np.linalg.inv(P[:-1]) @ P[1:]


def snippet_ates(gt_relative: Sequence[np.ndarray], pred_relative: Sequence[np.ndarray],
                 track_length: int = TRACK_LENGTH, full_snippets_only: bool = False) -> np.ndarray:
    """One ATE per snippet start ``i``: the GT and predicted transforms ``i .. i + track_length - 2``
    chained (:func:`snippet_positions`) and scored by :func:`compute_ate`.

    ``gt_relative`` / ``pred_relative``: ``(N - 1)`` frame-to-frame transforms ``T_{i, i+1}`` (4x4).
    Monodepth2 starts a snippet at every frame (the last ones shorter); with
    ``full_snippets_only`` only snippets of ``track_length`` frames are scored.
    """
    if len(gt_relative) != len(pred_relative):
        raise ValueError(f"{len(gt_relative)} ground-truth but {len(pred_relative)} predicted transforms")
    if track_length < 2:
        raise ValueError(f"track_length must be >= 2, got {track_length}")
    n = len(gt_relative)
    last = n - (track_length - 1) + 1 if full_snippets_only else n
    ates = [compute_ate(snippet_positions(gt_relative[i:i + track_length - 1]),
                        snippet_positions(pred_relative[i:i + track_length - 1])) for i in range(max(last, 0))]
    return np.asarray(ates, dtype=np.float64)


def ate_summary(ates: np.ndarray) -> dict[str, float]:
    """``{"ate_mean", "ate_std", "n_snippets"}`` (thesis tab:pose reports mean ± std)."""
    ates = np.asarray(ates, dtype=np.float64)
    if ates.size == 0:
        raise ValueError("no snippet to summarise")
    return {"ate_mean": float(ates.mean()), "ate_std": float(ates.std()), "n_snippets": int(ates.size)}
