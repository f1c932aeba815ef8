"""An instance-study-style training for the kill -9 resume test: ``ch4_instance.train`` of ablation A6
(piece-wise rigid, the renderer's instance masks, weight EMA) on a tiny synthetic KITTI.

``python instance_study_toy.py KITTI_ROOT RUN_DIR``. ``TOY_KILL_AFTER_CHECKPOINT=1`` makes the
process SIGKILL itself in the step after the first step that follows its first checkpoint (so the
kill loses a trained step and its EMA update). Prints ``RESULT {json}`` (fit's metrics) last.
"""

from __future__ import annotations

import json
import os
import signal
import sys

import torch

torch.set_num_threads(1)

from depthcast.config import preset, validate  # noqa: E402
from depthcast.experiments import ch4_instance  # noqa: E402
from depthcast.training import loop  # noqa: E402

MAX_STEPS, CHECKPOINT_EVERY, EMA_DECAY = 4, 2, 0.9
HEIGHT, WIDTH = 64, 96


def params(kitti_root: str):
    raw = preset("smoke").model_dump()
    raw["data"].update(kitti_root=kitti_root, height=HEIGHT, width=WIDTH)
    inst = raw["ch4"]["instance"]
    inst.update(masks="gt", min_instance_pixels=4, ema_decay=EMA_DECAY, automask_warmup=1, instance_warmup=1)
    inst["train"].update(max_steps=MAX_STEPS, checkpoint_every=CHECKPOINT_EVERY, batch_size=2)
    inst["ours"] = dict(fpn=dict(backbone="resnet18", weights=None, channels=16), ego_width=16,
                        decoder_channels=[8, 8, 16, 16, 32],
                        instance=dict(d_model=32, heads=4, encoder_layers=1, decoder_layers=1, ffn=64))
    inst["larger_fpn"] = dict(channels=24)
    return validate(raw)


def arm_kill() -> None:
    """SIGKILL at the second batch drawn after the first checkpoint was written."""
    state = {"saved": False, "batches": 0}
    save, to_device = loop.ck.save_checkpoint, loop.to_device

    def saving(*args, **kw):
        out = save(*args, **kw)
        state["saved"] = True
        return out

    def drawing(batch, device):
        if state["saved"]:
            state["batches"] += 1
            if state["batches"] == 2:
                os.kill(os.getpid(), signal.SIGKILL)
        return to_device(batch, device)

    loop.ck.save_checkpoint, loop.to_device = saving, drawing


if __name__ == "__main__":
    root, run_dir = sys.argv[1], sys.argv[2]
    if os.environ.get("TOY_KILL_AFTER_CHECKPOINT"):
        arm_kill()
    metrics = ch4_instance.train(params(root), "A6", run_dir=run_dir, validate_every=0)
    print("RESULT " + json.dumps(metrics), flush=True)
