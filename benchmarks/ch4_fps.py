"""Test-time speed of chapter 4's depth networks: frames per second for one image, on this machine.

What each model runs at test time: the single-frame depth network (encoder or backbone + BiFPN,
and the depth decoder/head) for Monodepth2-style, Insta-DM-style, A6 and ours (= A7); for
ManyDepth-style the pose network on (t-1, t), the cost-volume encoder over the tracked bins and
its decoder (the single-frame teacher is a training-time network and is not timed). The thesis
reports 34 FPS for A7 on an RTX 3090 at 640x192; these are CPU numbers, with the architectures
of the ``cpu`` preset (and the thesis's EfficientNet-b5/b6 pyramids for reference) at the
``cpu`` preset's 64x192 and at 192x640, fp32, batch 1, random weights (speed does not depend
on them).
"""

from __future__ import annotations

import copy

import torch

from depthcast.config import preset
from depthcast.experiments import ch4, ch4_instance

SIZES = ((64, 192), (192, 640))


def _no_weights(raw: dict) -> dict:
    """The preset's architectures without their weights files (nothing to load for a timing)."""
    raw = copy.deepcopy(raw)
    raw["ch4"]["model"].update(encoder_weights=None, pose_weights=None)
    inst = raw["ch4"]["instance"]
    inst["ours"]["fpn"]["weights"] = None
    for key in ("insta_dm", "manydepth"):
        inst[key] = {k: (None if k.endswith("weights") else v) for k, v in inst[key].items()}
    return raw


def _models() -> dict[str, tuple[torch.nn.Module, str]]:
    from depthcast.config import validate

    cpu = validate(_no_weights(preset("cpu").model_dump()))
    paper = validate(_no_weights(preset("paper").model_dump()))
    return {
        "monodepth2": (ch4.build_model(cpu.ch4), "single"),
        "insta_dm": (ch4_instance.build_model(cpu.ch4, "insta_dm"), "single"),
        "manydepth": (ch4_instance.build_model(cpu.ch4, "manydepth"), "multi"),
        "A6": (ch4_instance.build_model(cpu.ch4, "A6"), "single"),
        "ours": (ch4_instance.build_model(cpu.ch4, "ours"), "single"),
        "A6 (paper: EfficientNet-b5 BiFPN)": (ch4_instance.build_model(paper.ch4, "A6"), "single"),
        "ours (paper: EfficientNet-b6 BiFPN)": (ch4_instance.build_model(paper.ch4, "ours"), "single"),
    }


def _depth_of(model: torch.nn.Module, kind: str, frames: torch.Tensor, K: torch.Tensor):
    if kind == "single":
        return model.depth_outputs(frames[:, 1])[0]
    previous, target = frames[:, 0], frames[:, 1]
    poses = model.poses(target, previous[:, None], (True,))
    feats, _ = model.multi_encoder(target, previous[:, None], K, poses, model.bins.bins())
    return model.multi_decoder(feats)[0]


def run(cfg, timeit) -> dict:
    rows = []
    for name, (model, kind) in _models().items():
        model.eval()
        params_m = sum(p.numel() for p in model.parameters()) / 1e6
        for H, W in SIZES:
            if "paper" in name and H < 192:
                continue
            frames = torch.rand(1, 2, 3, H, W)
            K = torch.tensor([[[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1.0]]])

            def step():
                with torch.inference_mode():
                    return _depth_of(model, kind, frames, K)

            t = timeit(step)
            rows.append({"model": name, "height": H, "width": W, "fps": 1.0 / t["median_s"], "params_m": params_m,
                         **t})
    return {"rows": rows, "note": "batch 1, fp32, inference_mode; thesis: 34 FPS for A7 on an RTX 3090"}
