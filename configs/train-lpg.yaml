# LPG pre-training (latent diffusion on the frozen ATA's latents) on ingested Open X-Embodiment
# shards, with the paper's settings
# (docs/training.md): hidden 512, 8 heads, latent 32, dropout 0.1, batch 512, Adam with
# 1000 warm-up steps to 1e-4 then cosine decay, KL weight 0.01, h = 16, 95/5 split.
# Paths are relative to the working directory; override any key with --set key=value.
run: runs/pretrain/lpg
stage: lpg
seed: 1
threads: 2
data:
  shards: shards/oxe
  horizon: 16
  val_fraction: 0.05
  block_episodes: 64
  windows_per_episode: 8
init:
  ata: runs/pretrain/ata   # its latest good checkpoint
model:
  preset: paper
  dropout: 0.1
train:
  batch: 512
  steps: 200000
  log_every: 50
optim:
  peak_lr: 1.0e-4
  warmup: 1000
  min_lr: 0.0
  clip_norm: 1.0
  kl_weight: 0.01
validation:
  every: 2000
  windows: 4096
checkpoint:
  every_steps: 5000
  every_minutes: 30
  keep: 3
status:
  every_seconds: 5
