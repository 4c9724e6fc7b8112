# The smallest experiment that exercises every step of `rold experiment` in about a minute on
# 2 cores (tests/cli/experiment_test.py): three rows (RoLD and DP pre-trained, DP from scratch), one task,
# PH data, one seed; a handful of steps and episodes. Its numbers mean nothing.
name: smoke
methods: [rold, dp, dp_scratch]
tasks: [lift]
data: [ph]
seeds: [1]
threads: 1
preset: tiny
horizon: 8
corpus_preset: tiny
demos_ph: 3
demos_mh: 3
pretrain: {steps: 20, batch: 16, peak_lr: 1.0e-3, warmup: 5}
finetune: {steps: 20, ata_steps: 20, batch: 16, peak_lr: 1.0e-3, warmup: 5}
eval: {episodes: 2, max_steps: 40, steps: 10}
speed: {task: lift, data: ph, episodes: 1, samplers: [ddim-10, ode]}
