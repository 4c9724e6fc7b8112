# The demo's fine-tuning on the simulated lift task (rold demo): the tiny preset and short schedules so that
# the whole main job fits in 15 minutes on 2 cores. The paper-scale run is
# configs/train-finetune.yaml. `rold demo` sets run, data.shards and init.* itself.
run: rold-demo/runs/finetune
stage: finetune
seed: 1
threads: 2
data:
  shards: rold-demo/shards/downstream
  # lift from pixels (both cameras, one token each, through the trained image encoder) and
  # proprioception: the paper's protocol, no object state
  subsets: [robomimic_lift_ph]
  use_state: true
  all_views: true
  horizon: 16
  val_fraction: 0.05
  block_episodes: 32
  windows_per_episode: 8
init:
  ata: rold-demo/runs/ata
  lpg: rold-demo/runs/lpg
model:
  preset: tiny
  dropout: 0.1
train:
  batch: 32
  finetune_ata_steps: 2000
  steps: 2000
  log_every: 10
optim:
  peak_lr: 1.0e-3
  warmup: 50
  clip_norm: 1.0
  kl_weight: 0.01
validation:
  every: 250
  windows: 256
checkpoint:
  every_steps: 500
  every_minutes: 5
  keep: 2
status:
  every_seconds: 2
