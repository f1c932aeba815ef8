"""Can chapter 4's instance pose head read object motion at all? A supervised probe.

The diagnosis (``results/ch4/diagnosis/``, ``results/bench/ch4_diagnosis.json``) found the trained
head giving every object the same translation, for parked and moving objects and for still inputs
(every source the target itself), however it was initialised or how long it trained. Two causes
are possible: the head, on the features it pools, cannot express an object's motion; or it can and
the self-supervised objective does not ask it to. This probe separates them. It freezes a trained
chapter-4 model, pools every (instance, frame) ROI of the test images once, and trains only the
head's learned layers (projection, transformer, output) by regression on the renderer's true
object motion ``T_o`` (axis-angle and translation, the translation in the model's units: metres
divided by the image's median depth ratio). Fitted on half of the test drives, scored on the other
half, in metres:

- ``zero``: predicting no motion (the error is the true translation itself);
- ``constant``: the fit half's mean motion for every object (what a head that ignores its input can
  do at best);
- ``self_supervised``: the trained model's own head, as in the diagnosis, with its sensitivity to
  the target's and the sources' pooled features (:func:`sensitivity`);
- ``supervised_<head>``: the regressed head, started from the trained head's weights (``trained``)
  or fresh: the thesis's head (``fresh``), its tokens layer-normalised (``fresh_token_norm``),
  source tokens from the feature difference to the target (``fresh_motion_tokens``), each frame
  pooled with the object's own box there and that box embedded (``fresh_own_boxes``); each with its
  translation for still inputs.

``control_target``: the same fit on a target the inputs determine exactly (a fixed linear function of
the sources' channel-mean ROI features minus the target's). A head that cannot learn even that from
these pairs is limited by the amount of supervision, not by what its inputs carry.

If a regressed head beats ``zero`` on the held-out drives and predicts another motion for still
inputs, the head can read the motion and the self-supervised gradient is what fails it.

Run: ``python -m depthcast bench ch4_instance_head`` (about 10 minutes on two threads). The model is
the study's ``runs/ch4/ours`` (``DEPTHCAST_PROBE_RUN`` names another run folder of an ``ours`` model).
``DEPTHCAST_PROBE_FACTOR=2`` feeds it images twice the chapter's size; ``DEPTHCAST_PROBE_FIT_ON_TRAIN=1``
fits on every training drive and scores on every test drive; ``DEPTHCAST_PROBE_ONLY=<head>`` fits one
head and keeps the recorded others. Results are keyed by input size (and fit set).
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import numpy as np
import torch
from torch import nn

from depthcast.config import load_params
from depthcast.data.formats import synth_gt
from depthcast.data.formats.kitti_raw import read_split
from depthcast.data.kitti_frames import TRAIN_SPLIT
from depthcast.depthkit.instances import instances_from_ids
from depthcast.evaluation.instance_snippets import OFFSETS, TestSnippets
from depthcast.experiments import ch4_instance as ci
from depthcast.geometry.se3 import matrix_to_axis_angle
from depthcast.models.pose import POSE_SCALE

RUN = Path(os.environ.get("DEPTHCAST_PROBE_RUN", "runs/ch4/ours"))
STEPS = 600
LR = 3e-4
SEED = 0


class _Pooled(nn.Module):
    """Stands in for the head's ROI Align: returns the features pooled beforehand."""

    def __init__(self):
        super().__init__()
        self.value: torch.Tensor | None = None

    def forward(self, feats, boxes, sizes):
        return self.value


def collect(model, params, size: tuple[int, int], split: str = "test") -> list[dict]:
    """Per batch of test images: the pooled ROI features, the boxes, and per (instance, source) the
    true motion in the model's units, the image's scale, a moving flag and the drive.

    ``split="train"``: the training split's left images instead, their pooled features only (in
    bf16, to fit in memory; no still-input or own-box pooling)."""
    snippets = TestSnippets(params, "instance head probe", size)
    probes = split == "test"
    if not probes:   # the same walk over the training drives' snippets
        drives = snippets.drives
        entries = [e for e in read_split(params.data.root("kitti") / TRAIN_SPLIT, params.data.root("kitti"))
                   if e.cam == 2 and synth_gt.has_synth_gt(drives(e.folder).path)]
        snippets.entries = [e for e in entries
                            if e.frame - 1 >= 0 and e.frame + 1 in set(drives(e.folder).frame_ids(2))]
    cfg = params.ch4.instance
    head = model.instance_head
    captured: dict[str, torch.Tensor] = {}
    real_roi = head.roi
    head.roi = _Capture(real_roi, captured)
    family = ci.make_loss(model, params.ch4)
    batches = []
    for batch in snippets.batches("instance head probe"):
        inst, images, Ks, ids = batch.instances, batch.images, batch.K, batch.ids
        B, N = inst.boxes.shape[:2]
        with torch.no_grad():
            out = family.forward(model, images, Ks, 1, [0, 2], ci.SOURCE_IS_EARLIER, inst)
            pooled = captured["pooled"]
            extra = {}
            if probes:
                own = own_boxes(inst)                                             # (B, s+1, N, 4)
                extra["own_boxes"] = own
                extra["own_pooled"] = real_roi(captured["feats"], [own[b, f] for f in range(own.shape[1])
                                                                   for b in range(B)], captured["sizes"])
                still_inst = instances_from_ids(ids[:, 1], ids[:, [1, 1]], cfg.max_instances, cfg.min_instance_pixels)
                family.forward(model, images[:, [1, 1, 1]], Ks, 1, [0, 2], ci.SOURCE_IS_EARLIER, still_inst)
                extra["still_pooled"] = captured["pooled"]
            else:
                pooled = pooled.bfloat16()
        target = torch.zeros(B, N, len(OFFSETS), 6)
        use = torch.zeros(B, N, len(OFFSETS), dtype=torch.bool)
        moving = torch.zeros(B, N, dtype=torch.bool)
        scales = torch.ones(B)
        for b, e in enumerate(batch.entries):
            gt = torch.from_numpy(snippets.gt_depth(e)).float()
            gt = torch.nn.functional.interpolate(gt[None, None], size=size, mode="nearest")[0, 0]
            pred = out.depths[0][b, 0].float()
            has_gt = (gt > 0) & (gt < params.eval.max_depth)
            scales[b] = float(gt[has_gt].median() / pred[has_gt].median())
            for pair in snippets.pairs(batch, b):
                if not (inst.masks[b, pair.n] & has_gt).any():
                    continue
                T = torch.from_numpy(pair.T_obj)
                target[b, pair.n, pair.j] = torch.cat([matrix_to_axis_angle(T[None, :3, :3])[0],
                                                       T[:3, 3] / float(scales[b])]).float()
                use[b, pair.n, pair.j] = True
                moving[b, pair.n] = bool(pair.obj["moving"])
        batches.append(dict(pooled=pooled, **extra, boxes=inst.boxes, valid=inst.valid,
                            target=target, use=use, moving=moving, scales=scales,
                            self_supervised=out.instance_vectors if out.instance_vectors is not None
                            else torch.zeros_like(target),
                            drives=[e.folder for e in batch.entries], size=size))
    head.roi = real_roi
    return batches


class _Capture(nn.Module):
    """Wraps the head's ROI Align and keeps its last output."""

    def __init__(self, roi: nn.Module, store: dict):
        super().__init__()
        self.roi, self.store = roi, store

    def forward(self, feats, boxes, sizes):
        self.store.update(feats=feats, sizes=sizes, pooled=self.roi(feats, boxes, sizes))
        return self.store["pooled"]


def own_boxes(inst) -> torch.Tensor:
    """``(B, s+1, N, 4)``: each frame's own box of each instance (its mask there; the target's box
    where the instance is not visible in a source)."""
    from depthcast.models.instance_depth import mask_boxes

    B, S, N = inst.source_masks.shape[:3]
    if not N:
        return inst.boxes[:, None].repeat(1, S + 1, 1, 1)
    source = mask_boxes(inst.source_masks.flatten(0, 2)).view(B, S, N, 4)
    source = torch.where(inst.source_valid[..., None], source, inst.boxes[:, None])
    return torch.cat([inst.boxes[:, None], source], dim=1)


def _head_forward(head, batch: dict, still: bool = False) -> torch.Tensor:
    """The head's pose vectors ``(B, N, s, 6)`` from the pooled features (the ROI step skipped)."""
    own = isinstance(head.project, _OwnBoxTokens)
    if own:   # still inputs: every source is the target, so are its boxes
        boxes = batch["own_boxes"][:, [0] * batch["own_boxes"].shape[1]] if still else batch["own_boxes"]
        head.project.frame_boxes = boxes.transpose(0, 1).flatten(0, 2) / boxes.new_tensor(batch["size"][::-1] * 2)
    head.roi.value = batch["still_pooled" if still else ("own_pooled" if own else "pooled")].float()
    B = batch["boxes"].shape[0]
    dummy = [torch.zeros(B, 1, 1, 1) for _ in head.names]   # shapes only: the ROI step is replaced
    return head(dummy, [dummy] * head.num_sources, batch["boxes"], batch["valid"], batch["size"])


def _split(batches: list[dict]) -> tuple[set, set]:
    """Half of the drives for the fit, the other half held out (alternating in sorted order)."""
    names = sorted({d for b in batches for d in b["drives"]})
    return set(names[::2]), set(names[1::2])


def _rows(batch: dict, drives: set) -> torch.Tensor:
    """``(B, N, s)`` bool: the (instance, source) pairs with a true motion, of images in ``drives``."""
    in_set = torch.tensor([d in drives for d in batch["drives"]])
    return batch["use"] & in_set[:, None, None]


def _errors(pred: torch.Tensor, batch: dict, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Translation error in metres and the predicted translation's length, per selected pair."""
    scale = batch["scales"][:, None, None].expand(rows.shape)[rows]
    t_pred, t_true = pred[..., 3:][rows] * scale[:, None], batch["target"][..., 3:][rows] * scale[:, None]
    return (t_pred - t_true).norm(dim=-1), t_pred.norm(dim=-1)


def score(predict, batches: list[dict], drives: set) -> dict:
    """Mean translation error [m] and mean predicted |t| [m] of ``predict(batch)`` on moving and parked pairs."""
    out = {}
    for label, want in (("moving", True), ("parked", False)):
        errs, lengths = [], []
        for batch in batches:
            rows = _rows(batch, drives) & (batch["moving"] == want)[..., None]
            if rows.any():
                err, length = _errors(predict(batch), batch, rows)
                errs.append(err)
                lengths.append(length)
        if errs:
            out[label] = {"n": int(sum(len(e) for e in errs)), "translation_error_m": float(torch.cat(errs).mean()),
                          "translation_m": float(torch.cat(lengths).mean())}
    return out


def fit(head: nn.Module, batches: list[dict], drives: set, steps: int = STEPS) -> list[float]:
    """Regress the head's learned layers on the true motions (L1, in units of POSE_SCALE)."""
    torch.manual_seed(SEED)
    optimiser = torch.optim.Adam([p for p in head.parameters() if p.requires_grad], lr=LR)
    usable = [b for b in batches if _rows(b, drives).any()]
    losses = []
    head.train()
    for step in range(steps):
        batch = usable[step % len(usable)]
        rows = _rows(batch, drives)
        pred = _head_forward(head, batch)
        loss = ((pred[rows] - batch["target"][rows]).abs() / POSE_SCALE).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    head.eval()
    return losses


class _NormedProjection(nn.Module):
    """The head's projection followed by a LayerNorm: tokens at unit scale, beside the embeddings."""

    def __init__(self, project: nn.Linear):
        super().__init__()
        self.project, self.norm = project, nn.LayerNorm(project.out_features)

    def forward(self, x):
        return self.norm(self.project(x))


class _MotionTokens(nn.Module):
    """Source tokens from the feature *difference* to the target's ROI (the target token unchanged),
    all normalised: the temporal evidence enters the head directly instead of through attention."""

    def __init__(self, project: nn.Linear, frames: int):
        super().__init__()
        self.frames = frames
        self.project, self.motion = project, nn.Linear(project.in_features, project.out_features)
        self.norm = nn.LayerNorm(project.out_features)

    def forward(self, x):
        v = x.view(self.frames, -1, x.shape[-1])
        return self.norm(torch.cat([self.project(v[0])[None], self.motion(v[1:] - v[0])])).flatten(0, 1)


class _OwnBoxTokens(nn.Module):
    """Tokens of features pooled with each frame's own box, plus an embedding of that frame's box
    (the head's own embedding of the target box is switched off)."""

    def __init__(self, project: nn.Linear, box_embed: nn.Linear):
        super().__init__()
        self.project, self.box_embed = project, box_embed
        self.frame_boxes: torch.Tensor | None = None      # (F B N, 4) normalised, set per forward

    def forward(self, x):
        return self.project(x) + self.box_embed(self.frame_boxes)


def own_box_tokens(head) -> None:
    head.project = _OwnBoxTokens(head.project, head.box_embed)
    head.box_embed = None


def token_norm(head) -> None:
    head.project = _NormedProjection(head.project)


def motion_tokens(head) -> None:
    head.project = _MotionTokens(head.project, head.num_sources + 1)


#: the regressed heads: ``trained`` starts from the trained head, the others fresh (with a change)
HEADS = {"trained": None, "fresh": None, "fresh_token_norm": token_norm, "fresh_motion_tokens": motion_tokens,
         "fresh_own_boxes": own_box_tokens}
#: one head of HEADS (the recorded rows of the others are kept)
ONLY = os.environ.get("DEPTHCAST_PROBE_ONLY")
#: the input size as a multiple of the chapter's ``data.height x data.width`` (features of the same
#: trained network; a larger image shows the same motion over more pixels)
FACTOR = int(os.environ.get("DEPTHCAST_PROBE_FACTOR", "1"))
#: fit on every training drive's snippets (3x the steps) and score on every test drive, instead of
#: half the test drives each: ~13x the pairs, for the thesis head and the motion tokens only
FIT_ON_TRAIN = os.environ.get("DEPTHCAST_PROBE_FIT_ON_TRAIN") == "1"


def _load(run_dir: Path, params) -> nn.Module:
    """The network of a trained ``ours`` run folder (EMA weights), in eval mode."""
    from safetensors.torch import load_file

    model = ci.build_model(params.ch4, "ours")
    model.load_state_dict(load_file(run_dir / ci.WEIGHTS_NAME))
    return model.eval()


def sensitivity(head: nn.Module, batches: list[dict]) -> dict:
    """How much of the trained head's output can come from the sources: the gradient norm of its
    output magnitude w.r.t. the pooled features of the target and of the sources (per instance),
    the sources' projected tokens' difference to the target's, and the sizes of what is added."""
    head = copy.deepcopy(head)
    head.roi = _Pooled()
    grads, rel, tokens, boxes = [], [], [], []
    for batch in batches:
        pooled = batch["pooled"].clone().requires_grad_(True)
        out = _head_forward(head, dict(batch, pooled=pooled))
        valid = batch["valid"]
        (grad,) = torch.autograd.grad(out[valid].abs().sum(), pooled)
        F, (B, N) = head.num_sources + 1, valid.shape
        grads.append(grad.view(F, B, N, -1).norm(dim=-1)[:, valid])                 # (F, n)
        with torch.no_grad():
            tok = head.project(batch["pooled"].flatten(1)).view(F, B, N, -1)[:, valid]
            rel.append((tok[1:] - tok[:1]).norm(dim=-1) / tok[:1].norm(dim=-1))
            tokens.append(tok[0].norm(dim=-1))
            if head.box_embed is not None:
                size = batch["size"]
                scale = batch["boxes"].new_tensor(size[::-1] * 2)
                boxes.append(head.box_embed(batch["boxes"][valid] / scale).norm(dim=-1))
    g = torch.cat(grads, dim=1).mean(dim=1)
    return {"grad_norm_target": float(g[0]), "grad_norm_sources": float(g[1:].mean()),
            "source_token_relative_difference": float(torch.cat(rel, dim=1).mean()),
            "token_norm": float(torch.cat(tokens).mean()),
            "frame_embedding_norm": float(head.frame_embedding.detach().norm(dim=-1).mean()),
            "box_embedding_norm": float(torch.cat(boxes).mean()) if boxes else None}


def control_targets(batches: list[dict]) -> list[dict]:
    """The batches with a target the inputs determine: an x-translation that is a fixed random linear
    function of each source's channel-mean ROI features minus the target's, for every valid pair
    (``moving`` set on all, so that :func:`score` reports them under "moving")."""
    generator = torch.Generator().manual_seed(SEED + 1)
    channels = batches[0]["pooled"].shape[1]
    direction = torch.randn(channels, generator=generator) / channels ** 0.5
    out = []
    for batch in batches:
        B, N = batch["boxes"].shape[:2]
        if N == 0:   # no instance in these images (the head pooled one padded box)
            out.append(dict(batch, use=torch.zeros_like(batch["use"])))
            continue
        means = batch["pooled"].float().mean(dim=(2, 3)).view(-1, B, N, channels)  # (s+1, B, N, C)
        target = torch.zeros_like(batch["target"])
        target[..., 3] = ((means[1:] - means[:1]) @ direction).permute(1, 2, 0) * POSE_SCALE
        out.append(dict(batch, target=target, use=batch["valid"][..., None].expand(-1, -1, target.shape[2]).clone(),
                        moving=batch["valid"].clone(), scales=torch.ones(B)))
    return out


def _fit_and_score(trained, name: str, change, batches: list[dict], fit_drives: set, held_out: set,
                   steps: int) -> tuple[dict, list]:
    head = copy.deepcopy(trained)
    if name != "trained":
        torch.manual_seed(SEED)
        head = type(trained)(trained.project.in_features // trained.options.roi_size ** 2,
                             trained.num_sources, trained.options)
    if change is not None:
        change(head)
    head.roi = _Pooled()
    losses = fit(head, batches, fit_drives, steps)
    with torch.no_grad():
        scores = {"held_out": score(lambda b: _head_forward(head, b), batches, held_out),
                  "fit": score(lambda b: _head_forward(head, b), batches, fit_drives),
                  "still_inputs_held_out": score(lambda b: _head_forward(head, b, still=True), batches, held_out)}
    return scores, [round(float(np.mean(losses[i:i + 50])), 4) for i in range(0, len(losses), 50)]


def run(cfg, timeit) -> dict:
    params = load_params("params.yaml")
    model = _load(RUN, params)
    if getattr(model, "instance_head", None) is None:
        raise SystemExit(f"{RUN}: the model has no instance pose head")
    torch.set_grad_enabled(True)
    size = (params.data.height * FACTOR, params.data.width * FACTOR)
    batches = collect(model, params, size)
    fit_drives, held_out = _split(batches)
    key = f"{size[0]}x{size[1]}"
    heads = HEADS
    if FIT_ON_TRAIN:   # fit on every training drive, score on every test drive
        train = collect(model, params, size, split="train")
        fit_drives, held_out = {d for b in train for d in b["drives"]}, {d for b in batches for d in b["drives"]}
        batches = batches + train
        key += "_fit_on_training_drives"
        heads = {k: HEADS[k] for k in ("fresh", "fresh_motion_tokens")}
    trained = model.instance_head
    # the fit half's mean motion, one vector for every object
    rows = [(b["target"][_rows(b, fit_drives)]) for b in batches]
    mean = torch.cat(rows).mean(dim=0)
    arms = {"zero": score(lambda b: torch.zeros_like(b["target"]), batches, held_out),
            "constant": score(lambda b: mean.expand_as(b["target"]), batches, held_out),
            "self_supervised": score(lambda b: b["self_supervised"], batches, held_out)}
    shift = torch.cat([(b["own_boxes"][:, 1:] - b["own_boxes"][:, :1]).abs().mean(-1)[
        _rows(b, set(b["drives"])).transpose(1, 2)] for b in batches if "own_boxes" in b])
    recorded = Path("results/bench/ch4_instance_head.json")
    by_size = json.loads(recorded.read_text())["results"]["by_input_size"] if recorded.is_file() else {}
    curves = dict(by_size.get(key, {}).get("fit_loss_every_50_steps", {})) if ONLY else {}
    if ONLY and key in by_size:
        arms.update({k: v for k, v in by_size[key]["arms"].items() if k.startswith("supervised_")})
    for init, change in heads.items():
        if ONLY and init != ONLY:
            continue
        arms[f"supervised_{init}"], curves[init] = _fit_and_score(trained, init, change, batches, fit_drives, held_out,
                                                                  STEPS * (3 if FIT_ON_TRAIN else 1))
    control = control_targets(batches)
    if not ONLY:
        arms["self_supervised"]["sensitivity"] = sensitivity(trained, [b for b in batches if "still_pooled" in b])
        controls = {"zero": score(lambda b: torch.zeros_like(b["target"]), control, held_out)}
        for init in ("fresh", "fresh_motion_tokens"):
            controls[f"supervised_{init}"], _ = _fit_and_score(trained, init, HEADS[init], control, fit_drives,
                                                               held_out, STEPS * (3 if FIT_ON_TRAIN else 1))
    else:
        controls = by_size.get(key, {}).get("control_target", {})
    by_size[key] = {"fit_drives": sorted(fit_drives), "held_out_drives": sorted(held_out),
                    "mean_box_shift_px": float(shift.mean()), "arms": arms, "fit_loss_every_50_steps": curves,
                    "control_target": controls}
    return {"run": str(RUN), "steps": STEPS, "lr": LR, "by_input_size": by_size}
