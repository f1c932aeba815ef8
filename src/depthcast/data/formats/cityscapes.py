"""Cityscapes: ``leftImg8bit``, ``gtFine``, ``disparity``, ``camera`` and ``leftImg8bit_sequence``.

Layout under ``root`` (``<stem>`` = ``<city>_<seq:06d>_<frame:06d>``)::

    leftImg8bit/<split>/<city>/<stem>_leftImg8bit.png            RGB uint8
    gtFine/<split>/<city>/<stem>_gtFine_labelIds.png             uint8 label ids (table below)
    gtFine/<split>/<city>/<stem>_gtFine_instanceIds.png          uint16, see below
    gtFine/<split>/<city>/<stem>_gtFine_color.png                RGB colours of the label ids
    gtFine/<split>/<city>/<stem>_gtFine_polygons.json            {"imgHeight", "imgWidth", "objects"}
    disparity/<split>/<city>/<stem>_disparity.png                uint16 p: d = (p - 1) / 256 px, p = 0 invalid
    camera/<split>/<city>/<stem>_camera.json                     {"extrinsic": {...}, "intrinsic": {...}}
    leftImg8bit_sequence/<split>/<city>/<stem>_leftImg8bit.png   neighbouring video frames

instanceIds: ``labelId`` for pixels of classes without instances (and for "group" regions of
instance classes), ``labelId * 1000 + k`` (k = 0, 1, ...) for instance k of an instance class.
In the real data the annotated frame is frame 19 of each 30-frame snippet of the sequence set.

Differences of our stand-in from the devkit's output, all invisible to readers: ``_color.png``
is RGB (the devkit writes RGBA with opaque alpha); ``_polygons.json`` is derived from the label
mask with ``cv2.findContours`` (outer contours only, so holes are lost and regions thinner than
3 contour points are dropped), where the real polygons are the human annotations the masks were
rasterised from; its objects carry ``label`` and ``polygon`` only.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from depthcast.data.formats.common import DatasetFormatError, read_png, require_dir, require_file, write_png
from depthcast.io import atomic_write_json

IGNORE = 255  # trainId of every class not used for training or evaluation
# instanceIds: labelId * INSTANCE_ID_BASE + k on instance k of a class with instances, labelId elsewhere;
# the synthetic drives' synth_gt instance maps use the same encoding (k = the track id)
INSTANCE_ID_BASE = 1000


class Label(NamedTuple):
    name: str
    id: int
    train_id: int
    category: str
    has_instances: bool
    ignore_in_eval: bool
    color: tuple[int, int, int]


# The official Cityscapes label table (cityscapesscripts/helpers/labels.py).
LABELS: tuple[Label, ...] = (
    Label("unlabeled", 0, 255, "void", False, True, (0, 0, 0)),
    Label("ego vehicle", 1, 255, "void", False, True, (0, 0, 0)),
    Label("rectification border", 2, 255, "void", False, True, (0, 0, 0)),
    Label("out of roi", 3, 255, "void", False, True, (0, 0, 0)),
    Label("static", 4, 255, "void", False, True, (0, 0, 0)),
    Label("dynamic", 5, 255, "void", False, True, (111, 74, 0)),
    Label("ground", 6, 255, "void", False, True, (81, 0, 81)),
    Label("road", 7, 0, "flat", False, False, (128, 64, 128)),
    Label("sidewalk", 8, 1, "flat", False, False, (244, 35, 232)),
    Label("parking", 9, 255, "flat", False, True, (250, 170, 160)),
    Label("rail track", 10, 255, "flat", False, True, (230, 150, 140)),
    Label("building", 11, 2, "construction", False, False, (70, 70, 70)),
    Label("wall", 12, 3, "construction", False, False, (102, 102, 156)),
    Label("fence", 13, 4, "construction", False, False, (190, 153, 153)),
    Label("guard rail", 14, 255, "construction", False, True, (180, 165, 180)),
    Label("bridge", 15, 255, "construction", False, True, (150, 100, 100)),
    Label("tunnel", 16, 255, "construction", False, True, (150, 120, 90)),
    Label("pole", 17, 5, "object", False, False, (153, 153, 153)),
    Label("polegroup", 18, 255, "object", False, True, (153, 153, 153)),
    Label("traffic light", 19, 6, "object", False, False, (250, 170, 30)),
    Label("traffic sign", 20, 7, "object", False, False, (220, 220, 0)),
    Label("vegetation", 21, 8, "nature", False, False, (107, 142, 35)),
    Label("terrain", 22, 9, "nature", False, False, (152, 251, 152)),
    Label("sky", 23, 10, "sky", False, False, (70, 130, 180)),
    Label("person", 24, 11, "human", True, False, (220, 20, 60)),
    Label("rider", 25, 12, "human", True, False, (255, 0, 0)),
    Label("car", 26, 13, "vehicle", True, False, (0, 0, 142)),
    Label("truck", 27, 14, "vehicle", True, False, (0, 0, 70)),
    Label("bus", 28, 15, "vehicle", True, False, (0, 60, 100)),
    Label("caravan", 29, 255, "vehicle", True, True, (0, 0, 90)),
    Label("trailer", 30, 255, "vehicle", True, True, (0, 0, 110)),
    Label("train", 31, 16, "vehicle", True, False, (0, 80, 100)),
    Label("motorcycle", 32, 17, "vehicle", True, False, (0, 0, 230)),
    Label("bicycle", 33, 18, "vehicle", True, False, (119, 11, 32)),
    Label("license plate", -1, -1, "vehicle", False, True, (0, 0, 142)),
)
LABEL_BY_ID = {lab.id: lab for lab in LABELS if lab.id >= 0}
TRAIN_LABELS: tuple[Label, ...] = tuple(sorted((lab for lab in LABELS if 0 <= lab.train_id < IGNORE),
                                               key=lambda lab: lab.train_id))
NUM_TRAIN_CLASSES = len(TRAIN_LABELS)  # 19
TRAIN_CLASS_NAMES: tuple[str, ...] = tuple(lab.name for lab in TRAIN_LABELS)

_ID_TO_TRAIN = np.full(256, IGNORE, np.uint8)
_ID_TO_COLOR = np.zeros((256, 3), np.uint8)
for _lab in LABEL_BY_ID.values():
    _ID_TO_TRAIN[_lab.id] = _lab.train_id if _lab.train_id >= 0 else IGNORE
    _ID_TO_COLOR[_lab.id] = _lab.color
_HAS_INSTANCES = np.array([LABEL_BY_ID[i].has_instances if i in LABEL_BY_ID else False for i in range(256)])
_TRAIN_TO_ID = np.full(256, -1, np.int16)
_TRAIN_TO_ID[IGNORE] = 0  # "unlabeled"
_TRAIN_TO_COLOR = np.zeros((256, 3), np.uint8)
for _lab in TRAIN_LABELS:
    _TRAIN_TO_ID[_lab.train_id] = _lab.id
    _TRAIN_TO_COLOR[_lab.train_id] = _lab.color

SPLITS = ("train", "val", "test", "train_extra")
ANNOTATED_FRAME = 19  # index of the annotated frame in each 30-frame sequence snippet
DISPARITY_SCALE = 256.0
_STEM_RE = re.compile(r"^(?P<city>[^_/]+)_(?P<seq>\d{6})_(?P<frame>\d{6})_leftImg8bit\.png$")
EXTRINSIC_KEYS = ("baseline", "pitch", "roll", "x", "y", "yaw", "z")
INTRINSIC_KEYS = ("fx", "fy", "u0", "v0")


def label_ids_to_train_ids(label_ids: np.ndarray) -> np.ndarray:
    """(H, W) integer label ids -> (H, W) uint8 trainIds (0..18, 255 = ignore)."""
    label_ids = np.asarray(label_ids)
    out = np.full(label_ids.shape, IGNORE, np.uint8)
    ok = (label_ids >= 0) & (label_ids < 256)
    out[ok] = _ID_TO_TRAIN[label_ids[ok]]
    return out


def train_ids_to_label_ids(train_ids: np.ndarray) -> np.ndarray:
    """(H, W) uint8 trainIds (255 = ignore -> 'unlabeled', id 0) -> (H, W) uint8 label ids."""
    train_ids = np.asarray(train_ids)
    if train_ids.dtype != np.uint8:
        raise ValueError(f"trainIds must be uint8, got {train_ids.dtype}")
    ids = _TRAIN_TO_ID[train_ids]
    if (ids < 0).any():
        bad = np.unique(train_ids[ids < 0])
        raise ValueError(f"not Cityscapes trainIds: {bad.tolist()} (valid: 0..{NUM_TRAIN_CLASSES - 1}, 255)")
    return ids.astype(np.uint8)


def train_ids_to_color(train_ids: np.ndarray) -> np.ndarray:
    """(H, W) trainIds -> (H, W, 3) uint8 RGB official colours (ignore and unknown ids black)."""
    return _TRAIN_TO_COLOR[np.asarray(train_ids).astype(np.uint8)]


def label_ids_to_color(label_ids: np.ndarray) -> np.ndarray:
    """(H, W) label ids -> (H, W, 3) uint8 RGB, as in ``_gtFine_color.png``."""
    return _ID_TO_COLOR[np.asarray(label_ids).astype(np.uint8)]


def instance_label_ids(instance_ids: np.ndarray) -> np.ndarray:
    """Label id of each pixel of an instanceIds image (id // 1000 for instances, else id)."""
    inst = np.asarray(instance_ids).astype(np.int64)
    return np.where(inst >= INSTANCE_ID_BASE, inst // INSTANCE_ID_BASE, inst)


def encode_instance_ids(train_ids: np.ndarray, instance_index: np.ndarray) -> np.ndarray:
    """Build a Cityscapes instanceIds image (H, W) uint16.

    ``instance_index`` (H, W) int: instance number k >= 0 of each pixel, < 0 for none; it counts
    only on pixels of classes with instances (person, rider, car, truck, bus, train, motorcycle,
    bicycle), which get ``labelId * 1000 + k``; every other pixel gets its labelId.
    """
    label_ids = train_ids_to_label_ids(train_ids).astype(np.int64)
    k = np.asarray(instance_index).astype(np.int64)
    if k.shape != label_ids.shape:
        raise ValueError(f"instance_index shape {k.shape} != train_ids shape {label_ids.shape}")
    if k.max(initial=-1) >= INSTANCE_ID_BASE:
        raise ValueError(f"at most {INSTANCE_ID_BASE} instances per class")
    use = _HAS_INSTANCES[label_ids] & (k >= 0)
    return np.where(use, label_ids * INSTANCE_ID_BASE + np.maximum(k, 0), label_ids).astype(np.uint16)


def make_camera(fx: float, fy: float, u0: float, v0: float, baseline: float, *, x: float = 0.0,
                y: float = 0.0, z: float = 0.0, pitch: float = 0.0, roll: float = 0.0,
                yaw: float = 0.0) -> dict:
    """A ``_camera.json`` dict: intrinsics in pixels, baseline and camera position in metres,
    angles in radians (camera relative to the vehicle frame)."""
    return {"extrinsic": {"baseline": baseline, "pitch": pitch, "roll": roll, "x": x, "y": y,
                          "yaw": yaw, "z": z},
            "intrinsic": {"fx": fx, "fy": fy, "u0": u0, "v0": v0}}


def _check_camera(camera: dict, where: str, error=ValueError) -> dict:
    try:
        ext, intr = camera["extrinsic"], camera["intrinsic"]
        out = {"extrinsic": {k: float(ext[k]) for k in EXTRINSIC_KEYS},
               "intrinsic": {k: float(intr[k]) for k in INTRINSIC_KEYS}}
    except (KeyError, TypeError, ValueError) as exc:
        raise error(f"{where}: camera needs extrinsic {EXTRINSIC_KEYS} and intrinsic {INTRINSIC_KEYS} "
                    f"({exc!r})") from None
    return out


def _stem(city: str, seq: int, frame: int) -> str:
    if not city or "_" in city or "/" in city:
        raise ValueError(f"Cityscapes city name must be non-empty without '_' or '/': {city!r}")
    if not (0 <= int(seq) <= 999999 and 0 <= int(frame) <= 999999):
        raise ValueError(f"Cityscapes seq/frame must be 0..999999: {seq}, {frame}")
    return f"{city}_{int(seq):06d}_{int(frame):06d}"


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"Cityscapes split must be one of {SPLITS}, got {split!r}")
    return split


def encode_disparity(disparity: np.ndarray) -> np.ndarray:
    """Disparity in pixels (0 / non-finite = invalid) -> uint16 p = d * 256 + 1 (0 = invalid)."""
    d = np.asarray(disparity, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    p = np.where(valid, np.round(d * DISPARITY_SCALE) + 1, 0)
    if p.max(initial=0) > np.iinfo(np.uint16).max:
        raise ValueError(f"disparity beyond {(np.iinfo(np.uint16).max - 1) / DISPARITY_SCALE:.2f} px cannot be stored")
    p = np.where(valid & (p < 2), 2, p)  # p = 1 decodes to d = 0; keep tiny disparities valid
    return p.astype(np.uint16)


def decode_disparity(raw: np.ndarray) -> np.ndarray:
    """uint16 disparity PNG values -> float32 disparity in pixels, 0 where invalid."""
    raw = np.asarray(raw).astype(np.float32)
    return np.where(raw > 0, (raw - 1.0) / DISPARITY_SCALE, 0.0).astype(np.float32)


def disparity_to_depth(disparity: np.ndarray, baseline: float, fx: float) -> np.ndarray:
    """depth (m) = baseline (m) * fx (px) / disparity (px), float32, 0 where disparity <= 0."""
    d = np.asarray(disparity, dtype=np.float64)
    with np.errstate(divide="ignore"):
        depth = np.where(d > 0, baseline * fx / np.where(d > 0, d, 1.0), 0.0)
    return depth.astype(np.float32)


def _polygons(label_ids: np.ndarray, instance_ids: np.ndarray) -> dict:
    """Polygons of every labelled region (outer contours of each label / instance mask)."""
    h, w = label_ids.shape
    objects = []
    for value in np.unique(instance_ids):
        value = int(value)
        lab = LABEL_BY_ID.get(value // INSTANCE_ID_BASE if value >= INSTANCE_ID_BASE else value)
        if lab is None or lab.id == 0:
            continue
        name = lab.name
        if lab.has_instances and value < INSTANCE_ID_BASE:
            name += "group"  # instance-class region not split into instances, as in the real data
        mask = (instance_ids == value).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for contour in contours:
            if len(contour) >= 3:
                objects.append({"label": name, "polygon": contour.reshape(-1, 2).tolist()})
    return {"imgHeight": int(h), "imgWidth": int(w), "objects": objects}


def write_sample(root: str | Path, split: str, city: str, seq: int, frame: int, image: np.ndarray,
                 train_ids: np.ndarray, instance_ids: np.ndarray | None = None,
                 disparity: np.ndarray | None = None, camera: dict | None = None) -> str:
    """Write one annotated frame; returns its stem ``<city>_<seq>_<frame>``.

    image (H, W, 3) uint8 RGB; train_ids (H, W) uint8 (255 = ignore, written as 'unlabeled');
    instance_ids (H, W) uint16 in Cityscapes encoding (see :func:`encode_instance_ids`) or None
    (no instances: instanceIds = labelIds); disparity (H, W) float32 pixels (0 = invalid) or None;
    camera a :func:`make_camera` dict or None.
    """
    root, split = Path(root), _check_split(split)
    stem = _stem(city, seq, frame)
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"Cityscapes image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    hw = image.shape[:2]
    train_ids = np.asarray(train_ids)
    if train_ids.shape != hw:
        raise ValueError(f"train_ids shape {train_ids.shape} != image {hw}")
    label_ids = train_ids_to_label_ids(train_ids)
    if instance_ids is None:
        instance_ids = label_ids.astype(np.uint16)
    else:
        instance_ids = np.asarray(instance_ids)
        if instance_ids.shape != hw or instance_ids.dtype != np.uint16:
            raise ValueError(f"instance_ids must be {hw} uint16, got {instance_ids.shape} {instance_ids.dtype}")
        if not np.array_equal(instance_label_ids(instance_ids), label_ids):
            raise ValueError("instance_ids disagree with train_ids (label id = instance id // 1000)")
    if disparity is not None:
        disparity = np.asarray(disparity)
        if disparity.shape != hw:
            raise ValueError(f"disparity shape {disparity.shape} != image {hw}")
    if camera is not None:
        camera = _check_camera(camera, stem)

    gt = root / "gtFine" / split / city
    write_png(root / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png", image)
    write_png(gt / f"{stem}_gtFine_labelIds.png", label_ids)
    write_png(gt / f"{stem}_gtFine_instanceIds.png", instance_ids)
    write_png(gt / f"{stem}_gtFine_color.png", label_ids_to_color(label_ids))
    atomic_write_json(gt / f"{stem}_gtFine_polygons.json", _polygons(label_ids, instance_ids))
    if disparity is not None:
        write_png(root / "disparity" / split / city / f"{stem}_disparity.png", encode_disparity(disparity))
    if camera is not None:
        atomic_write_json(root / "camera" / split / city / f"{stem}_camera.json", camera)
    return stem


def write_sequence_frame(root: str | Path, split: str, city: str, seq: int, frame: int,
                         image: np.ndarray) -> Path:
    """Write a video frame (H, W, 3) uint8 RGB to ``leftImg8bit_sequence``."""
    stem = _stem(city, seq, frame)
    return write_png(Path(root) / "leftImg8bit_sequence" / _check_split(split) / city / f"{stem}_leftImg8bit.png",
                     image)


class CityscapesWriter:
    """``write_sample`` / ``write_sequence_frame`` bound to one dataset root."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def write_sample(self, split: str, city: str, seq: int, frame: int, image, train_ids,
                     instance_ids=None, disparity=None, camera=None) -> str:
        return write_sample(self.root, split, city, seq, frame, image, train_ids, instance_ids, disparity, camera)

    def write_sequence_frame(self, split: str, city: str, seq: int, frame: int, image) -> Path:
        return write_sequence_frame(self.root, split, city, seq, frame, image)


@dataclass(frozen=True)
class CityscapesSample:
    city: str
    seq: int
    frame: int

    @property
    def stem(self) -> str:
        return f"{self.city}_{self.seq:06d}_{self.frame:06d}"


def _read_json(path: Path, what: str) -> dict:
    require_file(path, what)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise DatasetFormatError(f"{path}: expected a JSON object")
    return obj


def _read_rgb8(path: Path) -> np.ndarray:
    image = read_png(path, rgb=True)
    if image.dtype != np.uint8:
        raise DatasetFormatError(f"{path}: expected an 8-bit RGB image, got {image.dtype}")
    return image


class CityscapesReader:
    """The samples of one split: every ``leftImg8bit/<split>/<city>/*_leftImg8bit.png``, sorted."""

    def __init__(self, root: str | Path, split: str = "train"):
        self.root = Path(root)
        self.split = split
        images_dir = require_dir(self.root / "leftImg8bit" / split, "Cityscapes leftImg8bit split folder")
        samples = []
        for city_dir in sorted(p for p in images_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            for f in sorted(city_dir.glob("*_leftImg8bit.png")):
                if f.name.startswith("."):
                    continue
                m = _STEM_RE.match(f.name)
                if m is None or m["city"] != city_dir.name:
                    raise DatasetFormatError(f"{f}: not a Cityscapes name <city>_<seq:06d>_<frame:06d>_leftImg8bit.png")
                samples.append(CityscapesSample(m["city"], int(m["seq"]), int(m["frame"])))
        if not samples:
            raise DatasetFormatError(f"{images_dir}: no *_leftImg8bit.png images")
        self.samples: list[CityscapesSample] = samples

    def __len__(self) -> int:
        return len(self.samples)

    def _path(self, i: int, folder: str, suffix: str) -> Path:
        s = self.samples[i]
        return self.root / folder / self.split / s.city / f"{s.stem}_{suffix}"

    def image(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        return _read_rgb8(self._path(i, "leftImg8bit", "leftImg8bit.png"))

    def label_ids(self, i: int) -> np.ndarray:
        """(H, W) uint8 Cityscapes label ids."""
        path = self._path(i, "gtFine", "gtFine_labelIds.png")
        ids = read_png(path, rgb=False)
        if ids.dtype != np.uint8:
            raise DatasetFormatError(f"{path}: labelIds must be 8-bit, got {ids.dtype}")
        return ids

    def train_ids(self, i: int) -> np.ndarray:
        """(H, W) uint8 trainIds 0..18, 255 = ignore."""
        return label_ids_to_train_ids(self.label_ids(i))

    def instances(self, i: int) -> np.ndarray:
        """(H, W) uint16 instanceIds (labelId, or labelId * 1000 + k)."""
        return read_png(self._path(i, "gtFine", "gtFine_instanceIds.png"), rgb=False).astype(np.uint16, copy=False)

    def polygons(self, i: int) -> dict:
        return _read_json(self._path(i, "gtFine", "gtFine_polygons.json"), "Cityscapes polygons file")

    def disparity(self, i: int) -> np.ndarray:
        """(H, W) float32 disparity in pixels, 0 where invalid."""
        path = self._path(i, "disparity", "disparity.png")
        raw = read_png(path, rgb=False)
        if raw.dtype != np.uint16:
            raise DatasetFormatError(f"{path}: disparity must be 16-bit, got {raw.dtype}")
        return decode_disparity(raw)

    def camera(self, i: int) -> dict:
        """``{"extrinsic": {baseline, pitch, roll, x, y, yaw, z}, "intrinsic": {fx, fy, u0, v0}}``
        (metres, radians, pixels)."""
        path = self._path(i, "camera", "camera.json")
        return _check_camera(_read_json(path, "Cityscapes camera file"), str(path), DatasetFormatError)

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 metres = baseline * fx / disparity, 0 where the disparity is invalid."""
        cam = self.camera(i)
        return disparity_to_depth(self.disparity(i), cam["extrinsic"]["baseline"], cam["intrinsic"]["fx"])

    def sequence_frame(self, i: int, offset: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB video frame ``frame + offset`` of sample i's snippet."""
        s = self.samples[i]
        frame = s.frame + int(offset)
        if not 0 <= frame <= 999999:
            raise DatasetFormatError(f"{s.stem}: sequence frame {frame} out of range")
        path = (self.root / "leftImg8bit_sequence" / self.split / s.city
                / f"{s.city}_{s.seq:06d}_{frame:06d}_leftImg8bit.png")
        return _read_rgb8(path)
