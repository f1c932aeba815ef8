"""Depth-model families by name: how the one evaluation entry point loads any chapter's model.

A family maps to ``"module:function"``; the function takes ``(run_dir, params)`` and returns a
:class:`DepthModel`. Imports are lazy so that evaluating one family does not import (or make the
DVC stage depend on) another chapter's code.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from depthcast.errors import UserError

# family name -> "module:loader"; a chapter adds its families here.
FAMILIES: dict[str, str] = {
    "monodepth2": "depthcast.experiments.ch4:load_monodepth2",
    "ch4_instance": "depthcast.experiments.ch4_instance:load_trained",   # ours, A1-A7, insta_dm, manydepth
    "train_mean": "depthcast.evaluation.references:load_train_mean",
    "train_mean_scaled": "depthcast.evaluation.references:load_train_mean_scaled",
    "copy_last_scan": "depthcast.evaluation.references:load_copy_last_scan",
    "ch5_forecaster": "depthcast.experiments.ch5:load_forecaster",   # ours, ablations, ForecastMonodepth2
}


@dataclass(frozen=True)
class DepthModel:
    """A trained depth predictor as the evaluation sees it.

    ``predict(frames)``: ``frames`` is (B, len(input_offsets), 3, H, W), RGB in [0, 1] resized to
    the network input size ``data.height`` x ``data.width``, the frames at ``input_offsets`` relative to the evaluated frame
    (``(0,)`` for single-frame depth; negative offsets for forecasting). It returns depth
    (B, 1, h, w) in the model's own units at any resolution; the evaluation resizes its inverse
    (disparity) to the GT size, as the KITTI protocol does.
    ``median_scaling``: False for stereo-trained (metric) models.
    ``target_offset``: the frame whose depth ``predict`` returns, relative to the evaluated frame
    ``t``: 0 for depth inference; ``n`` for a forecaster of ``D(t+n)`` from the context ending at
    ``t``, scored against the ground truth of frame ``t + n`` (thesis ch5/ch6).
    """

    family: str
    predict: Callable[[torch.Tensor], torch.Tensor]
    input_offsets: tuple[int, ...] = (0,)
    median_scaling: bool = True
    target_offset: int = 0


class UnknownFamilyError(UserError, KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def load_depth_model(family: str, run_dir: str | Path, params) -> DepthModel:
    """Load the model of ``family`` trained into ``run_dir`` (weights and whatever it wrote)."""
    if family not in FAMILIES:
        raise UnknownFamilyError(f"unknown depth-model family {family!r}; known: {', '.join(sorted(FAMILIES))}")
    module, _, fn = FAMILIES[family].partition(":")
    return getattr(importlib.import_module(module), fn)(Path(run_dir), params)
