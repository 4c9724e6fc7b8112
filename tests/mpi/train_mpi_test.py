#!/usr/bin/env python3
"""Data-parallel `rold train` under mpirun on this machine (ctest label mpi).

  train_mpi_test.py --rold BIN --work DIR --mpirun "mpirun --oversubscribe ..." CASE
  train_mpi_test.py --list

Uses the fixture, configuration and helpers of tests/cli/train_test.py (a tiny simulated
corpus, ingested; a tiny ATA with dropout, checkpoints every 10 steps). An N-rank run with
global batch B must log the losses of a 1-process run with batch B within LOSS_BOUND
(relative), the same N twice the same bits, and a job stopped by SIGTERM or killed by
SIGKILL on one rank must resume, with the same command, to the uninterrupted run's bits.
"""
import json
import os
import random
import re
import shlex
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "cli"))
import harness  # noqa: E402
import train_test  # noqa: E402  (the fixture, Ctx and the metric helpers)
from harness import Failure, case, check, rank_pids  # noqa: E402
from train_test import latest_step, metrics, stopped_at_checkpoint, wait_until  # noqa: E402

harness.CASES.clear()  # train_test's own cases are run by tests/cli, not by this script

# The largest relative difference allowed between an N-rank run's logged numbers (loss, mse,
# kl, grad_norm, val_loss) and the 1-process run's over the 60 steps of the comparison: the
# ranks' partial sums round differently, and training amplifies the difference step by step.
# Measured here (docs/training.md): about 1e-6 after 60 steps; the bound leaves a margin.
LOSS_BOUND = 1e-4
STEPS = 60


class MpiCtx(train_test.Ctx):
    def __init__(self, rold, work, name, mpirun):
        super().__init__(rold, work, name)
        check(mpirun, "--mpirun is required")
        self.mpirun = shlex.split(mpirun)

    def mpi(self, n, *args):
        return [*self.mpirun, "-np", str(n), self.rold, *args]

    def run_mpi(self, n, *args, rc=None, timeout=300):
        p = subprocess.run(self.mpi(n, *args), capture_output=True, text=True, timeout=timeout)
        if rc is not None:
            check(p.returncode == rc, f"mpirun -np {n} rold {' '.join(args)} exited {p.returncode}, expected {rc}\n"
                                      f"stdout: {p.stdout[-2000:]}\nstderr: {p.stderr[-3000:]}")
        return p

    def start_mpi(self, n, *args):
        return subprocess.Popen(self.mpi(n, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def final_model(run):
    with open(os.path.join(run, "latest")) as f:
        last = f.read().strip()
    with open(os.path.join(run, last, "model.safetensors"), "rb") as f:
        return last, f.read()


def largest_difference(ref, got, what):
    """The largest relative difference of the numbers of two runs' metric lines, which must
    otherwise be the same lines (same steps, phases and keys)."""
    check(len(ref) == len(got), f"{what}: {len(got)} metric lines, {len(ref)} in the 1-process run")
    worst, where = 0.0, None
    for i, (a, b) in enumerate(zip(ref, got)):
        check(a.keys() == b.keys() and a["step"] == b["step"] and a["phase"] == b["phase"],
              f"{what}: line {i} differs in its keys or step:\n  {a}\n  {b}")
        for k, v in a.items():
            if k in ("step", "phase"):
                continue
            if k == "lr":
                check(v == b[k], f"{what}: the learning rate differs at line {i}: {v} vs {b[k]}")
                continue
            d = abs(v - b[k]) / max(abs(v), 1e-12)
            if d > worst:
                worst, where = d, (i, k, v, b[k])
    return worst, where


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@case
def ranks_give_the_one_process_losses(ctx):
    """-np 2 and -np 3 against 1 process with the same global batch; -np 1 is the 1-process run."""
    cfg = ctx.config(STEPS)
    one = os.path.join(ctx.work, "one")
    ctx.run(*ctx.args(cfg, one), rc=0)
    ref = metrics(one)
    check(sum("loss" in m for m in ref) == STEPS, f"the 1-process run logged {len(ref)} lines")
    np1 = os.path.join(ctx.work, "np1")
    ctx.run_mpi(1, *ctx.args(cfg, np1), rc=0)
    check(metrics(np1) == ref, "mpirun -np 1 is not bit-identical to the plain run")
    report = []
    for n in (2, 3):
        run = os.path.join(ctx.work, f"np{n}")
        p = ctx.run_mpi(n, *ctx.args(cfg, run)[:-1], rc=0)  # without --quiet: rank 0's lines
        check(f"{n} ranks x 1 threads" in p.stderr, f"-np {n}: no word about the ranks: {p.stderr[-1500:]}")
        check(p.stdout.count("rold train: finished") == 1, f"-np {n}: one summary line expected: {p.stdout}")
        worst, where = largest_difference(ref, metrics(run), f"-np {n}")
        check(worst <= LOSS_BOUND, f"-np {n}: relative difference {worst:.3g} > {LOSS_BOUND} at {where}")
        check(worst > 0 or n == 1, f"-np {n}: bit-identical to 1 process: the ranks did not split the batch?")
        # Rank 0 alone wrote the run directory: the same files as the 1-process run's, no lock left.
        check(sorted(os.listdir(run)) == sorted(os.listdir(one)),
              f"-np {n} run directory {sorted(os.listdir(run))} vs {sorted(os.listdir(one))}")
        with open(os.path.join(run, "run.json")) as f:
            check(json.load(f)["ranks"] == n, f"-np {n}: run.json does not record the ranks")
        with open(os.path.join(run, "status.json")) as f:
            st = json.load(f)
        check(st["state"] == "finished" and st["step"] == STEPS, f"-np {n}: status {st}")
        report.append(f"-np {n}: largest relative difference {worst:.2e} ({where[1]} at line {where[0]})")
    print("; ".join(report))


@case
def finetune_phases_scale_latents_and_ema_stay_in_step(ctx):
    """Two phases in one run (the LPG initialised from the ATA checkpoint rank 0 just wrote),
    the latent scale measured on the next batches, EMA weights: -np 2 against 1 process."""
    cfg = os.path.join(ctx.work, "finetune.yaml")
    with open(cfg, "w") as f:
        f.write(train_test.CONFIG.replace("STEPS", "30").replace("stage: ata", "stage: finetune\ninit: {ata: none, lpg: none}")
                .replace("log_every: 1}", "log_every: 1, scale_latents: true}")
                .replace("warmup: 10}", "warmup: 10, ema_decay: 0.99}"))
    one, two = os.path.join(ctx.work, "one"), os.path.join(ctx.work, "np2")
    ctx.run(*ctx.args(cfg, one), rc=0)
    p = ctx.run_mpi(2, *ctx.args(cfg, two)[:-1], rc=0)
    check("latent scale" in p.stderr and "autoencoder from " + os.path.abspath(two) in p.stderr,
          f"no lpg phase from the run's own ATA checkpoint: {p.stderr[-1500:]}")
    ref = metrics(one)
    check({m["phase"] for m in ref} == {"ata", "lpg"}, f"phases {sorted({m['phase'] for m in ref})}")
    worst, where = largest_difference(ref, metrics(two), "finetune -np 2")
    check(worst <= LOSS_BOUND, f"finetune -np 2: relative difference {worst:.3g} > {LOSS_BOUND} at {where}")
    print(f"finetune (ata, lpg with scale_latents and EMA) -np 2: largest relative difference {worst:.2e}")


@case
def same_ranks_twice_are_bit_identical(ctx):
    cfg = ctx.config(STEPS)
    runs = [os.path.join(ctx.work, f"np2-{i}") for i in range(2)]
    for run in runs:
        ctx.run_mpi(2, *ctx.args(cfg, run), rc=0)
    a, b = metrics(runs[0]), metrics(runs[1])
    check(len(a) == STEPS + STEPS // 20, f"{len(a)} metric lines")
    for i, (x, y) in enumerate(zip(a, b)):
        check(x == y, f"line {i} differs between two -np 2 runs:\n  {x}\n  {y}")
    check(final_model(runs[0]) == final_model(runs[1]), "the final model files differ between two -np 2 runs")


def interrupted(ctx, sig, n=3, steps=300):
    """An uninterrupted -np n run, and one whose rank 1 gets `sig` after a random checkpoint;
    returns (uninterrupted, interrupted run dir, the mpirun process, the checkpoint reached,
    seed)."""
    cfg = ctx.config(steps)
    full, cut = os.path.join(ctx.work, "full"), os.path.join(ctx.work, "cut")
    ctx.run_mpi(n, *ctx.args(cfg, full), rc=0)
    seed = int(os.environ.get("ROLD_TEST_SEED", time.time_ns() % 1000))
    rng = random.Random(seed)
    after = rng.randrange(10, steps // 2, 10)
    p = ctx.start_mpi(n, *ctx.args(cfg, cut))
    try:
        wait_until(lambda: latest_step(cut) >= after or p.poll() is not None, 120, f"checkpoint {after}")
        time.sleep(rng.uniform(0.0, 0.05))
        check(p.poll() is None, f"the job ended before rank 1 got the signal (seed {seed})")
        pids = rank_pids(p.pid)
        check(sorted(pids) == list(range(n)), f"ranks found under mpirun: {pids}")
        os.kill(pids[1], sig)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    for r, pid in pids.items():
        wait_until(lambda: not alive(pid), 30, f"rank {r} (pid {pid}) to end")
    return cfg, full, cut, p, out, err, seed


def resumed_equals_uninterrupted(ctx, cfg, full, cut, n, seed, what):
    r = ctx.run_mpi(n, *ctx.args(cfg, cut)[:-1], rc=0)
    check("resuming from" in r.stderr, f"the same command did not resume after {what}: {r.stderr[-1500:]}")
    ref, got = metrics(full), metrics(cut)
    check(len(got) == len(ref), f"{len(got)} metric lines after {what} and resume, {len(ref)} uninterrupted")
    for i, (a, b) in enumerate(zip(ref, got)):
        check(a == b, f"line {i} differs after {what} and resume (seed {seed}):\n  {a}\n  {b}")
    check(final_model(full) == final_model(cut), f"the final model differs after {what} and resume (seed {seed})")
    return r


@case
def sigterm_to_one_rank_stops_the_job_at_a_checkpoint(ctx):
    n = 3
    cfg, full, cut, p, out, err, seed = interrupted(ctx, signal.SIGTERM, n)
    check(p.returncode == 0, f"mpirun exited {p.returncode} after SIGTERM to rank 1, expected 0: {err[-2000:]}")
    step, state = stopped_at_checkpoint(cut, err)
    check(state["ranks"] == n, f"state.json does not record the ranks: {state}")
    check(not os.path.exists(os.path.join(cut, ".rold.lock")), "the lock was not released")
    resumed_equals_uninterrupted(ctx, cfg, full, cut, n, seed, "SIGTERM")
    print(f"rank 1 got SIGTERM; every rank stopped at checkpoint {step} (seed {seed}); resumed to the same bits")


@case
def sigkill_of_one_rank_fails_the_job_and_the_same_command_resumes(ctx):
    n = 2
    cfg, full, cut, p, out, err, seed = interrupted(ctx, signal.SIGKILL, n)
    check(p.returncode != 0, f"mpirun exited 0 after SIGKILL of rank 1: {err[-1500:]}")
    step = latest_step(cut)
    check(step >= 10, f"no checkpoint before the kill (seed {seed})")
    resumed_equals_uninterrupted(ctx, cfg, full, cut, n, seed, "SIGKILL of rank 1")
    print(f"rank 1 killed after checkpoint {step}; mpirun exited {p.returncode}; resumed to the same bits "
          f"(seed {seed})")


@case
def a_batch_smaller_than_the_ranks_ends_the_job_naming_the_rank(ctx):
    cfg = ctx.config(STEPS)
    run = os.path.join(ctx.work, "run")
    p = ctx.run_mpi(3, *ctx.args(cfg, run), "--set", "train.batch=2", timeout=120)
    check(p.returncode != 0, "mpirun exited 0 with a batch of 2 on 3 ranks")
    check(re.search(r"rank \d of 3: .*train\.batch 2 is smaller than the 3 ranks", p.stderr),
          f"the error does not name the rank and the batch: {p.stderr[-2000:]}")
    check(not os.path.exists(os.path.join(run, "metrics.jsonl")), "a refused job wrote metrics")


if __name__ == "__main__":
    sys.exit(harness.main("train_mpi_test",
                          lambda a: train_test.make_fixture(a.rold, os.path.join(a.work, "fixture")),
                          lambda a: MpiCtx(a.rold, a.work, a.case, a.mpirun),
                          options=(("--mpirun", ""),)))
