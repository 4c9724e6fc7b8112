#!/usr/bin/env python3
"""End-to-end tests of `rold experiment` as a process (configs/experiments/smoke.yaml).

  experiment_test.py --rold BIN --work DIR --configs DIR CASE
  experiment_test.py --list
"""
import json
import math
import os
import shutil
import signal
import struct
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness  # noqa: E402
from harness import case, check  # noqa: E402

# Fields that differ between two runs of the same cell: wall times.
TIMING = {"ms_per_chunk", "train_seconds", "pretrain_seconds", "eval_seconds"}


def untimed_speed(runs):
    return sorted((x["row"], x["sampler"], x["successes"], x["fingerprint"]) for x in runs)


class Ctx:
    def __init__(self, a):
        self.rold = a.rold
        self.config = os.path.join(a.configs, "experiments", "smoke.yaml")
        self.registry = os.path.join(a.configs, "robomimic.yaml")
        self.work = os.path.join(a.work, a.case)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)

    def args(self, out, *more):
        return ["experiment", "--config", self.config, "--registry", self.registry, "--output", out, *more]

    def run(self, out, *more, rc=0):
        return harness.run_rold(self.rold, *self.args(out, *more), rc=rc, timeout=900)


def results(out):
    with open(os.path.join(out, "results.json")) as f:
        return json.load(f)


def untimed(cells):
    return [{k: v for k, v in c.items() if k not in TIMING} for c in cells]


@case
def smoke_experiment_writes_every_cell_and_resumes_after_sigkill(ctx):
    full = os.path.join(ctx.work, "full")
    p = ctx.run(full)
    r = results(full)
    cells = r["cells"]
    check(len(cells) == 3 and r["cells_expected"] == 3, f"cells: {cells}")
    check([c["row"] for c in cells] == ["rold", "dp", "dp_scratch"], f"rows: {[c['row'] for c in cells]}")
    for c in cells:
        check(c["episodes"] == 2 and 0 <= c["successes"] <= 2, f"cell {c}")
        check(c["task"] == "lift" and c["data"] == "ph" and c["pretrained"] == (c["row"] != "dp_scratch"), f"cell {c}")
        check(c["method"] == ("dp" if c["row"] == "dp_scratch" else c["row"]), f"cell {c}")
        lo, hi = c["ci95"]
        check(0 <= lo <= c["success_rate"] <= hi <= 1, f"interval {c}")
        check(os.path.exists(os.path.join(full, c["checkpoint"], "model.safetensors")), f"checkpoint {c}")
        with open(os.path.join(full, c["checkpoint"], "model.safetensors"), "rb") as f:  # counted independently
            header = json.loads(f.read(struct.unpack("<Q", f.read(8))[0]))
        counted = sum(math.prod(t["shape"]) for k, t in header.items() if k != "__metadata__")
        check(c["parameters"] == counted, f"{c['row']}: parameters {c['parameters']}, the header has {counted}")
    check(set(r["table"]) == {"rold", "dp", "dp_scratch"} and "avg" in r["table"]["rold"], f"table {r['table']}")
    with open(os.path.join(full, "table.md")) as f:
        md = f.read()
    check("| RoLD |" in md and "| DP |" in md and "| DP w/o pre-training |" in md, md)
    check("| method | parameters | of RoLD's |" in md and "| RoLD | " in md.split("| method | parameters |")[1], md)
    for png in ("table.png", "pretrain_gain.png"):
        check(os.path.getsize(os.path.join(full, png)) > 5000, f"{png} is missing or empty")
    check("cell 3/3" in p.stdout and "ETA" in p.stdout, f"progress lines: {p.stdout[-1500:]}")
    # The speed study: rold and dp with each sampler.
    check(sorted((x["row"], x["sampler"]) for x in r["speed"]) ==
          [("dp", "ddim-10"), ("dp", "ode"), ("rold", "ddim-10"), ("rold", "ode")], f"speed {r['speed']}")
    with open(os.path.join(full, "speed.md")) as f:
        sp = f.read()
    check("| ddim-10 |" in sp and "| ode |" in sp and " - |" not in sp, sp)
    # The scratch DP trained no pre-training of its own.
    check(sum(d.startswith("pre-dp") for d in os.listdir(os.path.join(full, "runs"))) == 1, "runs")
    # Run again: everything is kept.
    p = ctx.run(full)
    check("0 cells run, 3 kept" in p.stdout, p.stdout[-800:])
    # --only one cell of a fresh output: that cell and the pre-training it needs.
    part = os.path.join(ctx.work, "part")
    p = ctx.run(part, "--only", "dp")
    r2 = results(part)
    check([c["row"] for c in r2["cells"]] == ["dp"], f"--only dp: {r2['cells']}")
    check(not any("pre-ata" in d for d in os.listdir(os.path.join(part, "runs"))), "--only dp trained an ATA")
    check(untimed(r2["cells"]) == untimed([c for c in cells if c["row"] == "dp"]),
          "the dp cell differs from the full run's")
    # The rest merges into the same results.json.
    ctx.run(part, "--only", "rold")
    ctx.run(part, "--only", "dp_scratch:lift:ph")
    check(untimed(results(part)["cells"]) == untimed(cells), "merged cells differ from the full run's")
    # SIGKILL in the middle of a training run, then the same command: the same cells.
    killed = os.path.join(ctx.work, "killed")
    proc = subprocess.Popen([ctx.rold, *ctx.args(killed)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 600
    while time.time() < deadline:
        runs = os.path.join(killed, "runs")
        # a fine-tuning run with its first checkpoint (the end of its ATA phase): killed in its LPG phase
        if os.path.isdir(runs) and any(d.startswith("ft-") and os.path.exists(os.path.join(runs, d, "latest"))
                                       for d in os.listdir(runs)):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    ctx.run(killed)
    check(untimed(results(killed)["cells"]) == untimed(cells), "after SIGKILL: the cells differ")
    check(untimed_speed(results(killed)["speed"]) == untimed_speed(r["speed"]), "after SIGKILL: the speed runs differ")
    # SIGTERM while a cell is evaluated (outside any training run): the cell in hand is
    # finished, the run stops before the next one with exit 130, and the same command ends
    # with the same cells.
    termed = os.path.join(ctx.work, "termed")
    proc = subprocess.Popen([ctx.rold, *ctx.args(termed)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = ""
    for line in proc.stdout:
        seen += line
        if "cell 1/3" in line and "evaluating" in line:
            proc.send_signal(signal.SIGTERM)
            break
    seen += proc.stdout.read()
    rc = proc.wait(timeout=600)
    check(rc == 130 and "stopped; run the same command to continue" in seen, f"SIGTERM in evaluation: exit {rc}: {seen[-1500:]}")
    check("cell 3/3" not in seen, f"SIGTERM in evaluation: it went on to the last cell: {seen[-1500:]}")
    ctx.run(termed)
    check(untimed(results(termed)["cells"]) == untimed(cells), "after SIGTERM: the cells differ")


# The smoke experiment with RoLD and DP, a one-sampler speed study and the horizon study over
# h in {4, 8} (8 is the table's).
HORIZON_CONFIG = """name: horizon
methods: [rold, dp]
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
speed: {task: lift, data: ph, episodes: 1, samplers: [ddim-10]}
horizon_study: {horizons: [4, 8], windows: 120}
"""


@case
def horizon_study_trains_each_h_and_draws_its_latents(ctx):
    cfg = os.path.join(ctx.work, "horizon.yaml")
    with open(cfg, "w") as f:  # the preset's widths: the table says the budgets are unequal
        f.write(HORIZON_CONFIG + "equal_parameters: false\n")
    out = os.path.join(ctx.work, "out")
    harness.run_rold(ctx.rold, "experiment", "--config", cfg, "--registry", ctx.registry, "--output", out, rc=0,
                     timeout=900)
    r = results(out)
    check([(c["row"], c["horizon"]) for c in r["cells"]] == [("rold", 8), ("dp", 8)], f"table cells {r['cells']}")
    # The speed study samples the table's policies only, not the horizon study's.
    check(sorted(x["row"] for x in r["speed"]) == ["dp", "rold"], f"speed {r['speed']}")
    params = {c["row"]: c["parameters"] for c in r["cells"]}
    check(params["dp"] < 0.9 * params["rold"], f"parameters {params}")
    with open(os.path.join(out, "table.md")) as f:
        check("(unequal) |" in f.read(), "table.md does not mark DP's budget as unequal")
    h = r["horizon"]
    check(sorted(c["horizon"] for c in h["cells"]) == [4, 8], f"horizon cells {h['cells']}")
    check(untimed([c for c in h["cells"] if c["horizon"] == 8]) == untimed(r["cells"][:1]),
          "the study's h = 8 cell is not the table's")
    runs = os.listdir(os.path.join(out, "runs"))
    check(sum("-h4-" in d for d in runs) == 3 and not any("-h8" in d for d in runs), f"runs {runs}")
    check([l["h"] for l in h["latents"]] == [4, 8], f"latents {h['latents']}")
    for l in h["latents"]:
        check(l["windows"] == 120 and l["skills"] == {"lift": 120}, f"latents {l}")
        check(0 <= l["knn_skill_agreement"] <= 1, f"latents {l}")
        with open(os.path.join(out, "horizon", f"latents-h{l['h']}.csv")) as f:
            rows = f.read().splitlines()
        check(rows[0].startswith("subset,episode,step,skill,instruction,z0,") and len(rows) == 121, rows[:2])
        check(all(",lift," in row for row in rows[1:]), f"skill column: {rows[1]}")
    with open(os.path.join(out, "horizon.md")) as f:
        md = f.read()
    check("| 4 |" in md and "| 8 |" in md and "(120) |" in md, md)
    check(os.path.getsize(os.path.join(out, "horizon_tsne.png")) > 10000, "horizon_tsne.png is missing or empty")
    # Again: everything kept, the latents too.
    p = harness.run_rold(ctx.rold, "experiment", "--config", cfg, "--registry", ctx.registry, "--output", out, rc=0,
                         timeout=900)
    check("0 cells run, 3 kept" in p.stdout and "horizon study: latents" not in p.stdout and "speed:" not in p.stdout,
          p.stdout[-800:])
    if os.environ.get("ROLD_KEEP_WORK"):
        shutil.copytree(out, os.environ["ROLD_KEEP_WORK"], dirs_exist_ok=True)


@case
def single_task_mode_fine_tunes_one_policy_per_task(ctx):
    cfg = os.path.join(ctx.work, "single.yaml")
    with open(cfg, "w") as f:
        f.write(HORIZON_CONFIG.replace("tasks: [lift]", "tasks: [lift, drawer]")
                .replace("methods: [rold, dp]", "methods: [dp]")
                .replace("speed: {task: lift, data: ph, episodes: 1, samplers: [ddim-10]}\n", "")
                .replace("horizon_study: {horizons: [4, 8], windows: 120}", "multi_task: false"))
    out = os.path.join(ctx.work, "out")
    harness.run_rold(ctx.rold, "experiment", "--config", cfg, "--registry", ctx.registry, "--output", out, rc=0,
                     timeout=900)
    cells = results(out)["cells"]
    check([(c["row"], c["task"]) for c in cells] == [("dp", "lift"), ("dp", "drawer")], f"cells {cells}")
    runs = sorted(os.listdir(os.path.join(out, "runs")))
    ft = [d for d in runs if d.startswith("ft-")]
    check(len(ft) == 2 and all(any(c["subset"] in d for d in ft) for c in cells), f"runs {runs}")
    check(sum(d.startswith("pre-dp") for d in runs) == 1, f"one shared pre-training: {runs}")
    for c in cells:  # each policy was fine-tuned on its own task's subset alone
        with open(os.path.join(out, os.path.dirname(c["checkpoint"]), "run.json")) as f:
            run = json.load(f)
        trained_on = [x["name"] for x in run["data"]["subsets"]]
        check(trained_on == [c["subset"]], f"{c['task']}: trained on {trained_on}")


@case
def trained_encoder_all_views_ema_latent_scale_and_prediction_reach_every_method(ctx):
    cfg = os.path.join(ctx.work, "encoder.yaml")
    with open(cfg, "w") as f:
        f.write(HORIZON_CONFIG.replace("speed: {task: lift, data: ph, episodes: 1, samplers: [ddim-10]}\n", "")
                .replace("horizon_study: {horizons: [4, 8], windows: 120}",
                         "image_encoder: {steps: 3, batch: 8}\nall_views: true")
                .replace("warmup: 5}\nfinetune", "warmup: 5, prediction: sample}\nfinetune")
                .replace("warmup: 5}\neval", "warmup: 5, ema_decay: 0.9, scale_latents: true, prediction: sample}\neval"))
    out = os.path.join(ctx.work, "out")
    harness.run_rold(ctx.rold, "experiment", "--config", cfg, "--registry", ctx.registry, "--output", out, rc=0,
                     timeout=900)
    enc = os.path.join(out, "encoder", "encoder.safetensors")
    check(os.path.exists(enc), "no trained encoder")
    for sset in ("oxe", "downstream"):  # both shard sets were ingested with it, checksum recorded
        with open(os.path.join(out, "shards", sset, "manifest.json")) as f:
            subsets = json.load(f)["subsets"]
        names = {s["sections"]["ingest"]["image_encoder"] for s in subsets.values() if "ingest" in s["sections"]}
        check(len(names) == 1 and next(iter(names)).startswith("trained:" + os.path.abspath(enc) + "#crc32c="),
              f"{sset}: {names}")
    cells = results(out)["cells"]
    check(sorted(c["row"] for c in cells) == ["dp", "rold"] and all(c["episodes"] == 2 for c in cells), f"{cells}")
    for c in cells:  # fine-tuned on both views with the EMA of the weights
        with open(os.path.join(out, os.path.dirname(c["checkpoint"]), "run.json")) as f:
            run = json.load(f)
        check(run["config"]["data"].get("all_views") is True and run["config"]["optim"]["ema_decay"] == 0.9,
              f"{c['row']}: {run['config']['data']} {run['config']['optim']}")
        # the LPG diffuses unit-variance latents; DP has no latent and its run says nothing of it
        scaled = run["config"]["train"].get("scale_latents", False)
        check(scaled == (c["row"] == "rold"), f"{c['row']}: train {run['config']['train']}")
        with open(os.path.join(out, c["checkpoint"], "model.safetensors"), "rb") as f:  # the safetensors header's model config
            header = json.loads(f.read(struct.unpack("<Q", f.read(8))[0]))
        model = json.loads(header["__metadata__"]["config"])
        scale = model.get("latent_scale", 1.0)
        check((scale != 1.0) == (c["row"] == "rold"), f"{c['row']}: latent_scale {scale}")
        # both denoisers (the LPG's and DP's) predict x0
        check(model.get("prediction") == "sample", f"{c['row']}: prediction {model.get('prediction')}")
    # Equal budgets (equal_parameters, the default): DP at the width whose count is RoLD's.
    params = {c["row"]: c["parameters"] for c in cells}
    check(abs(params["dp"] / params["rold"] - 1) <= 0.1, f"parameters {params}")
    with open(os.path.join(out, "table.md")) as f:
        check("(unequal) |" not in f.read(), "table.md marks an unequal budget")
    # The encoder's settings are in the data fingerprint: a changed encoder re-runs everything.
    with open(os.path.join(out, "data", "done.json")) as f:
        check(json.load(f)["image_encoder"]["steps"] == 3, "the data fingerprint lacks the encoder")


# The CI guard's floor: RoLD and DP together, successes out of their 2 x 10 episodes. Measured
# 2026-12-24 on the 2-core AVX-512 machine at 119ed78: RoLD 4/10, DP 3/10 (7/20). The floor
# leaves room for other kernels' rounding (another CPU samples other trajectories) and fails
# on a collapse of the policy path.
GUARD_FLOOR = 3


@case
def policy_path_keeps_its_success_floor(ctx):
    out = os.path.join(ctx.work, "guard")
    guard = os.path.join(os.path.dirname(ctx.config), "ci-guard.yaml")
    harness.run_rold(ctx.rold, "experiment", "--config", guard, "--registry", ctx.registry, "--output", out, rc=0,
                     timeout=1200)
    cells = results(out)["cells"]
    check(len(cells) == 2 and all(c["episodes"] == 10 for c in cells), f"cells {cells}")
    got = {c["row"]: c["successes"] for c in cells}
    print(f"ci guard: {got} (floor {GUARD_FLOOR} of 20 together)")
    check(sum(got.values()) >= GUARD_FLOOR, f"the policy path's success fell below its floor: {got}, "
                                             f"floor {GUARD_FLOOR} of 20 (measured 7: RoLD 4, DP 3)")


@case
def bad_configuration_names_the_key(ctx):
    bad = os.path.join(ctx.work, "bad.yaml")
    with open(bad, "w") as f:
        f.write("methods: [rold, vq_bet]\ntasks: [lift]\neval: {episodez: 2}\n")
    p = harness.run_rold(ctx.rold, "experiment", "--config", bad, "--output", os.path.join(ctx.work, "o"), rc=1)
    check("unknown method 'vq_bet'" in p.stderr and "eval.episodez: unknown key" in p.stderr, p.stderr)
    p = ctx.run(os.path.join(ctx.work, "o2"), "--only", "act", rc=1)
    check("method 'act' is not in the configuration" in p.stderr, p.stderr)


if __name__ == "__main__":
    sys.exit(harness.main("experiment_test", lambda a: None, Ctx, options=(("--configs", ""),)))
