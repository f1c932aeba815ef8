"""Depth during training, and the single-frame depth predictor of every family with ``depth_outputs``."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from depthcast.config import Params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, parse_sequence, split_index
from depthcast.data.sequences import SnippetSpec
from depthcast.metrics.depth import EvalProtocol, evaluate_image

#: the frames around a validation frame that must exist (those of the chapter-4 snippets), so
#: that every family validates on the same frames
VALIDATION_NEIGHBOURS = (-1, 1)


Predictor = Callable[..., torch.Tensor]
_PREDICTORS: dict[type, Callable[..., tuple[Predictor, tuple[int, ...]]]] = {}


def register_predictor(model_class: type[nn.Module]):
    """Decorator: ``fn(model, intrinsics) -> (predict, input_offsets)`` is the evaluation predictor of
    ``model_class`` (default for every family: :func:`depth_predictor`, single frame)."""
    def register(fn):
        _PREDICTORS[model_class] = fn
        return fn
    return register


def family_predictor(model: nn.Module, intrinsics: Callable[[Sequence], torch.Tensor] | None = None
                     ) -> tuple[Predictor, tuple[int, ...]]:
    """``(predict, input_offsets)`` of ``model`` for the evaluation (a registered multi-frame one, or
    single-frame depth); ``intrinsics(entries) -> (B, 3, 3)`` for predictors that need K."""
    for cls in type(model).__mro__:
        if cls in _PREDICTORS:
            return _PREDICTORS[cls](model, intrinsics)
    return depth_predictor(model), (0,)


def depth_predictor(model: nn.Module) -> Callable[[torch.Tensor], torch.Tensor]:
    """``frames (B, k, 3, H, W) -> depth (B, 1, H, W)`` from the full-resolution output of
    ``model.depth_outputs`` on the first frame (single-frame depth: ``input_offsets = (0,)``)."""
    device = next(model.parameters()).device

    def predict(frames: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model.to_depth(model.depth_outputs(frames[:, 0].to(device))[0].float())

    return predict


class TrainValidation:
    """AbsRel & co. during training, on GT-carrying frames of the *training* drives.

    The self-supervised loss never sees depth, so these frames are fair for a convergence curve,
    and the test split stays untouched until the final evaluation. Dense synthetic GT inside the
    Garg crop, median scaling: the protocol of DESIGN §5.

    ``input_offsets``: the frames a predictor is given around each validation frame, in that
    order (``(0,)`` single-frame; ``(-3, -2, -1, 0)`` for k = 4 context frames): the predictor gets
    ``(B, len(input_offsets), 3, H, W)``, as in the evaluation. Validation frames are those with
    every input offset and the chapter-4 neighbours available, left camera.
    """

    def __init__(self, params: Params, n_images: int = 48, input_offsets: Sequence[int] = (0,)):
        self.input_offsets = tuple(int(o) for o in input_offsets)
        root = params.data.root("kitti")
        frames = KittiFrames(root, params.data.height, params.data.width)
        spec = SnippetSpec("validation", inputs=self.input_offsets, targets=(0,), sources={0: VALIDATION_NEIGHBOURS})
        index = split_index(frames, TRAIN_SPLIT, spec)
        index = [(s, f) for s, f in index if s.endswith("image_02")]
        picks = np.linspace(0, len(index) - 1, min(n_images, len(index))).round().astype(int)
        self.images, self.gts = [], []
        for i in sorted(set(picks.tolist())):
            sequence, frame = index[i]
            folder, cam = parse_sequence(sequence)
            drive = frames.drive(folder)
            if not synth_gt.has_synth_gt(drive.path):
                continue  # real KITTI: no dense GT on training drives; validation stays empty
            self.images.append(torch.stack([
                torch.from_numpy(frames(sequence, frame + o)["image"]).permute(2, 0, 1).float() / 255
                for o in self.input_offsets]))
            self.gts.append(torch.from_numpy(synth_gt.read_dense_depth(drive.path, frame, cam)))
        self.protocol = EvalProtocol.from_config(params.eval)

    def score(self, predict: Callable[[torch.Tensor], torch.Tensor]) -> dict[str, float]:
        """``predict(frames (B, len(input_offsets), 3, H, W)) -> depth (B, 1, h, w)`` scored on the frames."""
        scores: list[dict[str, float]] = []
        for k in range(0, len(self.images), 16):
            depth = predict(torch.stack(self.images[k:k + 16]))
            for j, gt in enumerate(self.gts[k:k + 16]):
                pred = torch.nn.functional.interpolate(1 / depth[j:j + 1], size=gt.shape, mode="bilinear",
                                                       align_corners=False)[0, 0]
                scores.append(evaluate_image(gt, 1 / pred, self.protocol)["all"])
        return {m: float(np.mean([s[m] for s in scores])) for m in ("abs_rel", "rmse", "a1")}

    def __call__(self, model: nn.Module) -> dict[str, float]:
        return self.score(depth_predictor(model)) if self.images else {}

    def constant_reference(self) -> dict[str, float]:
        """The same frames scored for a constant map (median-scaled: each image's GT median)."""
        return self.score(lambda frames: torch.ones(frames.shape[0], 1, *frames.shape[-2:])) if self.images else {}
