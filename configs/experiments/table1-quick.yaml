# The paper's Table 1 in miniature, sized for the 2-core machine (docs/experiments.md: what
# has been measured of it): every method, ablation and baseline, the paper's eight tasks, PH
# and MH, one training seed; the tiny preset, short schedules and fewer demonstrations. The
# protocol is the paper's: no privileged state, at most 400 steps per episode, fixed episode
# seeds; 20 episodes per cell instead of 50. The horizon study over the paper's h in
# {4, 8, 16, 32}.
#   rold experiment --config configs/experiments/table1-quick.yaml --output table1-quick
name: table1-quick
methods: [rold, rold_scratch, rold_regress, rold_task_aware, rold_obs_agnostic, dp, dp_scratch, act, act_scratch, lisa, lisa_scratch]
# the paper's columns: robomimic's Lift, Can, Square and the Meta-World-like five
tasks: [lift, can, square, assembly, button, hammer, bin, drawer]
data: [ph, mh]
seeds: [1]
threads: 2
preset: tiny
horizon: 16
corpus_preset: default
demos_ph: 20
demos_mh: 30
multi_task: true
# every method reads the trained spatial-softmax encoder (the built-in one keeps too little
# of where the objects are: docs/experiments.md, "Why RoLD failed from pixels") and both
# cameras, one token each (the probe recovers the cube best from both views)
image_encoder: {objective: autoencoder, steps: 600, batch: 48}
all_views: true
# the baselines at RoLD's parameter count (equal_parameters, the default: each gets the
# width d whose count is nearest RoLD's; docs/experiments.md)
equal_parameters: true
# the denoisers (RoLD's LPG, DP) predict x0: with epsilon they run away (docs/experiments.md
# point 7: DP on lift 4/50 with epsilon, 40/50 with x0; RoLD 31 and 27)
pretrain: {steps: 600, batch: 32, peak_lr: 5.0e-4, warmup: 50, prediction: sample}
finetune: {steps: 600, ata_steps: 600, batch: 32, peak_lr: 1.0e-3, warmup: 50, prediction: sample}
eval: {episodes: 20, max_steps: 400, seed: 1000, sampler: ddim, steps: 50, execute: 8}
# the paper's Table 2: DP and RoLD of lift PH with each sampler (speed.md)
speed: {task: lift, data: ph, episodes: 20, samplers: [ddpm, ddim-250, ddim-100, ddim-50, ode, dpm2m-20]}
# the paper's horizon study on the Robomimic trio (horizon.md, horizon_tsne.png): RoLD
# pre-trained and fine-tuned at each h; h = 16 is the table's own
horizon_study: {horizons: [4, 8, 16, 32], method: rold, tasks: [lift, can, square], data: ph, windows: 1500}
