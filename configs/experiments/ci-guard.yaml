# The CI guard (tests/cli/experiment_test.py, policy_path_keeps_its_success_floor): RoLD and DP
# pre-trained on the tiny corpus and fine-tuned on drawer PH, 10 episodes each under the
# paper's protocol, in a few minutes on 2 cores. Their success must stay at or above the floor
# measured when the guard was set (the test states it): a regression anywhere on the policy
# path (data, normalization, models, training, sampling, evaluation) shows here.
name: ci-guard
methods: [rold, dp]
tasks: [drawer]
data: [ph]
seeds: [1]
threads: 2
preset: tiny
horizon: 16
corpus_preset: tiny
demos_ph: 10
demos_mh: 2
pretrain: {steps: 300, batch: 32, peak_lr: 5.0e-4, warmup: 30}
finetune: {steps: 400, ata_steps: 400, batch: 32, peak_lr: 1.0e-3, warmup: 30}
eval: {episodes: 10, max_steps: 400, seed: 1000, sampler: ddim, steps: 50, execute: 8}
# the floor was measured at the preset's widths for both (DP is not sized to RoLD's count here)
equal_parameters: false
