# The paper's Table 1 at the paper's settings (sized for a real machine, not this 2-core one;
# docs/experiments.md): the paper preset (d = 512, 8 heads), robomimic's 200 PH / 300 MH
# demonstrations per task, three training seeds, 50 episodes of at most 400 steps per cell.
# Schedules are in steps of batch 64, chosen as the paper's proportions (a long ATA phase,
# half as long an LPG phase: its "200 + 100 fine-tuning epochs"); not yet run here.
#   rold experiment --config configs/experiments/table1.yaml --output table1
name: table1
methods: [rold, rold_scratch, rold_regress, rold_task_aware, rold_obs_agnostic, dp, dp_scratch, act, act_scratch, lisa, lisa_scratch]
# the paper's columns: robomimic's Lift, Can, Square and the Meta-World-like five
tasks: [lift, can, square, assembly, button, hammer, bin, drawer]
data: [ph, mh]
seeds: [1, 2, 3]
threads: 2
preset: paper
horizon: 16
corpus_preset: default
demos_ph: 200
demos_mh: 300
multi_task: true
# the baselines at RoLD's parameter count (equal_parameters, the default: each gets the
# width d whose count is nearest RoLD's; docs/experiments.md)
equal_parameters: true
# the denoisers predict x0 (docs/experiments.md point 7)
pretrain: {steps: 20000, batch: 64, peak_lr: 1.0e-4, warmup: 1000, prediction: sample}
finetune: {steps: 15000, ata_steps: 30000, batch: 64, peak_lr: 1.0e-4, warmup: 1000, prediction: sample}
eval: {episodes: 50, max_steps: 400, seed: 1000, sampler: ddim, steps: 50, execute: 8}
# the paper's Table 2: DP and RoLD of lift PH with each sampler (speed.md)
speed: {task: lift, data: ph, episodes: 50, samplers: [ddpm, ddim-250, ddim-100, ddim-50, ode, dpm2m-20]}
# the paper's horizon study on the Robomimic trio (horizon.md, horizon_tsne.png): RoLD
# pre-trained and fine-tuned at each h; h = 16 is the table's own
horizon_study: {horizons: [4, 8, 16, 32], method: rold, tasks: [lift, can, square], data: ph, windows: 2000}
