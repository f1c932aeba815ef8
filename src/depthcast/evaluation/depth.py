"""The one depth-evaluation entry point: any chapter's model on the KITTI Eigen test split.

``python -m depthcast evaluate --chapter C --model M --family F --run-dir DIR`` loads the model
through :func:`depthcast.models.registry.load_depth_model` and writes

- ``results/C/metrics/M.json``: ``all``, ``static``, ``dynamic``, ``per_category_mean``, the same
  three under the class definition (``static_class``, ``dynamic_class``,
  ``per_category_mean_class``; each the seven metrics of tab:depth_metrics), ``ranges`` (per
  distance range: the metrics and ``share``), ``static_share``, ``static_class_share``, and
  ``_meta`` (family, protocol, GT kind, image counts, notes);
- ``results/C/per_image/M.csv``: one row per (test image, subset) — columns ``item`` (the split
  line, identical for every model, so runs pair), ``sequence``, ``frame``, ``side``, ``subset``,
  ``n_points``, ``scale`` and the metrics — the layout :mod:`depthcast.claims.evidence` reads
  for its paired bootstraps; a subset without a valid point in an image has no row;
- ``results/C/samples/M.npz``: the first ``eval.samples`` test images (rgb, predicted depth after
  median scaling and clamping, GT, dynamic mask, semantic trainIds) for figures.

Protocol (DESIGN §5, thesis sec:depth-eval and the chapters' setups):

- inputs: the frames at the model's ``input_offsets`` from the test frame, resized to
  ``data.height`` x ``data.width`` (:func:`~depthcast.data.kitti_frames.resize_image`, the training frames' resize), RGB in [0, 1];
- the scored frame: the test frame ``t`` itself, or, for a forecaster (the model's
  ``target_offset`` n > 0: thesis ch5/ch6, "the prediction for t+n is compared to the GT of frame
  t+n"), frame ``t + n`` — its GT, dynamic mask and (in the samples) its image; rows keep the
  test frame's split line as ``item``, so that every horizon pairs with every other;
- the predicted depth is inverted to disparity, resized bilinearly to the GT size and inverted
  back (the KITTI convention);
- ground truth (``eval.gt``, :mod:`depthcast.evaluation.kitti_gt`): ``lidar`` = the test frame's
  raw LiDAR scan projected into the camera, the Eigen protocol the thesis follows ("testing is
  performed on all points that have LiDAR ground truth", "median ground-truth LiDAR");
  ``lidar_export`` = the same scan as the community's GT export stores it (forward distance, one
  pixel up-left; the ``paper`` preset's default); ``improved`` = the dense improved GT of
  ``proj_depth/groundtruth`` (Uhrig et al. 2017) for those who want it;
- :func:`depthcast.metrics.depth.evaluate_image`: valid range, Garg crop, one median scale per
  image over *all* valid points (only when both ``eval.median_scaling`` and the model's
  ``median_scaling`` are true: stereo-trained and metric references are not scaled), clamping,
  then each subset scored with that same scale.

Subsets and aggregation:

- ``all``: per-image metrics, then the mean over test images (the community's convention);
- ``static`` / ``dynamic``: valid points outside / inside the synthetic world's *dynamic* mask
  (pixels of objects that move); each the mean over the images where the subset has at least
  one valid point (an image without a moving object says nothing about dynamic points);
- ``per_category_mean``: the mean of the ``static`` and ``dynamic`` rows, metric by metric. The
  thesis's "per static/dynamic category mean" (ch4 dynamic-and-static evaluation, ch6
  sec:dynamic-obj): its tab:staticVSdynamic and tab:stdepth_staticVSdynamic rows are exactly
  (static + dynamic) / 2 (e.g. ManyDepth Abs Rel (0.085 + 0.192) / 2 = 0.139). The categories are
  these two motion categories, not semantic classes;
- ``static_class`` / ``dynamic_class`` / ``per_category_mean_class``: the same with the thesis's
  definition of dynamic points, every instance of a movable class (car, person, rider, bicycle,
  truck, bus), parked and standing ones included, as a Mask R-CNN would mark them (thesis ch4:
  "dynamic objects ... detected by the instance segmentation"): the pixels whose ``synth_gt``
  instance id carries a track (``labelId * 1000 + track``);
- ``ranges``: valid points with GT depth in [0, 10), [10, 30) and [30, 80] m (thesis
  tab:distance_filtred), each the mean over the images with points in the range, and ``share``
  = the range's valid points / all valid points of the whole test set (thesis: 37.95 / 50.74 /
  11.30 %);
- ``static_share``: static valid points / all valid points over the whole test set (thesis:
  86.43 %); ``static_class_share`` the same under the class definition.

Real KITTI has no ``synth_gt`` (dynamic masks, semantics, instances): the static / dynamic rows
of both definitions and their shares are then null and ``_meta.notes`` says why.
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.data.formats.cityscapes import INSTANCE_ID_BASE   # synth_gt maps are Cityscapes instanceIds
from depthcast.data.formats.common import DatasetFormatError
from depthcast.data.kitti_frames import resize_image
from depthcast.errors import UserError
from depthcast.evaluation.kitti_gt import TEST_SPLIT, Drives, ground_truth
from depthcast.io import atomic_write_json, atomic_write_text, csv_text, write_npz
from depthcast.layout import RESULTS, evaluation_paths
from depthcast.metrics.depth import METRIC_NAMES, EvalProtocol, EvaluationError, crop_mask, evaluate_image

CHAPTERS = ("ch3", "ch4", "ch5", "ch6")

# Distance ranges of thesis tab:distance_filtred, by GT depth in metres: label, low, high, high included.
RANGES: tuple[tuple[str, float, float, bool], ...] = (
    ("0-10m", 0.0, 10.0, False),
    ("10-30m", 10.0, 30.0, False),
    ("30-80m", 30.0, 80.0, True),
)
MOTION_SUBSETS = ("static", "dynamic")                  # the renderer's moving objects
CLASS_SUBSETS = ("static_class", "dynamic_class")        # every instance of a movable class
#: (static, dynamic, per-category mean, static share) keys of each definition of dynamic points
DEFINITIONS = (("static", "dynamic", "per_category_mean", "static_share"),
               ("static_class", "dynamic_class", "per_category_mean_class", "static_class_share"))
NO_MASKS_NOTE = ("static/dynamic/per-category: the test drives have no synth_gt dynamic masks (real KITTI), "
                 "reported as null")
NO_SEMANTIC = 255  # semantic map of a sample without synth_gt (Cityscapes' ignore id)


class ModelOutputError(UserError):
    """A model's prediction that the protocol cannot score (wrong shape, non-positive depth)."""


# ----------------------------------------------------------------------------------------- inputs

def read_test_split(root: Path) -> list[kitti_raw.SplitEntry]:
    entries = kitti_raw.read_split(root / TEST_SPLIT, root)
    if not entries:
        raise DatasetFormatError(f"{root / TEST_SPLIT}: the test split is empty")
    return entries


def item_id(entry: kitti_raw.SplitEntry) -> str:
    """The split line of an entry: the id that pairs test images across models."""
    return f"{entry.folder} {entry.frame:010d} {entry.side}"


def _has_masks(drive: kitti_raw.KittiRawDrive, entry: kitti_raw.SplitEntry) -> bool:
    return synth_gt.has_synth_gt(drive.path) and entry.cam == 2  # synth_gt labels are camera 2's


def _input_frames(drive, entry, offsets: Sequence[int], height: int, width: int) -> np.ndarray:
    """(len(offsets), 3, height, width) float32 RGB in [0, 1], in the order of ``offsets`` (context
    frames, e.g. ``(-3, -2, -1, 0)`` for k = 4: the test frame last)."""
    out = []
    available = set(drive.frame_ids(entry.cam)) if any(o != 0 for o in offsets) else {entry.frame}
    for o in offsets:
        f = entry.frame + o
        if f < 0 or f not in available:
            raise DatasetFormatError(f"{item_id(entry)}: input frame {f} (offset {o}) does not exist in "
                                     f"{drive.path}; the model's context needs frames {entry.frame + min(offsets)}"
                                     f"..{entry.frame + max(offsets)} around every test frame")
        out.append(resize_image(drive.image(f, entry.cam), height, width))
    return np.stack(out).transpose(0, 3, 1, 2).astype(np.float32) / 255.0


def as_forecast(model, target_offset: int | None):
    """``model`` scored against the GT of ``t + target_offset`` (``evaluate --target-offset``): a model
    that predicts the present (a reference, or the depth of frame t reused as the forecast of
    t + n) gets that horizon; a forecaster keeps its own and must agree; None keeps the model's."""
    if target_offset is None or int(target_offset) == model.target_offset:
        return model
    if target_offset < 0:
        raise UserError(f"--target-offset must be >= 0 (a forecast horizon in frames), got {target_offset}")
    if model.target_offset:
        raise UserError(f"family {model.family!r} forecasts {model.target_offset} frames ahead; it cannot be "
                        f"scored at --target-offset {target_offset}")
    return replace(model, target_offset=int(target_offset))


def _scored_frame(drive, entry, target_offset: int) -> int:
    """The frame whose GT scores the prediction: ``t + target_offset`` (a forecaster's horizon)."""
    frame = entry.frame + target_offset
    if target_offset and frame not in set(drive.frame_ids(entry.cam)):
        raise DatasetFormatError(f"{item_id(entry)}: the forecast target frame {frame} (t+{target_offset}) does not "
                                 f"exist in {drive.path}; a forecast horizon of {target_offset} frames needs that many "
                                 "frames after every test frame (shorten the horizon or the test split)")
    return frame


def prediction_to_gt_size(depth: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(h, w) predicted depth -> (H, W): its disparity resized bilinearly, inverted back (KITTI)."""
    disparity = 1.0 / depth.double()
    if tuple(disparity.shape) != tuple(size):
        disparity = F.interpolate(disparity[None, None], size=size, mode="bilinear", align_corners=False)[0, 0]
    return 1.0 / disparity


# ---------------------------------------------------------------------------------------- scoring

@dataclass
class ImageScore:
    """One test image: metrics per subset ({} where the subset has no valid point), valid-point
    counts per subset (``all`` included), and the median scale applied."""

    metrics: dict[str, dict[str, float]]
    counts: dict[str, int]
    scale: float
    item: str = ""
    extra: dict = field(default_factory=dict)


def range_masks(gt: torch.Tensor) -> dict[str, torch.Tensor]:
    return {label: (gt >= lo) & ((gt <= hi) if closed else (gt < hi)) for label, lo, hi, closed in RANGES}


def movable_mask(instance_ids: np.ndarray) -> np.ndarray:
    """Pixels of an instance of a movable class (parked ones included) from a synth_gt instance map."""
    return np.asarray(instance_ids) >= INSTANCE_ID_BASE


def score_image(gt, pred, protocol: EvalProtocol, dynamic=None, movable=None) -> ImageScore:
    """Score one (H, W) prediction against its GT; ``dynamic`` (moving objects) and ``movable``
    (every instance of a movable class): (H, W) bool masks or None."""
    gt = torch.as_tensor(np.asarray(gt)) if not isinstance(gt, torch.Tensor) else gt
    pred = torch.as_tensor(np.asarray(pred)) if not isinstance(pred, torch.Tensor) else pred
    subsets = {}
    for (static, dyn_name), mask in ((MOTION_SUBSETS, dynamic), (CLASS_SUBSETS, movable)):
        if mask is not None:
            m = torch.as_tensor(np.asarray(mask, dtype=bool))
            subsets |= {static: ~m, dyn_name: m}
    subsets.update(range_masks(gt))
    out = evaluate_image(gt, pred, protocol, subsets)
    valid = (gt > protocol.min_depth) & (gt < protocol.max_depth) & crop_mask(*gt.shape, protocol.crop)
    counts = {"all": int(valid.sum())} | {name: int((valid & m).sum()) for name, m in subsets.items()}
    metrics = {name: out[name] for name in ("all", *subsets)}
    return ImageScore(metrics, counts, float(out["_info"]["scale"]))


def _mean_rows(rows: list[dict[str, float]]) -> dict[str, float] | None:
    rows = [r for r in rows if r]
    if not rows:
        return None
    return {m: float(np.mean([r[m] for r in rows])) for m in METRIC_NAMES}


def aggregate(scores: Sequence[ImageScore], masks: bool) -> dict:
    """The metrics file's content (without ``_meta``) from per-image scores; see the module doc."""
    if not scores:
        raise EvaluationError("no test image to aggregate")
    total = sum(s.counts["all"] for s in scores)
    result: dict = {"all": _mean_rows([s.metrics["all"] for s in scores])}
    for static, dynamic, mean, _ in DEFINITIONS:
        for name in (static, dynamic):
            result[name] = _mean_rows([s.metrics.get(name, {}) for s in scores]) if masks else None
        both = result[static] is not None and result[dynamic] is not None
        result[mean] = ({m: (result[static][m] + result[dynamic][m]) / 2 for m in METRIC_NAMES} if both else None)
    result["ranges"] = {}
    for label, *_ in RANGES:
        row = _mean_rows([s.metrics[label] for s in scores]) or dict.fromkeys(METRIC_NAMES)
        result["ranges"][label] = row | {"share": sum(s.counts[label] for s in scores) / total}
    for static, _, _, share in DEFINITIONS:
        scored = masks and all(static in s.counts for s in scores)   # a definition whose mask was given
        result[share] = sum(s.counts[static] for s in scores) / total if scored else None
    return result


# ------------------------------------------------------------------------------------ entry point

def _accepts_entries(predict) -> bool:
    try:
        return "entries" in inspect.signature(predict).parameters
    except (TypeError, ValueError):
        return False


def _batches(items: Sequence, size: int) -> Iterable[Sequence]:
    for i in range(0, len(items), size):
        yield items[i:i + size]


def _check_prediction(depth, n: int, family: str) -> torch.Tensor:
    if not isinstance(depth, torch.Tensor) or depth.ndim != 4 or depth.shape[:2] != (n, 1):
        shape = tuple(depth.shape) if isinstance(depth, torch.Tensor) else type(depth).__name__
        raise ModelOutputError(f"family {family!r}: predict must return depth (B={n}, 1, h, w), got {shape}")
    depth = depth.detach().float().cpu()
    if not (torch.isfinite(depth).all() and (depth > 0).all()):
        raise ModelOutputError(f"family {family!r}: predicted depth must be positive and finite everywhere")
    return depth


def _check_name(name: str, what: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+=-]*", name or ""):
        raise UserError(f"{what} {name!r}: use letters, digits and _ . + = - only (it names result files)")
    return name


def evaluate(model, params, *, chapter: str, name: str, results: Path = RESULTS, progress: bool = True) -> dict:
    """Evaluate ``model`` (a :class:`~depthcast.models.registry.DepthModel`) on the KITTI test
    split of ``params``; write the three result files (module doc) and return the metrics dict.

    ``model.predict(frames)`` gets (B, len(input_offsets), 3, data.height, data.width) on the
    device of ``runtime.device``; a ``predict`` that also takes an ``entries`` keyword receives the
    batch's split entries (for references that read the dataset, e.g. a past LiDAR scan).
    """
    from depthcast.training.distributed import choose_device

    if chapter not in CHAPTERS:
        raise UserError(f"chapter {chapter!r}: choose one of {', '.join(CHAPTERS)}")
    _check_name(name, "model name")
    cfg = params.eval
    protocol = EvalProtocol.from_config(cfg)
    protocol = replace(protocol, median_scaling=protocol.median_scaling and model.median_scaling)
    offsets = tuple(int(o) for o in model.input_offsets)
    root = params.data.root("kitti")
    entries = read_test_split(root)
    drives = Drives(root)
    masks = all(_has_masks(drives(e.folder), e) for e in entries)
    target = int(model.target_offset)
    device = choose_device(params.runtime.device)
    pass_entries = _accepts_entries(model.predict)
    height, width = params.data.height, params.data.width

    scores: list[ImageScore] = []
    samples: dict[str, list] = {k: [] for k in ("rgb", "pred", "gt", "dynamic", "semantic")}
    with tqdm(total=len(entries), desc=f"evaluate {chapter}/{name}", unit="img", disable=not progress) as bar:
        for batch in _batches(entries, cfg.batch_size):
            frames = torch.from_numpy(np.stack([_input_frames(drives(e.folder), e, offsets, height, width)
                                                for e in batch])).to(device)
            with torch.inference_mode():
                out = model.predict(frames, entries=list(batch)) if pass_entries else model.predict(frames)
            depth = _check_prediction(out, len(batch), model.family)
            for e, d in zip(batch, depth[:, 0]):
                drive = drives(e.folder)
                frame = _scored_frame(drive, e, target)
                gt = torch.from_numpy(ground_truth(drive, frame, e.cam, cfg.gt))
                pred = prediction_to_gt_size(d, tuple(gt.shape))
                dynamic = synth_gt.read_dynamic(drive.path, frame) if masks else None
                movable = movable_mask(synth_gt.read_instance(drive.path, frame)) if masks else None
                try:
                    score = score_image(gt, pred, protocol, dynamic, movable)
                except EvaluationError as err:
                    raise EvaluationError(f"{item_id(e)} ({cfg.gt} GT): {err}") from None
                score.item = item_id(e)
                score.extra = {"sequence": e.folder, "frame": e.frame, "side": e.side}
                scores.append(score)
                if len(samples["rgb"]) < cfg.samples:
                    _keep_sample(samples, drive, e, frame, gt, pred, score.scale, protocol, dynamic, masks)
            bar.update(len(batch))

    result = aggregate(scores, masks)
    result["_meta"] = {
        "chapter": chapter, "model": name, "family": model.family, "n_images": len(scores),
        "gt": cfg.gt, "synth_gt": masks,
        "input_offsets": list(offsets),
        **({"target_offset": target} if target else {}),   # forecasters only (the GT is of frame t + n)
        "protocol": {"min_depth": protocol.min_depth, "max_depth": protocol.max_depth, "crop": protocol.crop,
                     "median_scaling": protocol.median_scaling},
        "images_with_points": {k: sum(1 for s in scores if s.metrics.get(k)) for k in
                               ("all", *(MOTION_SUBSETS + CLASS_SUBSETS if masks else ()), *(r[0] for r in RANGES))},
        "ranges_m": {label: [lo, hi] for label, lo, hi, _ in RANGES},
        "notes": [] if masks else [NO_MASKS_NOTE],
    }
    paths = evaluation_paths(chapter, name, results)
    atomic_write_text(paths["per_image"], per_image_csv(scores))
    _write_samples(paths["samples"], samples, masks)
    atomic_write_json(paths["metrics"], result)  # last: its presence means the evaluation completed
    return result


PER_IMAGE_COLUMNS = ("item", "sequence", "frame", "side", "subset", "n_points", "scale", *METRIC_NAMES)


def per_image_csv(scores: Sequence[ImageScore]) -> str:
    """One row per image and subset with points (floats round-trip exact: ``depthcast.io.csv_text``)."""
    rows = [{"item": s.item, "sequence": s.extra.get("sequence", ""), "frame": s.extra.get("frame", ""),
             "side": s.extra.get("side", ""), "subset": subset, "n_points": s.counts[subset], "scale": s.scale,
             **{m: row[m] for m in METRIC_NAMES}}
            for s in scores for subset, row in s.metrics.items() if row]
    return csv_text(rows, PER_IMAGE_COLUMNS)


def _keep_sample(samples, drive, entry, frame, gt, pred, scale, protocol, dynamic, masks) -> None:
    """Keep one scored image for figures: ``frame`` is the scored frame (``t + n`` for a forecaster),
    ``items`` the test frame's split line."""
    if samples["gt"] and tuple(gt.shape) != samples["gt"][0].shape:
        return  # a sample set is one array per kind: keep the images of the first one's size
    samples["rgb"].append(drive.image(frame, entry.cam))
    scaled = (pred * scale).clamp(protocol.min_depth, protocol.max_depth)
    samples["pred"].append(scaled.numpy().astype(np.float16))
    samples["gt"].append(gt.numpy().astype(np.float16))
    samples["dynamic"].append(np.asarray(dynamic, dtype=bool) if masks else np.zeros(gt.shape, bool))
    samples["semantic"].append(synth_gt.read_semantic(drive.path, frame) if masks
                               else np.full(gt.shape, NO_SEMANTIC, np.uint8))
    samples.setdefault("items", []).append(item_id(entry))
    samples.setdefault("scale", []).append(scale)


def _write_samples(path: Path, samples: dict, masks: bool) -> None:
    """Depth maps as float16 (metres; 0 = no GT) to keep the file small enough to commit."""
    arrays = {k: np.stack(v) for k, v in samples.items() if v and k not in ("items", "scale")}
    arrays["items"] = np.array(samples.get("items", []), dtype=str)
    arrays["scale"] = np.array(samples.get("scale", []), dtype=np.float64)
    arrays["has_synth_gt"] = np.array(masks)
    write_npz(path, arrays)
