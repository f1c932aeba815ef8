"""Chapter 5's reference rows of tab:depth-accuracy, every horizon in one stage.

``python -m depthcast ch5-references`` scores, against the GT of ``t + n`` for each horizon of
:data:`HORIZONS`, the predictors a forecaster must beat (thesis ch5 "Baselines"):

- ``copy_last``: the LiDAR scan of the present frame t copied as the forecast;
- ``train_mean``: the LiDAR train-set mean depth map;
- ``depth_t``: the chapter-4 baseline's depth of frame t reused as the forecast of t+n (what a
  forecaster must beat to forecast at all).

Each is one :func:`depthcast.evaluation.depth.evaluate` call writing
``results/ch5/{metrics,per_image,samples}/<reference>_<horizon>.*``; one process serves the six
(each its own stage would start Python and torch six times for a few seconds of scoring).
"""

from __future__ import annotations

from pathlib import Path

from depthcast.config import Params
from depthcast.evaluation.depth import as_forecast, evaluate
from depthcast.layout import REFERENCE_RUNS, RESULTS, run_dir
from depthcast.models.registry import load_depth_model

#: tab:depth-accuracy's horizons in frames at 10 Hz, by the suffix of the result names
HORIZONS: dict[str, int] = {"500ms": 5, "1s": 10}
#: reference name -> (registry family, the run directory its loader reads)
REFERENCES: dict[str, tuple[str, Path]] = {
    "copy_last": ("copy_last_scan", REFERENCE_RUNS),
    "train_mean": ("train_mean", REFERENCE_RUNS),
    "depth_t": ("monodepth2", run_dir("ch4", "monodepth2")),
}


def evaluate_references(params: Params, results: Path = RESULTS, progress: bool = True) -> dict[str, dict]:
    """Every reference at every horizon; returns ``{result name: metrics dict}``."""
    out = {}
    for name, (family, run_dir) in REFERENCES.items():
        model = load_depth_model(family, run_dir, params)
        for suffix, n in HORIZONS.items():
            key = f"{name}_{suffix}"
            out[key] = evaluate(as_forecast(model, n), params, chapter="ch5", name=key, results=results,
                                progress=progress)
    return out
