"""Typed schema of ``params.yaml``, the three presets, and validation.

``params.yaml`` holds the *materialised* configuration: every value is written out, nothing is
resolved from another key. ``python -m depthcast params --preset NAME`` writes it. Any unknown
key, wrong type or impossible value raises :class:`ConfigError` whose message is one line naming
the key, before a stage does any work.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ruamel.yaml import YAML, YAMLError
from typing_extensions import TypedDict

from depthcast import layout
from depthcast.errors import UserError

PRESETS = ("smoke", "cpu", "paper")
DEFAULT_PARAMS = Path("params.yaml")

# Encoders downsample by 2**5: every network input side must be a multiple of this.
NETWORK_STRIDE = 32

PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
# random seeds: torch.manual_seed overflows beyond 64 bits; 63 leave room for a signed int64
Seed = Annotated[int, Field(ge=0, lt=2**63)]


class ConfigError(UserError, ValueError):
    """A bad ``params.yaml``; ``str(err)`` is one line naming the key and the problem."""


def _depth_range_ordered(section):
    """Validator of the sections with a ``min_depth`` < ``max_depth`` pair."""
    if section.max_depth <= section.min_depth:
        raise ValueError(f"max_depth ({section.max_depth}) must exceed min_depth ({section.min_depth})")
    return section


class Section(BaseModel):
    # strict: "8.0" is not a batch size nor "yes" a boolean; say so instead of coercing.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


DATASETS = ("kitti", "kitti_odometry", "cityscapes", "nyu_v2", "cifar10", "robotcar")
# Where the prepare stages render the synthetic stand-ins (fixed: it is each stage's DVC output).
SYNTH_ROOT = Path("data/synth")


class DataConfig(Section):
    """Where each dataset lives, and the network input resolution.

    A root equal to ``data/synth/<dataset>`` is rendered there by the ``prepare_<dataset>`` stage;
    any other root is a real dataset in its original layout, which the stage checks and every
    later stage reads in place (DESIGN §4).
    """

    kitti_root: str
    kitti_odometry_root: str
    cityscapes_root: str
    nyu_v2_root: str
    cifar10_root: str
    robotcar_root: str
    height: PositiveInt
    width: PositiveInt

    def root(self, dataset: str) -> Path:
        return Path(getattr(self, f"{dataset}_root"))

    def is_synthetic(self, dataset: str) -> bool:
        return self.root(dataset).resolve() == (SYNTH_ROOT / dataset).resolve()

    @field_validator("height", "width")
    @classmethod
    def _divisible_by_stride(cls, v: int) -> int:
        if v % NETWORK_STRIDE:
            raise ValueError(f"must be a multiple of {NETWORK_STRIDE} (the encoders' stride), got {v}")
        return v


class TrainConfig(Section):
    """Settings of the shared training loop (``depthcast.training``); each model carries its own copy.
    Where and how the process runs (device, loader workers, determinism, threads) is ``runtime``."""

    batch_size: PositiveInt  # global batch: split evenly over the torchrun processes
    lr: PositiveFloat
    weight_decay: NonNegativeFloat
    max_steps: PositiveInt
    checkpoint_every: PositiveInt
    log_every: PositiveInt


# ``runtime.cpu_capability``: "auto" leaves the choice to torch (the best this CPU has); the others are
# ATen's own names (ATEN_CPU_CAPABILITY), "default" being its portable kernels without AVX
CpuCapability = Literal["auto", "default", "avx2", "avx512"]
CPU_CAPABILITIES: tuple[str, ...] = get_args(CpuCapability)


class RuntimeConfig(Section):
    """How every stage's process runs; one section for all stages, applied by the entry point
    (``depthcast.runtime.apply``) before the stage's work, and declared by every stage in dvc.yaml.

    The floats of a training depend on ``threads`` (the order of reductions), on
    ``cpu_capability`` (the vector width of ATen's and oneDNN's CPU kernels) and on
    ``num_workers`` (0: augmentations draw from the main process's RNG; more: each sample is seeded
    from (seed, epoch, index)); ``deterministic`` also refuses non-deterministic GPU kernels.
    """

    device: Literal["auto", "cpu", "cuda"]
    num_workers: NonNegativeInt          # DataLoader worker processes of the trainings
    deterministic: bool                  # torch.use_deterministic_algorithms, cuDNN benchmark off
    threads: PositiveInt                 # torch intra-op CPU threads (and OMP/MKL for child processes)
    cpu_capability: CpuCapability


class DepthEvalConfig(Section):
    """The depth evaluation protocol of DESIGN §5 / thesis sec:depth-eval."""

    min_depth: PositiveFloat
    max_depth: PositiveFloat
    crop: Literal["garg", "eigen", "none"]
    median_scaling: bool
    # Which KITTI ground truth is scored (depthcast.evaluation.kitti_gt): the test frame's raw LiDAR
    # scan projected into the camera (the Eigen protocol the thesis follows: "all points that have
    # LiDAR ground truth"), exactly (lidar) or as the community's GT export does it (lidar_export:
    # forward distance, one pixel up-left; what the published rows are scored on), or the improved
    # dense GT of proj_depth/groundtruth (Uhrig et al.; 652 of 697 real test frames).
    gt: Literal["lidar", "lidar_export", "improved"]
    batch_size: PositiveInt   # test images per forward pass (depthcast.evaluation.depth)
    samples: NonNegativeInt   # first test images whose maps are kept in results/<ch>/samples/ for figures

    _range = model_validator(mode="after")(lambda self: _depth_range_ordered(self))


class BackgroundConfig(Section):
    """The worked example of tab:depth_metrics: a sparse LiDAR-like map of KITTI size."""

    example_height: PositiveInt
    example_width: PositiveInt
    lidar_density: Annotated[float, Field(gt=0, le=1)]
    seed: Seed


class Size(Section):
    height: PositiveInt
    width: PositiveInt


class SynthKittiConfig(Size):
    """The synthetic KITTI raw: drives of ``frames`` frames, split by drive like Eigen's."""

    train_drives: PositiveInt
    test_drives: PositiveInt
    frames: Annotated[int, Field(ge=16)]
    test_every: PositiveInt           # every n-th frame with enough context enters the test list
    stop_drives: NonNegativeInt       # drives that start standing still (Zhou's list drops those frames)
    texture_detail: Annotated[float, Field(ge=0, le=1)]  # world.Style.texture_detail: 0 smooth, 1 street detail

    @model_validator(mode="after")
    def _stops_in_training_drives(self) -> "SynthKittiConfig":
        if self.stop_drives > self.train_drives:
            raise ValueError(f"stop_drives ({self.stop_drives}) cannot exceed train_drives ({self.train_drives})")
        return self


class SynthOdometryConfig(Size):
    sequences: Annotated[int, Field(ge=11, le=22)]   # 00-10 as in KITTI odometry (+ test-only 11-21)
    frames: Annotated[int, Field(ge=16)]
    texture_detail: Annotated[float, Field(ge=0, le=1)]


class SynthCityscapesConfig(Size):
    train: PositiveInt
    val: PositiveInt
    context: NonNegativeInt           # video frames rendered before each annotated val frame


class SynthNyuConfig(Size):
    train: PositiveInt
    test: PositiveInt


class SynthCifarConfig(Section):
    train_per_class: PositiveInt
    test_per_class: PositiveInt


class SynthRobotcarConfig(Size):
    train_frames: PositiveInt         # per condition (day, night): unpaired training traversals
    test_frames: Annotated[int, Field(ge=8)]   # paired day/night and weather test traversals


class SynthConfig(Section):
    """Sizes of the rendered stand-ins (only used where a dataset's root is synthetic)."""

    seed: Seed
    workers: PositiveInt
    kitti: SynthKittiConfig
    kitti_odometry: SynthOdometryConfig
    cityscapes: SynthCityscapesConfig
    nyu_v2: SynthNyuConfig
    cifar10: SynthCifarConfig
    robotcar: SynthRobotcarConfig


class DepthNetConfig(Section):
    """A monocular depth network and its pose network (thesis ch4 "Depth branch", ch6 setup)."""

    encoder: str                       # timm model name, e.g. resnet18, resnet34, efficientnet_b0
    encoder_weights: str | None        # local weights file; null = from scratch (nothing is downloaded)
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]
    pose_encoder: str
    pose_weights: str | None
    min_depth: PositiveFloat           # D = 1 / (a sigma + b) spans [min_depth, max_depth]
    max_depth: PositiveFloat
    # the untrained heads' output (models.depth_decoder.DepthDecoder); null: PyTorch's init (~0.5)
    initial_sigmoid: Annotated[float, Field(gt=0, lt=1)] | None

    _range = model_validator(mode="after")(lambda self: _depth_range_ordered(self))


class ObjectiveConfig(Section):
    """The self-supervised objective (``depthcast.losses.reprojection``); every part switchable."""

    ssim_alpha: Annotated[float, Field(ge=0, le=1)]   # weight of L1 in eq:ssim (thesis 0.15)
    smoothness: NonNegativeFloat                      # alpha_d (thesis 1e-3)
    scales: Annotated[int, Field(ge=1, le=4)]
    min_reprojection: bool
    automask: bool
    upsample: bool                                    # every scale's error at full resolution


class PretrainConfig(Section):
    """The ImageNet stand-in: an encoder classifying the synthetic object crops (no depth seen)."""

    encoder: str
    size: PositiveInt          # crops (32x32) are resized to size x size
    train: TrainConfig


class Ch4VariantConfig(Section):
    """One trained model of chapter 4's instance study.

    ``family``: ``instance_depth`` (ours and the ablations A1-A6 of tab:ablations,
    ``models.instance_depth``), ``insta_dm`` or ``manydepth`` (the comparisons; their sizes are
    ``ch4.instance.insta_dm`` / ``manydepth``). The switches of tab:ablations apply to
    ``instance_depth`` only (null for the others): ``ego_level``, the pyramid level (stride) the
    ego pose is read from (32 = the backbone's last stage, A1); ``shared_backbone``, one backbone
    for depth and pose (A5 on); ``piecewise``, a rigid pose per instance (A6 on); ``pyramid``,
    ``base`` (``ch4.instance.ours.fpn``), ``resnet`` (A1, overridden by ``ch4.instance.resnet_fpn``)
    or ``larger`` (A7 = ours, ``ch4.instance.larger_fpn``).
    """

    family: Literal["instance_depth", "insta_dm", "manydepth"]
    ego_level: Literal[4, 8, 16, 32] | None
    shared_backbone: bool | None
    piecewise: bool | None
    pyramid: Literal["base", "resnet", "larger"] | None

    @model_validator(mode="after")
    def _switches_apply(self) -> "Ch4VariantConfig":
        switches = {k: getattr(self, k) for k in ("ego_level", "shared_backbone", "piecewise", "pyramid")}
        if self.family == "instance_depth":
            unset = [k for k, v in switches.items() if v is None]
            if unset:
                raise ValueError(f"an instance_depth variant sets {', '.join(unset)}")
        elif any(v is not None for v in switches.values()):
            raise ValueError(f"{self.family} has none of the instance_depth switches: set "
                             f"{', '.join(k for k, v in switches.items() if v is not None)} to null")
        return self

    @property
    def has_object_poses(self) -> bool:
        """A rigid pose per instance: Insta-DM, or an instance_depth variant with ``piecewise``."""
        return self.family == "insta_dm" or (self.family == "instance_depth" and bool(self.piecewise))


class Ch4ReplicatesConfig(Section):
    """The instance study's arms trained again under other seeds (stages ``train_ch4_replicate`` /
    ``evaluate_ch4_replicate``, one per variant x seed; ``runs/ch4/seeds/<variant>_seed<s>``). With
    the variants' main runs (the top-level ``seed``), the ledger's chapter-4 claims pair the arms
    seed by seed, and their intervals resample seeds as well as test images."""

    variants: list[str]          # keys of ch4.variants
    seeds: list[Seed]            # besides the top-level seed; [] = one run per arm

    @model_validator(mode="after")
    def _each_once(self) -> "Ch4ReplicatesConfig":
        for key in ("variants", "seeds"):
            values = getattr(self, key)
            if len(set(values)) != len(values):
                raise ValueError(f"{key}: a value is named twice")
        return self


class Ch4Config(Section):
    """Chapter 4: the Monodepth2-style baseline and the instance-aware study."""

    model: DepthNetConfig
    loss: ObjectiveConfig
    train: TrainConfig
    precision: Literal["fp32", "bf16"]   # bf16 autocast for the networks; losses and geometry in fp32
    stereo: bool                         # the baseline also warps the other camera's frame (Monodepth2 MS)
    lr_decay_at: Annotated[float, Field(gt=0, le=1)]   # share of max_steps after which lr drops x0.1
    augment: bool                        # flip + colour jitter (thesis p = 0.5 / p = 1)
    automask_warmup: NonNegativeInt      # first steps without the auto-mask (0 = the thesis's objective throughout)
    instance: Ch4InstanceConfig
    # the instance study's trained models (tab:ablations, tab:results, tab:staticVSdynamic), each a
    # stage of its own (dvc.yaml foreach): adding a row is adding an entry
    variants: dict[Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_+=-]*$")], Ch4VariantConfig]
    # the variants whose object poses are scored against the renderer's (stage object_poses_ch4)
    # and those the diagnosis probes (stage diagnose_ch4); dvc.yaml iterates over both lists
    object_pose_variants: Annotated[list[str], Field(min_length=1)]
    diagnosis_variants: Annotated[list[str], Field(min_length=1)]
    # the arms trained again under other seeds, so that a claim's interval holds training noise
    replicates: Ch4ReplicatesConfig

    @model_validator(mode="after")
    def _ours_is_a_variant(self) -> "Ch4Config":
        if "ours" not in self.variants or self.variants["ours"].family != "instance_depth":
            raise ValueError("variants: 'ours' (the thesis's full model, A7) must be an instance_depth entry")
        if "A7" in self.variants:   # A7's results are ours's run, scored under its ablation name
            raise ValueError("variants: 'A7' is ours (the entry 'ours'); name another variant differently")
        for key in ("object_pose_variants", "diagnosis_variants"):
            names = getattr(self, key)
            unknown = [n for n in names if n not in self.variants]
            if unknown:
                raise ValueError(f"{key}: {', '.join(unknown)} not in ch4.variants ({', '.join(self.variants)})")
            if len(set(names)) != len(names):
                raise ValueError(f"{key}: a variant is named twice")
        unknown = [n for n in self.replicates.variants if n not in self.variants]
        if unknown:
            raise ValueError(f"replicates.variants: {', '.join(unknown)} not in ch4.variants ({', '.join(self.variants)})")
        rigid = [n for n in self.object_pose_variants if not self.variants[n].has_object_poses]
        if rigid:
            raise ValueError(f"object_pose_variants: without object poses: {', '.join(rigid)}")
        return self


class _OptionMap(TypedDict, total=False):
    # a params mapping onto an options dataclass of ``depthcast.models``: any subset of its fields
    # (the dataclass's defaults fill the rest), typed, an unknown key refused. Plain dicts, so the
    # model code reads them as before; tests/test_config.py checks the keys against the dataclasses.
    __pydantic_config__ = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)  # type: ignore[misc]


class FPNOptionsMap(_OptionMap, total=False):
    """``models.fpn.FPNOptions``: the chapter-4 backbone and pyramid."""

    backbone: str
    weights: str | None
    channels: PositiveInt
    repeats: PositiveInt
    in_chans: PositiveInt


class InstancePoseOptionsMap(_OptionMap, total=False):
    """``models.instance_pose.InstancePoseOptions``: the per-instance pose transformer."""

    roi_size: PositiveInt
    sampling_ratio: PositiveInt
    d_model: PositiveInt
    heads: PositiveInt
    ffn: PositiveInt
    encoder_layers: PositiveInt
    decoder_layers: PositiveInt
    dropout: Annotated[float, Field(ge=0, lt=1)]
    box_embedding: bool


class InstanceDepthOptionsMap(_OptionMap, total=False):
    """``models.instance_depth.InstanceDepthOptions``: ours (= A7), the base of A1-A6."""

    fpn: FPNOptionsMap
    pose_fpn: FPNOptionsMap | None
    shared_backbone: bool
    ego_level: Literal[4, 8, 16, 32]
    ego_width: PositiveInt
    piecewise: bool
    instance: InstancePoseOptionsMap
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]
    scales: Annotated[int, Field(ge=1, le=4)]
    num_sources: PositiveInt
    min_depth: PositiveFloat
    max_depth: PositiveFloat
    max_instances: PositiveInt


class InstaDMOptionsMap(_OptionMap, total=False):
    """``models.insta_dm.InstaDMOptions``: the Insta-DM-style comparison."""

    encoder: str
    encoder_weights: str | None
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]
    scales: Annotated[int, Field(ge=1, le=4)]
    pose_encoder: str
    pose_weights: str | None
    object_encoder: str
    object_weights: str | None
    min_depth: PositiveFloat
    max_depth: PositiveFloat
    warp_source_by_ego: bool


class ManyDepthOptionsMap(_OptionMap, total=False):
    """``models.manydepth.ManyDepthOptions``: the ManyDepth-style comparison."""

    encoder: str
    encoder_weights: str | None
    pose_encoder: str
    pose_weights: str | None
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]
    scales: Annotated[int, Field(ge=1, le=4)]
    num_bins: PositiveInt
    matching_channels: PositiveInt
    binning: Literal["linear", "inverse"]
    bins_momentum: Annotated[float, Field(ge=0, le=1)]
    min_depth: PositiveFloat
    init_min_depth: PositiveFloat
    init_max_depth: PositiveFloat
    max_depth: PositiveFloat
    consistency_threshold: PositiveFloat
    matching_sources: list[NonNegativeInt]


class SegmenterOptionsMap(_OptionMap, total=False):
    """``models.instance_segmenter.SegmenterOptions``: the Mask R-CNN's sizes."""

    backbone: str
    weights: str | None
    fpn_channels: PositiveInt
    fpn_repeats: PositiveInt
    anchor_sizes: list[PositiveInt]
    aspect_ratios: list[PositiveFloat]
    rpn_pre_nms_top_n_train: PositiveInt
    rpn_post_nms_top_n_train: PositiveInt
    rpn_pre_nms_top_n_test: PositiveInt
    rpn_post_nms_top_n_test: PositiveInt
    rpn_batch_size_per_image: PositiveInt
    box_batch_size_per_image: PositiveInt
    representation_size: PositiveInt
    mask_layers: list[PositiveInt]
    box_score_thresh: Annotated[float, Field(ge=0, le=1)]
    box_nms_thresh: Annotated[float, Field(gt=0, le=1)]
    detections_per_img: PositiveInt


class SegmenterStageMap(_OptionMap, total=False):
    """``experiments.ch4_segmenter.SegmenterStageConfig`` less what the stage adds (``kitti_root``, ``seed``)."""

    height: PositiveInt
    width: PositiveInt
    model: SegmenterOptionsMap
    train: TrainConfig
    class_map: dict[str, str]
    min_area: PositiveInt
    flip: bool
    max_train_images: PositiveInt | None
    max_eval_images: PositiveInt | None
    score_threshold: Annotated[float, Field(ge=0, le=1)]


class Ch4InstanceConfig(Section):
    """Chapter 4's instance-aware study: ours (= A7), A1-A6, Insta-DM- and ManyDepth-style.

    The model sections are typed subsets of their ``depthcast.models`` options dataclasses (``ours``:
    ``InstanceDepthOptions``, ``insta_dm``: ``InstaDMOptions``, ``manydepth``: ``ManyDepthOptions``;
    ``segmenter``: ``experiments.ch4_segmenter.SegmenterStageConfig``), kept as plain mappings that
    the model code turns into its options; the dataclasses' defaults fill the keys left out.
    """

    masks: Literal["gt", "segmenter"]    # instance masks: the renderer's, or the frozen segmenter's
    max_instances: PositiveInt           # per image, the largest first
    min_instance_pixels: PositiveInt     # at the network size
    ema_decay: Annotated[float, Field(ge=0, lt=1)]   # weight EMA (thesis 0.995); 0 = off
    automask_warmup: NonNegativeInt
    instance_warmup: NonNegativeInt      # first steps warped rigidly (the instance poses enter after)
    lr_decay_at: Annotated[float, Field(gt=0, le=1)]
    train: TrainConfig
    ours: InstanceDepthOptionsMap
    resnet_fpn: FPNOptionsMap            # A1's pyramid: overrides of ours.fpn
    larger_fpn: FPNOptionsMap            # A7's (= ours) pyramid: overrides of ours.fpn
    insta_dm: InstaDMOptionsMap
    manydepth: ManyDepthOptionsMap
    segmenter: SegmenterStageMap


class Ch5NetConfig(Section):
    """Chapter 5's networks (``depthcast.models.forecaster``): the encoders, the TAM, the decoder."""

    encoder: str                       # timm model, applied to every context frame (thesis ResNet-34)
    encoder_weights: str | None        # local weights file; null = from scratch
    pose_encoder: str
    pose_weights: str | None
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]   # strides 1 .. 16
    # the TAM forecaster's decoder: "transposed" = the thesis's (transposed convolutions + BatchNorm,
    # skips from the present frame's first and last levels); "monodepth2" = the kit's decoder over the
    # present frame's whole pyramid, which can start from a trained single-frame decoder
    # (ForecastMonodepth2 always has the Monodepth2 decoder)
    decoder: Literal["transposed", "monodepth2"]
    # a trained Monodepth2-style model's weights (its "decoder." tensors are read); null = from scratch
    decoder_weights: str | None
    # a trained Monodepth2-style model's weights whose frame-pair pose decoder ("pose.decoder.") starts
    # the forecast pose decoder, its output scaled by the horizon (constant velocity); null = from scratch
    pose_decoder_weights: str | None
    embed_channels: PositiveInt        # the TAM's embedding projection: 1x1 conv to this, then linear
    d_model: PositiveInt               # thesis 2048
    heads: PositiveInt                 # thesis 16
    layers: PositiveInt                # thesis N = 3
    ffn: PositiveInt                   # transformer feed-forward width
    pose_width: PositiveInt            # the pose decoder's channels (Monodepth2: 256)
    min_depth: PositiveFloat           # D = 1 / (a sigma + b) in [min_depth, max_depth] (thesis 0.1 .. 100)
    max_depth: PositiveFloat

    _range = model_validator(mode="after")(lambda self: _depth_range_ordered(self))

    @model_validator(mode="after")
    def _heads_divide(self) -> "Ch5NetConfig":
        if self.d_model % self.heads:
            raise ValueError(f"d_model ({self.d_model}) must be a multiple of heads ({self.heads})")
        return self


class Ch5VariantConfig(Section):
    """One trained chapter-5 model: a row of tab:depth-accuracy or tab:ablation.

    ``family``: ``tam`` (the thesis's forecaster) or ``forecast_monodepth2`` (Monodepth2 on the
    concatenated context); ``horizon``: n frames ahead (5 = 0.5 s, 10 = 1 s at 10 Hz); the four
    ablation switches of tab:ablation: (a) ``tam`` false = the last-level features concatenated,
    (b) ``shared_encoder`` = the pose decoder on the depth encoder's features, (c) ``scales`` 1,
    (d) ``automask`` false. ForecastMonodepth2 has neither a TAM nor a shared encoder.
    """

    family: Literal["tam", "forecast_monodepth2"]
    horizon: PositiveInt
    tam: bool
    shared_encoder: bool
    scales: Annotated[int, Field(ge=1, le=4)]
    automask: bool

    @model_validator(mode="after")
    def _switches_apply(self) -> "Ch5VariantConfig":
        if self.family == "forecast_monodepth2" and (self.tam or self.shared_encoder):
            raise ValueError("forecast_monodepth2 has no TAM and no shared encoder: set tam and shared_encoder false")
        return self


class Ch5PoseConfig(Section):
    """tab:pose: the forecaster and a non-forecasting pose network trained on the odometry
    sequences ``train_sequences`` (00-08), scored on ``test_sequences`` (09, 10).

    ``warm_start``: false = both from scratch (the thesis: real KITTI raw, which the depth models
    are trained on, holds the odometry test sequences); true = the forecaster starts as the depth
    forecasters do (``ch5.model``'s weight files) and the non-forecasting network from the trained
    Monodepth2-style model those name (``ch5.model.decoder_weights``, loaded whole) — sound only
    where the depth models' training drives are not the odometry test sequences (the synthetic
    world renders them apart)."""

    train_sequences: Annotated[list[NonNegativeInt], Field(min_length=1)]
    test_sequences: Annotated[list[NonNegativeInt], Field(min_length=1)]
    horizon: PositiveInt                 # the forecast step n; ATE snippets are 5 poses n frames apart
    warm_start: bool
    train: TrainConfig

    @model_validator(mode="after")
    def _no_leakage(self) -> "Ch5PoseConfig":
        shared = sorted(set(self.train_sequences) & set(self.test_sequences))
        if shared:
            raise ValueError(f"sequences {shared} are both trained and tested on")
        return self


class Ch5Config(Section):
    """Chapter 5: self-supervised forecasting of depth and ego-motion (experiments/ch5.py)."""

    context: PositiveInt                 # k context frames t-(k-1) .. t (thesis 4)
    model: Ch5NetConfig
    loss: ObjectiveConfig                # the variants' scales / automask override these two
    train: TrainConfig
    precision: Literal["fp32", "bf16"]
    lr_decay_at: Annotated[float, Field(gt=0, le=1)]   # thesis: x0.1 at epoch 15 of 20
    augment: bool                        # flip p = 0.5 + colour jitter, the same on every frame of a snippet
    automask_warmup: NonNegativeInt
    # each key names its result files and its stages' params (ch5.variants.KEY): no dots in it
    variants: dict[Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_+=-]*$")], Ch5VariantConfig]
    pose: Ch5PoseConfig

    @model_validator(mode="after")
    def _has_variants(self) -> "Ch5Config":
        if not self.variants:
            raise ValueError("variants must name at least one model")
        return self


class Ch6NetConfig(Section):
    """STDepthFormer's networks (``depthcast.models.stdepthformer``; thesis ch6 "Architecture")."""

    backbone: str                      # timm Swin architecture (thesis: Swin-T)
    backbone_weights: str | None       # local weights file of that architecture; null = from scratch
    embed_dim: PositiveInt             # the backbone's patch embedding (Swin-T 96)
    depths: Annotated[list[PositiveInt], Field(min_length=4, max_length=4)]   # Swin-T [2, 2, 6, 2]
    heads: Annotated[list[PositiveInt], Field(min_length=4, max_length=4)]    # Swin-T [3, 6, 12, 24]
    window: PositiveInt                # the backbone's attention window (Swin-T 7)
    st_embed: PositiveInt              # ST-block and state-predictor embedding (thesis 96)
    st_depth: PositiveInt              # Swin blocks in each (thesis 2)
    st_heads: Annotated[list[PositiveInt], Field(min_length=4, max_length=4)]  # high to low resolution (thesis [3, 6, 12, 24])
    st_window: Annotated[int, Field(ge=2, multiple_of=2)]   # w: windows of w x w patches (x k frames in the ST-block)
    decoder_channels: Annotated[list[PositiveInt], Field(min_length=5, max_length=5)]   # strides 1 .. 16
    pose_encoder: str
    pose_weights: str | None           # a frame-pair pose encoder's weights, spread over the triplet
    pose_width: PositiveInt
    kl_weight: NonNegativeFloat        # E2: weight of the latent's KL divergence in the loss
    min_depth: PositiveFloat           # D = 1 / (a sigma + b) in [min_depth, max_depth] for training (thesis 0.1 .. 100)
    max_depth: PositiveFloat
    eval_min_depth: PositiveFloat      # ... and in [eval_min_depth, max_depth] at evaluation (thesis 0.5)

    _range = model_validator(mode="after")(lambda self: _depth_range_ordered(self))

    @model_validator(mode="after")
    def _heads_divide(self) -> "Ch6NetConfig":
        for i, h in enumerate(self.heads):
            if (self.embed_dim * 2 ** i) % h:
                raise ValueError(f"heads[{i}] ({h}) must divide the backbone's stage-{i} width {self.embed_dim * 2 ** i}")
        bad = [h for h in self.st_heads if self.st_embed % h]
        if bad:
            raise ValueError(f"st_heads {bad} do not divide st_embed ({self.st_embed})")
        if not self.min_depth <= self.eval_min_depth < self.max_depth:
            raise ValueError("eval_min_depth must lie in [min_depth, max_depth)")
        return self


class Ch6VariantConfig(Section):
    """One trained STDepthFormer: the full model, an ablation of fig:ablations-chap6 or the
    inference-only model of fig:generalization_study.

    ``targets``: the depth states output (thesis {0, 1, 3, 5}; the inference-only model [0]);
    ``state_predictor``: ``shared`` (thesis), ``unshared`` (E1), ``vae`` (E2); ``stereo`` (E3):
    each target warped from the rig's other camera with the known extrinsics, no pose network;
    ``context``: the variant's own k (null: ``ch6.context``); 1 for ``ch6.single_frame``, the
    single-frame Swin model (DepthFormer-like) of fig:generalization_study; ``steps``: its own
    training steps (null: ``ch6.train.max_steps``).
    """

    targets: Annotated[list[NonNegativeInt], Field(min_length=1)]
    context: PositiveInt | None
    steps: PositiveInt | None
    state_predictor: Literal["shared", "unshared", "vae"]
    stereo: bool
    scored: Annotated[list[NonNegativeInt], Field(min_length=1)]   # the targets evaluated on the test split

    @field_validator("targets", "scored")
    @classmethod
    def _increasing(cls, v: list[int]) -> list[int]:
        if v != sorted(set(v)):
            raise ValueError(f"must be increasing without repeats, got {v}")
        return v

    @model_validator(mode="after")
    def _scored_are_targets(self) -> "Ch6VariantConfig":
        if not set(self.scored) <= set(self.targets):
            raise ValueError(f"scored {self.scored} must be among the targets {self.targets}")
        return self


GENERALISATION = "generalisation"   # results/ch6/{metrics,per_image}/generalisation/
SINGLE_FRAME = "single_frame"       # ch6.single_frame, trained into runs/ch6/single_frame


class Ch6GeneralisationConfig(Section):
    """fig:generalization_study (``depthcast.experiments.ch6_generalisation``): depth inference
    without retraining under a domain gap (the Cityscapes stand-in, its disparity GT), wrong
    intrinsics (KITTI test split with ``focal_px`` and a centred principal point) and weather (the
    RobotCar stand-in's traversals of ``weather``), against chapter 4's ManyDepth-style model."""

    variants: Annotated[list[str], Field(min_length=1)]   # ch6 variants compared (inference-only, single-frame)
    cityscapes_split: Literal["train", "val", "test"]
    focal_px: PositiveFloat             # the wrong focal length, in pixels of the network input (thesis f = 1)
    weather: Annotated[list[str], Field(min_length=1)]    # RobotCar conditions, as each traversal's condition.txt names it
    # RobotCar's normalised intrinsics fx/W, fy/H, cx/W, cy/H: the dataset keeps its camera models
    # apart from the images (the SDK's models/); the stand-in renders with the Bumblebee XB3 centre's
    robotcar_intrinsics: Annotated[list[PositiveFloat], Field(min_length=4, max_length=4)]


class Ch6StereoScaleConfig(Section):
    """E3 warm-started from the monocular single-frame model: the depth factors tried before
    training, geometrically spaced from ``low`` to ``high``, each scored by the stereo photometric
    error over the first ``snippets`` training snippets (``depthcast.depthkit.stdepth.fit_stereo_scale``)."""

    low: PositiveFloat
    high: PositiveFloat
    candidates: Annotated[int, Field(ge=2)]
    snippets: PositiveInt

    @model_validator(mode="after")
    def _ordered(self) -> "Ch6StereoScaleConfig":
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        return self

    def factors(self) -> list[float]:
        ratio = (self.high / self.low) ** (1.0 / (self.candidates - 1))
        return [self.low * ratio ** i for i in range(self.candidates)]


class Ch6Config(Section):
    """Chapter 6: STDepthFormer, video-to-video depth (experiments/ch6.py)."""

    context: PositiveInt                 # k context frames t-(k-1) .. t (thesis 4)
    model: Ch6NetConfig
    loss: ObjectiveConfig
    train: TrainConfig
    precision: Literal["fp32", "bf16"]
    lr_decay_at: Annotated[float, Field(gt=0, le=1)]   # share of max_steps after which lr drops x0.1 (1 = never)
    augment: bool                        # flip p = 0.5 + colour jitter p = 1, the same on every frame
    automask_warmup_share: Annotated[float, Field(ge=0, lt=1)]   # share of a model's steps without the auto-mask
    vae_samples: Annotated[int, Field(ge=2)]   # E2: samples per test image to measure whether hypotheses differ
    # each key names its result files and its stages' params (ch6.variants.KEY): no dots in it
    variants: dict[Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_+=-]*$")], Ch6VariantConfig]
    # the single-frame Swin model (k = 1, D(t)): fig:generalization_study's DepthFormer-like
    # baseline, trained first (runs/ch6/single_frame); with warm_start every variant starts from the
    # tensors of it that fit (cpu / smoke: the stand-in for the thesis's ImageNet Swin-T)
    single_frame: Ch6VariantConfig
    warm_start: bool
    stereo_scale: Ch6StereoScaleConfig   # read when a stereo variant is warm-started
    generalisation: Ch6GeneralisationConfig

    @model_validator(mode="after")
    def _has_variants(self) -> "Ch6Config":
        if not self.variants:
            raise ValueError("variants must name at least one model")
        taken = {GENERALISATION: "the generalisation study's results", SINGLE_FRAME: "ch6.single_frame"}
        if clash := sorted(set(taken) & set(self.variants)):
            raise ValueError(f"variant name {clash[0]!r} is taken by {taken[clash[0]]}")
        if self.single_frame.context != 1 or self.single_frame.targets != [0]:
            raise ValueError("single_frame must see the present frame alone (context: 1) and output D(t) (targets: [0])")
        missing = [v for v in self.generalisation.variants if v not in {*self.variants, SINGLE_FRAME}]
        if missing:
            raise ValueError(f"generalisation.variants {missing} are neither in ch6.variants nor {SINGLE_FRAME!r}")
        return self

    def context_of(self, variant: Ch6VariantConfig) -> int:
        return variant.context or self.context


class Ch3SegmenterConfig(Section):
    """The segmentation model M of chapter 3 (DeepLabV3+, ``depthcast.models.segmentation``)."""

    encoder: str                       # timm backbone, from scratch (nothing is downloaded)
    encoder_width: NonNegativeInt      # ResNet stage widths w, 2w, 4w, 8w; 0 = the backbone's own
    aspp_rates: Annotated[list[PositiveInt], Field(min_length=3, max_length=3)]   # atrous rates at stride 16
    decoder_channels: PositiveInt      # ASPP and decoder width (the library ties them)
    train: TrainConfig                 # on the day training traversal, cross-entropy, flips only


class Ch3CycleGanConfig(Section):
    """The day→night CycleGAN (``depthcast.models.gan``): ResNet generators, PatchGAN discriminators."""

    ngf: PositiveInt
    ndf: PositiveInt
    n_blocks: NonNegativeInt           # ResNet blocks of each generator (CycleGAN: 9 at 256², 6 at 128²)
    d_layers: PositiveInt              # PatchGAN depth (3: 70×70 patches)
    gan_loss: Literal["lsgan", "bce"]
    lambda_cycle: NonNegativeFloat     # thesis λ (CycleGAN: 10)
    lambda_identity: NonNegativeFloat  # identity weight relative to λ_cycle (CycleGAN: 0.5)
    pool_size: NonNegativeInt          # image pool of past fakes per discriminator (CycleGAN: 50)
    beta1: Annotated[float, Field(ge=0, lt=1)]
    decay_from: Annotated[float, Field(ge=0, le=1)]   # share of max_steps after which lr decays linearly to 0
    train: TrainConfig


class Ch3AdapterNetConfig(Section):
    """The adapter A (fig:ch3_architecture) and its loss eq:adpt_eq (two-phase training)."""

    width: PositiveInt                 # channels of the first level (doubling per level)
    levels: PositiveInt                # max-pool steps
    n_blocks: NonNegativeInt           # ResNet blocks at the lowest resolution
    upsample: Literal["transposed_k2", "transposed_k4", "resize_conv"]   # x2 upsampling (models.adapter)
    target: Literal["probabilities", "labels"]   # what M(I_day) is in |M(A(.)) - M(I_day)| (see adapter_loss)
    train: TrainConfig                 # phase two: G and M frozen; lr also the adapter's lr end to end


class Ch3EndToEndConfig(Section):
    """CycleGAN and adapter trained together: L = lambda_adapter L_adpt + L_CycleGAN."""

    lambda_adapter: NonNegativeFloat
    train: TrainConfig                 # lr: the CycleGAN's; the adapter keeps adapter.train.lr


class Ch3AdapterConfig(Section):
    """Chapter 3, "Improving generalization using cGANs": M, CycleGAN, adapter (two-phase, end to end)."""

    seed: Seed
    height: PositiveInt                # network input; the traversals are resized to it if needed
    width: PositiveInt
    crop: NonNegativeInt               # square random crops for GAN and adapter training; 0 = whole frames
    test_generator_seed: Seed          # the held-out CycleGAN that generates the thesis-protocol night test set
    segmenter: Ch3SegmenterConfig
    cyclegan: Ch3CycleGanConfig
    adapter: Ch3AdapterNetConfig
    end_to_end: Ch3EndToEndConfig

    @field_validator("height", "width")
    @classmethod
    def _divisible_by_stride(cls, v: int) -> int:
        if v % NETWORK_STRIDE:
            raise ValueError(f"must be a multiple of {NETWORK_STRIDE} (the encoders' stride), got {v}")
        return v

    @model_validator(mode="after")
    def _crop_fits(self) -> "Ch3AdapterConfig":
        if self.crop % NETWORK_STRIDE:
            raise ValueError(f"crop must be 0 or a multiple of {NETWORK_STRIDE}, got {self.crop}")
        if self.crop > min(self.height, self.width):
            raise ValueError(f"crop ({self.crop}) exceeds the input size {self.height}x{self.width}")
        return self


# ---- chapter 3: the a contrario cGAN (depthcast.experiments.ch3) -------------------------------
class Ch3GanCommon(Section):
    """Optimisation shared by the chapter's cGANs (pix2pix: Adam 2e-4, β1 0.5, linear decay over
    the second half); each experiment carries its own TrainConfig (steps, batch, lr)."""

    beta1: Annotated[float, Field(ge=0, lt=1)]
    decay_from: Annotated[float, Field(ge=0, le=1)]   # share of max_steps after which lr decays linearly to 0
    jitter: Annotated[float, Field(ge=1)]             # resize to jitter·size, random crop back (pix2pix 286/256)
    d_norm: Literal["instance", "batch", "none"]      # discriminators' norm (see experiments.ch3 docstring)
    dropout: Annotated[float, Field(ge=0, lt=1)]      # generators' dropout (pix2pix 0.5)


class Ch3DepthConfig(Section):
    """Image→depth on the NYUv2 stand-in: ResNet generator (1 channel, ReLU), PatchGAN."""

    height: PositiveInt
    width: PositiveInt
    max_depth: PositiveFloat          # depth is fed to the networks as depth / max_depth
    min_depth: PositiveFloat          # evaluation: GT valid above it; predictions clamped to [min, max]
    seeds: PositiveInt                # seeds per model (thesis 6)
    ngf: PositiveInt
    ndf: PositiveInt
    n_blocks: NonNegativeInt          # thesis 9
    d_layers: PositiveInt             # 3: 70x70 PatchGAN
    l1: NonNegativeFloat              # pix2pix λ_L1 = 100
    gan_loss: Literal["bce", "lsgan", "hinge"]
    eval_every: PositiveInt           # NDB/K over training (fig:collapse)
    ndb_bins: Annotated[int, Field(ge=2)]        # K of NDB/K (thesis 100)
    ndb_patch: PositiveInt                       # side of the non-overlapping patches (thesis 64 at 256²)
    train: TrainConfig


class Ch3SegmenterNetConfig(Section):
    """The frozen segmenter scoring generated street images (mIoU, PA; FID features)."""

    encoder: str
    encoder_width: NonNegativeInt
    aspp_rates: Annotated[list[PositiveInt], Field(min_length=3, max_length=3)]   # the library's ASPP: three
    decoder_channels: PositiveInt      # ASPP and decoder width (the library ties them)
    output_stride: Literal[8, 16]
    train: TrainConfig


class Ch3Pix2PixConfig(Section):
    """The U-Net generator + PatchGAN pair that label→image and image→label share."""

    ngf: PositiveInt
    ndf: PositiveInt
    num_downs: Annotated[int, Field(ge=2)]
    d_layers: PositiveInt
    l1: NonNegativeFloat
    gan_loss: Literal["bce", "lsgan", "hinge"]
    eval_every: PositiveInt                                   # mIoU over training (fig:mIoU c, fig:city)


class Ch3Label2ImageConfig(Ch3Pix2PixConfig):
    """Label→image pix2pix (U-Net, PatchGAN) ± a contrario; conditionality test; λ strategies."""

    strategies: list[Literal["strategy2", "strategy3"]]       # extra λ strategies (fig:lambda_choice)
    lengths: Annotated[list[Annotated[float, Field(gt=0, le=1)]], Field(min_length=1)]  # shares of training
    optimal_steps: PositiveInt                                # D updates with G frozen (eq:optimaldiscrim)
    optimal_lr: PositiveFloat
    train: TrainConfig


class Ch3HighResConfig(Section):
    """tab:high_resolution: pix2pixHD-, SPADE- and CC-FPSE-style label→image ± a contrario."""

    architectures: list[Literal["pix2pixhd", "spade", "cc_fpse"]]
    ngf: PositiveInt
    ndf: PositiveInt
    n_blocks: NonNegativeInt          # pix2pixHD global generator's ResNet blocks
    n_up: PositiveInt                 # SPADE generator's upsamplings
    num_d: PositiveInt                # scales of the multi-scale discriminator
    d_layers: PositiveInt             # layers of each scale's PatchGAN (3: 70x70; 2 at the cpu sizes)
    feature_matching: NonNegativeFloat   # λ_FM (pix2pixHD/SPADE 10)
    train: TrainConfig


class Ch3Image2LabelConfig(Ch3Pix2PixConfig):
    """Image→label pix2pix (U-Net with a softmax over the classes) ± a contrario."""

    train: TrainConfig


class Ch3ClassifierConfig(Section):
    width: PositiveInt
    train: TrainConfig


class Ch3SingleLabelConfig(Section):
    """Class-conditional BigGAN-style GAN (projection D, hinge loss) ± a contrario."""

    size: Literal[8, 16, 32]          # CIFAR images resized to size² (32: native); the classifier's too
    z_dim: PositiveInt
    g_ch: PositiveInt
    d_ch: PositiveInt
    embed_dim: PositiveInt
    n_blocks: PositiveInt
    d_steps: PositiveInt              # D updates per G update (BigGAN on CIFAR: 4)
    n_per_class: PositiveInt          # generated images per class for accuracy / IS / FID (thesis 10k)
    train: TrainConfig

    @model_validator(mode="after")
    def _fits(self) -> "Ch3SingleLabelConfig":
        if 4 * 2**self.n_blocks != self.size:
            raise ValueError(f"n_blocks ({self.n_blocks}) up-blocks from 4x4 give {4 * 2**self.n_blocks}², not size {self.size}")
        if self.z_dim % (self.n_blocks + 1):
            raise ValueError(f"z_dim ({self.z_dim}) must split into n_blocks + 1 = {self.n_blocks + 1} equal chunks")
        return self


class Ch3Config(Section):
    """Chapter 3, "Image-to-X with conditional GANs": the a contrario cGAN experiments."""

    seed: Seed
    city_height: PositiveInt          # Cityscapes stand-in resized to this for every label/image task
    city_width: PositiveInt
    gan: Ch3GanCommon
    depth: Ch3DepthConfig
    segmenter: Ch3SegmenterNetConfig
    label2image: Ch3Label2ImageConfig
    high_resolution: Ch3HighResConfig
    image2label: Ch3Image2LabelConfig
    classifier: Ch3ClassifierConfig
    single_label: Ch3SingleLabelConfig


class BenchConfig(Section):
    repeats: PositiveInt
    n_images: PositiveInt


class Params(Section):
    preset: Literal["smoke", "cpu", "paper"]
    seed: Seed
    runtime: RuntimeConfig
    data: DataConfig
    synth: SynthConfig
    eval: DepthEvalConfig
    background: BackgroundConfig
    ch3_adapter: Ch3AdapterConfig
    ch3: Ch3Config
    pretrain: PretrainConfig
    ch4: Ch4Config
    ch5: Ch5Config
    ch6: Ch6Config
    bench: BenchConfig

    @model_validator(mode="after")
    def _replicate_seeds_are_new(self) -> "Params":
        if self.seed in self.ch4.replicates.seeds:   # that run is the variant's main one
            raise ValueError(f"ch4.replicates.seeds: {self.seed} is the top-level seed (the main runs'); "
                             f"name other seeds")
        return self

    @model_validator(mode="after")
    def _ch5_decoder_keeps_its_depth_range(self) -> "Params":
        # chapter 5 starts its decoder from the chapter-4 baseline's: the same sigmoid -> depth map,
        # or the started network predicts depths in other units than it learned
        ch4, ch5 = self.ch4.model, self.ch5.model
        if ch5.decoder_weights == TRUNK_MODEL_WEIGHTS and (ch5.min_depth, ch5.max_depth) != (ch4.min_depth, ch4.max_depth):
            raise ValueError(f"ch5.model.min_depth / max_depth ({ch5.min_depth}, {ch5.max_depth}) must be ch4.model's "
                             f"({ch4.min_depth}, {ch4.max_depth}): chapter 5 starts from the chapter-4 baseline's "
                             f"decoder ({TRUNK_MODEL_WEIGHTS})")
        return self


# ----------------------------------------------------------------------------------------- presets

def _data(root: str, height: int, width: int) -> dict:
    return dict(height=height, width=width, **{f"{d}_root": f"{root}/{d}" for d in DATASETS})


def _runtime(name: str) -> dict:
    """``runtime``. cpu: two threads and the AVX2 kernels, those of the machine the committed results
    come from (a CPU without AVX2 is refused: set ``auto`` there, and expect other last digits); smoke
    (tests, CI): the same but ``auto``, so that it runs on any CPU; paper: GPUs, eight loader workers,
    torch's default (not deterministic) kernels."""
    if name == "paper":
        return dict(device="auto", num_workers=8, deterministic=False, threads=8, cpu_capability="auto")
    return dict(device="cpu", num_workers=0, deterministic=True, threads=2,
                cpu_capability="avx2" if name == "cpu" else "auto")


def _synth(scale: str) -> dict:
    if scale == "smoke":
        return dict(seed=0, workers=2,
                    kitti=dict(height=64, width=192, train_drives=2, test_drives=1, frames=24, test_every=4,
                               stop_drives=1, texture_detail=1.0),
                    kitti_odometry=dict(height=64, width=192, sequences=11, frames=16, texture_detail=1.0),
                    cityscapes=dict(height=64, width=128, train=6, val=3, context=3),
                    nyu_v2=dict(height=48, width=64, train=6, test=3),
                    cifar10=dict(train_per_class=4, test_per_class=2),
                    robotcar=dict(height=64, width=96, train_frames=6, test_frames=8))
    return dict(seed=0, workers=2,
                kitti=dict(height=96, width=320, train_drives=12, test_drives=4, frames=80, test_every=2,
                           stop_drives=3, texture_detail=1.0),
                kitti_odometry=dict(height=96, width=320, sequences=11, frames=60, texture_detail=1.0),
                cityscapes=dict(height=128, width=256, train=240, val=60, context=3),
                nyu_v2=dict(height=120, width=160, train=320, test=80),
                cifar10=dict(train_per_class=300, test_per_class=60),
                robotcar=dict(height=96, width=128, train_frames=160, test_frames=40))


_OBJECTIVE = dict(ssim_alpha=0.15, smoothness=1e-3, scales=4, min_reprojection=True, automask=True,
                  upsample=True)


# the encoder `python -m depthcast pretrain` leaves (stage pretrain_encoder): the ImageNet stand-in
CROPS_WEIGHTS = (layout.run_dir("pretrain", "resnet18") / "model.safetensors").as_posix()
# the trained chapter-4 baseline's encoders (experiments/ch4.export_encoders): the shared starting
# point of every instance-study model in the cpu and smoke presets (the tables say so)
_TRUNK = layout.run_dir("ch4", "monodepth2")
TRUNK_DEPTH_WEIGHTS = (_TRUNK / "depth_encoder.safetensors").as_posix()
TRUNK_POSE_WEIGHTS = (_TRUNK / "pose_encoder.safetensors").as_posix()
TRUNK_MODEL_WEIGHTS = (_TRUNK / "model.safetensors").as_posix()   # the whole baseline (chapter 5 reads its decoder)


# The sigmoid's depth floor D >= min_depth (D = 1 / (a sigma + b)) is in the network's own units, and
# a monocular model's scale is free: with the thesis's 0.1 the cpu baseline settles at ~86 m per
# unit, which puts the floor at ~8.6 m, above the parked cars and hedges beside the road (19 % of its
# sigmoids sit above 0.9, where the gradient vanishes). With 0.01 the scale settles at ~455 m per
# unit, the floor at ~4.6 m, no sigmoid saturates, and the training-drive AbsRel after 400 steps
# drops from 0.298 to 0.266 (benchmarks/ch4_convergence.py, rows preset_400*). The cpu and smoke
# presets of chapters 4 and 5 (which starts from the chapter-4 decoder) use it; paper keeps 0.1.
THESIS_MIN_DEPTH = 0.1
CPU_MIN_DEPTH = 0.01


def _depth_net(encoder: str = "resnet18", decoder=(16, 32, 64, 128, 256), weights: str | None = None,
               min_depth: float = THESIS_MIN_DEPTH) -> dict:
    return dict(encoder=encoder, encoder_weights=weights, decoder_channels=list(decoder), pose_encoder=encoder,
                pose_weights=weights, min_depth=min_depth, max_depth=100.0, initial_sigmoid=None)


def _pretrain(name: str) -> dict:
    steps = {"smoke": 3, "cpu": 600, "paper": 20_000}[name]
    train = dict(batch_size=4 if name == "smoke" else 64, lr=1e-3, weight_decay=5e-4, max_steps=steps,
                 checkpoint_every=max(steps // 3, 1), log_every=1 if name == "smoke" else 25)
    return dict(encoder="resnet18", size=32, train=train)


def _ch4(name: str) -> dict:
    if name == "smoke":
        train = dict(batch_size=2, lr=5e-4, weight_decay=0.0, max_steps=3, checkpoint_every=3, log_every=1)
        return dict(model=_depth_net(min_depth=CPU_MIN_DEPTH), loss=_OBJECTIVE, train=train, precision="fp32",
                    stereo=False, lr_decay_at=0.75, augment=True, automask_warmup=1,
                    instance=_ch4_instance(name), **_ch4_variants(name))
    if name == "cpu":
        # the depth-kit study (benchmarks/ch4_convergence.py, results/bench/ch4_convergence.json,
        # AbsRel on training drives): the detailed world (0.22 vs 0.26 smooth at 600 steps of batch
        # 8), batch 4 (0.24 after 2400 samples vs 0.25-0.27 at batch 8, and cheaper steps), lr
        # 2e-4 (5e-4 was at 0.60 after 100 steps), fp32 on two threads (bf16 has no fast kernel on
        # CPUs without AVX-512 BF16: benchmarks/ch4_train_step.py). From scratch: the crops
        # encoder was 0.02 better at 600 steps, but its weights come from another stage whose
        # floats differ between CPU models, which would tie chapter 4 to chapter 3's data.
        train = dict(batch_size=4, lr=2e-4, weight_decay=0.0, max_steps=1000, checkpoint_every=100, log_every=25)
        # automask_warmup: with the mask from step 0 the pose network never finds the forward motion
        # (depthkit/common.Objective); 100 unmasked steps are twice what it needed in a probe
        return dict(model=_depth_net(min_depth=CPU_MIN_DEPTH), loss=_OBJECTIVE, train=train, precision="fp32",
                    stereo=False, lr_decay_at=0.75, augment=True, automask_warmup=100,
                    instance=_ch4_instance(name), **_ch4_variants(name))
    # paper: thesis ch4 (40 epochs of batch 2 on KITTI Eigen-Zhou, lr 1e-4 decayed at epoch 15). The
    # thesis's encoders start from ImageNet: name such a local file in ch4.model.encoder_weights.
    train = dict(batch_size=2, lr=1e-4, weight_decay=0.0, max_steps=40 * 19_905, checkpoint_every=5000,
                 log_every=100)
    return dict(model=_depth_net(), loss=_OBJECTIVE, train=train, precision="fp32", stereo=False,
                lr_decay_at=15 / 40, augment=True, automask_warmup=0, instance=_ch4_instance(name),
                **_ch4_variants(name))


def _ch4_variants(name: str) -> dict:
    """tab:ablations' A1-A6 and ours (= A7), then the comparisons of tab:results, which of them
    the object-pose scoring and the diagnosis look at (the same in every preset), and the arms of
    the ledger's paired claims trained again under two more seeds (smoke: one, of A6 only)."""
    none = dict(ego_level=None, shared_backbone=None, piecewise=None, pyramid=None)

    def ablation(ego_level, shared_backbone, piecewise, pyramid="base"):
        return dict(family="instance_depth", ego_level=ego_level, shared_backbone=shared_backbone,
                    piecewise=piecewise, pyramid=pyramid)

    variants = {"ours": ablation(4, True, True, "larger"),
                "A1": ablation(32, False, False, "resnet"),  # a ResNet backbone, the ego pose from its last stage
                "A2": ablation(16, False, False),
                "A3": ablation(8, False, False),
                "A4": ablation(4, False, False),
                "A5": ablation(4, True, False),               # one backbone for depth and pose
                "A6": ablation(4, True, True),                # + a rigid pose per instance
                "insta_dm": dict(family="insta_dm", **none),
                "manydepth": dict(family="manydepth", **none)}
    # every model with object poses; the diagnosis adds A5 (A6 without them: the rigid control)
    # C4.1 (A5, A6), C4.3 (A1-A4), C4.4 (A6, ours), C4.5 (manydepth, ours): three seeds per arm
    replicates = (dict(variants=["A6"], seeds=[1]) if name == "smoke" else
                  dict(variants=["A1", "A2", "A3", "A4", "A5", "A6", "ours", "manydepth"], seeds=[1, 2]))
    return dict(variants=variants, object_pose_variants=["ours", "A6", "insta_dm"],
                diagnosis_variants=["ours", "A6", "insta_dm", "A5"], replicates=replicates)


def _ch4_instance(name: str) -> dict:
    """Chapter 4's instance-aware study (``ch4.instance``); see experiments/ch4_instance.py."""
    depth_w, pose_w = (TRUNK_DEPTH_WEIGHTS, TRUNK_POSE_WEIGHTS) if name != "paper" else (None, None)
    nets = dict(encoder="resnet18", encoder_weights=depth_w, pose_encoder="resnet18", pose_weights=pose_w)
    # the baseline's depth floor (CPU_MIN_DEPTH), in every family they start from its encoders;
    # ManyDepth's initial depth-bin range moves with it (thesis 0.1 .. 10)
    floor = dict(min_depth=CPU_MIN_DEPTH)
    manydepth_floor = dict(floor, init_min_depth=CPU_MIN_DEPTH, init_max_depth=100 * CPU_MIN_DEPTH)
    if name == "paper":
        # thesis ch4: EfficientNet-b5 + BiFPN (256), 512-d instance tokens, EMA 0.995; the baseline's 40
        # epochs of batch 2, here over the left-camera snippets (the masks are the segmenter's)
        ours = dict(fpn=dict(backbone="efficientnet_b5", weights=None, channels=256, repeats=3), ego_width=256,
                    instance=dict(d_model=512, heads=8, ffn=2048, encoder_layers=3, decoder_layers=3))
        resnet_fpn, larger_fpn = dict(backbone="resnet18"), dict(backbone="efficientnet_b6")
        train = dict(batch_size=2, lr=1e-4, weight_decay=0.0, max_steps=40 * 9_952, checkpoint_every=5000,
                     log_every=100)
        segmenter = dict(height=192, width=640, train=dict(batch_size=4, lr=1e-3, weight_decay=0.0,
                         max_steps=20_000, checkpoint_every=2000, log_every=100))
        return dict(masks="segmenter", max_instances=16, min_instance_pixels=64, ema_decay=0.995, automask_warmup=0,
                    instance_warmup=0,
                    lr_decay_at=15 / 40, train=train, ours=ours, resnet_fpn=resnet_fpn, larger_fpn=larger_fpn,
                    insta_dm=dict(encoder="resnet18", pose_encoder="resnet18", object_encoder="resnet18"),
                    manydepth=dict(num_bins=96), segmenter=segmenter)
    # cpu / smoke: every backbone starts from the trained baseline's ResNet-18 encoders (depth
    # encoder for the depth / pyramid backbones, pose encoder for the pose networks), so A1 differs
    # from A2-A4 only in reading the ego pose from the last stage; "a larger backbone" (A7 = ours)
    # is the same ResNet-18 under a twice-wider, twice-deeper BiFPN
    ours = dict(fpn=dict(backbone="resnet18", weights=depth_w, channels=64, repeats=1), ego_width=64,
                instance=dict(d_model=128, heads=4, ffn=256, encoder_layers=2, decoder_layers=2), **floor)
    if name == "smoke":
        train = dict(batch_size=2, lr=2e-4, weight_decay=0.0, max_steps=2, checkpoint_every=2, log_every=1)
        seg_train = dict(batch_size=2, lr=1e-3, weight_decay=0.0, max_steps=2, checkpoint_every=2, log_every=1)
        segmenter = dict(height=64, width=192, train=seg_train, max_train_images=8, max_eval_images=4)
        warmup, instance_warmup, ema = 1, 1, 0.5
    else:
        # Every model starts from the trained baseline's encoders (TRUNK_*) and trains 150 steps of
        # batch 4 at lr 2e-4 (about 1.5 minutes per model on two threads,
        # results/bench/stage_times_ch4.json; a pilot of A5 / A6 from a baseline's encoders reached
        # validation AbsRel 0.39 at 100 steps). The ego-pose heads of ours / A1-A7 are new: 50
        # steps without the auto-mask let them find the forward motion; the instance poses enter at
        # step 75 (experiments/ch4_instance); EMA 0.95 averages the last ~20 steps
        train = dict(batch_size=4, lr=2e-4, weight_decay=0.0, max_steps=150, checkpoint_every=50, log_every=10)
        seg_train = dict(batch_size=2, lr=1e-3, weight_decay=0.0, max_steps=320, checkpoint_every=80, log_every=20)
        segmenter = dict(height=96, width=320, train=seg_train)
        warmup, instance_warmup, ema = 50, 75, 0.95
    return dict(masks="gt", max_instances=8, min_instance_pixels=16, ema_decay=ema, automask_warmup=warmup,
                instance_warmup=instance_warmup,
                lr_decay_at=0.75, train=train, ours=ours, resnet_fpn={}, larger_fpn=dict(channels=128, repeats=2),
                insta_dm=dict(nets, object_encoder="resnet18", object_weights=pose_w, **floor),
                manydepth=dict(nets, num_bins=32, **manydepth_floor), segmenter=segmenter)


def _ch5_variants() -> dict:
    """tab:depth-accuracy's trained rows at 0.5 s and 1 s, and tab:ablation's (a)-(d) at 0.5 s."""
    ours = dict(family="tam", horizon=5, tam=True, shared_encoder=False, scales=4, automask=True)
    fm2 = dict(ours, family="forecast_monodepth2", tam=False)
    return {"ours_500ms": ours, "ours_1s": dict(ours, horizon=10),
            "forecast_monodepth2_500ms": fm2, "forecast_monodepth2_1s": dict(fm2, horizon=10),
            "ablation_a": dict(ours, tam=False), "ablation_b": dict(ours, shared_encoder=True),
            "ablation_c": dict(ours, scales=1), "ablation_d": dict(ours, automask=False)}


def _ch5(name: str) -> dict:
    """Chapter 5. paper: the thesis (ResNet-34 encoders from ImageNet, d_model 2048, 16 heads, N = 3,
    20 epochs of batch 8, lr 1e-4 decayed x0.1 at epoch 15). cpu / smoke: ResNet-18 encoders
    started from the chapter-4 baseline's trained encoders (as the instance study), a small TAM."""
    def train(batch, lr, steps, every, log):
        return dict(batch_size=batch, lr=lr, weight_decay=0.0, max_steps=steps, checkpoint_every=every,
                    log_every=log)

    if name == "paper":
        net = dict(encoder="resnet34", encoder_weights=None, pose_encoder="resnet34", pose_weights=None,
                   decoder_channels=[16, 32, 64, 128, 256], decoder="transposed", decoder_weights=None,
                   pose_decoder_weights=None, embed_channels=128, d_model=2048, heads=16, layers=3,
                   ffn=2048, pose_width=256, min_depth=0.1, max_depth=100.0)
        steps = 20 * 19_905 // 8
        return dict(context=4, model=net, loss=_OBJECTIVE, train=train(8, 1e-4, steps, 5000, 100),
                    precision="fp32", lr_decay_at=15 / 20, augment=True, automask_warmup=0,
                    variants=_ch5_variants(),
                    pose=dict(train_sequences=list(range(9)), test_sequences=[9, 10], horizon=5, warm_start=False,
                              train=train(8, 1e-4, 20 * 20_400 // 8, 5000, 100)))
    smoke = name == "smoke"
    # cpu / smoke: from scratch, the thesis's transposed-convolution decoder left every forecaster at
    # the median-scaled constant after 100 steps (AbsRel 0.47-0.50 at 0.5 s); so the decoders start
    # from the chapter-4 baseline's (the TAM's map enters through zero weights: ours starts as D(t))
    net = dict(encoder="resnet18", encoder_weights=TRUNK_DEPTH_WEIGHTS, pose_encoder="resnet18",
               pose_weights=TRUNK_POSE_WEIGHTS, decoder_channels=[16, 32, 64, 128, 256], decoder="monodepth2",
               decoder_weights=TRUNK_MODEL_WEIGHTS, pose_decoder_weights=TRUNK_MODEL_WEIGHTS,
               embed_channels=16 if smoke else 64, d_model=32 if smoke else 256, heads=4, layers=1 if smoke else 3,
               ffn=64 if smoke else 512, pose_width=256,   # the baseline's pose decoder width
               min_depth=CPU_MIN_DEPTH, max_depth=100.0)   # the baseline's range: its decoder is the start
    # cpu: every network starts trained (depth, and the pose as the constant-velocity extrapolation),
    # so this is a fine-tuning: at lr 2e-4 ours' 0.5 s AbsRel went from 0.304 untrained to 0.447 in
    # 30 steps, at 1e-4 to 0.303, at 5e-5 to 0.297 (60 steps 0.293; these four with a 30-step auto-mask
    # warm-up, so none in the 30-step runs); with the auto-mask after a third of the steps 0.295
    if smoke:
        depth_train, pose_train, warmup = train(2, 5e-5, 2, 2, 1), train(2, 5e-5, 2, 2, 1), 1
    else:
        depth_train, pose_train, warmup = train(4, 5e-5, 30, 30, 5), train(4, 5e-5, 30, 30, 5), 10
    # smoke: the odometry sequences have 16 frames, too few for 5 poses 5 frames apart after a context of 4
    return dict(context=4, model=net, loss=_OBJECTIVE, train=depth_train, precision="fp32",
                lr_decay_at=0.75, augment=True, automask_warmup=warmup, variants=_ch5_variants(),
                pose=dict(train_sequences=list(range(9)), test_sequences=[9, 10], horizon=2 if smoke else 5,
                          warm_start=True, train=pose_train))


def _ch6_variants() -> dict:
    """tab:results-1's model, fig:ablations-chap6's E1-E3 and fig:generalization_study's inference-only model."""
    # scored: every step for tab:results-1; the ablations at t+5 (fig:ablations-chap6, forecasting),
    # the stereo variant also at t (tab:stdepth_staticVSdynamic)
    ours = dict(targets=[0, 1, 3, 5], context=None, steps=None, state_predictor="shared", stereo=False,
                scored=[0, 1, 3, 5])
    return {"ours": ours, "e1_unshared": dict(ours, state_predictor="unshared", scored=[5]),
            "e2_vae": dict(ours, state_predictor="vae", scored=[5]), "e3_stereo": dict(ours, stereo=True, scored=[0, 5]),
            "inference_only": dict(ours, targets=[0], scored=[0])}


def _ch6_single_frame(steps: int | None = None) -> dict:
    return dict(targets=[0], context=1, steps=steps, state_predictor="shared", stereo=False, scored=[0])


def _ch6_generalisation() -> dict:
    # 983.044 px at 1280 x 960 (the XB3 centre camera), the principal point at the centre as rendered
    return dict(variants=["inference_only", "single_frame"], cityscapes_split="val", focal_px=1.0,
                weather=["overcast", "rain", "snow"], robotcar_intrinsics=[0.768, 1.024, 0.5, 0.5])


# factors 1 .. 1024, 1.26 apart (the warm start's monocular depth is ~1/100 of metres on the synthetic
# street); 8 snippets: two batches
_STEREO_SCALE = dict(low=1.0, high=1024.0, candidates=31, snippets=8)


def _ch6(name: str) -> dict:
    """Chapter 6. paper: the thesis (Swin-T, ST-block and state predictor of embedding 96, depth 2,
    heads [3, 6, 12, 24]; 6 epochs of batch 4, Adam 1e-4). cpu / smoke: the same structure, a
    narrower and shallower Swin from scratch; the pose network starts from the chapter-4
    baseline's pose encoder (its pair kernels spread over the triplet), and every variant from the
    single-frame model trained first (``warm_start``: in 60 steps from scratch the four-frame
    models stay at the constant map, the single-frame one does not; the stereo variant then first
    gets its metric scale, ``stereo_scale``)."""
    def train(batch, lr, steps, every, log):
        return dict(batch_size=batch, lr=lr, weight_decay=0.0, max_steps=steps, checkpoint_every=every,
                    log_every=log)

    common = dict(min_depth=0.1, max_depth=100.0, eval_min_depth=0.5, kl_weight=1e-3)
    if name == "paper":
        net = dict(common, backbone="swin_tiny_patch4_window7_224", backbone_weights=None, embed_dim=96,
                   depths=[2, 2, 6, 2], heads=[3, 6, 12, 24], window=7, st_embed=96, st_depth=2,
                   st_heads=[3, 6, 12, 24], st_window=8, decoder_channels=[16, 32, 64, 128, 256],
                   pose_encoder="resnet18", pose_weights=None, pose_width=256)
        return dict(context=4, model=net, loss=_OBJECTIVE, train=train(4, 1e-4, 6 * 39_810 // 4, 5000, 100),
                    precision="fp32", lr_decay_at=1.0, augment=True, automask_warmup_share=0.0, vae_samples=8,
                    variants=_ch6_variants(), single_frame=_ch6_single_frame(), warm_start=False,
                    stereo_scale=_STEREO_SCALE, generalisation=_ch6_generalisation())
    smoke = name == "smoke"
    net = dict(common, backbone="swin_tiny_patch4_window7_224", backbone_weights=None, embed_dim=16 if smoke else 32,
               depths=[1, 1, 1, 1] if smoke else [1, 1, 2, 1], heads=[1, 2, 4, 8], window=4,
               st_embed=16 if smoke else 32, st_depth=1 if smoke else 2, st_heads=[1, 2, 4, 8],
               st_window=2 if smoke else 4,
               decoder_channels=[16, 32, 64, 128, 256], pose_encoder="resnet18", pose_weights=TRUNK_POSE_WEIGHTS,
               pose_width=64 if smoke else 256)
    # cpu: 35 steps of batch 4 (~1.9 s a step for the full model on two threads) keep the chapter's six
    # trainings and its evaluations within the 13-minute budget (60 steps: 14.8 min, 40: 12.7-13.6);
    # the first third without the auto-mask. The single-frame model, which every variant starts
    # from, keeps its 60 (~0.75 s a step)
    depth_train, warmup = (train(2, 2e-4, 2, 2, 1), 0.5) if smoke else (train(4, 2e-4, 35, 35, 5), 1 / 3)
    return dict(context=4, model=net, loss=_OBJECTIVE, train=depth_train, precision="fp32",
                lr_decay_at=0.75, augment=True, automask_warmup_share=warmup, vae_samples=2 if smoke else 4,
                variants=_ch6_variants(), single_frame=_ch6_single_frame(None if smoke else 60), warm_start=True,
                stereo_scale=_STEREO_SCALE | (dict(candidates=5, snippets=2) if smoke else {}),
                generalisation=_ch6_generalisation())


_EVAL_KITTI = dict(min_depth=1e-3, max_depth=80.0, crop="garg", median_scaling=True, gt="lidar", batch_size=8,
                   samples=4)
_BACKGROUND = dict(example_height=375, example_width=1242, lidar_density=0.05, seed=0)


def _ch3_adapter(name: str) -> dict:
    """Chapter 3 day→night adapter. cpu: narrow networks on 64² crops of the 96×128 RobotCar stand-in,
    sized to train every stage in about 6 minutes on 2 cores; equal steps and batch for the
    two-phase adapter and the end-to-end run, so the two see the same number of samples."""
    def train(batch, lr, steps, every, log):
        return dict(batch_size=batch, lr=lr, weight_decay=0.0, max_steps=steps, checkpoint_every=every,
                    log_every=log)

    # the adapter's x2 upsampling: resize then convolve. The thesis's transposed convolutions
    # (transposed_k2, _k4) paint a checkerboard into what M sees (share of 2x2 detail 6.5-7x the
    # input's vs 0.7x; benchmarks/ch3_adapter_upsampling.py, where the mIoU cost is measured)
    UPSAMPLE = "resize_conv"
    if name == "smoke":
        seg = dict(encoder="resnet18", encoder_width=8, aspp_rates=[1, 2, 3], decoder_channels=16,
                   train=train(2, 1e-3, 3, 3, 1))
        gan = dict(ngf=8, ndf=8, n_blocks=1, d_layers=2, gan_loss="lsgan", lambda_cycle=10.0, lambda_identity=0.5,
                   pool_size=50, beta1=0.5, decay_from=0.5, train=train(2, 2e-4, 3, 3, 1))
        ada = dict(width=8, levels=2, n_blocks=1, upsample=UPSAMPLE, target="probabilities",
                   train=train(2, 1e-3, 3, 3, 1))
        return dict(seed=0, height=64, width=96, crop=32, test_generator_seed=1, segmenter=seg, cyclegan=gan,
                    adapter=ada,
                    end_to_end=dict(lambda_adapter=1.0, train=train(2, 2e-4, 3, 3, 1)))
    if name == "cpu":
        seg = dict(encoder="resnet18", encoder_width=16, aspp_rates=[1, 2, 3], decoder_channels=64,
                   train=train(8, 1e-3, 300, 100, 10))
        gan = dict(ngf=16, ndf=16, n_blocks=3, d_layers=3, gan_loss="lsgan", lambda_cycle=10.0, lambda_identity=0.5,
                   pool_size=50, beta1=0.5, decay_from=0.5, train=train(4, 2e-4, 300, 100, 10))
        ada = dict(width=8, levels=3, n_blocks=2, upsample=UPSAMPLE, target="probabilities",
                   train=train(4, 1e-3, 300, 100, 10))
        return dict(seed=0, height=96, width=128, crop=64, test_generator_seed=1, segmenter=seg, cyclegan=gan,
                    adapter=ada,
                    end_to_end=dict(lambda_adapter=1.0, train=train(4, 2e-4, 300, 100, 10)))
    # paper: DeepLabV3+ as published (ResNet-101, 256 channels, rates 6/12/18), CycleGAN as published
    # (ngf = ndf = 64, 9 blocks, 256² crops, batch 1, lr 2e-4 for 100 + 100 epochs of linear decay)
    seg = dict(encoder="resnet101", encoder_width=0, aspp_rates=[6, 12, 18], decoder_channels=256,
               train=train(8, 1e-4, 50_000, 5000, 100))
    gan = dict(ngf=64, ndf=64, n_blocks=9, d_layers=3, gan_loss="lsgan", lambda_cycle=10.0, lambda_identity=0.5,
               pool_size=50, beta1=0.5, decay_from=0.5, train=train(1, 2e-4, 200_000, 5000, 100))
    ada = dict(width=32, levels=4, n_blocks=3, upsample=UPSAMPLE, target="probabilities",
               train=train(1, 2e-4, 200_000, 5000, 100))
    return dict(seed=0, height=384, width=512, crop=256, test_generator_seed=1, segmenter=seg, cyclegan=gan, adapter=ada,
                end_to_end=dict(lambda_adapter=1.0, train=train(1, 2e-4, 200_000, 5000, 100)))


def _ch3(name: str) -> dict:
    """Chapter 3 a contrario cGAN. cpu: tiny widths at low resolution (NYU 48x64, Cityscapes 32x64,
    CIFAR 32x32), a few hundred steps, sized for about 12 minutes of `dvc repro` on 2 cores.
    paper: the thesis's settings (256² pix2pix, 200 epochs with decay from 100, U-Net256,
    ResNet-9, 6 seeds; BigGAN's CIFAR settings)."""
    def train(batch, lr, steps, log):
        return dict(batch_size=batch, lr=lr, weight_decay=0.0, max_steps=steps, checkpoint_every=steps,
                    log_every=log)

    gan = dict(beta1=0.5, decay_from=0.5, jitter=286 / 256, d_norm="instance", dropout=0.5)
    # cpu: the BigGAN-style GAN at 16² with lr 4e-4 (2e-4 in BigGAN) to learn anything in 600 steps
    if name in ("smoke", "cpu"):
        s = name == "smoke"
        n = (lambda smoke, cpu: smoke if s else cpu)  # noqa: E731
        depth = dict(height=32 if s else 48, width=32 if s else 64, max_depth=10.0, min_depth=1e-3,
                     seeds=n(2, 6), ngf=n(4, 8), ndf=n(4, 8), n_blocks=n(1, 2), d_layers=n(2, 3), l1=100.0,
                     gan_loss="bce", eval_every=n(2, 25), ndb_bins=n(4, 20), ndb_patch=n(16, 16),
                     train=train(2 if s else 8, 2e-4, n(3, 150), n(1, 10)))
        seg = dict(encoder="resnet18", encoder_width=n(8, 16), aspp_rates=[1, 2, 3], decoder_channels=n(16, 48),
                   output_stride=8,
                   train=train(2 if s else 8, 1e-3, n(3, 300), n(1, 10)))
        l2i = dict(ngf=n(4, 16), ndf=n(4, 16), num_downs=5, d_layers=n(2, 3), l1=100.0, gan_loss="bce",
                   eval_every=n(2, 50), strategies=["strategy2", "strategy3"], lengths=[0.5, 1.0],
                   optimal_steps=n(3, 150), optimal_lr=2e-4, train=train(2 if s else 4, 2e-4, n(4, 300), n(1, 10)))
        hr = dict(architectures=["pix2pixhd", "spade", "cc_fpse"], ngf=n(4, 12), ndf=n(4, 12), n_blocks=n(1, 2),
                  n_up=n(3, 4), num_d=2, d_layers=2, feature_matching=10.0, train=train(2 if s else 4, 2e-4, n(3, 150), n(1, 10)))
        i2l = dict(ngf=n(4, 16), ndf=n(4, 16), num_downs=5, d_layers=n(2, 3), l1=100.0, gan_loss="bce",
                   eval_every=n(2, 50), train=train(2 if s else 4, 2e-4, n(3, 300), n(1, 10)))
        cls = dict(width=n(4, 16), train=train(4 if s else 64, 1e-3, n(3, 300), n(1, 25)))
        single = dict(size=16, z_dim=n(15, 30), g_ch=n(4, 16), d_ch=n(4, 16), embed_dim=n(8, 16), n_blocks=2,
                      d_steps=1, n_per_class=n(4, 100), train=train(4 if s else 16, 4e-4, n(3, 600), n(1, 25)))
        return dict(seed=0, city_height=32, city_width=64, gan=gan, depth=depth, segmenter=seg, label2image=l2i,
                    high_resolution=hr, image2label=i2l, classifier=cls, single_label=single)
    # paper: thesis ch3 / appendix "Reproducibility" (256² inputs, 200 epochs, decay from epoch 100, batch 1)
    gan = dict(gan, d_norm="batch")
    depth = dict(height=256, width=256, max_depth=10.0, min_depth=1e-3, seeds=6, ngf=64, ndf=64, n_blocks=9,
                 d_layers=3, l1=100.0, gan_loss="bce", eval_every=5000, ndb_bins=100, ndb_patch=64,
                 train=train(1, 2e-4, 200 * 795, 100))
    seg = dict(encoder="resnet101", encoder_width=0, aspp_rates=[6, 12, 18], decoder_channels=256, output_stride=16,
               train=train(8, 1e-4, 50_000, 100))
    l2i = dict(ngf=64, ndf=64, num_downs=8, d_layers=3, l1=100.0, gan_loss="bce", eval_every=5000,
               strategies=["strategy2", "strategy3"], lengths=[0.1, 0.5, 1.0], optimal_steps=2975,
               optimal_lr=2e-4, train=train(1, 2e-4, 200 * 2975, 100))
    hr = dict(architectures=["pix2pixhd", "spade", "cc_fpse"], ngf=64, ndf=64, n_blocks=9, n_up=5, num_d=2, d_layers=3,
              feature_matching=10.0, train=train(16, 2e-4, 200 * 2975 // 16, 100))
    i2l = dict(ngf=64, ndf=64, num_downs=8, d_layers=3, l1=100.0, gan_loss="bce", eval_every=5000,
               train=train(1, 2e-4, 200 * 2975, 100))
    cls = dict(width=64, train=train(128, 1e-3, 30_000, 100))
    single = dict(size=32, z_dim=128, g_ch=64, d_ch=64, embed_dim=128, n_blocks=3, d_steps=4, n_per_class=10_000,
                  train=train(50, 2e-4, 100_000, 100))
    return dict(seed=0, city_height=256, city_width=512, gan=gan, depth=depth, segmenter=seg, label2image=l2i,
                high_resolution=hr, image2label=i2l, classifier=cls, single_label=single)


def preset(name: str) -> Params:
    """The complete configuration of preset ``name`` (``smoke``, ``cpu`` or ``paper``)."""
    if name not in PRESETS:
        raise ConfigError(f"preset: unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    # real KITTI (paper) is scored as the published rows are; the synthetic scans exactly
    evaluation = dict(_EVAL_KITTI, gt="lidar_export") if name == "paper" else _EVAL_KITTI
    common = dict(preset=name, seed=0, eval=evaluation, background=_BACKGROUND, pretrain=_pretrain(name),
                  ch4=_ch4(name), ch5=_ch5(name), ch6=_ch6(name))
    if name == "smoke":
        cfg = dict(
            common, runtime=_runtime(name),
            data=_data("data/synth", 64, 192), synth=_synth("smoke"),
            background=dict(_BACKGROUND, example_height=96, example_width=320),
            bench=dict(repeats=2, n_images=2),
        )
    elif name == "cpu":
        cfg = dict(
            common, runtime=_runtime(name),
            data=_data("data/synth", 64, 192), synth=_synth("cpu"),
            bench=dict(repeats=5, n_images=8),
        )
    else:  # paper: the thesis's resolution and hyper-parameters (chapter 6 setup), real data on GPUs
        cfg = dict(
            common, runtime=_runtime(name),
            data=_data("data/raw", 192, 640), synth=_synth("cpu"),
            bench=dict(repeats=10, n_images=32),
        )
    cfg["ch3_adapter"] = _ch3_adapter(name)
    cfg["ch3"] = _ch3(name)
    return validate(cfg)


# -------------------------------------------------------------------------------------- validation


def _one_line(err: ValidationError) -> str:
    first = err.errors()[0]
    key = ".".join(str(p) for p in first["loc"]) or "<root>"
    msg = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    elif first["type"] == "missing":
        msg = "missing key"
    elif "input" in first and not isinstance(first["input"], (dict, list)):
        msg = f"{msg} (got {first['input']!r})"
    more = len(err.errors()) - 1
    return f"{key}: {msg}" + (f" [and {more} more problem(s)]" if more else "")


def validate(raw: Any) -> Params:
    """Validate a parsed params mapping; raise :class:`ConfigError` naming the first bad key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"<root>: params must be a mapping, got {type(raw).__name__}")
    try:
        return Params.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_one_line(err)) from None


def load_params(path: str | Path = DEFAULT_PARAMS) -> Params:
    """Read and validate ``params.yaml``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: not found; write one with `python -m depthcast params --preset cpu`")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        line = path.read_bytes()[:err.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte {err.object[err.start]:#04x} on line {line})") from None
    try:
        # YAML 1.2, as DVC reads it: `1e-05` is a float, `yes` a string; repeated keys are errors
        raw = YAML(typ="safe", pure=True).load(text)
    except YAMLError as err:
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        mark = getattr(err, "problem_mark", None)
        where = f", line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML ({problem.strip()}{where})") from None
    try:
        return validate(raw)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def dump_params(params: Params) -> str:
    header = (
        f"# depthcast parameters, preset '{params.preset}'.\n"
        f"# Regenerate with: python -m depthcast params --preset {params.preset}\n"
        "# Every value is materialised here; edit freely (or `dvc exp run -S key=value`).\n"
    )
    return header + yaml.safe_dump(params.model_dump(), sort_keys=False, default_flow_style=False)
