# depthcast parameters, preset 'cpu'.
# Regenerate with: python -m depthcast params --preset cpu
# Every value is materialised here; edit freely (or `dvc exp run -S key=value`).
preset: cpu
seed: 0
runtime:
  device: cpu
  num_workers: 0
  deterministic: true
  threads: 2
  cpu_capability: avx2
data:
  kitti_root: data/synth/kitti
  kitti_odometry_root: data/synth/kitti_odometry
  cityscapes_root: data/synth/cityscapes
  nyu_v2_root: data/synth/nyu_v2
  cifar10_root: data/synth/cifar10
  robotcar_root: data/synth/robotcar
  height: 64
  width: 192
synth:
  seed: 0
  workers: 2
  kitti:
    height: 96
    width: 320
    train_drives: 12
    test_drives: 4
    frames: 80
    test_every: 2
    stop_drives: 3
    texture_detail: 1.0
  kitti_odometry:
    height: 96
    width: 320
    sequences: 11
    frames: 60
    texture_detail: 1.0
  cityscapes:
    height: 128
    width: 256
    train: 240
    val: 60
    context: 3
  nyu_v2:
    height: 120
    width: 160
    train: 320
    test: 80
  cifar10:
    train_per_class: 300
    test_per_class: 60
  robotcar:
    height: 96
    width: 128
    train_frames: 160
    test_frames: 40
eval:
  min_depth: 0.001
  max_depth: 80.0
  crop: garg
  median_scaling: true
  gt: lidar
  batch_size: 8
  samples: 4
background:
  example_height: 375
  example_width: 1242
  lidar_density: 0.05
  seed: 0
ch3_adapter:
  seed: 0
  height: 96
  width: 128
  crop: 64
  test_generator_seed: 1
  segmenter:
    encoder: resnet18
    encoder_width: 16
    aspp_rates:
    - 1
    - 2
    - 3
    decoder_channels: 64
    train:
      batch_size: 8
      lr: 0.001
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 100
      log_every: 10
  cyclegan:
    ngf: 16
    ndf: 16
    n_blocks: 3
    d_layers: 3
    gan_loss: lsgan
    lambda_cycle: 10.0
    lambda_identity: 0.5
    pool_size: 50
    beta1: 0.5
    decay_from: 0.5
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 100
      log_every: 10
  adapter:
    width: 8
    levels: 3
    n_blocks: 2
    upsample: resize_conv
    target: probabilities
    train:
      batch_size: 4
      lr: 0.001
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 100
      log_every: 10
  end_to_end:
    lambda_adapter: 1.0
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 100
      log_every: 10
ch3:
  seed: 0
  city_height: 32
  city_width: 64
  gan:
    beta1: 0.5
    decay_from: 0.5
    jitter: 1.1171875
    d_norm: instance
    dropout: 0.5
  depth:
    height: 48
    width: 64
    max_depth: 10.0
    min_depth: 0.001
    seeds: 6
    ngf: 8
    ndf: 8
    n_blocks: 2
    d_layers: 3
    l1: 100.0
    gan_loss: bce
    eval_every: 25
    ndb_bins: 20
    ndb_patch: 16
    train:
      batch_size: 8
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 150
      checkpoint_every: 150
      log_every: 10
  segmenter:
    encoder: resnet18
    encoder_width: 16
    aspp_rates:
    - 1
    - 2
    - 3
    decoder_channels: 48
    output_stride: 8
    train:
      batch_size: 8
      lr: 0.001
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 300
      log_every: 10
  label2image:
    ngf: 16
    ndf: 16
    num_downs: 5
    d_layers: 3
    l1: 100.0
    gan_loss: bce
    eval_every: 50
    strategies:
    - strategy2
    - strategy3
    lengths:
    - 0.5
    - 1.0
    optimal_steps: 150
    optimal_lr: 0.0002
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 300
      log_every: 10
  high_resolution:
    architectures:
    - pix2pixhd
    - spade
    - cc_fpse
    ngf: 12
    ndf: 12
    n_blocks: 2
    n_up: 4
    num_d: 2
    d_layers: 2
    feature_matching: 10.0
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 150
      checkpoint_every: 150
      log_every: 10
  image2label:
    ngf: 16
    ndf: 16
    num_downs: 5
    d_layers: 3
    l1: 100.0
    gan_loss: bce
    eval_every: 50
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 300
      log_every: 10
  classifier:
    width: 16
    train:
      batch_size: 64
      lr: 0.001
      weight_decay: 0.0
      max_steps: 300
      checkpoint_every: 300
      log_every: 25
  single_label:
    size: 16
    z_dim: 30
    g_ch: 16
    d_ch: 16
    embed_dim: 16
    n_blocks: 2
    d_steps: 1
    n_per_class: 100
    train:
      batch_size: 16
      lr: 0.0004
      weight_decay: 0.0
      max_steps: 600
      checkpoint_every: 600
      log_every: 25
pretrain:
  encoder: resnet18
  size: 32
  train:
    batch_size: 64
    lr: 0.001
    weight_decay: 0.0005
    max_steps: 600
    checkpoint_every: 200
    log_every: 25
ch4:
  model:
    encoder: resnet18
    encoder_weights: null
    decoder_channels:
    - 16
    - 32
    - 64
    - 128
    - 256
    pose_encoder: resnet18
    pose_weights: null
    min_depth: 0.01
    max_depth: 100.0
    initial_sigmoid: null
  loss:
    ssim_alpha: 0.15
    smoothness: 0.001
    scales: 4
    min_reprojection: true
    automask: true
    upsample: true
  train:
    batch_size: 4
    lr: 0.0002
    weight_decay: 0.0
    max_steps: 1000
    checkpoint_every: 100
    log_every: 25
  precision: fp32
  stereo: false
  lr_decay_at: 0.75
  augment: true
  automask_warmup: 100
  instance:
    masks: gt
    max_instances: 8
    min_instance_pixels: 16
    ema_decay: 0.95
    automask_warmup: 50
    instance_warmup: 75
    lr_decay_at: 0.75
    train:
      batch_size: 4
      lr: 0.0002
      weight_decay: 0.0
      max_steps: 150
      checkpoint_every: 50
      log_every: 10
    ours:
      fpn:
        backbone: resnet18
        weights: runs/ch4/monodepth2/depth_encoder.safetensors
        channels: 64
        repeats: 1
      ego_width: 64
      instance:
        d_model: 128
        heads: 4
        ffn: 256
        encoder_layers: 2
        decoder_layers: 2
      min_depth: 0.01
    resnet_fpn: {}
    larger_fpn:
      channels: 128
      repeats: 2
    insta_dm:
      encoder: resnet18
      encoder_weights: runs/ch4/monodepth2/depth_encoder.safetensors
      pose_encoder: resnet18
      pose_weights: runs/ch4/monodepth2/pose_encoder.safetensors
      object_encoder: resnet18
      object_weights: runs/ch4/monodepth2/pose_encoder.safetensors
      min_depth: 0.01
    manydepth:
      encoder: resnet18
      encoder_weights: runs/ch4/monodepth2/depth_encoder.safetensors
      pose_encoder: resnet18
      pose_weights: runs/ch4/monodepth2/pose_encoder.safetensors
      num_bins: 32
      min_depth: 0.01
      init_min_depth: 0.01
      init_max_depth: 1.0
    segmenter:
      height: 96
      width: 320
      train:
        batch_size: 2
        lr: 0.001
        weight_decay: 0.0
        max_steps: 320
        checkpoint_every: 80
        log_every: 20
  variants:
    ours:
      family: instance_depth
      ego_level: 4
      shared_backbone: true
      piecewise: true
      pyramid: larger
    A1:
      family: instance_depth
      ego_level: 32
      shared_backbone: false
      piecewise: false
      pyramid: resnet
    A2:
      family: instance_depth
      ego_level: 16
      shared_backbone: false
      piecewise: false
      pyramid: base
    A3:
      family: instance_depth
      ego_level: 8
      shared_backbone: false
      piecewise: false
      pyramid: base
    A4:
      family: instance_depth
      ego_level: 4
      shared_backbone: false
      piecewise: false
      pyramid: base
    A5:
      family: instance_depth
      ego_level: 4
      shared_backbone: true
      piecewise: false
      pyramid: base
    A6:
      family: instance_depth
      ego_level: 4
      shared_backbone: true
      piecewise: true
      pyramid: base
    insta_dm:
      family: insta_dm
      ego_level: null
      shared_backbone: null
      piecewise: null
      pyramid: null
    manydepth:
      family: manydepth
      ego_level: null
      shared_backbone: null
      piecewise: null
      pyramid: null
  object_pose_variants:
  - ours
  - A6
  - insta_dm
  diagnosis_variants:
  - ours
  - A6
  - insta_dm
  - A5
  replicates:
    variants:
    - A1
    - A2
    - A3
    - A4
    - A5
    - A6
    - ours
    - manydepth
    seeds:
    - 1
    - 2
ch5:
  context: 4
  model:
    encoder: resnet18
    encoder_weights: runs/ch4/monodepth2/depth_encoder.safetensors
    pose_encoder: resnet18
    pose_weights: runs/ch4/monodepth2/pose_encoder.safetensors
    decoder_channels:
    - 16
    - 32
    - 64
    - 128
    - 256
    decoder: monodepth2
    decoder_weights: runs/ch4/monodepth2/model.safetensors
    pose_decoder_weights: runs/ch4/monodepth2/model.safetensors
    embed_channels: 64
    d_model: 256
    heads: 4
    layers: 3
    ffn: 512
    pose_width: 256
    min_depth: 0.01
    max_depth: 100.0
  loss:
    ssim_alpha: 0.15
    smoothness: 0.001
    scales: 4
    min_reprojection: true
    automask: true
    upsample: true
  train:
    batch_size: 4
    lr: 5.0e-05
    weight_decay: 0.0
    max_steps: 30
    checkpoint_every: 30
    log_every: 5
  precision: fp32
  lr_decay_at: 0.75
  augment: true
  automask_warmup: 10
  variants:
    ours_500ms:
      family: tam
      horizon: 5
      tam: true
      shared_encoder: false
      scales: 4
      automask: true
    ours_1s:
      family: tam
      horizon: 10
      tam: true
      shared_encoder: false
      scales: 4
      automask: true
    forecast_monodepth2_500ms:
      family: forecast_monodepth2
      horizon: 5
      tam: false
      shared_encoder: false
      scales: 4
      automask: true
    forecast_monodepth2_1s:
      family: forecast_monodepth2
      horizon: 10
      tam: false
      shared_encoder: false
      scales: 4
      automask: true
    ablation_a:
      family: tam
      horizon: 5
      tam: false
      shared_encoder: false
      scales: 4
      automask: true
    ablation_b:
      family: tam
      horizon: 5
      tam: true
      shared_encoder: true
      scales: 4
      automask: true
    ablation_c:
      family: tam
      horizon: 5
      tam: true
      shared_encoder: false
      scales: 1
      automask: true
    ablation_d:
      family: tam
      horizon: 5
      tam: true
      shared_encoder: false
      scales: 4
      automask: false
  pose:
    train_sequences:
    - 0
    - 1
    - 2
    - 3
    - 4
    - 5
    - 6
    - 7
    - 8
    test_sequences:
    - 9
    - 10
    horizon: 5
    warm_start: true
    train:
      batch_size: 4
      lr: 5.0e-05
      weight_decay: 0.0
      max_steps: 30
      checkpoint_every: 30
      log_every: 5
ch6:
  context: 4
  model:
    backbone: swin_tiny_patch4_window7_224
    backbone_weights: null
    embed_dim: 32
    depths:
    - 1
    - 1
    - 2
    - 1
    heads:
    - 1
    - 2
    - 4
    - 8
    window: 4
    st_embed: 32
    st_depth: 2
    st_heads:
    - 1
    - 2
    - 4
    - 8
    st_window: 4
    decoder_channels:
    - 16
    - 32
    - 64
    - 128
    - 256
    pose_encoder: resnet18
    pose_weights: runs/ch4/monodepth2/pose_encoder.safetensors
    pose_width: 256
    kl_weight: 0.001
    min_depth: 0.1
    max_depth: 100.0
    eval_min_depth: 0.5
  loss:
    ssim_alpha: 0.15
    smoothness: 0.001
    scales: 4
    min_reprojection: true
    automask: true
    upsample: true
  train:
    batch_size: 4
    lr: 0.0002
    weight_decay: 0.0
    max_steps: 35
    checkpoint_every: 35
    log_every: 5
  precision: fp32
  lr_decay_at: 0.75
  augment: true
  automask_warmup_share: 0.3333333333333333
  vae_samples: 4
  variants:
    ours:
      targets:
      - 0
      - 1
      - 3
      - 5
      context: null
      steps: null
      state_predictor: shared
      stereo: false
      scored:
      - 0
      - 1
      - 3
      - 5
    e1_unshared:
      targets:
      - 0
      - 1
      - 3
      - 5
      context: null
      steps: null
      state_predictor: unshared
      stereo: false
      scored:
      - 5
    e2_vae:
      targets:
      - 0
      - 1
      - 3
      - 5
      context: null
      steps: null
      state_predictor: vae
      stereo: false
      scored:
      - 5
    e3_stereo:
      targets:
      - 0
      - 1
      - 3
      - 5
      context: null
      steps: null
      state_predictor: shared
      stereo: true
      scored:
      - 0
      - 5
    inference_only:
      targets:
      - 0
      context: null
      steps: null
      state_predictor: shared
      stereo: false
      scored:
      - 0
  single_frame:
    targets:
    - 0
    context: 1
    steps: 60
    state_predictor: shared
    stereo: false
    scored:
    - 0
  warm_start: true
  stereo_scale:
    low: 1.0
    high: 1024.0
    candidates: 31
    snippets: 8
  generalisation:
    variants:
    - inference_only
    - single_frame
    cityscapes_split: val
    focal_px: 1.0
    weather:
    - overcast
    - rain
    - snow
    robotcar_intrinsics:
    - 0.768
    - 1.024
    - 0.5
    - 0.5
bench:
  repeats: 5
  n_images: 8
