#!/usr/bin/env python3
"""End-to-end tests of `rold train` as a process: kill -9 and resume, SIGTERM, bad configs, one
writer per run directory.

  train_test.py --rold BIN --work DIR CASE     run one case (exit 0 = pass)
  train_test.py --rold BIN --work DIR --make-fixture
  train_test.py --list

The fixture is a tiny simulated corpus (`rold sim generate --preset tiny`) ingested with its
own registry: real shards with normalization sections, made by rold's own commands.
"""
import csv
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness  # noqa: E402
from harness import Failure, case, check, snapshot  # noqa: E402

# A small model and schedule: a few seconds per run, checkpoints every 10 steps.
CONFIG = """\
stage: ata
seed: 5
threads: 1
data: {horizon: 8, block_episodes: 8, windows_per_episode: 4, val_fraction: 0.1}
model: {preset: tiny, d: 32, heads: 2, enc_layers: 1, cond_layers: 1, dec_layers: 1, dz: 8}
train: {batch: 16, steps: STEPS, log_every: 1}
optim: {peak_lr: 1.0e-3, warmup: 10}
validation: {every: 20, windows: 32}
checkpoint: {every_steps: 10, every_minutes: 60, keep: 2}
status: {every_seconds: 0.2}
"""


class Ctx:
    def __init__(self, rold, work, name):
        self.rold = rold
        self.shards = os.path.join(work, "fixture", "shards")
        self.work = os.path.join(work, name)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        if not os.path.exists(os.path.join(self.shards, "manifest.json")):
            make_fixture(rold, os.path.join(work, "fixture"))

    def config(self, steps=120):
        p = os.path.join(self.work, f"train-{steps}.yaml")
        with open(p, "w") as f:
            f.write(CONFIG.replace("STEPS", str(steps)))
        return p

    def args(self, config, run):
        return ["train", "--config", config, "--set", f"run={run}", "--set", f"data.shards={self.shards}", "--quiet"]

    def run(self, *args, rc=None, timeout=300):
        return harness.run_rold(self.rold, *args, rc=rc, timeout=timeout)

    def start(self, *args):
        return subprocess.Popen([self.rold, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def make_fixture(rold, where):
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    sim = os.path.join(tmp, "sim")
    for args in (["sim", "generate", "--preset", "tiny", "--output", sim, "--workers", "2"],
                 ["ingest", "--registry", os.path.join(sim, "registry.yaml"), "--input", sim,
                  "--output", os.path.join(tmp, "shards"), "--quiet"]):
        p = subprocess.run([rold, *args], capture_output=True, text=True, timeout=300)
        check(p.returncode == 0, f"rold {' '.join(args)} exited {p.returncode}: {p.stderr[-2000:]}")
    shutil.rmtree(sim)
    shutil.rmtree(where, ignore_errors=True)
    os.replace(tmp, where)


def metrics(run, killed=False):
    """The metric lines of a run; killed: of a run killed by SIGKILL, whose last line may be
    cut in the middle (the resumed run drops it, trainer/src/run.cc open_metrics)."""
    with open(os.path.join(run, "metrics.jsonl")) as f:
        lines = f.read().split("\n")
    if lines[-1] and not killed:
        raise Failure(f"{run}/metrics.jsonl ends in an incomplete line: {lines[-1][:200]!r}")
    return [json.loads(line) for line in lines[:-1]]


def latest_step(run):
    try:
        with open(os.path.join(run, "latest")) as f:
            name = f.read().strip()
        return int(name.split("-")[1])
    except (OSError, ValueError, IndexError):
        return -1


def wait_until(pred, seconds, what):
    end = time.time() + seconds
    while time.time() < end:
        if pred():
            return
        time.sleep(0.02)
    raise Failure(f"timed out after {seconds} s waiting for {what}")


@case
def kill9_resume_gives_identical_losses(ctx):
    steps = 400  # long enough (a few seconds) that the kill lands well before the end
    cfg = ctx.config(steps)
    full, cut = os.path.join(ctx.work, "full"), os.path.join(ctx.work, "cut")
    ctx.run(*ctx.args(cfg, full), rc=0)
    ref = metrics(full)
    check(len([m for m in ref if "loss" in m]) == steps, f"uninterrupted run logged {len(ref)} lines")
    # Kill at a random moment after a random checkpoint: between checkpoints, so that the
    # resumed run repeats steps it had already logged.
    seed = int(os.environ.get("ROLD_TEST_SEED", time.time_ns() % 1000))
    rng = random.Random(seed)
    kill_after = rng.randrange(10, 250, 10)
    p = ctx.start(*ctx.args(cfg, cut))
    try:
        wait_until(lambda: latest_step(cut) >= kill_after or p.poll() is not None, 120, f"checkpoint {kill_after}")
        time.sleep(rng.uniform(0.0, 0.05))
        check(p.poll() is None, f"the run ended before it could be killed (seed {seed})")
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(timeout=60)
        p.stdout.close()
        p.stderr.close()
    check(p.returncode == -signal.SIGKILL, f"exit status {p.returncode}, expected SIGKILL")
    killed_at = latest_step(cut)
    logged = len(metrics(cut, killed=True))
    r = ctx.run(*ctx.args(cfg, cut)[:-1], rc=0)  # without --quiet: the resume is reported
    check("resuming from" in r.stderr, f"the re-run did not resume: {r.stderr[-1500:]}")
    got = metrics(cut)
    check(len(got) == len(ref), f"{len(got)} metric lines after resume, {len(ref)} uninterrupted (seed {seed})")
    for i, (a, b) in enumerate(zip(ref, got)):
        check(a == b, f"line {i} differs after kill -9 near step {killed_at} (seed {seed}):\n  {a}\n  {b}")
    with open(os.path.join(full, "latest")) as f:
        last = f.read().strip()
    for name in ("model.safetensors", "optim.safetensors"):
        with open(os.path.join(full, last, name), "rb") as fa, open(os.path.join(cut, last, name), "rb") as fb:
            check(fa.read() == fb.read(), f"{name} of {last} differs after kill -9 and resume (seed {seed})")
    print(f"killed at checkpoint {killed_at} with {logged} lines logged (seed {seed}); "
          f"{len(got)} lines identical after resume")


def stopped_at_checkpoint(run, err):
    """After SIGTERM: the word about it, status.json "stopped" at the latest checkpoint; returns
    that step and its state.json."""
    check("after SIGTERM" in err, f"no word about the signal: {err[-1500:]}")
    step = latest_step(run)
    with open(os.path.join(run, "status.json")) as f:
        status = json.load(f)
    check(status["state"] == "stopped" and status["step"] == step, f"status after SIGTERM: {status} (latest {step})")
    with open(os.path.join(run, f"step-{step:07d}", "state.json")) as f:
        return step, json.load(f)


@case
def sigterm_writes_a_checkpoint_and_exits_zero(ctx):
    cfg = ctx.config(100000)
    run = os.path.join(ctx.work, "run")
    p = ctx.start(*ctx.args(cfg, run))
    try:
        wait_until(lambda: latest_step(run) >= 10 or p.poll() is not None, 120, "the first checkpoint")
        check(p.poll() is None, "the run ended by itself")
        os.kill(p.pid, signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    check(p.returncode == 0, f"exit {p.returncode} after SIGTERM, expected 0: {err[-1500:]}")
    step, state = stopped_at_checkpoint(run, err)
    check(state["step"] == step and set(state["files"]) == {"model.safetensors", "optim.safetensors"},
          f"state.json of the last checkpoint: {state}")
    # The checkpoint loads: a run with more steps resumes from exactly there.
    cfg2 = ctx.config(step + 5)
    # (a different step count is allowed: it only changes the schedule of the remaining steps)
    r = ctx.run(*ctx.args(cfg2, run)[:-1], rc=0)
    check(f"resuming from {os.path.abspath(run)}/step-{step:07d}" in r.stderr, f"resume: {r.stderr[-1500:]}")


def lock_holder(path):
    """The pid the lock file <dir>/.rold.lock names, None while there is none."""
    try:
        with open(os.path.join(path, ".rold.lock")) as f:
            return json.load(f)["pid"]
    except (OSError, ValueError, KeyError):
        return None


def final_files(run):
    """What a finished run leaves: its metric lines and the last checkpoint's files."""
    with open(os.path.join(run, "latest")) as f:
        last = f.read().strip()
    files = {name: open(os.path.join(run, last, name), "rb").read()
             for name in ("model.safetensors", "optim.safetensors")}
    return metrics(run), last, files


@case
def second_train_on_a_running_run_is_refused(ctx):
    """Issue: a second `rold train` on a run directory while the first runs is refused at
    start with the holder's pid, leaves every file of the first as it was, and the first
    ends exactly as an undisturbed run."""
    cfg = ctx.config(400)  # a few seconds: long enough to be caught running
    ref, run = os.path.join(ctx.work, "ref"), os.path.join(ctx.work, "run")
    ctx.run(*ctx.args(cfg, ref), rc=0)
    check(not os.path.exists(os.path.join(ref, ".rold.lock")), "a finished run leaves its lock file")
    p = ctx.start(*ctx.args(cfg, run))
    try:
        # Past its first checkpoint, then held still, so that the files compared below can
        # change only through the second writer.
        wait_until(lambda: (latest_step(run) >= 10 and lock_holder(run) == p.pid) or p.poll() is not None, 120,
                   "the first run's lock and checkpoint")
        check(p.poll() is None, "the first run ended before the second could start")
        os.kill(p.pid, signal.SIGSTOP)
        before = snapshot(run)
        t0 = time.time()
        second = ctx.run(*ctx.args(cfg, run)[:-1], timeout=60)
        took = time.time() - t0
        after = snapshot(run)
        os.kill(p.pid, signal.SIGCONT)
        check(second.returncode == 3, f"the second run exited {second.returncode}, expected 3: {second.stderr[-1500:]}")
        check(took < 20, f"the refusal took {took:.1f} s")
        want = f"is in use: another rold train (pid {p.pid}, started "
        check(want in second.stderr and f"kill {p.pid}" in second.stderr and
              os.path.join(run, ".rold.lock") in second.stderr, f"the refusal does not name the holder: {second.stderr!r}")
        check("resuming" not in second.stderr, f"the second run read the first's checkpoints: {second.stderr!r}")
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        check(changed == [], f"the refused run changed {changed} of the first run's files")
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
            p.kill()
            p.wait()
    check(p.returncode == 0, f"the first run exited {p.returncode}: {err[-1500:]}")
    got, want_got = final_files(run), final_files(ref)
    check(got[0] == want_got[0], "the first run's metrics differ from an undisturbed run's")
    check(got[1:] == want_got[1:], f"the first run's last checkpoint {got[1]} differs from an undisturbed run's")
    check(not os.path.exists(os.path.join(run, ".rold.lock")), "the first run left its lock file")


@case
def killed_run_lock_is_taken_over_and_resumes(ctx):
    """Issue: the stale lock of a killed `rold train` is taken over by the next one, which
    resumes and says whose lock it took."""
    cfg = ctx.config(300)
    ref, run = os.path.join(ctx.work, "ref"), os.path.join(ctx.work, "run")
    ctx.run(*ctx.args(cfg, ref), rc=0)
    p = ctx.start(*ctx.args(cfg, run))
    try:
        wait_until(lambda: latest_step(run) >= 20 or p.poll() is not None, 120, "a checkpoint")
        check(p.poll() is None, "the run ended before it could be killed")
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(timeout=60)
        p.stdout.close()
        p.stderr.close()
    check(lock_holder(run) == p.pid, f"the killed run's lock file does not name pid {p.pid}: {lock_holder(run)}")
    r = ctx.run(*ctx.args(cfg, run)[:-1], timeout=300)  # without --quiet: the takeover is logged
    check(r.returncode == 0, f"the run after kill -9 exited {r.returncode}: {r.stderr[-1500:]}")
    check(f"took over the stale lock {os.path.abspath(run)}/.rold.lock of rold train (pid {p.pid}," in r.stderr or
          f"took over the stale lock {run}/.rold.lock of rold train (pid {p.pid}," in r.stderr,
          f"no word of the stale lock: {r.stderr[-1500:]}")
    check(f"pid {p.pid} is no longer running" in r.stderr, f"the stale pid is not said dead: {r.stderr[-1500:]}")
    check("resuming from" in r.stderr, f"the run after kill -9 did not resume: {r.stderr[-1500:]}")
    check(final_files(run) == final_files(ref), "the resumed run ends unlike an undisturbed one")
    check(not os.path.exists(os.path.join(run, ".rold.lock")), "the resumed run left its lock file")


@case
def bad_configs_name_the_key(ctx):
    bad = os.path.join(ctx.work, "bad.yaml")
    with open(bad, "w") as f:
        f.write("run: r\nstage: ata\ndata: {shards: s, horizn: 8}\ntrain: {steps: ten}\n")
    p = ctx.run("train", "--config", bad, rc=1)
    check("data.horizn: unknown key" in p.stderr and "train.steps: expected an integer" in p.stderr,
          f"bad config: {p.stderr!r}")
    cfg = ctx.config(20)
    p = ctx.run(*ctx.args(cfg, os.path.join(ctx.work, "r")), "--set", "model.nosuch=3", rc=1)
    check("model.nosuch" in p.stderr, f"unknown model key: {p.stderr!r}")
    p = ctx.run("train", "--config", cfg, "--set", "run=" + os.path.join(ctx.work, "r2"), "--set",
                "data.shards=" + os.path.join(ctx.work, "nowhere"), rc=3)
    check("nowhere" in p.stderr, f"missing shards: {p.stderr!r}")
    p = ctx.run(*ctx.args(cfg, os.path.join(ctx.work, "r3")), "--resume", rc=1)
    check("--resume" in p.stderr, f"--resume without a checkpoint: {p.stderr!r}")


@case
def demo_runs_the_main_job(ctx):
    # README command one in miniature: the same eight stages on the tiny corpus, 5 steps per
    # training phase, 1 evaluation episode, 200 latents.
    out = os.path.join(ctx.work, "demo")
    p = ctx.run("demo", "--output", out, "--sim-preset", "tiny", "--demos", "3", "--steps", "5",
                "--eval-episodes", "1", "--latents", "200", "--quiet", rc=0, timeout=600)
    with open(os.path.join(out, "report.json")) as f:
        report = json.load(f)
    stages = report["stages"]
    want = ["simulate", "encoder", "ingest", "pretrain_ata", "pretrain_lpg", "finetune", "evaluate",
            "serve_latents_tsne"]
    check(list(stages) == want or sorted(stages) == sorted(want), f"stages {list(stages)}")
    kinds = {e["kind"] for e in stages["ingest"]["excluded_subsets"]}
    check(kinds == {"navigation", "bimanual", "ambiguous_action"}, f"excluded subsets {kinds}")
    for run, step in (("ata", 5), ("lpg", 5), ("finetune", 10)):
        st = stages["pretrain_" + run if run != "finetune" else "finetune"]["status"]
        check(st["state"] == "finished" and st["step"] == step, f"{run}: {st}")
        check(os.path.exists(os.path.join(out, "runs", run, "loss.png")), f"no loss.png for {run}")
    check(stages["evaluate"]["episodes"] == 1 and stages["evaluate"]["privileged_state"] == [],
          f"evaluate: {stages['evaluate']}")  # from pixels and proprioception only
    check(stages["encoder"]["steps"] == 5, f"encoder: {stages['encoder']}")
    with open(os.path.join(out, "shards", "downstream", "manifest.json")) as f:
        ing = json.load(f)["subsets"]["robomimic_lift_ph"]["sections"]["ingest"]
    check(ing["image_encoder"].startswith("trained:"), f"downstream encoder {ing['image_encoder']}")
    check(stages["serve_latents_tsne"]["latents"] == 200, f"latents: {stages['serve_latents_tsne']}")
    with open(os.path.join(out, "latents.csv")) as f:
        rows = f.read().splitlines()
    check(len(rows) == 201, f"latents.csv has {len(rows)} lines")
    # The corpus is simulated: every latent's skill is its episode's task family.
    table = list(csv.DictReader(rows))
    skills = {r["skill"] for r in table}
    check(all(re.fullmatch(r"[a-z_]+", s) for s in skills), f"latents.csv skills {sorted(skills)}")
    check(len(skills) > 1, f"latents.csv has one skill only: {sorted(skills)}")
    check(os.path.getsize(os.path.join(out, "tsne.png")) > 10000, "tsne.png is missing or empty")
    # rold tsne never writes its coordinates over its input (latents.csv -> latents.png + .csv).
    lat = os.path.join(out, "latents.csv")
    with open(lat) as f:
        before = f.read()
    p2 = ctx.run("tsne", lat, "--out", os.path.join(out, "latents.png"), rc=1)
    check("would replace the input" in p2.stderr, f"tsne over its input: {p2.stderr!r}")
    with open(lat) as f:
        check(f.read() == before, "rold tsne changed its input")
    for where in ("shards/{oxe,downstream}", "runs/{ata,lpg,finetune}", "eval.json", "tsne.png", "report.json"):
        check(where in p.stdout, f"the summary does not say where {where} is: {p.stdout[-1500:]}")
    # Run again without --force: everything is kept, nothing is trained again.
    with open(os.path.join(out, "runs", "ata", "metrics.jsonl")) as f:
        before = f.read()
    p = ctx.run("demo", "--output", out, "--sim-preset", "tiny", "--demos", "3", "--steps", "5",
                "--eval-episodes", "1", "--latents", "200", "--quiet", rc=0, timeout=600)
    check("continuing in" in p.stdout, f"second run: {p.stdout[-800:]}")
    with open(os.path.join(out, "runs", "ata", "metrics.jsonl")) as f:
        check(f.read() == before, "the finished ATA run was trained again")


if __name__ == "__main__":
    sys.exit(harness.main("train_test", lambda a: make_fixture(a.rold, os.path.join(a.work, "fixture")),
                          lambda a: Ctx(a.rold, a.work, a.case)))
