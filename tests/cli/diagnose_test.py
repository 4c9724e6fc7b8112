#!/usr/bin/env python3
"""End-to-end test of `rold diagnose` as a process: simulated lift demos written with their
seeds, ingested, a tiny ATA trained a few steps, then `rold diagnose ata` with a replay and
`--json`, and the errors for a non-LPG checkpoint, an unknown subset and every view given to
a one-view model.

  diagnose_test.py --rold BIN --work DIR --configs DIR CASE
  diagnose_test.py --list
"""
import json
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness  # noqa: E402
from harness import case, check  # noqa: E402

ATA_CONFIG = """run: {run}
stage: ata
seed: 1
threads: 1
data:
  shards: {shards}
  subsets: [robomimic_lift_ph]
  use_state: true
  horizon: 8
  val_fraction: 0.5
model: {{preset: tiny, d: 32, heads: 2, enc_layers: 1, cond_layers: 1, dec_layers: 1, dz: 8, dropout: 0.0}}
train: {{batch: 16, steps: 20, log_every: 10}}
optim: {{peak_lr: 1.0e-3, warmup: 5}}
validation: {{every: 10, windows: 32}}
checkpoint: {{every_steps: 20, keep: 1}}
"""


class Ctx:
    def __init__(self, a):
        self.rold = a.rold
        self.registry = os.path.join(a.configs, "robomimic.yaml")
        self.work = os.path.join(a.work, a.case)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)

    def run(self, *args, rc=0, timeout=300):
        return harness.run_rold(self.rold, *args, rc=rc, timeout=timeout)


@case
def ata_replay_figures_and_errors(ctx):
    data, shards, run = (os.path.join(ctx.work, d) for d in ("hdf5", "shards", "run"))
    ctx.run("sim", "downstream", "--output", data, "--tasks", "lift", "--demos", "3")
    ctx.run("ingest", "--registry", ctx.registry, "--input", data, "--output", shards,
            "--subsets", "robomimic_lift_ph", "--workers", "1", "--quiet")
    config = os.path.join(ctx.work, "ata.yaml")
    with open(config, "w") as f:
        f.write(ATA_CONFIG.format(run=run, shards=shards))
    ctx.run("train", "--config", config, "--quiet")
    out = os.path.join(ctx.work, "ata.json")
    p = ctx.run("diagnose", "ata", "--checkpoint", run, "--shards", shards, "--subset", "lift_ph",
                "--split", "all", "--hdf5", os.path.join(data, "lift", "ph", "image.hdf5"),
                "--episodes", "3", "--execute", "4", "--json", out)
    with open(out) as f:
        j = json.load(f)
    check(j["subset"] == "robomimic_lift_ph" and j["model_kind"] == "ata", f"json head: {j}")
    check(j["val_fraction"] == 0.5 and j["val_fraction_from"] == "checkpoint", f"split: {j}")
    check(j["view"] == "agentview", f"the canonical view by default for one image token: {j['view']}")
    rec = j["reconstruction"]
    for k in ("ata", "mean_chunk"):
        for g in ("position", "rotation", "gripper", "all"):
            v = rec[k][g]
            check(isinstance(v, float) and 0 <= v < 100, f"{k}.{g} = {v}")
    check(rec["mean_chunk"]["all"] > 0, f"mean chunk: {rec}")
    rep = j["replay"]
    check(rep["demos"] == 3 and rep["raw_successes"] == 3, f"raw replay: {rep}")
    check(all(d["raw_drift_m"] == 0 and d["seed"].isdigit() for d in rep["per_demo"]), f"per demo: {rep['per_demo']}")
    check("raw demo actions, open loop:                 3/3" in p.stdout, p.stdout)
    check("ATA reconstruction (posterior mean)" in p.stdout and "open loop" in p.stdout, p.stdout)
    # An ATA is not an LPG; a subset that is not there is named with the ones that are.
    p = ctx.run("diagnose", "lpg", "--checkpoint", run, "--shards", shards, "--subset", "lift_ph", rc=1)
    check("is a ata model, not a RoLD LPG" in p.stderr, p.stderr)
    p = ctx.run("diagnose", "ata", "--checkpoint", run, "--shards", shards, "--subset", "can_ph", rc=1)
    check("subset 'can_ph' is not in the shard set" in p.stderr and "robomimic_lift_ph" in p.stderr, p.stderr)
    # Every view for a model that reads one image token: both counts.
    p = ctx.run("diagnose", "ata", "--checkpoint", run, "--shards", shards, "--subset", "lift_ph", "--view", "all",
                rc=1)
    check("does not fit subset 'robomimic_lift_ph': n_img = 1, diagnose feeds 2 image feature(s) per step "
          "(view agentview+eye_in_hand)" in p.stderr, p.stderr)


def make_ctx(a):
    return Ctx(a)


if __name__ == "__main__":
    sys.exit(harness.main("diagnose_test.py", lambda a: None, make_ctx, options=[("--configs", None)]))
