"""Chapter 3, "Improving generalization using cGANs": the day→night domain adapter.

Pipeline (fig:PipelineAdaption), one DVC stage per step, ``python -m depthcast ch3-adapter STEP``:

1. ``segmenter``  — M, a DeepLabV3+, trained on the day training traversal (then frozen);
2. ``cyclegan``   — CycleGAN day↔night on the unpaired day and night training traversals;
3. ``two_phase``  — the adapter A trained with G_day→night and M frozen, on eq:adpt_eq
   ``|M(A(G(I_day))) − M(I_day)|`` (Porav et al. 2019, as reproduced by the thesis);
4. ``end_to_end`` — CycleGAN and a fresh adapter trained together on ``L_adpt + L_CycleGAN``,
   from scratch, for as many steps and samples as the two-phase adapter;
5. ``test_generator`` — a second CycleGAN, trained as in step 2 from another seed, whose
   G_day→night generates the night test images of the thesis's protocol; neither adapter was
   trained on its output (with step 2's G the two-phase adapter would be tested on its own
   training distribution, and the end-to-end one would not);
6. ``evaluate``   — mIoU of M without adapter, with the two-phase adapter and with the end-to-end
   adapter on two night test sets: the rendered night test traversal, whose frames pair
   one-to-one with the day test traversal (same drive, same timestamps), and the thesis's
   protocol, the day test frames translated by the test generator. Each is scored against two
   label sources: the renderer's labels (of the night frame; of the day frame for a translated
   one, as exact as G keeps the scene) and M's prediction on the paired day image (the thesis's
   ground truth). Inference routes by condition as the thesis describes: day images go to M
   directly, night images through A. Also measured: the share of the adapted images' energy at
   the finest 2×2 scale over their inputs' (``metrics.image``), the check for checkerboard
   artefacts.

Data: the RobotCar layout (``depthcast.data.formats.robotcar``) with our ``semantic/`` labels;
which traversal plays which role is read from ``traversals.csv`` at the root (written by the
synthetic renderer; write one for other data: ``traversal,condition,role,paired_with``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import Dataset
from tqdm import tqdm

from depthcast import layout
from depthcast.config import Ch3AdapterConfig, Params
from depthcast.data.formats.cityscapes import NUM_TRAIN_CLASSES, TRAIN_CLASS_NAMES
from depthcast.data.formats.common import DatasetFormatError
from depthcast.data.formats.robotcar import RobotCarTraversal, paired_frames
from depthcast.errors import UserError
from depthcast.io import atomic_write_json, write_csv, write_npz
from depthcast.metrics.image import detail_share_ratio
from depthcast.metrics.segmentation import IGNORE_INDEX, confusion_matrix, per_class_iou, scores
from depthcast.models.adapter import Adapter, adapter_loss
from depthcast.models.gan import CycleGAN, from_gan, to_gan
from depthcast.models.segmentation import DeepLabV3Plus, freeze
from depthcast.training import WEIGHTS_NAME, choose_device, fit, seed_everything
from depthcast.training.adversarial import fit_alternating, linear_decay

RUNS = layout.run_dir("ch3_adapter")
STEPS = ("segmenter", "cyclegan", "two_phase", "end_to_end", "test_generator")
RESULTS = layout.result_dir("ch3")   # its results sit beside the a contrario cGAN's, as the thesis's chapter
METRICS = layout.metrics_path("ch3", "adapter")
SAMPLES = layout.samples_path("ch3", "adapter")
SYSTEMS = ("no_adapter", "two_phase", "end_to_end")
PROTOCOLS = {"exact": "", "m_day": "_m_day"}   # label source -> per-image file suffix
TEST_SETS = {"rendered": "", "generated": "_generated"}   # night test images -> per-image file infix
# Inference routing (thesis: "if the source image belongs to the [reference] category, we simply
# use the model M without any adaptations ... if [it] comes from a different condition, we apply
# the corresponding adapter"): condition -> adapter used (None = M directly).
ROUTES = {"day": None, "night": "adapter"}
N_SAMPLES_EVEN, N_SAMPLES_WORST = 3, 1   # frames kept for the figures: evenly spaced + worst-translated
EVAL_BATCH = 8


def run_dir(step: str) -> Path:
    return RUNS / step


def per_image_path(system: str, protocol: str, test_set: str = "rendered") -> Path:
    return layout.per_image_path("ch3", f"night_{system}{TEST_SETS[test_set]}{PROTOCOLS[protocol]}")


# ------------------------------------------------------------------------------------------ data


@dataclass(frozen=True)
class Frames:
    """One traversal in memory: RGB ``(N, H, W, 3)`` uint8, trainIds ``(N, H, W)`` uint8, timestamps."""

    name: str
    condition: str
    images: np.ndarray
    labels: np.ndarray
    timestamps: np.ndarray


def traversal_roles(root: Path) -> list[dict[str, str]]:
    """Rows of ``<root>/traversals.csv``: traversal, condition, role, paired_with."""
    path = root / "traversals.csv"
    if not path.is_file():
        raise UserError(f"{path}: not found; it lists each RobotCar traversal's condition, role (train/test) "
                        "and paired traversal (the synthetic renderer writes it)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"traversal", "condition", "role", "paired_with"} <= set(rows[0]):
        raise UserError(f"{path}: expected the columns traversal,condition,role,paired_with")
    return rows


def _find(rows: list[dict[str, str]], root: Path, condition: str, role: str) -> dict[str, str]:
    found = [r for r in rows if r["condition"] == condition and r["role"] == role]
    if len(found) != 1:
        raise UserError(f"{root / 'traversals.csv'}: expected exactly one {condition} {role} traversal, "
                        f"found {len(found)}")
    return found[0]


def _resize(img: np.ndarray, size: tuple[int, int], labels: bool) -> np.ndarray:
    h, w = size
    if img.shape[:2] == (h, w):
        return img
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST if labels else cv2.INTER_AREA)


def load_frames(root: Path, name: str, size: tuple[int, int], timestamps=None) -> Frames:
    """Read a traversal (all frames, or ``timestamps``) resized to ``size``."""
    trav = RobotCarTraversal(root / name)
    ts = list(trav.timestamps() if timestamps is None else timestamps)
    images, labels = [], []
    for t in tqdm(ts, desc=f"read {name}", unit="frame", leave=False):
        images.append(_resize(trav.image(t), size, labels=False))
        labels.append(_resize(trav.semantic(t), size, labels=True))  # a missing label file: one-line error
    images_a = np.stack(images)
    if images_a.dtype != np.uint8:
        raise DatasetFormatError(f"{trav.root}: expected 8-bit images, got {images_a.dtype}")
    return Frames(name, trav.condition or "", images_a, np.stack(labels), np.asarray(ts, np.int64))


def load_role(root: Path, condition: str, role: str, size: tuple[int, int]) -> Frames:
    return load_frames(root, _find(traversal_roles(root), root, condition, role)["traversal"], size)


def load_test_pairs(root: Path, size: tuple[int, int]) -> tuple[Frames, Frames]:
    """The day and night test traversals, frame-aligned (same drive, matching timestamps)."""
    rows = traversal_roles(root)
    night = _find(rows, root, "night", "test")
    day_name = night["paired_with"]
    if not day_name:
        raise UserError(f"{root / 'traversals.csv'}: the night test traversal {night['traversal']} names no "
                        "paired day traversal")
    pairs = paired_frames(root / day_name, root / night["traversal"])
    return (load_frames(root, day_name, size, [d for d, _ in pairs]),
            load_frames(root, night["traversal"], size, [n for _, n in pairs]))


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 → ``(N, 3, H, W)`` float in [0, 1]."""
    return torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255)


def to_uint8(images: torch.Tensor) -> np.ndarray:
    """``(N, 3, H, W)`` float in [0, 1] (clamped) → ``(N, H, W, 3)`` uint8."""
    return (images.clamp(0, 1) * 255).round().byte().permute(0, 2, 3, 1).cpu().numpy()


def _flip(*tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
    if float(torch.rand(())) < 0.5:
        return tuple(t.flip(-1) for t in tensors)
    return tensors


def _crop_box(h: int, w: int, crop: int) -> tuple[int, int, int, int]:
    if not crop:
        return 0, h, 0, w
    y = int(torch.randint(0, h - crop + 1, ()))
    x = int(torch.randint(0, w - crop + 1, ()))
    return y, y + crop, x, x + crop


class LabelledDay(Dataset):
    """Day frames with their labels, randomly flipped (no photometric augmentation: M is a
    plain day model, and making it robust to darkness would beg the chapter's question)."""

    def __init__(self, frames: Frames):
        self.images = to_tensor(frames.images)
        self.labels = torch.from_numpy(frames.labels).long()

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        return _flip(self.images[i], self.labels[i])


class Unpaired(Dataset):
    """A day frame and a random night frame (CycleGAN's unaligned sampling), each randomly
    cropped and flipped on its own."""

    def __init__(self, day: torch.Tensor, night: torch.Tensor, crop: int):
        self.day, self.night, self.crop = day, night, crop

    def __len__(self) -> int:
        return len(self.day)

    def _view(self, img: torch.Tensor) -> torch.Tensor:
        y0, y1, x0, x1 = _crop_box(*img.shape[-2:], self.crop)
        return _flip(img[:, y0:y1, x0:x1])[0]

    def __getitem__(self, i: int):
        j = int(torch.randint(0, len(self.night), ()))
        return self._view(self.day[i]), self._view(self.night[j])


class Aligned(Dataset):
    """Pixel-aligned tensors (a day frame and its translation), cropped and flipped together."""

    def __init__(self, *tensors: torch.Tensor, crop: int):
        self.tensors, self.crop = tensors, crop

    def __len__(self) -> int:
        return len(self.tensors[0])

    def __getitem__(self, i: int):
        y0, y1, x0, x1 = _crop_box(*self.tensors[0].shape[-2:], self.crop)
        return _flip(*(t[i, :, y0:y1, x0:x1] for t in self.tensors))


# ---------------------------------------------------------------------------------------- models


def build_segmenter(cfg: Ch3AdapterConfig) -> DeepLabV3Plus:
    s = cfg.segmenter
    return DeepLabV3Plus(NUM_TRAIN_CLASSES, encoder=s.encoder, encoder_width=s.encoder_width,
                         aspp_rates=tuple(s.aspp_rates), decoder_channels=s.decoder_channels)


def build_cyclegan(cfg: Ch3AdapterConfig) -> CycleGAN:
    g = cfg.cyclegan
    crop = (cfg.crop, cfg.crop) if cfg.crop else (cfg.height, cfg.width)
    return CycleGAN(ngf=g.ngf, ndf=g.ndf, n_blocks=g.n_blocks, d_layers=g.d_layers, gan_loss=g.gan_loss,
                    lambda_cycle=g.lambda_cycle, lambda_identity=g.lambda_identity, pool_size=g.pool_size,
                    pool_shape=crop)


def build_adapter(cfg: Ch3AdapterConfig) -> Adapter:
    a = cfg.adapter
    return Adapter(width=a.width, levels=a.levels, n_blocks=a.n_blocks, upsample=a.upsample)


def load_weights(module: nn.Module, path: Path, prefix: str = "") -> nn.Module:
    """Load ``module``'s weights from a safetensors file (keys under ``prefix``), strictly."""
    from safetensors.torch import load_file

    if not path.is_file():
        raise UserError(f"{path}: not found; run the stage that trains it first (dvc repro)")
    state = load_file(str(path))
    if prefix:
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise UserError(f"{path}: weights do not fit the configured network ({str(err).splitlines()[0]}); "
                        "retrain with the current params") from None
    return module


def frozen_segmenter(cfg: Ch3AdapterConfig) -> DeepLabV3Plus:
    return freeze(load_weights(build_segmenter(cfg), run_dir("segmenter") / WEIGHTS_NAME))


def trained_generator(cfg: Ch3AdapterConfig, step: str, run: Path | None = None) -> nn.Module:
    """G_day→night of the ``cyclegan``, ``test_generator`` or ``end_to_end`` run (or of ``run``), frozen."""
    prefix = "cyclegan.G_ab." if step == "end_to_end" else "G_ab."
    return freeze(load_weights(build_cyclegan(cfg).G_ab, (run or run_dir(step)) / WEIGHTS_NAME, prefix))


def trained_adapter(cfg: Ch3AdapterConfig, step: str, run: Path | None = None) -> Adapter:
    """The adapter of the ``two_phase`` or ``end_to_end`` run (or of ``run``, trained that way), frozen."""
    prefix = "" if step == "two_phase" else "adapter."
    return freeze(load_weights(build_adapter(cfg), (run or run_dir(step)) / WEIGHTS_NAME, prefix))


@torch.no_grad()
def _batched(fn, images: torch.Tensor, device: torch.device, desc: str) -> torch.Tensor:
    out = []
    for i in tqdm(range(0, len(images), EVAL_BATCH), desc=desc, unit="batch", leave=False):
        out.append(fn(images[i:i + EVAL_BATCH].to(device)).cpu())
    return torch.cat(out)


def translate(G: nn.Module, images01: torch.Tensor, device: torch.device) -> torch.Tensor:
    """G_day→night on [0, 1] images → [0, 1] images."""
    return _batched(lambda x: from_gan(G(to_gan(x))).clamp(0, 1), images01, device, "translate")


# ------------------------------------------------------------------------------------ the stages


def _size(cfg: Ch3AdapterConfig) -> tuple[int, int]:
    return cfg.height, cfg.width


def train_segmenter(p: Params) -> dict:
    """Stage ``segmenter``: M on the labelled day training traversal (cross-entropy, ignore 255)."""
    cfg = p.ch3_adapter
    day = load_role(p.data.root("robotcar"), "day", "train", _size(cfg))
    seed_everything(cfg.seed)
    model = build_segmenter(cfg)

    def loss_fn(net, batch):
        images, labels = batch
        logits = net(images)
        loss = F.cross_entropy(logits, labels, ignore_index=IGNORE_INDEX)
        valid = labels != IGNORE_INDEX
        acc = (logits.argmax(1) == labels)[valid].float().mean()
        return loss, {"pixel_acc": acc.detach()}

    return fit(model, loss_fn, LabelledDay(day), cfg.segmenter.train, run_dir("segmenter"), seed=cfg.seed,
               runtime=p.runtime)


def _gan_optimizers(cg: CycleGAN, cfg: Ch3AdapterConfig, lr: float, adapter: Adapter | None = None) -> dict:
    betas = (cfg.cyclegan.beta1, 0.999)
    groups = [{"params": cg.generators()}]
    if adapter is not None:  # the adapter keeps its own two-phase learning rate and Adam's default betas
        groups.append({"params": list(adapter.parameters()), "lr": cfg.adapter.train.lr, "betas": (0.9, 0.999)})
    return {"generators": torch.optim.Adam(groups, lr=lr, betas=betas),
            "discriminators": torch.optim.Adam(cg.discriminators(), lr=lr, betas=betas)}


def _schedulers(optimizers: dict, steps: int, decay_from: float) -> dict:
    return {n: torch.optim.lr_scheduler.LambdaLR(o, linear_decay(steps, decay_from)) for n, o in optimizers.items()}


def _unpaired(p: Params) -> Unpaired:
    cfg = p.ch3_adapter
    root = p.data.root("robotcar")
    day = load_role(root, "day", "train", _size(cfg))
    night = load_role(root, "night", "train", _size(cfg))
    return Unpaired(to_tensor(day.images), to_tensor(night.images), cfg.crop)


def cyclegan_step(cg: CycleGAN, day: torch.Tensor, night: torch.Tensor, update, extra_generator_loss=None) -> dict:
    """One CycleGAN step (eq:cycle_gan): the generators' update, then the discriminators'.

    ``extra_generator_loss(fake_night01) -> (loss, logs)`` is added to the generators' objective
    (the end-to-end adapter term) and back-propagated with it.
    """
    real_a, real_b = to_gan(day), to_gan(night)
    cg.set_discriminators_trainable(False)
    loss_g, logs, fakes = cg.generator_objective(real_a, real_b)
    if extra_generator_loss is not None:
        extra, extra_logs = extra_generator_loss(from_gan(fakes["fake_b"]))
        loss_g = loss_g + extra
        logs.update(extra_logs)
    update("generators", loss_g)
    cg.set_discriminators_trainable(True)
    loss_d, d_logs = cg.discriminator_objective(real_a, real_b, fakes["fake_a"].detach(), fakes["fake_b"].detach())
    update("discriminators", loss_d)
    return {**logs, **d_logs}


def train_cyclegan(p: Params, seed: int | None = None, out: Path | None = None) -> dict:
    """Stage ``cyclegan``: phase one, CycleGAN day (A) ↔ night (B) on unpaired training traversals
    (``seed``: default ``ch3_adapter.seed``; ``out``: default the stage's run dir)."""
    cfg = p.ch3_adapter
    seed = cfg.seed if seed is None else seed
    train = cfg.cyclegan.train
    data = _unpaired(p)
    seed_everything(seed)
    cg = build_cyclegan(cfg).to(choose_device(p.runtime.device))
    opts = _gan_optimizers(cg, cfg, train.lr)

    def step_fn(m, batch, update):
        return cyclegan_step(m, *batch, update)

    return fit_alternating(cg, opts, step_fn, data, train, out or run_dir("cyclegan"), seed=seed, runtime=p.runtime,
                           schedulers=_schedulers(opts, train.max_steps, cfg.cyclegan.decay_from))


def train_test_generator(p: Params) -> dict:
    """Stage ``test_generator``: phase one again from ``ch3_adapter.test_generator_seed``; its
    G_day→night makes the thesis-protocol night test images that no adapter was trained on."""
    return train_cyclegan(p, seed=p.ch3_adapter.test_generator_seed, out=run_dir("test_generator"))


def train_two_phase(p: Params, out: Path | None = None) -> dict:
    """Stage ``two_phase``: phase two, the adapter on eq:adpt_eq with the phase-one G and M frozen.

    The synthetic night of every day training frame, G_day→night(I_day), is computed once at
    full resolution (G is frozen and deterministic); crops and flips then apply to the pair.
    """
    cfg = p.ch3_adapter
    train = cfg.adapter.train
    device = choose_device(p.runtime.device)
    day = to_tensor(load_role(p.data.root("robotcar"), "day", "train", _size(cfg)).images)
    fake_night = translate(trained_generator(cfg, "cyclegan").to(device), day, device)
    M = frozen_segmenter(cfg).to(device)
    seed_everything(cfg.seed)
    adapter = build_adapter(cfg)
    target = cfg.adapter.target

    def loss_fn(net, batch):
        day_crop, night_crop = batch
        with torch.no_grad():
            day_logits = M(day_crop)
        return adapter_loss(M(net(night_crop)), day_logits, target), {}

    def sched(opt):
        return torch.optim.lr_scheduler.LambdaLR(opt, linear_decay(train.max_steps, cfg.cyclegan.decay_from))

    return fit(adapter, loss_fn, Aligned(day, fake_night, crop=cfg.crop), train, out or run_dir("two_phase"),
               seed=cfg.seed, runtime=p.runtime, scheduler_factory=sched)


def train_end_to_end(p: Params, out: Path | None = None) -> dict:
    """Stage ``end_to_end``: CycleGAN and adapter trained together (thesis, "End-to-end training").

    The generators' update minimises ``L_CycleGAN + λ_adpt · L_adpt`` (λ_adpt = 1 in the thesis),
    with L_adpt (eq:adpt_eq) on the generator's own fresh translation, so its gradient reaches
    G_day→night as well as A; the discriminators' update is CycleGAN's. Both networks start from
    scratch, with the seeds, steps and batch of the two-phase runs.
    """
    cfg = p.ch3_adapter
    train = cfg.end_to_end.train
    device = choose_device(p.runtime.device)
    data = _unpaired(p)
    M = frozen_segmenter(cfg).to(device)
    seed_everything(cfg.seed)
    cg = build_cyclegan(cfg)
    seed_everything(cfg.seed)
    adapter = build_adapter(cfg)
    modules = nn.ModuleDict({"cyclegan": cg, "adapter": adapter}).to(device)
    opts = _gan_optimizers(cg, cfg, train.lr, adapter)
    lam, target = cfg.end_to_end.lambda_adapter, cfg.adapter.target

    def step_fn(m, batch, update):
        day, night = batch

        def adapter_term(fake_night01):
            with torch.no_grad():
                day_logits = M(day)
            loss = adapter_loss(M(m["adapter"](fake_night01)), day_logits, target)
            return lam * loss, {"adapter": loss.detach()}

        return cyclegan_step(m["cyclegan"], day, night, update, adapter_term)

    return fit_alternating(modules, opts, step_fn, data, train, out or run_dir("end_to_end"), seed=cfg.seed,
                           runtime=p.runtime,
                           schedulers=_schedulers(opts, train.max_steps, cfg.cyclegan.decay_from))


# ------------------------------------------------------------------------------------ evaluation


def route(M: nn.Module, adapter: nn.Module | None, images01: torch.Tensor, condition: str,
          device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Segment a batch of one condition as deployed: (labels ``(N, H, W)`` uint8, M's input images).

    Day images go to M directly; night images pass through the adapter first (``adapter=None``:
    the unadapted baseline, M on everything).
    """
    if condition not in ROUTES:
        raise UserError(f"no route for condition {condition!r}; known: {', '.join(ROUTES)}")
    use_adapter = ROUTES[condition] is not None and adapter is not None
    inputs = _batched(adapter, images01, device, "adapt") if use_adapter else images01
    logits = _batched(M, inputs, device, "segment")
    return logits.argmax(1).byte(), inputs


def _per_image_rows(pred: np.ndarray, labels: np.ndarray, items: np.ndarray) -> list[dict]:
    rows = []
    for p, t, item in zip(pred, labels, items):
        rows.append({"item": int(item), **scores(confusion_matrix(p, t, NUM_TRAIN_CLASSES))})
    return rows


def _dataset_scores(pred: np.ndarray, labels: np.ndarray) -> dict:
    cm = confusion_matrix(pred, labels, NUM_TRAIN_CLASSES)
    iou = per_class_iou(cm)
    return {**scores(cm),
            "per_class_iou": {n: (None if math.isnan(v) else float(v)) for n, v in zip(TRAIN_CLASS_NAMES, iou)},
            "pixels": int(cm.sum())}


def score_systems(M: nn.Module, adapters: dict[str, nn.Module | None], night01: torch.Tensor,
                  label_sets: dict[str, np.ndarray], device: torch.device) -> tuple[dict, dict, dict]:
    """Each system (adapter, or None = M alone) on night images routed as night.

    Returns (labels predicted per system, M's input images per system, dataset scores per system
    and label source of ``label_sets``).
    """
    preds, inputs, result = {}, {}, {}
    for system, adapter in adapters.items():
        pred, adapted = route(M, adapter, night01, "night", device)
        preds[system], inputs[system] = pred.numpy(), adapted
        result[system] = {protocol: _dataset_scores(preds[system], lab) for protocol, lab in label_sets.items()}
    return preds, inputs, result


def adapted_detail(adapted: dict[str, torch.Tensor], night01: torch.Tensor) -> dict[str, float]:
    """Each adapter's finest-detail share over its input's (1 = keeps the input's balance of 2×2 detail)."""
    return {s: detail_share_ratio(x, night01) for s, x in adapted.items() if s != "no_adapter"}


def evaluate(p: Params) -> dict:
    """Stage ``evaluate``: metrics JSON, per-image CSVs (claims ledger), figure samples."""
    cfg = p.ch3_adapter
    device = choose_device(p.runtime.device)
    day, night = load_test_pairs(p.data.root("robotcar"), _size(cfg))
    if day.condition != "day" or night.condition != "night":
        raise UserError(f"test pair {day.name}/{night.name}: conditions are {day.condition!r}/{night.condition!r}, "
                        "expected day/night")
    M = frozen_segmenter(cfg).to(device)
    adapters = {"no_adapter": None, "two_phase": trained_adapter(cfg, "two_phase").to(device),
                "end_to_end": trained_adapter(cfg, "end_to_end").to(device)}
    generators = {"two_phase": trained_generator(cfg, "cyclegan").to(device),
                  "end_to_end": trained_generator(cfg, "end_to_end").to(device),
                  "test": trained_generator(cfg, "test_generator").to(device)}
    day_x, night_x = to_tensor(day.images), to_tensor(night.images)
    if not np.array_equal(day.labels, night.labels):  # same drive: the renderer's labels coincide
        print("note: day and night test labels differ; each is scored against its own")

    day_pred, _ = route(M, None, day_x, "day", device)
    day_pred = day_pred.numpy()
    # test set -> (night images, label source -> labels); m_day = M on the paired day frame
    generated_x = translate(generators["test"], day_x, device)
    test_sets = {"rendered": (night_x, {"exact": night.labels, "m_day": day_pred}),
                 "generated": (generated_x, {"exact": day.labels, "m_day": day_pred})}
    result: dict = {
        "day": {"exact": _dataset_scores(day_pred, day.labels)},
        "routing": {c: (r or "M directly") for c, r in ROUTES.items()},
        "_meta": {"day_test": day.name, "night_test": night.name, "frames": len(day_x),
                  "size": [cfg.height, cfg.width], "classes": NUM_TRAIN_CLASSES,
                  "adapter_target": cfg.adapter.target, "adapter_upsample": cfg.adapter.upsample,
                  "test_generator_seed": cfg.test_generator_seed,
                  "test_sets": {"rendered": "the rendered night test traversal (the day test drive at night)",
                                "generated": "the day test frames translated by the test generator, a CycleGAN "
                                             "trained as phase one's from another seed (thesis protocol)"},
                  "protocols": {"exact": "the renderer's labels (of the night frame; of the day frame when the "
                                         "night image is generated from it)",
                                "m_day": "M's labels on the paired day frame (the thesis's ground truth)"}},
    }
    preds, adapted = {}, {}
    for test_set, (images, label_sets) in test_sets.items():
        preds[test_set], adapted[test_set], scored = score_systems(M, adapters, images, label_sets, device)
        result["night" if test_set == "rendered" else "generated_night"] = scored
        for system in SYSTEMS:
            for protocol, lab in label_sets.items():
                write_csv(per_image_path(system, protocol, test_set),
                          _per_image_rows(preds[test_set][system], lab, night.timestamps))
    result["adapted_detail_share"] = {t: adapted_detail(adapted[t], test_sets[t][0]) for t in TEST_SETS}

    # The day→night translations of the day test frames, against the real night render of the
    # same scene (a paired check only the synthetic world allows), and how hard they are for M.
    fakes, translation = {}, {"identity_day_vs_night": float((day_x - night_x).abs().mean())}
    per_frame_err = {}
    for name, G in generators.items():
        fakes[name] = generated_x if name == "test" else translate(G, day_x, device)
        err = (fakes[name] - night_x).abs().mean(dim=(1, 2, 3))
        per_frame_err[name] = err.numpy()
        translation[name] = {
            "l1_to_real_night": float(err.mean()),
            "mean_brightness": float(fakes[name].mean()),
            "m_on_fake_night_exact": _dataset_scores(route(M, None, fakes[name], "night", device)[0].numpy(),
                                                     night.labels)["miou"],
        }
    translation["real_night_mean_brightness"] = float(night_x.mean())
    translation["day_mean_brightness"] = float(day_x.mean())
    result["translation"] = translation

    n = len(day_x)
    even = np.unique(np.linspace(0, n - 1, min(N_SAMPLES_EVEN, n)).round().astype(int))
    worst = [int(i) for i in np.argsort(-per_frame_err["two_phase"]) if i not in even][:N_SAMPLES_WORST]
    idx = np.concatenate([even, np.asarray(worst, dtype=int)]).astype(int)
    rendered, generated = preds["rendered"], preds["generated"]
    samples = {
        "index": idx, "timestamps": day.timestamps[idx], "worst_translated": np.isin(idx, worst),
        "day": day.images[idx], "night": night.images[idx], "labels": night.labels[idx], "pred_day": day_pred[idx],
        **{f"fake_night_{k}": to_uint8(v[idx]) for k, v in fakes.items()},
        **{f"pred_{k}": v[idx] for k, v in rendered.items()},
        **{f"pred_generated_{k}": v[idx] for k, v in generated.items()},
        **{f"adapted_{k}": to_uint8(adapted["rendered"][k][idx]) for k in ("two_phase", "end_to_end")},
        **{f"translation_l1_{k}": v[idx] for k, v in per_frame_err.items()},
    }

    write_npz(SAMPLES, samples)
    atomic_write_json(METRICS, result)
    return result


STAGES = {"segmenter": train_segmenter, "cyclegan": train_cyclegan, "two_phase": train_two_phase,
          "end_to_end": train_end_to_end, "test_generator": train_test_generator, "evaluate": evaluate}


def run(step: str, p: Params) -> dict:
    if step not in STAGES:
        raise UserError(f"unknown ch3 adapter step {step!r}; choose one of {', '.join(STAGES)}")
    return STAGES[step](p)
