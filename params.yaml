# depthcast parameters, preset 'cpu'.
# Regenerate with: python -m depthcast params --preset cpu
# Every value is materialised here; edit freely (or `dvc exp run -S key=value`).
preset: cpu
seed: 0
data:
  source: synth
  synth_root: data/synth
  raw_root: data/raw
  height: 96
  width: 320
train:
  batch_size: 8
  lr: 0.0001
  weight_decay: 0.0
  max_steps: 2000
  checkpoint_every: 200
  log_every: 10
  num_workers: 0
  device: cpu
  deterministic: true
eval:
  min_depth: 0.001
  max_depth: 80.0
  crop: garg
  median_scaling: true
background:
  example_height: 375
  example_width: 1242
  lidar_density: 0.05
  seed: 0
bench:
  repeats: 5
  n_images: 8
