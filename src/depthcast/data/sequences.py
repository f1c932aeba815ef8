"""Snippets of frames for the depth chapters (4, 5, 6), and augmentation shared across a snippet.

A *snippet* is the set of frames one training/evaluation sample needs around a centre frame ``t``:
the frames fed to the network (``inputs``), the frames whose depth/pose is predicted
(``targets``), and, per target, the frames warped into it for the photometric loss
(``sources``). All are offsets relative to ``t``. :class:`SnippetSpec` describes one such
layout; :data:`CH4`, :func:`ch5` / :data:`CH5_SHORT` / :data:`CH5_MID` and :data:`CH6` are the
thesis's.

Sample layout returned by :class:`SnippetDataset` (``T = len(spec.offsets)``, frames in the
order of ``spec.offsets``, so frame ``t+o`` is at position ``spec.position(o)``):

================  ==========================  ===============================================
key               shape / type                what
================  ==========================  ===============================================
``image``         float32 (T, 3, H, W)        RGB in [0, 1] (uint8 / 255); never jittered
``image_aug``     float32 (T, 3, H, W)        colour-jittered copy (only when augmenting)
(H, W) map keys   (T, 1, H, W)                e.g. ``depth`` (float32), ``mask`` (int64);
                                              a channel axis so maps line up with the
                                              network's (B, 1, H, W) depth outputs
4x4 keys          float32 (T, 4, 4)           e.g. ``pose``; any 4x4 array is a pose
``K``             float32 (3, 3)              per-sequence intrinsics in pixels, taken once
``offsets``       int64 (T,)                  ``spec.offsets``
``sequence``      str                         sequence name
``frame``         int                         centre frame ``t``
``flipped``       bool tensor ()              only when augmenting
``stereo_image``  float32 (n, 3, H, W)        with ``spec.stereo``: each target's frame from the
                                              rig's other camera (n = len(spec.targets))
``stereo_T``      float32 (n, 4, 4)           with ``spec.stereo``: the known target-to-source
                                              pose of that frame (rectified rig: a pure
                                              translation by the baseline, from the calib)
other numbers     stacked as given (T, ...)   e.g. timestamps; not touched by augmentation
other objects     list of T values            e.g. a ``stereo_side`` string
================  ==========================  ===============================================

Any other (H, W, C) array raises: a vector field such as optical flow would need its sign
changed by a flip, which this module does not guess. Frames must not be 4x4 pixels (a 4x4
array is read as a pose).

Geometry conventions (shared with ``depthcast.geometry``): camera frame x right, y down,
z forward; pixel index u is the centre of column u, so a horizontal mirror maps
u -> W - 1 - u.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from depthcast.errors import UserError

__all__ = [
    "CH4",
    "CH5_HORIZONS",
    "CH5_MID",
    "CH5_SHORT",
    "CH6",
    "CH6_TARGETS",
    "AugmentParams",
    "SnippetAugment",
    "SnippetDataset",
    "SnippetError",
    "SnippetSpec",
    "build_index",
    "ch5",
    "ch6",
    "context_offsets",
    "flip_intrinsics",
    "flip_pose",
    "neighbour_sources",
    "snippet_seed",
    "stack_frames",
    "stack_stereo",
    "valid_centres",
]


class SnippetError(UserError, ValueError):
    """A snippet spec, index or frame dict is inconsistent (one-line message naming it).

    A ``ValueError`` for library callers and a :class:`~depthcast.errors.UserError` so that the
    CLI reports it in one line.
    """


# --------------------------------------------------------------------------------------------
# Specs
# --------------------------------------------------------------------------------------------


def _as_offset(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise SnippetError(f"{what}: offsets must be integers, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise SnippetError(f"{what}: offsets must be integers, got {value!r}") from None


def _offset_tuple(values: Iterable[Any], what: str) -> tuple[int, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise SnippetError(f"{what}: expected a sequence of integer offsets, got {values!r}")
    out = tuple(_as_offset(v, what) for v in values)
    if not out:
        raise SnippetError(f"{what}: must not be empty")
    dup = sorted({o for o in out if out.count(o) > 1})
    if dup:
        raise SnippetError(f"{what}: duplicate offsets {dup}")
    return out


@dataclass(frozen=True)
class SnippetSpec:
    """Which frames around a centre ``t`` a sample uses, as offsets relative to ``t``.

    ``inputs``: fed to the network; ``targets``: whose depth (and pose) is predicted;
    ``sources``: target offset -> offsets warped into that target for the photometric loss.
    Every target has a non-empty source tuple, no target is its own source, and sources are
    given for targets only. Inputs and targets may overlap (e.g. depth at ``t`` from ``t``).

    Context frames: ``inputs`` may hold ``k`` past frames (:func:`context_offsets`; thesis ch5/ch6
    k = 4: ``(-3, -2, -1, 0)``); frames without that much past drop out of the index.
    ``stereo``: each target also has its frame from the stereo rig's other camera as a source,
    with the known extrinsics (thesis ch6's stereo-trained variant); the dataset then needs a
    ``load_stereo`` loader and samples carry ``stereo_image`` / ``stereo_T`` (module table).
    """

    name: str
    inputs: tuple[int, ...]
    targets: tuple[int, ...]
    sources: Mapping[int, tuple[int, ...]]
    stereo: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SnippetError(f"SnippetSpec: name must be a non-empty string, got {self.name!r}")
        where = f"SnippetSpec {self.name!r}"
        inputs = _offset_tuple(self.inputs, f"{where}: inputs")
        targets = _offset_tuple(self.targets, f"{where}: targets")
        if not isinstance(self.sources, Mapping):
            raise SnippetError(f"{where}: sources must map each target offset to its source offsets")
        sources: dict[int, tuple[int, ...]] = {}
        for key, srcs in self.sources.items():
            tgt = _as_offset(key, f"{where}: sources key")
            if tgt in sources:
                raise SnippetError(f"{where}: sources lists target {tgt} twice")
            srcs = _offset_tuple(srcs, f"{where}: sources of target {tgt}")
            if tgt in srcs:
                raise SnippetError(f"{where}: target {tgt} is listed among its own sources {srcs}")
            sources[tgt] = srcs
        missing = [t for t in targets if t not in sources]
        if missing:
            raise SnippetError(f"{where}: targets {missing} have no sources")
        extra = sorted(set(sources) - set(targets))
        if extra:
            raise SnippetError(f"{where}: sources given for {extra}, which are not targets {targets}")
        if not isinstance(self.stereo, bool):
            raise SnippetError(f"{where}: stereo must be true or false, got {self.stereo!r}")
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "targets", targets)
        # Read-only and in target order, so that equal specs compare and print alike.
        object.__setattr__(self, "sources", MappingProxyType({t: sources[t] for t in targets}))

    def __hash__(self) -> int:  # the mapping field is not hashable by itself
        return hash((self.name, self.inputs, self.targets, tuple(self.sources.items()), self.stereo))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SnippetSpec):
            return NotImplemented
        return (self.name, self.inputs, self.targets, dict(self.sources), self.stereo) == (
            other.name,
            other.inputs,
            other.targets,
            dict(other.sources),
            other.stereo,
        )

    def __repr__(self) -> str:
        return (
            f"SnippetSpec(name={self.name!r}, inputs={self.inputs}, targets={self.targets}, "
            f"sources={dict(self.sources)}{', stereo=True' if self.stereo else ''})"
        )

    @property
    def offsets(self) -> tuple[int, ...]:
        """Sorted union of inputs, targets and sources: the frames a sample loads, in order."""
        return tuple(sorted(set(self.inputs).union(self.targets, *self.sources.values())))

    def position(self, offset: int) -> int:
        """Index along the T axis of a sample of the frame at ``t + offset``."""
        try:
            return self.offsets.index(offset)
        except ValueError:
            raise SnippetError(f"SnippetSpec {self.name!r}: offset {offset} is not in {self.offsets}") from None

    @property
    def input_positions(self) -> tuple[int, ...]:
        return tuple(self.position(o) for o in self.inputs)

    @property
    def target_positions(self) -> tuple[int, ...]:
        return tuple(self.position(o) for o in self.targets)

    def source_positions(self, target: int) -> tuple[int, ...]:
        if target not in self.sources:
            raise SnippetError(f"SnippetSpec {self.name!r}: {target} is not a target {self.targets}")
        return tuple(self.position(o) for o in self.sources[target])


def context_offsets(k: int) -> tuple[int, ...]:
    """The ``k`` context frames ending at ``t``: (-(k-1), ..., 0)."""
    k = _as_offset(k, "context length")
    if k < 1:
        raise SnippetError(f"context length must be >= 1, got {k}")
    return tuple(range(-(k - 1), 1))


def neighbour_sources(targets: Iterable[int], steps: Sequence[int] = (-1, 1)) -> dict[int, tuple[int, ...]]:
    """Each target warped from ``target + s`` for s in ``steps`` (default its ±1 neighbours)."""
    return {int(t): tuple(int(t) + int(s) for s in steps) for t in targets}


# Chapter 4 (thesis "Image-to-depth inference", sec. Experiments/Setup, line 1247: "Two source
# images I_{t-1} and I_{t+1} are used"; ego-pose branch, line 1196: pose "predicted for t-1 and
# t+1"). Depth from I_t alone (Monodepth2-style). The instance model also feeds the source frames
# to its two pose heads (fig:iros_architecture caption); those are the sources below, so a
# consumer builds the pose-head input from ``targets`` + ``sources``.
CH4 = SnippetSpec("ch4", inputs=(0,), targets=(0,), sources={0: (-1, 1)})

# Chapter 5 horizons (sec:icpr-exp "Setting", line 1501): n = 5 (0.5 s) and n = 10 (1.0 s).
CH5_HORIZONS: tuple[int, ...] = (5, 10)


def ch5(n: int, *, context: int = 4, sources: Sequence[int] = (0,)) -> SnippetSpec:
    """Chapter 5 forecasting: context t-(k-1)..t in, D(t+n) and the pose t -> t+n forecast.

    Thesis: k = 4 context frames (line 1501; fig:icpr_architecture caption, line 1401; note
    line 1444 writes f_{t-4:t}, which we read as the same 4 frames, t-3..t); the target is
    I_{t+n} (sec:formulation, eq:problem_formulation, line 1408: forecast D_{t+n} and
    ^{t+n}T_t "given only the context frames"). The photometric loss reconstructs I_{t+n}
    from the *last context frame* I_t with the forecast depth and pose: the auto-mask
    (sec:objetives, lines 1476–1478) compares pe(I_{t+n}, Î_{t+n}) with pe(I_{t+n}, I_t),
    "the original unwarped image I_t", i.e. I_t is the source. The thesis does *not* warp
    t+n from t+n±1 in chapter 5 (that is chapter 6's loss). ``sources`` (offsets relative to
    t) lets an ablation choose otherwise, e.g. ``sources=(n - 1, n + 1)``.
    """
    n = _as_offset(n, "ch5 horizon n")
    if n < 1:
        raise SnippetError(f"ch5: the forecast horizon n must be >= 1, got {n}")
    return SnippetSpec(f"ch5_n{n}", inputs=context_offsets(context), targets=(n,), sources={n: tuple(sources)})


CH5_SHORT = ch5(5)
CH5_MID = ch5(10)

# Chapter 6 targets (sec:new-method, line 1747: "tgt = {0,1,3,5}"; decoder outputs
# D_t, D_{t+1}, D_{t+3}, D_{t+5}).
CH6_TARGETS: tuple[int, ...] = (0, 1, 3, 5)


def ch6(targets: Sequence[int] = CH6_TARGETS, *, context: int = 4) -> SnippetSpec:
    """Chapter 6 STDepthFormer: context t-3..t in, depth at each target, each warped from ±1.

    Thesis: k = 4 context images (line 1747; the likelihood on line 1790 writes
    I_{t-4:t+6}, the span of context plus sources, with the same off-by-one as line 1444);
    targets {0, 1, 3, 5} (line 1747); the pose network takes the triplet (tgt-1, tgt, tgt+1)
    (lines 1747, 1781) and Î_{tgt±1 -> tgt} is "reconstructed from two views: I_{tgt-1} and
    I_{tgt+1}" (line 1799; example for I_{t+1} on line 1818). Offsets: -3..6.
    """
    targets = tuple(targets)
    name = "ch6" if (targets, context) == (CH6_TARGETS, 4) else f"ch6_k{context}_t{'_'.join(map(str, targets))}"
    return SnippetSpec(name, inputs=context_offsets(context), targets=targets, sources=neighbour_sources(targets))


CH6 = ch6()


# --------------------------------------------------------------------------------------------
# Centre selection
# --------------------------------------------------------------------------------------------


def _frame_set(frames: Iterable[Any], what: str) -> set[int]:
    if isinstance(frames, (str, bytes)) or not isinstance(frames, Iterable):
        raise SnippetError(f"{what}: expected a sequence of frame numbers, got {frames!r}")
    out = set()
    for f in frames:
        if isinstance(f, bool):
            raise SnippetError(f"{what}: frame numbers must be integers, got {f!r}")
        try:
            out.add(operator.index(f))
        except TypeError:
            raise SnippetError(f"{what}: frame numbers must be integers, got {f!r}") from None
    return out


def valid_centres(
    available_frames: Iterable[int], spec: SnippetSpec, candidates: Iterable[int] | None = None
) -> list[int]:
    """Centres ``t`` (ascending, unique) such that ``t + o`` is available for every o in spec.offsets.

    Frames without enough context (sequence starts/ends, gaps) are excluded, as the thesis does
    (ch5 Setting, line 1490). ``candidates`` restricts the centres (a Zhou-style train list
    without static frames, an Eigen-style test list), while the neighbours may be any available
    frame. Without candidates every available frame is a candidate.
    """
    available = _frame_set(available_frames, "available frames")
    pool = available if candidates is None else _frame_set(candidates, "candidate centres")
    offsets = spec.offsets
    return sorted(t for t in pool if all(t + o in available for o in offsets))


def build_index(
    sequences: Mapping[str, Iterable[int]],
    spec: SnippetSpec,
    candidates: Mapping[str, Iterable[int]] | None = None,
) -> list[tuple[str, int]]:
    """(sequence, centre) pairs over many sequences: sequences by sorted name, centres ascending.

    With ``candidates``, a sequence absent from it contributes nothing (the list restricts);
    a candidate sequence absent from ``sequences`` is an error (e.g. a split file naming a drive
    that is not on disk). Treat each camera of a stereo rig as its own sequence name
    (e.g. ``".../image_02"``), so a split's ``l``/``r`` column selects the sequence.
    """
    if candidates is not None:
        unknown = sorted(set(candidates) - set(sequences))
        if unknown:
            shown = ", ".join(map(repr, unknown[:3])) + (" ..." if len(unknown) > 3 else "")
            raise SnippetError(f"candidate list names {len(unknown)} sequence(s) not available: {shown}")
    index: list[tuple[str, int]] = []
    for name in sorted(sequences):
        if candidates is not None and name not in candidates:
            continue
        cands = None if candidates is None else candidates[name]
        index.extend((name, t) for t in valid_centres(sequences[name], spec, cands))
    return index


# --------------------------------------------------------------------------------------------
# Stacking frames into a sample
# --------------------------------------------------------------------------------------------


def _to_tensor(value: Any) -> torch.Tensor | None:
    """An array-like as a tensor (sharing memory where possible), or None for other objects."""
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, np.generic):
        value = np.asarray(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            return None
        value = np.ascontiguousarray(value)
        return torch.from_numpy(value if value.flags.writeable else value.copy())
    if isinstance(value, (bool, int, float)):
        return torch.as_tensor(value)
    return None


def _map_dtype(x: torch.Tensor) -> torch.Tensor:
    if x.is_floating_point():
        return x.to(torch.float32)
    if x.dtype in (torch.bool, torch.uint8):
        return x
    return x.to(torch.int64)


def stack_frames(frames: Sequence[Mapping[str, Any]], spec: SnippetSpec, sequence: str, frame: int) -> dict[str, Any]:
    """Stack per-frame dicts (in ``spec.offsets`` order) into one sample; see the module table."""
    where = f"{sequence} frame {frame}"
    if len(frames) != len(spec.offsets):
        raise SnippetError(f"{where}: {len(frames)} frames for {len(spec.offsets)} offsets")
    keys = list(frames[0].keys())
    for o, fr in zip(spec.offsets, frames):
        if set(fr.keys()) != set(keys):
            raise SnippetError(
                f"{where}: frame {frame + o} has keys {sorted(fr.keys())}, frame {frame + spec.offsets[0]} "
                f"has {sorted(keys)}"
            )
    if "image" not in frames[0]:
        raise SnippetError(f"{where}: the frame dict has no 'image'")
    image0 = _to_tensor(frames[0]["image"])
    if image0 is None or image0.ndim != 3 or image0.shape[2] != 3:
        shape = None if image0 is None else tuple(image0.shape)
        raise SnippetError(f"{where}: 'image' must be an (H, W, 3) array, got shape {shape}")
    hw = tuple(image0.shape[:2])

    sample: dict[str, Any] = {}
    for key in keys:
        values = [fr[key] for fr in frames]
        if key == "K":
            k0 = _to_tensor(values[0])
            if k0 is None or tuple(k0.shape) != (3, 3):
                raise SnippetError(f"{where}: 'K' must be 3x3, got {getattr(values[0], 'shape', values[0])!r}")
            k0 = k0.to(torch.float64)
            for o, v in zip(spec.offsets, values):
                kv = _to_tensor(v)
                if kv is None or kv.shape != k0.shape or not torch.allclose(kv.to(torch.float64), k0, atol=1e-6):
                    first = frame + spec.offsets[0]
                    raise SnippetError(f"{where}: 'K' of frame {frame + o} differs from frame {first}")
            sample["K"] = k0.to(torch.float32).clone()
            continue
        tensors = [_to_tensor(v) for v in values]
        if any(t is None for t in tensors):
            sample[key] = list(values)  # strings and other objects, e.g. a stereo side
            continue
        shapes = {tuple(t.shape) for t in tensors}
        if len(shapes) != 1:
            raise SnippetError(f"{where}: key {key!r} has different shapes across frames: {sorted(shapes)}")
        shape = shapes.pop()
        x = torch.stack(tensors)
        if len(shape) == 3 and shape[:2] == hw and shape[2] == 3:  # image, channels last
            if x.dtype == torch.uint8:
                x = x.permute(0, 3, 1, 2).to(torch.float32) / 255.0
            elif x.is_floating_point():
                x = x.permute(0, 3, 1, 2).to(torch.float32)
            else:
                raise SnippetError(f"{where}: image key {key!r} must be uint8 or float in [0, 1], got {x.dtype}")
            sample[key] = x.contiguous()
        elif shape == (4, 4) and hw != (4, 4):  # pose
            sample[key] = x.to(torch.float32)
        elif len(shape) == 2 and shape == hw:  # map
            sample[key] = _map_dtype(x).unsqueeze(1).contiguous()
        elif len(shape) >= 2 and shape[:2] == hw:
            raise SnippetError(
                f"{where}: key {key!r} has spatial shape {shape}; only (H, W, 3) images and (H, W) maps are "
                "supported (a flip would not know how to transform it)"
            )
        else:
            sample[key] = x
    sample["offsets"] = torch.tensor(spec.offsets, dtype=torch.int64)
    sample["sequence"] = sequence
    sample["frame"] = int(frame)
    return sample


def stack_stereo(views: Sequence[Mapping[str, Any]], hw: tuple[int, int], where: str) -> dict[str, torch.Tensor]:
    """``stereo_image`` (n, 3, H, W) float in [0, 1] and ``stereo_T`` (n, 4, 4) from the targets'
    other-camera views (``{"image": (H, W, 3) uint8, "T_source_target": 4x4}``)."""
    images, poses = [], []
    for view in views:
        image, T = _to_tensor(view.get("image")), _to_tensor(view.get("T_source_target"))
        if image is None or image.ndim != 3 or tuple(image.shape) != (*hw, 3) or image.dtype != torch.uint8:
            raise SnippetError(f"{where}: the stereo view's 'image' must be ({hw[0]}, {hw[1]}, 3) uint8, got "
                               f"{None if image is None else (tuple(image.shape), image.dtype)}")
        if T is None or tuple(T.shape) != (4, 4):
            raise SnippetError(f"{where}: the stereo view's 'T_source_target' must be 4x4")
        images.append(image.permute(2, 0, 1).to(torch.float32) / 255.0)
        poses.append(T.to(torch.float32))
    return {"stereo_image": torch.stack(images).contiguous(), "stereo_T": torch.stack(poses)}


def _layout(sample: Mapping[str, Any]) -> tuple[list[str], list[str], list[str]]:
    """Image, map and pose keys of a stacked sample (unambiguous by rank: 4-D C=3, 4-D C=1, 3-D 4x4)."""
    tensors = {
        k: v
        for k, v in sample.items()
        if isinstance(v, torch.Tensor) and k not in ("K", "offsets", "flipped") and not k.endswith("_aug")
    }
    images = [k for k, v in tensors.items() if v.ndim == 4 and v.shape[1] == 3 and v.is_floating_point()]
    hw = tuple(tensors[images[0]].shape[-2:]) if images else None
    maps = [k for k, v in tensors.items() if v.ndim == 4 and v.shape[1] == 1 and tuple(v.shape[-2:]) == hw]
    poses = [k for k, v in tensors.items() if v.ndim == 3 and tuple(v.shape[1:]) == (4, 4)]
    return images, maps, poses


# --------------------------------------------------------------------------------------------
# Augmentation
# --------------------------------------------------------------------------------------------

_FLIP_SIGNS = torch.tensor([-1.0, 1.0, 1.0, 1.0])
_POSE_FLIP = _FLIP_SIGNS[:, None] * _FLIP_SIGNS[None, :]  # F @ T @ F == T * outer(f, f)
JITTER_OPS = ("brightness", "contrast", "saturation", "hue")


def flip_pose(pose: torch.Tensor) -> torch.Tensor:
    """Mirror 4x4 rigid transforms (..., 4, 4) across the camera's x = 0 plane: F·T·F, F = diag(-1, 1, 1, 1).

    Valid for camera-to-world, world-to-camera and relative poses alike (F is its own inverse);
    a left->right stereo extrinsic gets its baseline negated, as monodepth2's ``baseline_sign``.
    """
    return pose * _POSE_FLIP.to(pose.dtype)


def flip_intrinsics(K: torch.Tensor, width: int) -> torch.Tensor:
    """Intrinsics of the mirrored image: cx' = W - 1 - cx (pixel-centre convention), skew negated."""
    K = K.clone()
    K[..., 0, 2] = (width - 1) - K[..., 0, 2]
    K[..., 0, 1] = -K[..., 0, 1]
    return K


@dataclass(frozen=True)
class AugmentParams:
    """One snippet's draw: applied identically to every frame."""

    flip: bool
    jitter: bool
    order: tuple[int, ...]  # permutation of range(4), indices into JITTER_OPS
    brightness: float
    contrast: float
    saturation: float
    hue: float


class SnippetAugment:
    """Horizontal flip and colour jitter with one draw per snippet (monodepth2's augmentation).

    Defaults follow the thesis (flip p = 0.5, colour jitter p = 1: lines 1247, 1500, 1840) and
    monodepth2's jitter ranges (brightness/contrast/saturation 0.2, hue 0.1). Monodepth2 itself
    jitters with p = 0.5; pass ``jitter_p=0.5`` for that.

    The jitter factors are drawn like torchvision's ColorJitter (factor ~ U[max(0, 1-b), 1+b],
    hue ~ U[-h, h]) and the four ops applied in one random order, with torchvision's v2
    functional ops on the whole (T, 3, H, W) stack: same factors for every frame; contrast uses
    each frame's own mean grey level, as a per-frame ColorJitter with fixed factors would.
    Jitter writes ``<key>_aug`` for each image key; ``<key>`` stays un-jittered for the
    photometric loss. Both are flipped.

    A flip mirrors every image and (T, 1, H, W) map (an exact index reversal, so integer maps
    keep their values, as nearest-neighbour resampling would), sets cx' = W - 1 - cx in ``K``,
    and mirrors every (T, 4, 4) pose by F·T·F. Stereo: mirroring swaps the roles of the left and
    right cameras. A 4x4 stereo extrinsic stored as a frame key is mirrored like a pose, which
    negates its baseline (monodepth2 negates ``baseline_sign``); a ``stereo_side`` string is left
    as loaded, and the sample's ``flipped`` flag tells a consumer to swap it. ``on_flip``
    (sample -> sample, picklable for DataLoader workers) is a hook for anything else a flip
    must change.
    """

    def __init__(
        self,
        flip_p: float = 0.5,
        brightness: float = 0.2,
        contrast: float = 0.2,
        saturation: float = 0.2,
        hue: float = 0.1,
        jitter_p: float = 1.0,
        on_flip: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    ) -> None:
        for name, p in (("flip_p", flip_p), ("jitter_p", jitter_p)):
            if not 0.0 <= p <= 1.0:
                raise SnippetError(f"SnippetAugment: {name} must be in [0, 1], got {p}")
        for name, v in (("brightness", brightness), ("contrast", contrast), ("saturation", saturation)):
            if v < 0:
                raise SnippetError(f"SnippetAugment: {name} must be >= 0, got {v}")
        if not 0.0 <= hue <= 0.5:
            raise SnippetError(f"SnippetAugment: hue must be in [0, 0.5], got {hue}")
        self.flip_p, self.jitter_p = float(flip_p), float(jitter_p)
        self.brightness, self.contrast, self.saturation, self.hue = map(float, (brightness, contrast, saturation, hue))
        self.on_flip = on_flip

    def __repr__(self) -> str:
        return (
            f"SnippetAugment(flip_p={self.flip_p}, brightness={self.brightness}, contrast={self.contrast}, "
            f"saturation={self.saturation}, hue={self.hue}, jitter_p={self.jitter_p})"
        )

    def draw(self, generator: torch.Generator) -> AugmentParams:
        """Draw one snippet's parameters; always consumes the same amount of randomness."""
        u = torch.rand(6, generator=generator, dtype=torch.float64).tolist()
        order = tuple(torch.randperm(4, generator=generator).tolist())

        def factor(width: float, x: float) -> float:
            lo, hi = max(0.0, 1.0 - width), 1.0 + width
            return lo + (hi - lo) * x

        return AugmentParams(
            flip=u[0] < self.flip_p,
            jitter=u[1] < self.jitter_p,
            order=order,
            brightness=factor(self.brightness, u[2]),
            contrast=factor(self.contrast, u[3]),
            saturation=factor(self.saturation, u[4]),
            hue=-self.hue + 2.0 * self.hue * u[5],
        )

    def jitter(self, images: torch.Tensor, params: AugmentParams) -> torch.Tensor:
        """Colour-jitter float images (..., 3, H, W) in [0, 1] with ``params`` (identity if not params.jitter)."""
        if not params.jitter:
            return images.clone()
        # imported here: torchvision costs ~1.6 s at import, and most readers of this module never jitter
        from torchvision.transforms.v2 import functional as TF

        ops = {
            0: (TF.adjust_brightness, params.brightness),
            1: (TF.adjust_contrast, params.contrast),
            2: (TF.adjust_saturation, params.saturation),
            3: (TF.adjust_hue, params.hue),
        }
        out = images
        for i in params.order:
            fn, value = ops[i]
            out = fn(out, value)
        return out.clamp(0.0, 1.0)

    def apply(self, sample: Mapping[str, Any], params: AugmentParams) -> dict[str, Any]:
        """Apply one draw to a stacked sample (see the module table); returns a new dict."""
        out = dict(sample)
        images, maps, poses = _layout(out)
        if not images:
            raise SnippetError("SnippetAugment: the sample has no (T, 3, H, W) image")
        if params.flip:
            width = out[images[0]].shape[-1]
            for key in images + maps:
                out[key] = out[key].flip(-1)
            for key in poses:
                out[key] = flip_pose(out[key])
            if "K" in out:
                out["K"] = flip_intrinsics(out["K"], width)
            if self.on_flip is not None:
                out = dict(self.on_flip(out))
        for key in images:
            out[f"{key}_aug"] = self.jitter(out[key], params)
        out["flipped"] = torch.tensor(params.flip)
        return out

    def __call__(self, sample: Mapping[str, Any], generator: torch.Generator) -> dict[str, Any]:
        return self.apply(sample, self.draw(generator))


# --------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------


def snippet_seed(seed: int, epoch: int, index: int) -> int:
    """A 63-bit seed for sample ``index`` of ``epoch`` (numpy SeedSequence mixing, so nearby
    triples give unrelated streams)."""
    for name, v in (("seed", seed), ("epoch", epoch), ("index", index)):
        if isinstance(v, bool) or not hasattr(v, "__index__") or operator.index(v) < 0:
            raise SnippetError(f"snippet seed: {name} must be a non-negative integer, got {v!r}")
    lo, hi = np.random.SeedSequence([int(seed), int(epoch), int(index)]).generate_state(2, dtype=np.uint32)
    return ((int(hi) << 32) | int(lo)) & ((1 << 63) - 1)


FrameLoader = Callable[[str, int], Mapping[str, Any]]


class SnippetDataset(Dataset):
    """Samples of ``spec.offsets`` frames around each (sequence, centre) of ``index``.

    ``load_frame(sequence, frame)`` returns one frame's dict (``image`` (H, W, 3) uint8,
    optionally ``depth`` (H, W) float, integer masks, ``pose`` 4x4, per-sequence ``K`` 3x3, ...);
    ``augment(sample, generator)`` (e.g. :class:`SnippetAugment`) gets a ``torch.Generator``
    seeded from (seed, epoch, index) only, so a sample's draw does not depend on the DataLoader's
    worker count, the order samples are read in, or the global RNG. Call :meth:`set_epoch` before
    each epoch's iterator is created; with ``persistent_workers=True`` the workers keep the epoch
    they were started with, so do not combine the two.

    ``load_stereo(sequence, frame)`` (needed when ``spec.stereo``) returns the frame's view from the
    rig's other camera: ``{"image": (H, W, 3) uint8, "T_source_target": 4x4}`` (e.g.
    :meth:`depthcast.data.kitti_frames.KittiFrames.stereo`).
    """

    def __init__(
        self,
        index: Sequence[tuple[str, int]],
        spec: SnippetSpec,
        load_frame: FrameLoader,
        augment: Callable[[Mapping[str, Any], torch.Generator], Mapping[str, Any]] | None = None,
        seed: int = 0,
        load_stereo: FrameLoader | None = None,
    ) -> None:
        if not isinstance(spec, SnippetSpec):
            raise SnippetError(f"SnippetDataset: spec must be a SnippetSpec, got {type(spec).__name__}")
        if spec.stereo and load_stereo is None:
            raise SnippetError(f"SnippetDataset: snippet {spec.name!r} has stereo sources but no load_stereo was given")
        self.load_stereo = load_stereo
        self.index = [(str(s), operator.index(t)) for s, t in index]
        self.spec = spec
        self.load_frame = load_frame
        self.augment = augment
        snippet_seed(seed, 0, 0)  # validates
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        snippet_seed(self.seed, epoch, 0)  # validates
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.index)

    def _normalise(self, i: int) -> int:
        i = operator.index(i)
        n = len(self.index)
        if not -n <= i < n:
            raise IndexError(f"snippet index {i} out of range for {n} samples")
        return i % n

    def generator(self, i: int) -> torch.Generator:
        """The generator sample ``i`` draws its augmentation from at the current epoch."""
        return torch.Generator().manual_seed(snippet_seed(self.seed, self.epoch, self._normalise(i)))

    def __getitem__(self, i: int) -> dict[str, Any]:
        i = self._normalise(i)
        sequence, centre = self.index[i]
        frames = [self.load_frame(sequence, centre + o) for o in self.spec.offsets]
        sample = stack_frames(frames, self.spec, sequence, centre)
        if self.spec.stereo:
            sample.update(stack_stereo([self.load_stereo(sequence, centre + o) for o in self.spec.targets],
                                       tuple(sample["image"].shape[-2:]), f"{sequence} frame {centre}"))
        if self.augment is not None:
            sample = dict(self.augment(sample, self.generator(i)))
        return sample
