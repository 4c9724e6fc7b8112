# The demo's LPG pre-training (rold demo): the tiny preset and short schedules so that
# the whole main job fits in 15 minutes on 2 cores. The paper-scale run is
# configs/train-lpg.yaml. `rold demo` sets run, data.shards and init.* itself.
run: rold-demo/runs/lpg
stage: lpg
seed: 1
threads: 2
data:
  shards: rold-demo/shards/oxe
  horizon: 16
  val_fraction: 0.05
  block_episodes: 32
  windows_per_episode: 8
init:
  ata: rold-demo/runs/ata
model:
  preset: tiny
  dropout: 0.1
train:
  batch: 32
  steps: 1000
  log_every: 10
optim:
  peak_lr: 5.0e-4
  warmup: 50
  clip_norm: 1.0
  kl_weight: 0.01
validation:
  every: 125
  windows: 256
checkpoint:
  every_steps: 250
  every_minutes: 5
  keep: 2
status:
  every_seconds: 2
