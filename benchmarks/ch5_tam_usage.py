"""Chapter 5: is the TAM unused because its map starts without effect, or because 30 steps are few?

In the ``cpu`` preset the TAM forecaster starts from the chapter-4 baseline, its motion map entering
the decoder through zero weights (``models/forecaster.load_decoder``), and ``diagnose_ch5`` finds
that fed a still context (the present frame k times) it scores the same to four digits. Two levers
could change that, each measured here on ``ours_500ms`` (everything else as ``params.yaml``):

- ``gain`` — the motion map multiplied by a constant before the decoder. Adam moves each weight by
  about the learning rate per step whatever its gradient, so a map x g makes its zero-started
  decoder columns act g times faster: the same as a g-fold learning rate on them alone;
- ``steps`` — training longer than the preset's.

Each configuration is trained with ``depthcast.experiments.ch5.train`` and scored on the test split
(GT of t+n) with the real context and with a still one (``ch5_diagnosis.still_context``). If the TAM
is used, the two differ. ``map_change`` says whether there is anything to use: the relative change
of the TAM's map ``||m(real) - m(still)|| / ||m(real)||`` on test contexts, before training
(``untrained``) and after.

Run: ``python -m depthcast bench ch5_tam_usage`` (about 12 min on two threads; finished runs under
``runs/bench/ch5_tam_usage/`` are reused). Minutes are wall time on a machine that may have had
other work.
"""

from __future__ import annotations

from pathlib import Path

import torch
import yaml
from safetensors.torch import load_file
from torch import nn

from depthcast.bench import train_once
from depthcast.config import validate
from depthcast.depthkit import forecast
from depthcast.evaluation.depth import evaluate
from depthcast.experiments import ch5
from depthcast.experiments.ch5_diagnosis import still_context
from depthcast.training import WEIGHTS_NAME

RUNS = Path("runs/bench/ch5_tam_usage")
VARIANT = "ours_500ms"
# name -> (gain on the TAM's map, steps)
CONFIGS = {"gain1_30": (1.0, 30), "gain20_30": (20.0, 30), "gain100_30": (100.0, 30),
           "gain1_200": (1.0, 200), "gain20_200": (20.0, 200)}


class Gain(nn.Module):
    def __init__(self, gain: float):
        super().__init__()
        self.gain = gain

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.gain * x


def with_gain(gain: float):
    """``ch5.build_forecaster`` whose TAM map is scaled by ``gain`` (a wrapper module: no weights added)."""
    def build(*args, **kwargs):
        model = forecast.build_forecaster(*args, **kwargs)
        if isinstance(model, forecast.TAMForecaster):
            model.motion = nn.Sequential(model.motion, Gain(gain))
        return model

    return build


def test_contexts(params, k: int, n: int = 32) -> torch.Tensor:
    """``(n, k, 3, H, W)`` contexts t-(k-1) .. t of the first ``n`` left-camera test frames."""
    from depthcast.data.kitti_frames import KittiFrames, sequence_name
    from depthcast.evaluation.depth import read_test_split

    root = params.data.root("kitti")
    frames = KittiFrames(root, params.data.height, params.data.width)
    entries = [e for e in read_test_split(root) if e.cam == 2][:n]
    return torch.stack([torch.stack([torch.from_numpy(frames(sequence_name(e.folder, 2), e.frame + o)["image"])
                                     .permute(2, 0, 1) for o in range(-(k - 1), 1)]) for e in entries]).float() / 255


def map_change(model, contexts: torch.Tensor) -> float:
    """Mean relative change of the TAM's map when the context is the present frame k times."""
    model.eval()
    with torch.no_grad():
        def motion_map(context):
            b, k = context.shape[:2]
            last = model.encoder(context.flatten(0, 1))[-1]
            return model.motion(last.view(b, k, *last.shape[1:])).flatten(1)

        real = motion_map(contexts)
        still = motion_map(contexts[:, -1:].expand_as(contexts).contiguous())
    return float(((real - still).norm(dim=1) / real.norm(dim=1).clamp_min(1e-12)).mean())


def configured(steps: int):
    raw = yaml.safe_load(Path("params.yaml").read_text())
    raw["ch5"]["train"].update(max_steps=steps, checkpoint_every=steps)
    return validate(raw)


def run(cfg, timeit) -> dict:
    out = {}
    original = ch5.build_forecaster
    try:
        for name, (gain, steps) in CONFIGS.items():
            ch5.build_forecaster = with_gain(gain)   # training and loading build the same network
            params = configured(steps)
            run_dir = RUNS / name
            minutes = train_once(run_dir, lambda: ch5.train(params, VARIANT, run_dir=run_dir), WEIGHTS_NAME)
            model = ch5.load_forecaster(run_dir, params)
            network = ch5.build_model(params, ch5.variant_config(params.ch5, VARIANT), weights=False)
            network.load_state_dict(load_file(run_dir / WEIGHTS_NAME))
            contexts = test_contexts(params, params.ch5.context)
            torch.manual_seed(params.seed)   # the initial weights, as ch5.train draws them
            untrained = ch5.build_model(params, ch5.variant_config(params.ch5, VARIANT))
            results = RUNS / f"{name}_results"
            real = evaluate(model, params, chapter="ch5", name=VARIANT, results=results, progress=False)["all"]
            still = evaluate(still_context(model), params, chapter="ch5", name=f"still_context_{VARIANT}",
                             results=results, progress=False)["all"]
            out[name] = {"gain": gain, "steps": steps, "train_minutes": minutes,
                         "abs_rel": real["abs_rel"], "abs_rel_still_context": still["abs_rel"],
                         "still_minus_real": still["abs_rel"] - real["abs_rel"],
                         "sq_rel": real["sq_rel"], "sq_rel_still_context": still["sq_rel"],
                         "map_change": {"untrained": map_change(untrained, contexts),
                                        "trained": map_change(network, contexts)}}
    finally:
        ch5.build_forecaster = original
    return {"variant": VARIANT, "protocol": "test split, GT of t+n, the pipeline's evaluation", "configs": out}
