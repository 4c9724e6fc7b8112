# Pre-training where it should matter most: one task (lift) with few demonstrations (20 PH,
# the quick table's count), every method at RoLD's parameter count, a single-task budget that
# works on lift (2000 + 2000 fine-tuning steps; the baselines 4000 in one phase), 50
# episodes a cell. Each method pre-trained on the corpus and from scratch
# (docs/experiments.md, "Why RoLD failed from pixels", point 11).
#   rold experiment --config configs/experiments/lift-lowdata.yaml --output lift-lowdata
name: lift-lowdata
methods: [rold, rold_scratch, dp, dp_scratch, act, act_scratch]
tasks: [lift]
data: [ph]
seeds: [1]
threads: 2
preset: tiny
horizon: 16
corpus_preset: default
demos_ph: 20
demos_mh: 20
multi_task: false
image_encoder: {objective: autoencoder, steps: 600, batch: 48}
all_views: true
equal_parameters: true
pretrain: {steps: 1000, batch: 32, peak_lr: 5.0e-4, warmup: 50, prediction: sample}
finetune: {steps: 2000, ata_steps: 2000, batch: 32, peak_lr: 1.0e-3, warmup: 50, prediction: sample}
eval: {episodes: 50, max_steps: 400, seed: 1000, sampler: ddim, steps: 50, execute: 8}
