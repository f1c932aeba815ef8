"""Chapter 3's adapter: which upsampling paints the checkerboard, and what removing it costs in mIoU.

For each upsampling of ``models.adapter.UPSAMPLERS`` the two-phase adapter and the end-to-end run
are trained as the pipeline trains them (``params.yaml``, only ``ch3_adapter.adapter.upsample``
changed), from the pipeline's segmenter M and phase-one CycleGAN, and scored as
``ch3_adapter_evaluate`` scores them: night mIoU on the rendered night test traversal and on the
test generator's translations of the day test frames, against the renderer's labels, and the
share of the adapted images' energy at the finest 2×2 scale over their inputs' share
(``metrics.image``; 1 = the input's balance of fine detail, whatever the brightening; the
checkerboard's signature is a large ratio).

Needs the pipeline's ``runs/ch3_adapter/{segmenter,cyclegan,test_generator}`` (``dvc repro
ch3_adapter_test_generator``). Run: ``python -m depthcast bench ch3_adapter_upsampling`` (about
3 min per upsampling on two idle threads; finished trainings under
``runs/bench/ch3_adapter_upsampling/`` are reused, and ``train_minutes`` are those of the
trainings this benchmark ran — wall time, on a machine that may have had other work).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import yaml

from depthcast.config import validate
from depthcast.experiments import ch3_adapter as ca
from depthcast.io import atomic_write_json
from depthcast.models.adapter import UPSAMPLERS
from depthcast.training import WEIGHTS_NAME, choose_device

RUNS = Path("runs/bench/ch3_adapter_upsampling")
TRAINERS = {"two_phase": ca.train_two_phase, "end_to_end": ca.train_end_to_end}


def configured(upsample: str):
    raw = yaml.safe_load(Path("params.yaml").read_text())
    raw["ch3_adapter"]["adapter"]["upsample"] = upsample
    return validate(raw)


def run(cfg, timeit) -> dict:
    out = {}
    for kind in UPSAMPLERS:
        p = configured(kind)
        c = p.ch3_adapter
        times_path = RUNS / kind / "train_minutes.json"
        minutes = json.loads(times_path.read_text()) if times_path.is_file() else {}
        for step, train in TRAINERS.items():
            run_dir = RUNS / kind / step
            if not (run_dir / WEIGHTS_NAME).is_file():
                start = time.perf_counter()
                train(p, out=run_dir)
                minutes[step] = round((time.perf_counter() - start) / 60, 2)
                atomic_write_json(times_path, minutes)
        device = choose_device(p.runtime.device)
        day, night = ca.load_test_pairs(p.data.root("robotcar"), (c.height, c.width))
        day_x, night_x = ca.to_tensor(day.images), ca.to_tensor(night.images)
        generated_x = ca.translate(ca.trained_generator(c, "test_generator").to(device), day_x, device)
        M = ca.frozen_segmenter(c).to(device)
        adapters = {s: ca.trained_adapter(c, s, RUNS / kind / s).to(device) for s in TRAINERS}
        scores = {}
        for test_set, images, labels in (("rendered", night_x, night.labels), ("generated", generated_x, day.labels)):
            _, adapted, scored = ca.score_systems(M, adapters, images, {"exact": labels}, device)
            detail = ca.adapted_detail(adapted, images)
            scores[test_set] = {s: {"miou": round(scored[s]["exact"]["miou"], 4),
                                    "detail_share_ratio": round(detail[s], 2)} for s in TRAINERS}
        out[kind] = {"train_minutes": minutes, "night": scores}
    pipeline = Path("results/ch3/metrics/adapter.json")
    return {"protocol": "night mIoU against the renderer's labels (rendered night test traversal; day test frames "
                        "translated by the test generator); detail share ratio = share of the adapted images' "
                        "energy in finest 2x2 Haar detail over that share in their inputs",
            "pipeline_upsample": yaml.safe_load(Path("params.yaml").read_text())["ch3_adapter"]["adapter"]["upsample"],
            "pipeline_metrics": str(pipeline) if pipeline.is_file() else None,
            "upsample": out}
