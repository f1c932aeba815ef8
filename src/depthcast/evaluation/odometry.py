"""tab:pose: the ATE of (forecast) ego-motion on the odometry test sequences (thesis ch5).

Protocol: the SfMLearner / Monodepth2 ATE on 5-pose snippets (:mod:`depthcast.metrics.pose`).
A forecaster predicts one motion, ``^{t+n}T_t`` from the context ending at ``t``, so a snippet
here is 5 poses ``n`` frames apart — ``s, s+n, .., s+4n`` — chained from 4 steps
``T_{t, t+n}``; every model of the table is scored on the same snippets (those whose first step
has the forecaster's whole context), the non-forecasting network from the frame pairs
``(I_t, I_{t+n})``, "mean odometry" with the training sequences' mean step. With n = 1 this is
the community's protocol exactly.

Besides the ATE, the direction of each predicted step's translation is compared with the true
one (cosine; 1 = the forecast moves the camera the right way): the check that a forecaster
learned the ego-motion. The ATE cannot make it: its least-squares scale may be negative, so a
trajectory driven backwards aligns as well as the true one (tests/test_ch5.py).

Writes ``results/ch5/pose/<name>.json`` (``sequences`` → ``{ate_mean, ate_std, n_snippets}``,
``translation_cosine``, ``_meta``) and ``results/ch5/per_image/pose_<name>_ate.csv`` (one row
per snippet: ``item`` = ``"<sequence> <start>"``, ``sequence``, ``start``, ``ate``), which the
claims ledger pairs across models.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from depthcast.data.formats import kitti_odometry
from depthcast.data.odometry_frames import OdometryFrames
from depthcast.io import atomic_write_json, write_csv
from depthcast.layout import RESULTS, per_image_path, result_dir
from depthcast.metrics.pose import TRACK_LENGTH, ate_summary, compute_ate, snippet_positions

StepPredictor = Callable[[str, Sequence[int]], torch.Tensor]   # (sequence, ts) -> (len(ts), 4, 4) T_{t, t+n}


def snippet_starts(frame_ids: Sequence[int], context: int, n: int, track: int = TRACK_LENGTH) -> list[int]:
    """Starts ``s`` whose context ``s-(context-1) ..`` and poses ``s, s+n, .., s+(track-1)n`` all exist."""
    have = set(frame_ids)
    needed = [*range(-(context - 1), 1), *(j * n for j in range(1, track))]
    return [s for s in sorted(have) if all(s + o in have for o in needed)]


def true_steps(camera_poses: np.ndarray, ts: Sequence[int], n: int) -> np.ndarray:
    """``T_{t, t+n} = P_t^-1 P_{t+n}`` from camera-to-first-camera poses ``P`` (``poses/NN.txt``)."""
    P = np.asarray(camera_poses, dtype=np.float64)
    ts = np.asarray(ts)
    return np.linalg.inv(P[ts]) @ P[ts + n]


def mean_step_predictor(frames: OdometryFrames, sequences: Sequence[int], n: int) -> tuple[StepPredictor, dict]:
    """"Mean odometry": every step is the training sequences' mean ``T_{t, t+n}`` (mean translation,
    chordal mean rotation)."""
    steps = []
    for seq in sequences:
        name = kitti_odometry.sequence_name(seq)
        ids = frames.frames(name)
        ts = [t for t in ids if t + n in set(ids)]
        steps.append(true_steps(frames.camera_poses(name), ts, n))
    steps = np.concatenate(steps)
    mean = np.eye(4)
    mean[:3, :3] = Rotation.from_matrix(steps[:, :3, :3]).mean().as_matrix()
    mean[:3, 3] = steps[:, :3, 3].mean(axis=0)

    def step(sequence: str, ts: Sequence[int]) -> torch.Tensor:
        return torch.from_numpy(np.repeat(mean[None], len(ts), axis=0))

    return step, {"mean_translation": mean[:3, 3].tolist(), "n_steps": int(len(steps))}


def _cosines(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    a, b = pred[:, :3, 3], true[:, :3, 3]
    norm = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    return np.where(norm > 0, (a * b).sum(axis=1) / np.maximum(norm, 1e-12), 0.0)


def evaluate_pose(step: StepPredictor, frames: OdometryFrames, sequences: Sequence[int], context: int, n: int,
                  *, name: str, results: Path = RESULTS, meta: dict | None = None, batch: int = 16) -> dict:
    """Score ``step`` on ``sequences``; write the JSON and the per-snippet CSV (module doc)."""
    rows, summary, cosines = [], {}, []
    for seq in sequences:
        seq_name = kitti_odometry.sequence_name(seq)
        starts = snippet_starts(frames.frames(seq_name), context, n)
        if not starts:
            raise ValueError(f"sequence {seq_name}: no snippet of {TRACK_LENGTH} poses {n} frames apart with "
                             f"{context} context frames (the sequence is too short)")
        ts = sorted({s + j * n for s in starts for j in range(TRACK_LENGTH - 1)})
        pred = np.concatenate([step(seq_name, ts[i:i + batch]).numpy() for i in range(0, len(ts), batch)])
        true = true_steps(frames.camera_poses(seq_name), ts, n)
        at = {t: i for i, t in enumerate(ts)}
        cosines.append(_cosines(pred, true))
        ates = []
        for s in starts:
            idx = [at[s + j * n] for j in range(TRACK_LENGTH - 1)]
            ate = compute_ate(snippet_positions(true[idx]), snippet_positions(pred[idx]))
            ates.append(ate)
            rows.append((f"{seq_name} {s:06d}", seq_name, s, ate))
        summary[seq_name] = ate_summary(np.asarray(ates))
    cos = np.concatenate(cosines)
    result = {"sequences": summary,
              "translation_cosine": {"mean": float(cos.mean()), "min": float(cos.min()), "n": int(cos.size)},
              "_meta": {"model": name, "horizon": n, "context": context, "track_length": TRACK_LENGTH,
                        "snippet": f"{TRACK_LENGTH} poses {n} frames apart", **(meta or {})}}
    write_csv(per_image_path("ch5", f"pose_{name}_ate", results),
              [dict(item=item, sequence=seq, start=s, ate=ate) for item, seq, s, ate in rows],
              ("item", "sequence", "start", "ate"))
    atomic_write_json(result_dir("ch5", "pose", results) / f"{name}.json", result)   # last: its presence means complete
    return result
