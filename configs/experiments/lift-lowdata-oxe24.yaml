# lift-lowdata.yaml's RoLD rows with the 2.5 times larger oxe24 corpus (498 episodes, 17,204
# steps instead of 204 and 6,943): does pre-training on more of the corpus stop hurting the
# 20-demo fine-tuning? The image encoder is trained on this corpus's frames, so the row from
# scratch is run again too (docs/experiments.md, point 11).
#   rold experiment --config configs/experiments/lift-lowdata-oxe24.yaml --output lift-lowdata-oxe24
name: lift-lowdata-oxe24
methods: [rold, rold_scratch]
tasks: [lift]
data: [ph]
seeds: [1]
threads: 2
preset: tiny
horizon: 16
corpus_preset: oxe24
demos_ph: 20
demos_mh: 20
multi_task: false
image_encoder: {objective: autoencoder, steps: 600, batch: 48}
all_views: true
equal_parameters: true
pretrain: {steps: 1000, batch: 32, peak_lr: 5.0e-4, warmup: 50, prediction: sample}
finetune: {steps: 2000, ata_steps: 2000, batch: 32, peak_lr: 1.0e-3, warmup: 50, prediction: sample}
eval: {episodes: 50, max_steps: 400, seed: 1000, sampler: ddim, steps: 50, execute: 8}
