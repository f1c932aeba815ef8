"""Chapter 3, "Image-to-X with conditional GANs": the *a contrario* cGAN experiments.

One DVC stage per step, ``python -m depthcast ch3 STEP``:

* ``depth``           — image→depth, pix2pix baseline vs a contrario, several seeds (:mod:`.depth`);
* ``segmenter``       — the frozen DeepLabV3+ scoring generated street images (:mod:`.segmenter`);
* ``label2image``     — pix2pix label→image ± a contrario, λ strategies, conditionality test;
* ``high_resolution`` — pix2pixHD-, SPADE-, CC-FPSE-style label→image ± a contrario (:mod:`.high_resolution`);
* ``image2label``     — pix2pix image→label ± a contrario (:mod:`.image2label`);
* ``classifier``      — the CIFAR stand-in classifier (accuracy, IS, FID) (:mod:`.single_label`);
* ``single_label``    — BigGAN-style class-conditional GAN ± a contrario.

The day→night adapter of the same chapter is :mod:`depthcast.experiments.ch3_adapter`.
The a contrario loss is :mod:`depthcast.losses.acontrario`; shared machinery :mod:`.common`.
"""

from __future__ import annotations

import importlib

from depthcast.config import Params
from depthcast.errors import UserError

STEPS = {
    "depth": ("depth", "run"),
    "segmenter": ("segmenter", "train_segmenter"),
    "label2image": ("label2image", "run"),
    "high_resolution": ("high_resolution", "run"),
    "image2label": ("image2label", "run"),
    "classifier": ("single_label", "train_classifier"),
    "single_label": ("single_label", "run"),
}


def run(step: str, p: Params) -> dict:
    if step not in STEPS:
        raise UserError(f"unknown ch3 step {step!r}; choose one of {', '.join(STEPS)}")
    module, fn = STEPS[step]
    return getattr(importlib.import_module(f"depthcast.experiments.ch3.{module}"), fn)(p)
