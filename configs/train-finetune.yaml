# Fine-tuning on one downstream task (robomimic shards): the pre-trained ATA, then the LPG,
# each with the low-dim state token added, on the downstream action distribution. Paper settings
# (docs/training.md): hidden 512, 8 heads, latent 32, dropout 0.1, batch 512, Adam with
# 1000 warm-up steps to 1e-4 then cosine decay, KL weight 0.01, h = 16, 95/5 split.
# Paths are relative to the working directory; override any key with --set key=value.
run: runs/finetune/lift_ph
stage: finetune
seed: 1
threads: 2
data:
  shards: shards/downstream
  subsets: [robomimic_lift_ph]
  use_state: true
  horizon: 16
  val_fraction: 0.05
  block_episodes: 64
  windows_per_episode: 8
init:
  ata: runs/pretrain/ata
  lpg: runs/pretrain/lpg
model:
  preset: paper
  dropout: 0.1
train:
  batch: 512
  finetune_ata_steps: 20000
  steps: 20000
  log_every: 50
optim:
  peak_lr: 1.0e-4
  warmup: 1000
  min_lr: 0.0
  clip_norm: 1.0
  kl_weight: 0.01
validation:
  every: 1000
  windows: 1024
checkpoint:
  every_steps: 2000
  every_minutes: 30
  keep: 3
status:
  every_seconds: 5
