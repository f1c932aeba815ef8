# The pipeline. Each stage declares exactly the params it reads and depends on the modules that
# compute its outputs (not on all of src/), so touching one chapter does not rerun another.
# Shared plumbing is deliberately not a dep: cli.py only dispatches, config.py's schema changes
# show up in params.yaml, errors.py only words messages (depthcast.pipeline_deps.EXEMPT).
# Every stage that computes declares `runtime` (device, loader workers, determinism, threads, CPU
# kernels: one section for all stages), which the entry point applies (src/depthcast/runtime.py).
# Small results (metrics, tables, figures, executed notebooks) are committed to git
# (cache: false); big artefacts (data, checkpoints) go to the DVC cache.
stages:
  # Data: each stage renders its synthetic stand-in into data/synth/NAME (DVC-cached), or, when
  # data.NAME_root points elsewhere, checks the real dataset there and leaves only a manifest.
  # A real dataset is read in place and is not tracked by DVC (add it as a dep if you want that).
  # The outputs persist: DVC would delete them before the command runs, and prepare itself
  # refuses to empty a folder that holds a user's files (data/prepare.py).
  prepare_kitti:
    cmd: python -m depthcast prepare kitti
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.kitti_root
      - synth.seed
      - synth.kitti
    outs:
      - data/synth/kitti:
          persist: true

  prepare_kitti_odometry:
    cmd: python -m depthcast prepare kitti_odometry
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.kitti_odometry_root
      - synth.seed
      - synth.kitti_odometry
    outs:
      - data/synth/kitti_odometry:
          persist: true

  prepare_cityscapes:
    cmd: python -m depthcast prepare cityscapes
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.cityscapes_root
      - synth.seed
      - synth.cityscapes
    outs:
      - data/synth/cityscapes:
          persist: true

  prepare_nyu_v2:
    cmd: python -m depthcast prepare nyu_v2
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.nyu_v2_root
      - synth.seed
      - synth.nyu_v2
    outs:
      - data/synth/nyu_v2:
          persist: true

  prepare_cifar10:
    cmd: python -m depthcast prepare cifar10
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.cifar10_root
      - synth.seed
      - synth.cifar10
    outs:
      - data/synth/cifar10:
          persist: true

  prepare_robotcar:
    cmd: python -m depthcast prepare robotcar
    deps:
      - src/depthcast/data/formats
      - src/depthcast/data/prepare.py
      - src/depthcast/data/synth
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.robotcar_root
      - synth.seed
      - synth.robotcar
    outs:
      - data/synth/robotcar:
          persist: true

  lidar_points:
    # the test split's LiDAR points as the evaluation sees them (evaluation/lidar_points.py), for
    # the data notebook, which only renders them
    cmd: python -m depthcast lidar-points
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/evaluation/lidar_points.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/runtime.py
      - data/synth/kitti
    params:
      - runtime
      - data.kitti_root
      - eval.min_depth
      - eval.max_depth
      - eval.crop
    outs:
      - results/data/lidar_points.csv:
          cache: false
      - results/data/lidar_points.json:
          cache: false

  notebook_data:
    cmd: python -m depthcast notebook data
    deps:
      - notebooks/data.py
      - src/depthcast/data/formats
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/report
      - data/reference/ch4/tab_staticVSdynamic.csv
      - data/reference/ch5/tab_distance_filtred.csv
      - results/data/lidar_points.csv
      - results/data/lidar_points.json
      - data/synth/kitti
      - data/synth/kitti_odometry
      - data/synth/cityscapes
      - data/synth/nyu_v2
      - data/synth/cifar10
      - data/synth/robotcar
    params:
      - data
      - eval
    outs:
      - results/data/data.ipynb:
          cache: false
      - results/data/data.html:
          cache: false
      - results/data/tables:
          cache: false
      - results/data/figures:
          cache: false

  background:
    cmd: python -m depthcast background
    deps:
      - src/depthcast/experiments/background.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - eval
      - background
    metrics:
      - results/background/metrics/depth_metrics.json:
          cache: false

  notebook_background:
    cmd: python -m depthcast notebook background
    deps:
      - notebooks/background.py
      - src/depthcast/experiments/background.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/report
      - results/background/metrics/depth_metrics.json
      - data/reference/background
    params:
      - eval
      - background
    outs:
      - results/background/background.ipynb:
          cache: false
      - results/background/background.html:
          cache: false
      - results/background/tables:
          cache: false
      - results/background/figures:
          cache: false

  # Reads the chapters' per-image results; each chapter adds its result files here as deps.
  claims:
    cmd: python -m depthcast claims
    deps:
      - src/depthcast/claims
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - results/ch3/per_image/night_no_adapter.csv
      - results/ch3/per_image/night_two_phase.csv
      - results/ch3/per_image/night_end_to_end.csv
      - results/ch3/per_image/night_no_adapter_m_day.csv
      - results/ch3/per_image/night_two_phase_m_day.csv
      - results/ch3/per_image/night_end_to_end_m_day.csv
      - results/ch3/per_image/night_no_adapter_generated.csv
      - results/ch3/per_image/night_two_phase_generated.csv
      - results/ch3/per_image/night_end_to_end_generated.csv
      - results/ch3/per_image/night_no_adapter_generated_m_day.csv
      - results/ch3/per_image/night_two_phase_generated_m_day.csv
      - results/ch3/per_image/night_end_to_end_generated_m_day.csv
      # chapter 3 a contrario cGAN (C3.1-C3.6)
      - results/ch3/per_image/conditionality_baseline.csv
      - results/ch3/per_image/conditionality_acontrario.csv
      - results/ch3/per_seed/depth_pix2pix.csv
      - results/ch3/per_seed/depth_pix2pix_acontrario.csv
      - results/ch3/per_image/label2image_baseline.csv
      - results/ch3/per_image/label2image_acontrario.csv
      - results/ch3/per_image/single_label_baseline.csv
      - results/ch3/per_image/single_label_acontrario.csv
      - results/ch3/metrics/conditionality.json
      - results/ch3/metrics/label2image.json
      - results/ch3/metrics/high_resolution.json
      - results/ch3/metrics/single_label.json
      - results/ch3/per_image/image2label_baseline.csv
      - results/ch3/per_image/image2label_acontrario.csv
      # chapter 4 (C4.1-C4.5)
      - results/ch4/per_image/monodepth2.csv
      - results/ch4/per_image/insta_dm.csv
      - results/ch4/per_image/A1.csv
      - results/ch4/per_image/A2.csv
      - results/ch4/per_image/A3.csv
      - results/ch4/per_image/A4.csv
      - results/ch4/per_image/A5.csv
      - results/ch4/per_image/A6.csv
      - results/replicates/ch4/per_image   # the arms' other seeds (ch4.replicates)
      # chapter 5 (C5.1-C5.5)
      - results/ch5/per_image/ours_500ms.csv
      - results/ch5/per_image/ours_1s.csv
      - results/ch5/per_image/forecast_monodepth2_500ms.csv
      - results/ch5/per_image/copy_last_500ms.csv
      - results/ch5/per_image/train_mean_500ms.csv
      - results/ch5/per_image/ablation_a.csv
      - results/ch5/per_image/ablation_b.csv
      - results/ch5/per_image/ablation_c.csv
      - results/ch5/per_image/ablation_d.csv
      - results/ch5/per_image/pose_ours_ate.csv
      - results/ch5/per_image/pose_monodepth2_ate.csv
      - results/ch5/per_image/pose_mean_odometry_ate.csv
      # chapter 6 (C6.1-C6.5; C6.4 reads results/ch6/per_image/generalisation)
      - results/ch4/per_image/train_mean_scaled.csv     # has STDepthFormer learned the scene?
      - results/ch4/per_image/manydepth.csv
      - results/ch4/per_image/ours.csv
      - results/ch6/per_image
    outs:
      - results/claims.json:
          cache: false

  notebook_claims:
    cmd: python -m depthcast notebook claims
    deps:
      - notebooks/claims.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/report
      - results/claims.json
    outs:
      - results/claims/claims.ipynb:
          cache: false
      - results/claims/claims.html:
          cache: false
      - results/claims/tables:
          cache: false
      - results/claims/figures:
          cache: false

  # The page a reader starts from (results/index.html): the claims ledger linked to its evidence,
  # every notebook's tables and figures by label, the measured stage times. Rendered, not typed.
  index:
    cmd: python -m depthcast index
    deps:
      - src/depthcast/index_page.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - data/reference/thesis_labels.txt
      - results/claims.json
      - results/data/data.html
      - results/background/background.html
      - results/ch3/ch3.html
      - results/ch3_adapter/ch3_adapter.html
      - results/ch4/ch4.html
      - results/ch5/ch5.html
      - results/ch6/ch6.html
      - results/claims/claims.html
      # the stage-time records (results/bench/stage_times_*.json) are read but not a dependency:
      # every stage rewrites them, this one included, so they would keep the page stale forever
      - results/bench/smoke_pipeline.json
      - results/bench/smoke_pipeline_stage_server.json
    outs:
      - results/index.html:
          cache: false

  # Reference predictors that need no training (thesis tab:depth-accuracy), fitted on the
  # training split under the evaluation's GT kind and protocol (depthcast.evaluation.references).
  reference_train_mean:
    cmd: python -m depthcast reference train_mean
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/evaluation/references.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - data/synth/kitti
    params:
      - runtime
      - data.kitti_root
      - eval.gt
      - eval.min_depth
      - eval.max_depth
      - eval.crop
    outs:
      - runs/references/train_mean.json

  # Depth evaluation: one stage per evaluated model, all through `python -m depthcast evaluate`
  # (depthcast.evaluation.depth), writing results/<ch>/metrics/<model>.json (a DVC metric) and
  # results/<ch>/per_image/<model>.csv + results/<ch>/samples/<model>.npz (git, cache: false).
  # To add a model: copy this stage as evaluate_<ch>_<model>; in cmd set --chapter, --model (the
  # result name), --family (a key of depthcast.models.registry.FAMILIES) and --run-dir (what its
  # training stage wrote); replace the last two deps by the family's module and the training
  # stage's run-dir output, and keep the rest. For a `foreach` over variants, use
  # ${key} in --model and --run-dir. Then list the per_image csv as a dep of the claims stage.
  evaluate_ch4_train_mean:
    cmd: >-
      python -m depthcast evaluate --chapter ch4 --model train_mean --family train_mean
      --run-dir runs/references
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/evaluation/references.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/references/train_mean.json
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
    metrics:
      - results/ch4/metrics/train_mean.json:
          cache: false
    outs:
      - results/ch4/per_image/train_mean.csv:
          cache: false
      - results/ch4/samples/train_mean.npz:
          cache: false

  # the same constant, median-scaled per image like a monocular model (the floor it must beat)
  evaluate_ch4_train_mean_scaled:
    cmd: >-
      python -m depthcast evaluate --chapter ch4 --model train_mean_scaled --family train_mean_scaled
      --run-dir runs/references
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/evaluation/references.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/references/train_mean.json
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
    metrics:
      - results/ch4/metrics/train_mean_scaled.json:
          cache: false
    outs:
      - results/ch4/per_image/train_mean_scaled.csv:
          cache: false
      - results/ch4/samples/train_mean_scaled.npz:
          cache: false

  # The ImageNet stand-in: the encoder pre-trained on classifying the synthetic object crops
  # (CIFAR-10 stand-in; no depth). Depth models start from it where chN.model.encoder_weights
  # names runs/pretrain/<encoder>/model.safetensors.
  pretrain_encoder:
    cmd: python -m depthcast pretrain
    deps:
      - src/depthcast/data/formats/cifar10.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/experiments/pretrain.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/models/encoders.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/cifar10
    params:
      - runtime
      - seed
      - data.cifar10_root
      - pretrain
    outs:
      - runs/pretrain

  # Chapter 4: the Monodepth2-style baseline, self-supervised on the KITTI Eigen-Zhou split
  # (depthcast.experiments.ch4); its curves (loss, val/abs_rel on training drives) in dvclive/.
  train_ch4_monodepth2:
    cmd: python -m depthcast train ch4 monodepth2
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/monodepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/experiments/ch4.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
    params:
      - runtime
      - seed
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.model
      - ch4.loss
      - ch4.train
      - ch4.precision
      - ch4.stereo
      - ch4.lr_decay_at
      - ch4.augment
      - ch4.automask_warmup
    outs:
      - runs/ch4/monodepth2:
          persist: true

  evaluate_ch4_monodepth2:
    cmd: >-
      python -m depthcast evaluate --chapter ch4 --model monodepth2 --family monodepth2
      --run-dir runs/ch4/monodepth2
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/monodepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/experiments/ch4.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/ch4/monodepth2
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.model
    metrics:
      - results/ch4/metrics/monodepth2.json:
          cache: false
    outs:
      - results/ch4/per_image/monodepth2.csv:
          cache: false
      - results/ch4/samples/monodepth2.npz:
          cache: false

  # Chapter 4's instance-aware study (depthcast.experiments.ch4_instance): the frozen instance
  # segmenter (Mask R-CNN from scratch on the renderer's labels; its mask quality), then every entry
  # of ch4.variants (ours = ablation A7, A1-A6, Insta-DM- and ManyDepth-style), all trained on
  # ch4.instance.train's budget and evaluated like the baseline; ours/A6 and Insta-DM also on the
  # objects' true motion. Each stage reads its own entry: adding a row to tab:ablations is adding one.
  train_ch4_segmenter:
    cmd: python -m depthcast ch4-segmenter
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/pose.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
    params:
      - runtime
      - seed
      - data.kitti_root
      - ch4.instance.segmenter
    metrics:
      - results/ch4/segmenter/mask_quality.json:
          cache: false
    outs:
      - runs/ch4_segmenter

  # With ch4.instance.masks: segmenter (the thesis's set-up) these read the frozen segmenter:
  # then add runs/ch4_segmenter to their deps (left out so that the default, the renderer's
  # masks, does not retrain nine models whenever the segmenter changes).
  train_ch4_instance:
    foreach: ${ch4.variants}
    do:
      cmd: python -m depthcast train ch4_instance ${key}
      deps:
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/instance.py
        - src/depthcast/depthkit/instances.py
        - src/depthcast/depthkit/manydepth.py
        - src/depthcast/depthkit/validation.py
        - src/depthcast/experiments/ch4_instance.py
        - src/depthcast/experiments/ch4_masks.py
        - src/depthcast/experiments/ch4_segmenter.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/fpn.py
        - src/depthcast/models/insta_dm.py
        - src/depthcast/models/instance_depth.py
        - src/depthcast/models/instance_pose.py
        - src/depthcast/models/instance_segmenter.py
        - src/depthcast/models/manydepth.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        # the baseline's trained encoders: every study model's starting point (cpu / smoke presets)
        - runs/ch4/monodepth2/depth_encoder.safetensors
        - runs/ch4/monodepth2/pose_encoder.safetensors
      params:
        - runtime
        - seed
        - data.kitti_root
        - data.height
        - data.width
        - eval
        - ch4.loss
        - ch4.precision
        - ch4.augment
        - ch4.instance
        - ch4.variants.${key}
      outs:
        - runs/ch4/${key}:
            persist: true

  evaluate_ch4_instance:
    foreach: ${ch4.variants}
    do:
      cmd: >-
        python -m depthcast evaluate --chapter ch4 --model ${key} --family ch4_instance
        --run-dir runs/ch4/${key}
      deps:
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/instance.py
        - src/depthcast/depthkit/instances.py
        - src/depthcast/depthkit/manydepth.py
        - src/depthcast/depthkit/validation.py
        - src/depthcast/evaluation/depth.py
        - src/depthcast/evaluation/kitti_gt.py
        - src/depthcast/experiments/ch4_instance.py
        - src/depthcast/experiments/ch4_masks.py
        - src/depthcast/experiments/ch4_segmenter.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/fpn.py
        - src/depthcast/models/insta_dm.py
        - src/depthcast/models/instance_depth.py
        - src/depthcast/models/instance_pose.py
        - src/depthcast/models/instance_segmenter.py
        - src/depthcast/models/manydepth.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        - runs/ch4/${key}
      params:
        - runtime
        - data.kitti_root
        - data.height
        - data.width
        - eval
        - ch4.instance
        - ch4.variants.${key}
      metrics:
        - results/ch4/metrics/${key}.json:
            cache: false
      outs:
        - results/ch4/per_image/${key}.csv:
            cache: false
        - results/ch4/samples/${key}.npz:
            cache: false

  # tab:ablations' A7 is ours: the same run, scored under the ablation's name
  evaluate_ch4_A7:
    cmd: >-
      python -m depthcast evaluate --chapter ch4 --model A7 --family ch4_instance
      --run-dir runs/ch4/ours
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/instance.py
      - src/depthcast/depthkit/instances.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/experiments/ch4_instance.py
      - src/depthcast/experiments/ch4_masks.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/insta_dm.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/ch4/ours
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.instance
      - ch4.variants.ours
    metrics:
      - results/ch4/metrics/A7.json:
          cache: false
    outs:
      - results/ch4/per_image/A7.csv:
          cache: false
      - results/ch4/samples/A7.npz:
          cache: false

  # ch4.replicates: the arms of the paired chapter-4 claims trained again under other seeds (the
  # main runs above are the top-level seed), so that the ledger pairs arms seed by seed and its
  # intervals hold training noise. Results under results/replicates/ch4/{metrics,per_image}/ (the
  # ledger reads the folder); their samples are cached, not committed.
  train_ch4_replicate:
    matrix:
      variant: ${ch4.replicates.variants}
      seed: ${ch4.replicates.seeds}
    cmd: python -m depthcast train ch4_instance ${item.variant} --seed ${item.seed} --run-dir runs/ch4/seeds/${item.variant}_seed${item.seed}
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/instance.py
      - src/depthcast/depthkit/instances.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/experiments/ch4_instance.py
      - src/depthcast/experiments/ch4_masks.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/insta_dm.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      # the baseline's trained encoders: every study model's starting point (cpu / smoke presets)
      - runs/ch4/monodepth2/depth_encoder.safetensors
      - runs/ch4/monodepth2/pose_encoder.safetensors
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.loss
      - ch4.precision
      - ch4.augment
      - ch4.instance
      - ch4.variants.${item.variant}
    outs:
      - runs/ch4/seeds/${item.variant}_seed${item.seed}:
          persist: true

  evaluate_ch4_replicate:
    matrix:
      variant: ${ch4.replicates.variants}
      seed: ${ch4.replicates.seeds}
    cmd: >-
      python -m depthcast evaluate --chapter ch4 --model ${item.variant}_seed${item.seed} --family ch4_instance
      --run-dir runs/ch4/seeds/${item.variant}_seed${item.seed} --results results/replicates
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/instance.py
      - src/depthcast/depthkit/instances.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/experiments/ch4_instance.py
      - src/depthcast/experiments/ch4_masks.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/insta_dm.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/ch4/seeds/${item.variant}_seed${item.seed}
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.instance
      - ch4.variants.${item.variant}
    metrics:
      - results/replicates/ch4/metrics/${item.variant}_seed${item.seed}.json:
          cache: false
    outs:
      - results/replicates/ch4/per_image/${item.variant}_seed${item.seed}.csv:
          cache: false
      - results/replicates/ch4/samples/${item.variant}_seed${item.seed}.npz

  # the instance poses against the renderer's true object motion (and against predicting none)
  object_poses_ch4:
    foreach: ${ch4.object_pose_variants}
    do:
      cmd: python -m depthcast ch4-object-poses ${item}
      deps:
        - src/depthcast/claims
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/instance.py
        - src/depthcast/depthkit/instances.py
        - src/depthcast/depthkit/manydepth.py
        - src/depthcast/depthkit/validation.py
        - src/depthcast/evaluation/depth.py
        - src/depthcast/evaluation/instance_snippets.py
        - src/depthcast/evaluation/kitti_gt.py
        - src/depthcast/evaluation/object_poses.py
        - src/depthcast/experiments/ch4_instance.py
        - src/depthcast/experiments/ch4_masks.py
        - src/depthcast/experiments/ch4_segmenter.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/fpn.py
        - src/depthcast/models/insta_dm.py
        - src/depthcast/models/instance_depth.py
        - src/depthcast/models/instance_pose.py
        - src/depthcast/models/instance_segmenter.py
        - src/depthcast/models/manydepth.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        - runs/ch4/${item}
      params:
        - runtime
        - data.kitti_root
        - data.height
        - data.width
        - eval.max_depth
        - ch4.instance
        - ch4.variants.${item}
      metrics:
        - results/ch4/object_poses/${item}.json:
            cache: false
      outs:
        - results/ch4/object_poses/${item}.csv:
            cache: false

  # Chapter 4's diagnosis (issue: why the instance poses hurt moving objects): evaluation-only
  # probes per instance of the test images (depth scale inside the mask, induced-flow error,
  # centroid motion, poses from still inputs) for the models with instance poses and A5 (rigid).
  diagnose_ch4:
    foreach: ${ch4.diagnosis_variants}
    do:
      cmd: python -m depthcast ch4-diagnose ${item}
      deps:
        - src/depthcast/claims
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/instance.py
        - src/depthcast/depthkit/instances.py
        - src/depthcast/depthkit/manydepth.py
        - src/depthcast/depthkit/validation.py
        - src/depthcast/evaluation/depth.py
        - src/depthcast/evaluation/instance_diagnosis.py
        - src/depthcast/evaluation/instance_snippets.py
        - src/depthcast/evaluation/kitti_gt.py
        - src/depthcast/evaluation/object_poses.py
        - src/depthcast/experiments/ch4_instance.py
        - src/depthcast/experiments/ch4_masks.py
        - src/depthcast/experiments/ch4_segmenter.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/fpn.py
        - src/depthcast/models/insta_dm.py
        - src/depthcast/models/instance_depth.py
        - src/depthcast/models/instance_pose.py
        - src/depthcast/models/instance_segmenter.py
        - src/depthcast/models/manydepth.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        - runs/ch4/${item}
      params:
        - runtime
        - data.kitti_root
        - data.height
        - data.width
        - eval.max_depth
        - ch4.instance
        - ch4.variants.${item}
      metrics:
        - results/ch4/diagnosis/${item}.json:
            cache: false
      outs:
        - results/ch4/diagnosis/${item}.csv:
            cache: false

  intervals_ch4:
    # every bootstrap interval the notebook shows (evaluation/intervals.py); the notebook only renders
    cmd: python -m depthcast intervals ch4
    deps:
      - src/depthcast/claims
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/runtime.py
      - results/ch4/per_image/A1.csv
      - results/ch4/per_image/A2.csv
      - results/ch4/per_image/A3.csv
      - results/ch4/per_image/A4.csv
      - results/ch4/per_image/A5.csv
      - results/ch4/per_image/A6.csv
      - results/ch4/per_image/monodepth2.csv
      - results/ch4/per_image/ours.csv
      - results/ch4/per_image/insta_dm.csv
      - results/ch4/per_image/manydepth.csv
    params:
      - runtime
    outs:
      - results/ch4/intervals.csv:
          cache: false

  notebook_ch4:
    cmd: python -m depthcast notebook ch4
    deps:
      - notebooks/ch4.py
      - src/depthcast/claims
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/instance.py
      - src/depthcast/depthkit/instances.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/experiments/ch4_instance.py
      - src/depthcast/experiments/ch4_masks.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/insta_dm.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/report
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/reference/ch4
      - results/ch4/metrics/monodepth2.json
      - results/ch4/metrics/train_mean.json
      - results/ch4/metrics/train_mean_scaled.json
      - results/ch4/metrics/ours.json
      - results/ch4/metrics/insta_dm.json
      - results/ch4/metrics/manydepth.json
      - results/ch4/metrics/A1.json
      - results/ch4/metrics/A2.json
      - results/ch4/metrics/A3.json
      - results/ch4/metrics/A4.json
      - results/ch4/metrics/A5.json
      - results/ch4/metrics/A6.json
      - results/ch4/metrics/A7.json
      - results/ch4/intervals.csv
      # tab:ch4_seeds: the arms' runs under every seed (ch4.replicates)
      - results/ch4/per_image/A1.csv
      - results/ch4/per_image/A2.csv
      - results/ch4/per_image/A3.csv
      - results/ch4/per_image/A4.csv
      - results/ch4/per_image/A5.csv
      - results/ch4/per_image/A6.csv
      - results/ch4/per_image/ours.csv
      - results/ch4/per_image/manydepth.csv
      - results/replicates/ch4/per_image
      - results/ch4/samples/monodepth2.npz
      - results/ch4/samples/manydepth.npz
      - results/ch4/samples/insta_dm.npz
      - results/ch4/samples/ours.npz
      - results/ch4/object_poses/ours.json
      - results/ch4/object_poses/ours.csv
      - results/ch4/object_poses/A6.json
      - results/ch4/object_poses/A6.csv
      - results/ch4/object_poses/insta_dm.json
      - results/ch4/object_poses/insta_dm.csv
      - results/ch4/segmenter/mask_quality.json
      - results/ch4/diagnosis/ours.json
      - results/ch4/diagnosis/A6.json
      - results/ch4/diagnosis/insta_dm.json
      - results/ch4/diagnosis/A5.json
      - results/bench/ch4_convergence.json   # the depth-kit study (benchmarks/, committed)
      - results/bench/ch4_diagnosis.json     # the diagnosis trainings (benchmarks/, committed)
      - results/bench/ch4_objective_levers.json  # the baseline's levers (benchmarks/, committed)
      - results/bench/ch4_depth_bounds.json  # true-pose and supervised bounds (benchmarks/, committed)
      - results/bench/ch4_instance_head.json # the supervised probe of the instance pose head (benchmarks/, committed)
      - results/bench/ch4_train_step.json
      - runs/ch4/monodepth2
    params:
      - data.height
      - data.width
      - eval
      - ch4
    outs:
      - results/ch4/ch4.ipynb:
          cache: false
      - results/ch4/ch4.html:
          cache: false
      - results/ch4/tables:
          cache: false
      - results/ch4/figures:
          cache: false

  # Chapter 5: forecasting of depth and ego-motion (depthcast.experiments.ch5). Every entry of
  # ch5.variants (ours = the TAM forecaster, ForecastMonodepth2, ablations a-d; each with its
  # horizon) is trained on the Eigen-Zhou snippets (context t-3..t, target t+n) from the
  # chapter-4 baseline's encoders, then scored against the GT of t+n. Adding a row to
  # tab:depth-accuracy or tab:ablation is adding an entry to ch5.variants.
  train_ch5:
    foreach: ${ch5.variants}
    do:
      cmd: python -m depthcast train ch5 ${key}
      deps:
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/odometry_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/forecast.py
        - src/depthcast/depthkit/monodepth.py
        - src/depthcast/experiments/ch5.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/forecaster.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        # the trained baseline: every forecaster's encoders and decoder start from it (cpu / smoke)
        - runs/ch4/monodepth2/depth_encoder.safetensors
        - runs/ch4/monodepth2/pose_encoder.safetensors
        - runs/ch4/monodepth2/model.safetensors
      params:
        - runtime
        - seed
        - data.kitti_root
        - data.height
        - data.width
        - ch5.context
        - ch5.model
        - ch5.loss
        - ch5.train
        - ch5.precision
        - ch5.lr_decay_at
        - ch5.augment
        - ch5.automask_warmup
        - ch5.variants.${key}
      outs:
        - runs/ch5/${key}:
            persist: true

  evaluate_ch5:
    foreach: ${ch5.variants}
    do:
      cmd: >-
        python -m depthcast evaluate --chapter ch5 --model ${key} --family ch5_forecaster
        --run-dir runs/ch5/${key}
      deps:
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/odometry_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/forecast.py
        - src/depthcast/depthkit/monodepth.py
        - src/depthcast/evaluation/depth.py
        - src/depthcast/evaluation/kitti_gt.py
        - src/depthcast/experiments/ch5.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/forecaster.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        - runs/ch5/${key}
      params:
        - runtime
        - data.kitti_root
        - data.height
        - data.width
        - eval
        - ch5.context
        - ch5.model
        - ch5.variants.${key}
      metrics:
        - results/ch5/metrics/${key}.json:
            cache: false
      outs:
        - results/ch5/per_image/${key}.csv:
            cache: false
        - results/ch5/samples/${key}.npz:
            cache: false

  # The reference rows of tab:depth-accuracy at each horizon (frames at 10 Hz), on the same test
  # frames and GT of t+n: the LiDAR scan of t copied, the train-set mean, and the depth of t from
  # the chapter-4 baseline reused as the forecast (what a forecaster must beat to forecast at all).
  reference_copy_last_scan:
    cmd: python -m depthcast reference copy_last_scan
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/evaluation/references.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
    params:
      - runtime
      - data.kitti_root
      - eval.gt
      - eval.min_depth
      - eval.max_depth
      - eval.crop
    outs:
      - runs/references/copy_last_scan.json

  # One process for the six: each is a few seconds of scoring after a Python and torch start as long.
  evaluate_ch5_references:
    cmd: python -m depthcast ch5-references
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/odometry_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/forecast.py
      - src/depthcast/depthkit/instance.py
      - src/depthcast/depthkit/instances.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/monodepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/evaluation/references.py
      - src/depthcast/experiments/ch4.py
      - src/depthcast/experiments/ch4_instance.py
      - src/depthcast/experiments/ch4_masks.py
      - src/depthcast/experiments/ch4_segmenter.py
      - src/depthcast/experiments/ch5.py
      - src/depthcast/experiments/ch5_references.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/forecaster.py
      - src/depthcast/models/fpn.py
      - src/depthcast/models/insta_dm.py
      - src/depthcast/models/instance_depth.py
      - src/depthcast/models/instance_pose.py
      - src/depthcast/models/instance_segmenter.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/references/copy_last_scan.json
      - runs/references/train_mean.json
      # depth_t: the chapter-4 baseline
      - runs/ch4/monodepth2
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch4.model
    metrics:
      - results/ch5/metrics/copy_last_500ms.json:
          cache: false
      - results/ch5/metrics/copy_last_1s.json:
          cache: false
      - results/ch5/metrics/train_mean_500ms.json:
          cache: false
      - results/ch5/metrics/train_mean_1s.json:
          cache: false
      - results/ch5/metrics/depth_t_500ms.json:
          cache: false
      - results/ch5/metrics/depth_t_1s.json:
          cache: false
    outs:
      - results/ch5/per_image/copy_last_500ms.csv:
          cache: false
      - results/ch5/samples/copy_last_500ms.npz:
          cache: false
      - results/ch5/per_image/copy_last_1s.csv:
          cache: false
      - results/ch5/samples/copy_last_1s.npz:
          cache: false
      - results/ch5/per_image/train_mean_500ms.csv:
          cache: false
      - results/ch5/samples/train_mean_500ms.npz:
          cache: false
      - results/ch5/per_image/train_mean_1s.csv:
          cache: false
      - results/ch5/samples/train_mean_1s.npz:
          cache: false
      - results/ch5/per_image/depth_t_500ms.csv:
          cache: false
      - results/ch5/samples/depth_t_500ms.npz:
          cache: false
      - results/ch5/per_image/depth_t_1s.csv:
          cache: false
      - results/ch5/samples/depth_t_1s.npz:
          cache: false

  # tab:pose: the forecaster and a non-forecasting Monodepth2-style pose network trained on odometry
  # 00-08 (from scratch, or with ch5.pose.warm_start from the chapter-4 baseline), scored by the ATE
  # on 09/10 (depthcast.evaluation.odometry).
  train_ch5_pose:
    foreach: [ours, monodepth2]
    do:
      cmd: python -m depthcast ch5-pose train ${item}
      deps:
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/odometry_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/forecast.py
        - src/depthcast/depthkit/monodepth.py
        - src/depthcast/evaluation/odometry.py
        - src/depthcast/experiments/ch5.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/pose.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/forecaster.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti_odometry
        # ch5.pose.warm_start: both start from the chapter-4 baseline (cpu / smoke)
        - runs/ch4/monodepth2/depth_encoder.safetensors
        - runs/ch4/monodepth2/pose_encoder.safetensors
        - runs/ch4/monodepth2/model.safetensors
      params:
        - runtime
        - seed
        - data.kitti_odometry_root
        - data.height
        - data.width
        - ch4.model
        - ch5.context
        - ch5.model
        - ch5.loss
        - ch5.precision
        - ch5.lr_decay_at
        - ch5.augment
        - ch5.automask_warmup
        - ch5.pose
      outs:
        - runs/ch5/pose_${item}

  # tab:pose's three rows in one process (each is seconds of scoring after a Python and torch start).
  evaluate_ch5_pose:
    cmd: python -m depthcast ch5-pose evaluate ours monodepth2 mean_odometry
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/odometry_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/forecast.py
      - src/depthcast/depthkit/monodepth.py
      - src/depthcast/evaluation/odometry.py
      - src/depthcast/experiments/ch5.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/pose.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/forecaster.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti_odometry
      - runs/ch5/pose_ours
      - runs/ch5/pose_monodepth2
    params:
      - runtime
      - data.kitti_odometry_root
      - data.height
      - data.width
      - ch4.model
      - ch5.context
      - ch5.model
      - ch5.loss
      - ch5.pose
    metrics:
      - results/ch5/pose/ours.json:
          cache: false
      - results/ch5/pose/monodepth2.json:
          cache: false
      - results/ch5/pose/mean_odometry.json:
          cache: false
    outs:
      - results/ch5/per_image/pose_ours_ate.csv:
          cache: false
      - results/ch5/per_image/pose_monodepth2_ate.csv:
          cache: false
      - results/ch5/per_image/pose_mean_odometry_ate.csv:
          cache: false

  # Does the forecaster forecast? Fed a still context, scored against the GT of t, and its
  # forecast pose against the true t -> t+n motion (depthcast.experiments.ch5_diagnosis); ours and
  # ForecastMonodepth2 at 0.5 s in one process.
  diagnose_ch5:
    cmd: python -m depthcast ch5-diagnose ours_500ms forecast_monodepth2_500ms
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/odometry_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/forecast.py
      - src/depthcast/depthkit/monodepth.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/experiments/ch5.py
      - src/depthcast/experiments/ch5_diagnosis.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/forecaster.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - runs/ch5/ours_500ms
      - runs/ch5/forecast_monodepth2_500ms
    params:
      - runtime
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch5.context
      - ch5.model
      - ch5.variants.ours_500ms
      - ch5.variants.forecast_monodepth2_500ms
    metrics:
      - results/ch5/diagnosis/ours_500ms.json:
          cache: false
      - results/ch5/diagnosis/forecast_monodepth2_500ms.json:
          cache: false
    outs:
      - results/ch5/metrics/still_context_ours_500ms.json:
          cache: false
      - results/ch5/per_image/still_context_ours_500ms.csv:
          cache: false
      - results/ch5/samples/still_context_ours_500ms.npz:
          cache: false
      - results/ch5/metrics/ours_500ms_at_t.json:
          cache: false
      - results/ch5/per_image/ours_500ms_at_t.csv:
          cache: false
      - results/ch5/samples/ours_500ms_at_t.npz:
          cache: false
      - results/ch5/metrics/still_context_forecast_monodepth2_500ms.json:
          cache: false
      - results/ch5/per_image/still_context_forecast_monodepth2_500ms.csv:
          cache: false
      - results/ch5/samples/still_context_forecast_monodepth2_500ms.npz:
          cache: false
      - results/ch5/metrics/forecast_monodepth2_500ms_at_t.json:
          cache: false
      - results/ch5/per_image/forecast_monodepth2_500ms_at_t.csv:
          cache: false
      - results/ch5/samples/forecast_monodepth2_500ms_at_t.npz:
          cache: false

  intervals_ch5:
    # every bootstrap interval the notebook shows (evaluation/intervals.py); the notebook only renders
    cmd: python -m depthcast intervals ch5
    deps:
      - src/depthcast/claims
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/runtime.py
      - results/ch5/per_image/ours_500ms.csv
      - results/ch5/per_image/forecast_monodepth2_500ms.csv
      - results/ch5/per_image/copy_last_500ms.csv
      - results/ch5/per_image/train_mean_500ms.csv
      - results/ch5/per_image/depth_t_500ms.csv
      - results/ch5/per_image/ours_1s.csv
      - results/ch5/per_image/forecast_monodepth2_1s.csv
      - results/ch5/per_image/copy_last_1s.csv
      - results/ch5/per_image/train_mean_1s.csv
      - results/ch5/per_image/depth_t_1s.csv
      - results/ch5/per_image/still_context_ours_500ms.csv
      - results/ch5/per_image/still_context_forecast_monodepth2_500ms.csv
      - results/ch5/per_image/ablation_a.csv
      - results/ch5/per_image/ablation_b.csv
      - results/ch5/per_image/ablation_c.csv
      - results/ch5/per_image/ablation_d.csv
    params:
      - runtime
    outs:
      - results/ch5/intervals.csv:
          cache: false

  notebook_ch5:
    cmd: python -m depthcast notebook ch5
    deps:
      - notebooks/ch5.py
      - src/depthcast/bench.py
      - src/depthcast/claims
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/report
      - src/depthcast/stage_times.py
      - data/reference/ch5
      - data/reference/ch4/tab_staticVSdynamic.csv
      - results/ch5/metrics/ours_500ms.json
      - results/ch5/metrics/ours_1s.json
      - results/ch5/metrics/forecast_monodepth2_500ms.json
      - results/ch5/metrics/forecast_monodepth2_1s.json
      - results/ch5/metrics/copy_last_500ms.json
      - results/ch5/metrics/copy_last_1s.json
      - results/ch5/metrics/train_mean_500ms.json
      - results/ch5/metrics/train_mean_1s.json
      - results/ch5/metrics/depth_t_500ms.json
      - results/ch5/metrics/depth_t_1s.json
      - results/ch5/metrics/ablation_a.json
      - results/ch5/metrics/ablation_b.json
      - results/ch5/metrics/ablation_c.json
      - results/ch5/metrics/ablation_d.json
      - results/ch5/intervals.csv
      - results/ch5/samples/ours_500ms.npz
      - results/ch5/samples/forecast_monodepth2_500ms.npz
      - results/ch5/pose/ours.json
      - results/ch5/pose/monodepth2.json
      - results/ch5/pose/mean_odometry.json
      - results/ch5/diagnosis/ours_500ms.json
      - results/ch5/diagnosis/forecast_monodepth2_500ms.json
      - results/ch5/metrics/still_context_ours_500ms.json
      - results/ch5/metrics/still_context_forecast_monodepth2_500ms.json
      - results/ch5/metrics/ours_500ms_at_t.json
      - results/ch5/metrics/forecast_monodepth2_500ms_at_t.json
      - results/ch4/metrics/monodepth2.json   # the non-forecasting rows of tab:distance_filtred
      - runs/ch5                              # training times and curves
      - data/synth/kitti                      # the context frames of fig:icpr_qualitative
    params:
      - runtime.threads
      - data.kitti_root
      - data.height
      - data.width
      - eval
      - ch5
    outs:
      - results/ch5/ch5.ipynb:
          cache: false
      - results/ch5/ch5.html:
          cache: false
      - results/ch5/tables:
          cache: false
      - results/ch5/figures:
          cache: false

  # Chapter 6, STDepthFormer (depthcast.experiments.ch6): each entry of ch6.variants (the full model,
  # E1 unshared / E2 variational state predictor, E3 stereo-trained, the inference-only model) is
  # trained on the ch6 snippets (t-3 .. t+6) and its scored states evaluated against the GT of t+tgt.
  # the single-frame Swin model (ch6.single_frame, k = 1): the generalisation study's baseline and,
  # with ch6.warm_start, the start of every variant below
  train_ch6_single_frame:
    cmd: python -m depthcast train ch6 single_frame
    deps:
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/stdepth.py
      - src/depthcast/experiments/ch6.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/forecaster.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/stdepthformer.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      # the trained baseline's pose encoder: the triplet pose network starts from it (cpu / smoke)
      - runs/ch4/monodepth2/pose_encoder.safetensors
    params:
      - runtime
      - seed
      - data.kitti_root
      - data.height
      - data.width
      - ch6.model
      - ch6.loss
      - ch6.train
      - ch6.precision
      - ch6.lr_decay_at
      - ch6.augment
      - ch6.automask_warmup_share
      - ch6.single_frame
    outs:
      - runs/ch6/single_frame:
          persist: true

  train_ch6:
    foreach: ${ch6.variants}
    do:
      cmd: python -m depthcast train ch6 ${key}
      deps:
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/stdepth.py
        - src/depthcast/experiments/ch6.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/forecaster.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/stdepthformer.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        # the trained baseline's pose encoder: the triplet pose network starts from it (cpu / smoke)
        - runs/ch4/monodepth2/pose_encoder.safetensors
        # ch6.warm_start: every variant starts from the single-frame model's tensors that fit
        - runs/ch6/single_frame/model.safetensors
      params:
        - runtime
        - seed
        - data.kitti_root
        - data.height
        - data.width
        - ch6.context
        - ch6.model
        - ch6.loss
        - ch6.train
        - ch6.precision
        - ch6.lr_decay_at
        - ch6.augment
        - ch6.automask_warmup_share
        - ch6.warm_start
        - ch6.stereo_scale
        - ch6.variants.${key}
      outs:
        - runs/ch6/${key}:
            persist: true

  evaluate_ch6:
    foreach: ${ch6.variants}
    do:
      cmd: python -m depthcast ch6-evaluate ${key}
      deps:
        - src/depthcast/data/formats/cityscapes.py
        - src/depthcast/data/formats/common.py
        - src/depthcast/data/formats/kitti_odometry.py
        - src/depthcast/data/formats/kitti_raw.py
        - src/depthcast/data/formats/synth_gt.py
        - src/depthcast/data/kitti_frames.py
        - src/depthcast/data/sequences.py
        - src/depthcast/depthkit/common.py
        - src/depthcast/depthkit/stdepth.py
        - src/depthcast/evaluation/depth.py
        - src/depthcast/evaluation/kitti_gt.py
        - src/depthcast/experiments/ch6.py
        - src/depthcast/experiments/ch6_evaluation.py
        - src/depthcast/geometry
        - src/depthcast/io.py
        - src/depthcast/layout.py
        - src/depthcast/losses/photometric.py
        - src/depthcast/losses/reprojection.py
        - src/depthcast/metrics/depth.py
        - src/depthcast/models/depth_decoder.py
        - src/depthcast/models/encoders.py
        - src/depthcast/models/forecaster.py
        - src/depthcast/models/pose.py
        - src/depthcast/models/registry.py
        - src/depthcast/models/stdepthformer.py
        - src/depthcast/runtime.py
        - src/depthcast/training/__init__.py
        - src/depthcast/training/checkpoint.py
        - src/depthcast/training/curves.py
        - src/depthcast/training/distributed.py
        - src/depthcast/training/loop.py
        - data/synth/kitti
        - runs/ch6/${key}
      params:
        - runtime
        - seed
        - data.kitti_root
        - data.height
        - data.width
        - eval
        - ch6.context
        - ch6.model
        - ch6.vae_samples
        - ch6.variants.${key}
      outs:
        - results/ch6/metrics/${key}:
            cache: false
        - results/ch6/per_image/${key}:
            cache: false
        - results/ch6/samples/${key}:
            cache: false

  # fig:generalization_study: the inference-only and single-frame models of ch6.generalisation.variants
  # and chapter 4's ManyDepth-style model, without retraining, on KITTI told f = focal_px, the
  # Cityscapes stand-in and the RobotCar weather traversals (depthcast.experiments.ch6_generalisation)
  generalise_ch6:
    cmd: python -m depthcast ch6-generalise
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/kitti_odometry.py
      - src/depthcast/data/formats/kitti_raw.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/data/formats/synth_gt.py
      - src/depthcast/data/kitti_frames.py
      - src/depthcast/data/sequences.py
      - src/depthcast/depthkit/common.py
      - src/depthcast/depthkit/manydepth.py
      - src/depthcast/depthkit/stdepth.py
      - src/depthcast/depthkit/validation.py
      - src/depthcast/evaluation/depth.py
      - src/depthcast/evaluation/generalisation.py
      - src/depthcast/evaluation/kitti_gt.py
      - src/depthcast/experiments/ch6.py
      - src/depthcast/experiments/ch6_evaluation.py
      - src/depthcast/experiments/ch6_generalisation.py
      - src/depthcast/geometry
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/photometric.py
      - src/depthcast/losses/reprojection.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/models/depth_decoder.py
      - src/depthcast/models/encoders.py
      - src/depthcast/models/forecaster.py
      - src/depthcast/models/manydepth.py
      - src/depthcast/models/pose.py
      - src/depthcast/models/registry.py
      - src/depthcast/models/stdepthformer.py
      - src/depthcast/runtime.py
      - src/depthcast/training/__init__.py
      - src/depthcast/training/checkpoint.py
      - src/depthcast/training/curves.py
      - src/depthcast/training/distributed.py
      - src/depthcast/training/loop.py
      - data/synth/kitti
      - data/synth/cityscapes
      - data/synth/robotcar
      - runs/ch6/inference_only/model.safetensors
      - runs/ch6/inference_only/model.json
      - runs/ch6/single_frame/model.safetensors
      - runs/ch6/single_frame/model.json
      - runs/ch4/manydepth/model.safetensors
      - runs/ch4/manydepth/model.json
    params:
      - runtime
      - seed
      - data
      - eval
      - ch4.instance.manydepth
      - ch6.context
      - ch6.model
      - ch6.generalisation
      - ch6.variants.inference_only
      - ch6.single_frame
    outs:
      - results/ch6/metrics/generalisation:
          cache: false
      - results/ch6/per_image/generalisation:
          cache: false

  intervals_ch6:
    # every bootstrap interval the notebook shows (evaluation/intervals.py); the notebook only renders
    cmd: python -m depthcast intervals ch6
    deps:
      - src/depthcast/claims
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/runtime.py
      - results/ch6/per_image
      - results/ch6/metrics/generalisation
      - results/ch5/per_image/ours_500ms.csv
      - results/ch5/per_image/forecast_monodepth2_500ms.csv
      - results/ch4/per_image/manydepth.csv
      - results/ch4/per_image/ours.csv
    params:
      - runtime
      - ch6.generalisation.variants
    outs:
      - results/ch6/intervals.csv:
          cache: false

  notebook_ch6:
    cmd: python -m depthcast notebook ch6
    deps:
      - notebooks/ch6.py
      - src/depthcast/bench.py
      - src/depthcast/claims
      - src/depthcast/evaluation/intervals.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/report
      - src/depthcast/stage_times.py
      - data/reference/ch6
      - results/ch6/metrics
      - results/ch6/per_image
      - results/ch6/samples
      - results/ch5/metrics/ours_500ms.json               # tab:results-1's t+5 rows beside ours
      - results/ch5/metrics/forecast_monodepth2_500ms.json
      - results/ch6/intervals.csv
      - results/ch5/samples/ours_500ms.npz
      - results/ch4/metrics/manydepth.json                # tab:stdepth_staticVSdynamic's chapter-4 rows
      - results/ch4/metrics/ours.json
      - runs/ch6                                          # training times
    params:
      - runtime.threads
      - data.height
      - data.width
      - ch6
    outs:
      - results/ch6/ch6.ipynb:
          cache: false
      - results/ch6/ch6.html:
          cache: false
      - results/ch6/tables:
          cache: false
      - results/ch6/figures:
          cache: false

  # Chapter 3, "Improving generalization using cGANs": the day→night adapter
  # (depthcast.experiments.ch3_adapter). M (DeepLabV3+) on day frames; CycleGAN day↔night on the
  # unpaired training traversals; the adapter trained on eq:adpt_eq with G and M frozen (two-phase)
  # and, separately, together with a fresh CycleGAN (end to end); then both scored on the rendered
  # night test traversal. Each run dir holds checkpoint.pt, model.safetensors, train_metrics.json
  # and its dvclive/ curves.
  ch3_adapter_segmenter:
    cmd: python -m depthcast ch3-adapter segmenter
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.seed
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.segmenter
    outs:
      - runs/ch3_adapter/segmenter

  ch3_adapter_cyclegan:
    cmd: python -m depthcast ch3-adapter cyclegan
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.seed
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.crop
      - ch3_adapter.cyclegan
    outs:
      - runs/ch3_adapter/cyclegan

  ch3_adapter_two_phase:
    cmd: python -m depthcast ch3-adapter two_phase
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
      - runs/ch3_adapter/segmenter
      - runs/ch3_adapter/cyclegan
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.seed
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.crop
      - ch3_adapter.segmenter
      - ch3_adapter.cyclegan
      - ch3_adapter.adapter
    outs:
      - runs/ch3_adapter/two_phase

  ch3_adapter_end_to_end:
    cmd: python -m depthcast ch3-adapter end_to_end
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
      - runs/ch3_adapter/segmenter
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.seed
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.crop
      - ch3_adapter.segmenter
      - ch3_adapter.cyclegan
      - ch3_adapter.adapter
      - ch3_adapter.end_to_end
    outs:
      - runs/ch3_adapter/end_to_end

  # Phase one again from another seed: the test generator, whose translations of the day test
  # frames are the thesis protocol's night test set (no adapter was trained on them).
  ch3_adapter_test_generator:
    cmd: python -m depthcast ch3-adapter test_generator
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.test_generator_seed
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.crop
      - ch3_adapter.cyclegan
    outs:
      - runs/ch3_adapter/test_generator

  # Scores per system (no_adapter, two_phase, end_to_end), night test set (the rendered night
  # traversal, paired frame by frame with the day test drive; _generated = the thesis's protocol,
  # the day test frames translated by the test generator) and label source (the renderer's labels;
  # _m_day = the thesis's ground truth, labels of M on the paired day frame).
  ch3_adapter_evaluate:
    cmd: python -m depthcast ch3-adapter evaluate
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/robotcar
      - runs/ch3_adapter/segmenter
      - runs/ch3_adapter/cyclegan
      - runs/ch3_adapter/two_phase
      - runs/ch3_adapter/end_to_end
      - runs/ch3_adapter/test_generator
    params:
      - runtime
      - data.robotcar_root
      - ch3_adapter.height
      - ch3_adapter.width
      - ch3_adapter.test_generator_seed
      - ch3_adapter.segmenter
      - ch3_adapter.cyclegan
      - ch3_adapter.adapter
    metrics:
      - results/ch3/metrics/adapter.json:
          cache: false
    outs:
      - results/ch3/per_image/night_no_adapter.csv:
          cache: false
      - results/ch3/per_image/night_two_phase.csv:
          cache: false
      - results/ch3/per_image/night_end_to_end.csv:
          cache: false
      - results/ch3/per_image/night_no_adapter_m_day.csv:
          cache: false
      - results/ch3/per_image/night_two_phase_m_day.csv:
          cache: false
      - results/ch3/per_image/night_end_to_end_m_day.csv:
          cache: false
      - results/ch3/per_image/night_no_adapter_generated.csv:
          cache: false
      - results/ch3/per_image/night_two_phase_generated.csv:
          cache: false
      - results/ch3/per_image/night_end_to_end_generated.csv:
          cache: false
      - results/ch3/per_image/night_no_adapter_generated_m_day.csv:
          cache: false
      - results/ch3/per_image/night_two_phase_generated_m_day.csv:
          cache: false
      - results/ch3/per_image/night_end_to_end_generated_m_day.csv:
          cache: false
      - results/ch3/samples/adapter.npz:
          cache: false

  notebook_ch3_adapter:
    cmd: python -m depthcast notebook ch3_adapter
    deps:
      - notebooks/ch3_adapter.py
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/report
      - results/claims.json
      - data/reference/ch3/tab_results_adaptation.csv
      - results/bench/ch3_adapter_upsampling.json
      - results/ch3/metrics/adapter.json
      - results/ch3/per_image/night_no_adapter.csv
      - results/ch3/per_image/night_two_phase.csv
      - results/ch3/per_image/night_end_to_end.csv
      - results/ch3/per_image/night_no_adapter_m_day.csv
      - results/ch3/per_image/night_two_phase_m_day.csv
      - results/ch3/per_image/night_end_to_end_m_day.csv
      - results/ch3/per_image/night_no_adapter_generated.csv
      - results/ch3/per_image/night_two_phase_generated.csv
      - results/ch3/per_image/night_end_to_end_generated.csv
      - results/ch3/per_image/night_no_adapter_generated_m_day.csv
      - results/ch3/per_image/night_two_phase_generated_m_day.csv
      - results/ch3/per_image/night_end_to_end_generated_m_day.csv
      - results/ch3/samples/adapter.npz
      - runs/ch3_adapter/segmenter/dvclive
      - runs/ch3_adapter/cyclegan/dvclive
      - runs/ch3_adapter/two_phase/dvclive
      - runs/ch3_adapter/end_to_end/dvclive
    params:
      - ch3_adapter
    outs:
      - results/ch3_adapter/ch3_adapter.ipynb:
          cache: false
      - results/ch3_adapter/ch3_adapter.html:
          cache: false
      - results/ch3_adapter/tables:
          cache: false
      - results/ch3_adapter/figures:
          cache: false

  # Chapter 3, "Image-to-X with conditional GANs": the a contrario cGAN
  # (depthcast.experiments.ch3, loss in depthcast.losses.acontrario). Each stage trains a
  # baseline and its a contrario twin (same seed, networks, losses, steps; only D's loss differs)
  # and writes results/ch3/{metrics,per_image,per_seed,samples}; run dirs in runs/ch3/<stage>.
  ch3_depth:
    cmd: python -m depthcast ch3 depth
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/nyu_v2.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/depth.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/nyu_v2
    params:
      - runtime
      - data.nyu_v2_root
      - ch3.seed
      - ch3.gan
      - ch3.depth
    metrics:
      - results/ch3/metrics/depth.json:
          cache: false
    outs:
      - runs/ch3/depth
      - results/ch3/per_seed/depth_pix2pix.csv:
          cache: false
      - results/ch3/per_seed/depth_pix2pix_acontrario.csv:
          cache: false
      - results/ch3/per_image/depth_pix2pix.csv:
          cache: false
      - results/ch3/per_image/depth_pix2pix_acontrario.csv:
          cache: false
      - results/ch3/samples/depth.npz:
          cache: false

  ch3_segmenter:
    cmd: python -m depthcast ch3 segmenter
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/segmenter.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cityscapes
    params:
      - runtime
      - data.cityscapes_root
      - ch3.seed
      - ch3.city_height
      - ch3.city_width
      - ch3.segmenter
    outs:
      - runs/ch3/segmenter

  ch3_label2image:
    cmd: python -m depthcast ch3 label2image
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/label2image.py
      - src/depthcast/experiments/ch3/segmenter.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cityscapes
      - runs/ch3/segmenter
    params:
      - runtime
      - data.cityscapes_root
      - ch3.seed
      - ch3.city_height
      - ch3.city_width
      - ch3.gan
      - ch3.segmenter
      - ch3.label2image
    metrics:
      - results/ch3/metrics/label2image.json:
          cache: false
      - results/ch3/metrics/conditionality.json:
          cache: false
    outs:
      - runs/ch3/label2image
      - results/ch3/per_image/label2image_baseline.csv:
          cache: false
      - results/ch3/per_image/label2image_acontrario.csv:
          cache: false
      - results/ch3/per_image/conditionality_baseline.csv:
          cache: false
      - results/ch3/per_image/conditionality_acontrario.csv:
          cache: false
      - results/ch3/samples/label2image.npz:
          cache: false

  ch3_high_resolution:
    cmd: python -m depthcast ch3 high_resolution
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/high_resolution.py
      - src/depthcast/experiments/ch3/segmenter.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/models/spade.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cityscapes
      - runs/ch3/segmenter
    params:
      - runtime
      - data.cityscapes_root
      - ch3.seed
      - ch3.city_height
      - ch3.city_width
      - ch3.gan
      - ch3.segmenter
      - ch3.high_resolution
    metrics:
      - results/ch3/metrics/high_resolution.json:
          cache: false
    outs:
      - runs/ch3/high_resolution
      - results/ch3/samples/high_resolution.npz:
          cache: false

  ch3_image2label:
    cmd: python -m depthcast ch3 image2label
    deps:
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/image2label.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cityscapes
    params:
      - runtime
      - data.cityscapes_root
      - ch3.seed
      - ch3.city_height
      - ch3.city_width
      - ch3.gan
      - ch3.image2label
    metrics:
      - results/ch3/metrics/image2label.json:
          cache: false
    outs:
      - runs/ch3/image2label
      - results/ch3/per_image/image2label_baseline.csv:
          cache: false
      - results/ch3/per_image/image2label_acontrario.csv:
          cache: false
      - results/ch3/samples/image2label.npz:
          cache: false

  ch3_classifier:
    cmd: python -m depthcast ch3 classifier
    deps:
      - src/depthcast/data/formats/cifar10.py
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/single_label.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/biggan.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cifar10
    params:
      - runtime
      - data.cifar10_root
      - ch3.seed
      - ch3.classifier
    outs:
      - runs/ch3/classifier

  ch3_single_label:
    cmd: python -m depthcast ch3 single_label
    deps:
      - src/depthcast/data/formats/cifar10.py
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/data/formats/robotcar.py
      - src/depthcast/experiments/ch3/__init__.py
      - src/depthcast/experiments/ch3/common.py
      - src/depthcast/experiments/ch3/single_label.py
      - src/depthcast/experiments/ch3_adapter.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/metrics/gan.py
      - src/depthcast/metrics/image.py
      - src/depthcast/metrics/segmentation.py
      - src/depthcast/models/adapter.py
      - src/depthcast/models/biggan.py
      - src/depthcast/models/gan.py
      - src/depthcast/models/pix2pix.py
      - src/depthcast/models/segmentation.py
      - src/depthcast/runtime.py
      - src/depthcast/training
      - data/synth/cifar10
      - runs/ch3/classifier
    params:
      - runtime
      - data.cifar10_root
      - ch3.seed
      - ch3.gan
      - ch3.classifier
      - ch3.single_label
    metrics:
      - results/ch3/metrics/single_label.json:
          cache: false
    outs:
      - runs/ch3/single_label
      - results/ch3/per_image/single_label_baseline.csv:
          cache: false
      - results/ch3/per_image/single_label_acontrario.csv:
          cache: false
      - results/ch3/samples/single_label.npz:
          cache: false

  notebook_ch3:
    cmd: python -m depthcast notebook ch3
    deps:
      - notebooks/ch3.py
      - src/depthcast/data/formats/cifar10.py
      - src/depthcast/data/formats/cityscapes.py
      - src/depthcast/data/formats/common.py
      - src/depthcast/io.py
      - src/depthcast/layout.py
      - src/depthcast/losses/acontrario.py
      - src/depthcast/losses/gan.py
      - src/depthcast/report
      - results/claims.json
      - data/reference/ch3/tab_Depth_stat.csv
      - data/reference/ch3/tab_high_resolution.csv
      - data/reference/ch3/tab_biggan_table.csv
      - data/reference/ch3/tab_seg_table.csv
      - data/reference/ch3/fig_dist.csv
      - data/reference/ch3/fig_collapse.csv
      - data/reference/ch3/fig_mIoU.csv
      - results/ch3/metrics/depth.json
      - results/ch3/metrics/label2image.json
      - results/ch3/metrics/conditionality.json
      - results/ch3/metrics/high_resolution.json
      - results/ch3/metrics/image2label.json
      - results/ch3/metrics/single_label.json
      - results/ch3/per_seed/depth_pix2pix.csv
      - results/ch3/per_seed/depth_pix2pix_acontrario.csv
      - results/ch3/per_image/label2image_baseline.csv
      - results/ch3/per_image/label2image_acontrario.csv
      - results/ch3/per_image/conditionality_baseline.csv
      - results/ch3/per_image/conditionality_acontrario.csv
      - results/ch3/per_image/image2label_baseline.csv
      - results/ch3/per_image/image2label_acontrario.csv
      - results/ch3/per_image/single_label_baseline.csv
      - results/ch3/per_image/single_label_acontrario.csv
      - results/ch3/samples/depth.npz
      - results/ch3/samples/label2image.npz
      - results/ch3/samples/high_resolution.npz
      - results/ch3/samples/image2label.npz
      - results/ch3/samples/single_label.npz
      - runs/ch3/label2image
    params:
      - ch3
    outs:
      - results/ch3/ch3.ipynb:
          cache: false
      - results/ch3/ch3.html:
          cache: false
      - results/ch3/tables:
          cache: false
      - results/ch3/figures:
          cache: false
