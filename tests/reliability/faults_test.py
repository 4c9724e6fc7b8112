#!/usr/bin/env python3
"""Faults injected, nothing lost (issue 17 item 3): `rold ingest` and `rold train` killed with
SIGKILL at seeded random moments and at the named points of their write protocols
(ROLD_FAULT, shards/fault.h), then run again with the same command.

  faults_test.py --rold BIN --work DIR CASE     run one case (exit 0 = pass)
  faults_test.py --rold BIN --work DIR --make-fixture
  faults_test.py --list

ROLD_TEST_SEED fixes the seed of the random points (each case prints the seed it used);
ROLD_FAULT_KILLS the number of random kills of the ingest (20). The sources are the
independent TFDS datasets of tests/cli/ingest_test.py, made larger (60 shard files, one unit
each), and the tiny simulated corpus of tests/cli/train_test.py; their writers are imported,
not copied. SOURCE_DATE_EPOCH is set for every run, so that an interrupted and an
uninterrupted ingest can be compared byte for byte, manifest included.
"""
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "cli"))
import harness  # noqa: E402
import ingest_test  # noqa: E402  (its TFDS writer and registry)
import tfrecord_decode as td  # noqa: E402  (the independent CRC-32C)
import train_test  # noqa: E402  (its training fixture, config and metrics reader)
from harness import Failure, case, check, snapshot  # noqa: E402

harness.CASES.clear()  # the imported scripts' cases are theirs, not this script's

UNITS = 60             # TFDS shard files of the large source, one ingest unit each
EPISODES_PER_UNIT = 25
ENV = dict(os.environ, SOURCE_DATE_EPOCH="1798761600")  # 2027-01-01T00:00:00Z


def seed_of(default_tag):
    seed = int(os.environ.get("ROLD_TEST_SEED", time.time_ns() % 100000))
    print(f"{default_tag}: seed {seed} (ROLD_TEST_SEED={seed} repeats it)")
    return seed


class Ctx:
    def __init__(self, rold, work, name):
        self.rold = rold
        self.fixture = os.path.join(work, "fixture")
        self.work = os.path.join(work, name)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        if not os.path.exists(os.path.join(self.fixture, "ref", "manifest.json")):
            make_fixture(rold, self.fixture)
        self.input = os.path.join(self.fixture, "in")
        self.registry = os.path.join(self.fixture, "registry.yaml")
        self.ref = os.path.join(self.fixture, "ref")
        self.train_shards = os.path.join(self.fixture, "train", "shards")

    def ingest_args(self, out):
        return ["ingest", "--registry", self.registry, "--input", self.input, "--output", out, "--workers", "2",
                "--quiet"]

    def run(self, *args, rc=None, env=None, timeout=300):
        p = subprocess.run([self.rold, *args], capture_output=True, text=True, timeout=timeout, env=env or ENV)
        if rc is not None:
            check(p.returncode == rc, f"`rold {' '.join(args)}` exited {p.returncode}, expected {rc}\n"
                                      f"stdout: {p.stdout[-2000:]}\nstderr: {p.stderr[-2000:]}")
        return p

    def start(self, *args, env=None):
        return subprocess.Popen([self.rold, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                env=env or ENV)


def make_fixture(rold, where):
    """The large TFDS source, its registry, its uninterrupted ingest, and the training shards."""
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, "in"))
    # Episodes from 10 on: none of the NaN or short ones the small fixture drops on purpose.
    eps = [ingest_test.flat_episode(e) for e in range(10, 10 + UNITS * EPISODES_PER_UNIT)]
    shards = [eps[i:i + EPISODES_PER_UNIT] for i in range(0, len(eps), EPISODES_PER_UNIT)]
    ingest_test.write_dataset(os.path.join(tmp, "in"), ingest_test.FLAT, "0.1.0", ingest_test.FLAT_LEAVES,
                              {"train": shards}, 7)
    with open(os.path.join(tmp, "registry.yaml"), "w") as f:
        f.write(ingest_test.REGISTRY)
    train_test.make_fixture(rold, os.path.join(tmp, "train"))
    shutil.rmtree(where, ignore_errors=True)
    os.replace(tmp, where)
    # The reference at its final paths: the registry's and the input's paths are part of what
    # the manifest records.
    ref = os.path.join(where, "ref")
    args = ["ingest", "--registry", os.path.join(where, "registry.yaml"), "--input", os.path.join(where, "in"),
            "--output", ref + ".tmp", "--workers", "2", "--quiet"]
    p = subprocess.run([rold, *args], capture_output=True, text=True, timeout=300, env=ENV)
    check(p.returncode == 0, f"rold {' '.join(args)} exited {p.returncode}: {p.stderr[-2000:]}")
    os.replace(ref + ".tmp", ref)


# ---- what a killed ingest may leave --------------------------------------------------------------


def load_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def file_crc(path):
    with open(path, "rb") as f:
        return f"{td.crc32c(f.read()):08x}"


def check_manifest_names_whole_files(out, where):
    """Every file the manifest names exists with the recorded size and CRC-32C (shards and
    indexes), and the ingest state it names exists: no manifest names a partial shard."""
    path = os.path.join(out, "manifest.json")
    if not os.path.exists(path):
        return 0  # killed before the first commit: nothing is claimed
    m = load_json(path)
    named = 0
    for subset, info in m["subsets"].items():
        for sh in info.get("shards", []):
            for key, size_key, crc_key in (("file", "bytes", "crc32c"), ("index", "index_bytes", "index_crc32c")):
                p = os.path.join(out, sh[key])
                check(os.path.isfile(p), f"{where}: the manifest names {sh[key]}, which does not exist")
                check(os.path.getsize(p) == sh[size_key],
                      f"{where}: {sh[key]} has {os.path.getsize(p)} bytes, the manifest says {sh[size_key]}")
                check(file_crc(p) == sh[crc_key], f"{where}: {sh[key]} has CRC-32C {file_crc(p)}, "
                                                  f"the manifest says {sh[crc_key]}")
                named += 1
        state = info.get("sections", {}).get("ingest", {}).get("state")
        if state:
            check(os.path.isfile(os.path.join(out, state)), f"{where}: the manifest names {state}, which does not exist")
    return named


def units_done(out):
    try:
        m = load_json(os.path.join(out, "manifest.json"))
    except (OSError, ValueError):
        return 0
    return max((s.get("sections", {}).get("ingest", {}).get("units_done", 0) for s in m["subsets"].values()), default=0)


def compare_with_reference(ctx, out, where):
    """Byte-identical shards, indexes, manifest and ingest state; the same file list (no
    leftover .tmp); report.json holds this run's timings and is compared without them."""
    ref, got = snapshot(ctx.ref), snapshot(out)
    ref.pop("report.json"), got.pop("report.json", None)
    for name in [k for k in ref if k.startswith("ingest-state/")]:  # timings aside, the same state
        if got.get(name) != ref[name] and name in got:
            a, b = load_json(os.path.join(ctx.ref, name)), load_json(os.path.join(out, name))
            for st in (a, b):
                for sub in st["subsets"].values():
                    sub["counters"].pop("seconds", None)
            check(a == b, f"{where}: {name} differs from the uninterrupted ingest's beyond its timings")
            got[name] = ref[name]
    missing = sorted(set(ref) - set(got))
    extra = sorted(set(got) - set(ref))
    differ = sorted(k for k in set(ref) & set(got) if ref[k] != got[k])
    check(not missing and not extra and not differ,
          f"{where}: output differs from the uninterrupted ingest: missing {missing}, extra {extra}, differ {differ}")
    rep = load_json(os.path.join(out, "report.json"))
    ref_rep = load_json(os.path.join(ctx.ref, "report.json"))
    for r in (rep, ref_rep):  # the time spent, of every session
        for sub in r["subsets"].values():
            sub.pop("seconds", None)
    check(rep["complete"] and rep["subsets"] == ref_rep["subsets"] and
          rep["totals"]["episodes_out"] == ref_rep["totals"]["episodes_out"],
          f"{where}: report.json differs from the uninterrupted one")
    ctx.run("verify", out, rc=0)


def kill_and_reap(p):
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    err = p.stderr.read()
    p.stderr.close()
    return err


@case
def ingest_kill9_at_20_random_points_resumes_identically(ctx):
    """One output, killed again and again at seeded random points (a number of units
    committed, then a random delay of up to one unit's time), each kill checked to have landed
    in a running ingest; after each, the manifest names only whole files; then the same
    command finishes with the uninterrupted shard set, byte for byte."""
    kills = int(os.environ.get("ROLD_FAULT_KILLS", 20))
    rng = random.Random(seed_of("ingest kill -9"))
    # The points: distinct unit counts to wait for, ascending, leaving 8 units' margin at the
    # end so that the process is still running at every kill.
    span = range(0, UNITS - 8)
    targets = sorted(rng.sample(span, kills) if kills <= len(span) else rng.choices(span, k=kills))
    delays = [rng.uniform(0.0, 0.06) for _ in targets]
    out = os.path.join(ctx.work, "out")
    args = ctx.ingest_args(out)
    landed = []
    for k, (target, delay) in enumerate(zip(targets, delays)):
        p = ctx.start(*args)
        end = time.time() + 120
        while units_done(out) < target and p.poll() is None and time.time() < end:
            time.sleep(0.002)
        time.sleep(delay)
        if p.poll() is not None:  # (the message reads stderr, which waits for the end)
            raise Failure(f"kill {k + 1} (after {target} units + {delay * 1000:.0f} ms): the ingest had already "
                          f"exited {p.returncode}: {p.stderr.read()[-1500:]}")
        kill_and_reap(p)
        check(p.returncode == -signal.SIGKILL, f"kill {k + 1}: exit status {p.returncode}, expected SIGKILL")
        done = units_done(out)
        named = check_manifest_names_whole_files(out, f"after kill {k + 1}")
        landed.append((target, round(delay * 1000), done, named))
    check(units_done(out) < UNITS, "the ingest was complete before the last kill")
    r = ctx.run(*args, rc=0)
    compare_with_reference(ctx, out, f"after {kills} kills and a resume")
    print(f"{kills} kills, each (units waited for, delay ms, units committed, files the manifest named): {landed}")
    print(f"resumed: {r.stdout.strip().splitlines()[-2] if r.stdout.strip() else ''}; byte-identical to the reference")


# Every named point of the ingest's commit (shards/src/writer.cc, ingest/src/commit.cc), each
# hit at a seeded random pass: a shard renamed but its index missing, the index written but
# not yet in the manifest, the old manifest before the new one, the new manifest with the
# old state beside it, the new state with the old manifest.
INGEST_POINTS = ["shards.shard_committed", "shards.index_written", "shards.before_manifest",
                 "shards.manifest_written", "ingest.state_written", "ingest.manifest_written"]


@case
def ingest_kill9_inside_the_commit_resumes_identically(ctx):
    rng = random.Random(seed_of("ingest fault points"))
    out = os.path.join(ctx.work, "out")
    args = ctx.ingest_args(out)
    hits = []
    for point in INGEST_POINTS:
        n = rng.randrange(1, 8)  # the n-th pass of this (resumed) process
        p = ctx.start(*args, env=dict(ENV, ROLD_FAULT=f"{point}@{n}"))
        p.wait(timeout=300)
        err = p.stderr.read()
        p.stderr.close()
        check(p.returncode == -signal.SIGKILL,
              f"ROLD_FAULT={point}@{n}: exit status {p.returncode}, expected SIGKILL: {err[-1500:]}")
        check_manifest_names_whole_files(out, f"after the kill at {point}@{n}")
        hits.append((point, n, units_done(out)))
    ctx.run(*args, rc=0)
    compare_with_reference(ctx, out, "after the kills inside the commit")
    print(f"killed at (point, pass, units committed): {hits}; the resumed output is byte-identical")


# ---- training ------------------------------------------------------------------------------------


def train_args(ctx, cfg, run):
    return ["train", "--config", cfg, "--set", f"run={run}", "--set", f"data.shards={ctx.train_shards}", "--quiet"]


def train_config(ctx, steps):
    p = os.path.join(ctx.work, f"train-{steps}.yaml")
    with open(p, "w") as f:
        f.write(train_test.CONFIG.replace("STEPS", str(steps)))
    return p


def check_latest_loads(ctx, run, where):
    """The run's checkpoint that `latest` names passes its checks, or there is none yet; a
    partial one is never under a step-* name."""
    latest = train_test.latest_step(run)
    for name in os.listdir(run) if os.path.isdir(run) else []:
        if not name.startswith("step-"):
            continue
        d = os.path.join(run, name)
        state = load_json(os.path.join(d, "state.json"))
        for f, want in state["files"].items():
            p = os.path.join(d, f)
            check(os.path.getsize(p) == want["bytes"] and int(file_crc(p), 16) == want["crc32c"],
                  f"{where}: {p} is not the file its state.json records")
    return latest


def compare_losses(ref, run, where):
    got = train_test.metrics(run)
    check(len(got) == len(ref), f"{where}: {len(got)} metric lines, {len(ref)} uninterrupted")
    for i, (a, b) in enumerate(zip(ref, got)):
        check(a == b, f"{where}: metrics line {i} differs:\n  {a}\n  {b}")


def reference_run(ctx, steps):
    cfg = train_config(ctx, steps)
    full = os.path.join(ctx.work, "full")
    ctx.run(*train_args(ctx, cfg, full), rc=0)
    return cfg, full, train_test.metrics(full)


# The write protocol of a checkpoint (trainer/checkpoint_dir.h): an empty .tmp-step-N, its
# files without state.json, a complete .tmp-step-N, step-N under its name with the old
# pointers, best-<phase> new and latest old, latest new before the old checkpoints are pruned.
# best-ata first and at its first pass: it is written only when a validation improves on the
# best so far, which the fresh run's first validation (step 20) always does, and a resumed
# one's need not (ROLD_TEST_SEED=81201 once drew pass 3, and the run finished first).
CHECKPOINT_POINTS = ["checkpoint.pointer.best-ata", "checkpoint.begun", "checkpoint.files_written",
                     "checkpoint.state_written", "checkpoint.committed", "checkpoint.pointer.latest"]


@case
def train_kill9_inside_checkpoint_writing_gives_identical_losses(ctx):
    """One run directory killed at each point of the checkpoint protocol in turn (at a seeded
    random checkpoint of the resumed process), the latest checkpoint checked after each; the
    same command then ends with the uninterrupted run's metrics.jsonl, line for line."""
    steps = 200
    rng = random.Random(seed_of("train fault points"))
    cfg, full, ref = reference_run(ctx, steps)
    run = os.path.join(ctx.work, "cut")
    hits = []
    for point in CHECKPOINT_POINTS:
        n = 1 if point == "checkpoint.pointer.best-ata" else rng.randrange(1, 4)
        p = ctx.start(*train_args(ctx, cfg, run), env=dict(ENV, ROLD_FAULT=f"{point}@{n}"))
        p.wait(timeout=300)
        err = p.stderr.read()
        p.stderr.close()
        check(p.returncode == -signal.SIGKILL,
              f"ROLD_FAULT={point}@{n}: exit status {p.returncode}, expected SIGKILL: {err[-1500:]}")
        hits.append((point, n, check_latest_loads(ctx, run, f"after the kill at {point}@{n}")))
    r = ctx.run(*train_args(ctx, cfg, run)[:-1], rc=0)
    check("resuming from" in r.stderr, f"the re-run did not resume: {r.stderr[-1500:]}")
    compare_losses(ref, run, "after the kills inside checkpoint writing")
    print(f"killed at (point, pass, latest step after the kill): {hits}; {len(ref)} metric lines identical")


@case
def train_kill9_at_random_moments_gives_identical_losses(ctx):
    """One run directory killed at seeded random moments (after a random checkpoint, then a
    random delay: inside a step, a validation or a checkpoint write), each kill checked to have
    landed in a running process; the same command then ends with the uninterrupted losses."""
    steps = 300
    rng = random.Random(seed_of("train kill -9"))
    cfg, full, ref = reference_run(ctx, steps)
    run = os.path.join(ctx.work, "cut")
    targets = sorted(rng.sample(range(0, steps - 60, 10), 6))
    hits = []
    for target in targets:
        delay = rng.uniform(0.0, 0.08)
        p = ctx.start(*train_args(ctx, cfg, run))
        train_test.wait_until(lambda: train_test.latest_step(run) >= target or p.poll() is not None, 120,
                              f"checkpoint {target}")
        time.sleep(delay)
        if p.poll() is not None:
            raise Failure(f"the run ended before the kill after step {target}: {p.stderr.read()[-1500:]}")
        kill_and_reap(p)
        check(p.returncode == -signal.SIGKILL, f"exit status {p.returncode}, expected SIGKILL")
        hits.append((target, round(delay * 1000), check_latest_loads(ctx, run, f"after the kill near {target}")))
    ctx.run(*train_args(ctx, cfg, run), rc=0)
    compare_losses(ref, run, "after the random kills")
    print(f"killed at (checkpoint waited for, delay ms, latest after the kill): {hits}; "
          f"{len(ref)} metric lines identical")


# ---- disk full and read-only output -------------------------------------------------------------------
# Disk full: RLIMIT_FSIZE on the child (SIGXFSZ ignored, so that a write past the limit fails
# with EFBIG as on a full disk, instead of killing the process). Read-only: the output
# directory bind-mounted read-only in a mount namespace of the child's own (unshare -m; EROFS,
# which root cannot bypass, unlike file modes); where that is not permitted, the child runs
# as the unprivileged user nobody (EACCES on a directory of root's).

def fsize_limit(limit):
    import resource

    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def read_only_how():
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount --bind -o ro / / 2>/dev/null && echo ok"],
                           capture_output=True, text=True)
    return "mount" if probe.returncode == 0 and "ok" in probe.stdout else "nobody"


def run_read_only(ctx, directory, args, how):
    if how == "mount":
        cmd = ["unshare", "-m", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"', directory, ctx.rold, *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)

    def nobody():
        os.setgid(65534)
        os.setuid(65534)
    return subprocess.run([ctx.rold, *args], capture_output=True, text=True, timeout=300, env=ENV, preexec_fn=nobody)


def data_snapshot(d):
    """snapshot() of a directory but its lock file (the holder's bookkeeping: a killed
    process leaves it, the next one takes it over and removes it, docs/ingest.md)."""
    snap = snapshot(d)
    snap.pop(".rold.lock", None)
    return snap


def expect_io_error(p, where, names, what):
    err = p.stderr.strip()
    check(p.returncode == 3, f"{where}: exit {p.returncode}, expected 3 (I/O error): {err[-1500:]}")
    check(names in err and what in err, f"{where}: the error does not name {names!r} and say {what!r}: {err[-1500:]}")
    return err.splitlines()[-1]


def partial_ingest(ctx, units=20):
    """An ingest of the large source killed right after its units-th commit."""
    out = os.path.join(ctx.work, "out")
    p = ctx.start(*ctx.ingest_args(out), env=dict(ENV, ROLD_FAULT=f"ingest.manifest_written@{units}"))
    p.wait(timeout=300)
    p.stderr.close()
    check(p.returncode == -signal.SIGKILL, f"the partial ingest exited {p.returncode}")
    check(units_done(out) == units, f"the partial ingest committed {units_done(out)} units, expected {units}")
    return out


@case
def ingest_disk_full_exits_3_keeps_the_committed_units_and_resumes(ctx):
    out = partial_ingest(ctx)
    before = data_snapshot(out)
    limit = 64 * 1024  # below one shard file (about 140 KB): the next unit's shard cannot be written
    p = subprocess.run([ctx.rold, *ctx.ingest_args(out)], capture_output=True, text=True, timeout=300, env=ENV,
                       preexec_fn=fsize_limit(limit))
    line = expect_io_error(p, "ingest on a full disk", out + "/", "File too large")
    after = data_snapshot(out)
    check(after == before, f"the failed ingest changed {sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))}")
    check_manifest_names_whole_files(out, "after the disk-full failure")
    ctx.run(*ctx.ingest_args(out), rc=0)
    compare_with_reference(ctx, out, "after disk full and a resume")
    print(f"disk full (RLIMIT_FSIZE {limit}): {line}; the 20 committed units intact; resumed byte-identical")


@case
def ingest_read_only_output_exits_3_and_resumes(ctx):
    out = partial_ingest(ctx)
    before = data_snapshot(out)
    how = read_only_how()
    p = run_read_only(ctx, out, ctx.ingest_args(out), how)
    line = expect_io_error(p, f"ingest into a read-only output ({how})", out + "/",
                           "Read-only file system" if how == "mount" else "Permission denied")
    check(data_snapshot(out) == before, "the refused ingest changed its output")
    ctx.run(*ctx.ingest_args(out), rc=0)
    compare_with_reference(ctx, out, "after the read-only output and a resume")
    print(f"read-only output ({'read-only bind mount, unshare -m' if how == 'mount' else 'as nobody'}): {line}")


def partial_run(ctx, cfg, run, checkpoints=5):
    p = ctx.start(*train_args(ctx, cfg, run), env=dict(ENV, ROLD_FAULT=f"checkpoint.pointer.latest@{checkpoints}"))
    p.wait(timeout=300)
    p.stderr.close()
    check(p.returncode == -signal.SIGKILL, f"the partial run exited {p.returncode}")
    return train_test.latest_step(run)


@case
def train_disk_full_at_a_checkpoint_exits_3_and_resumes(ctx):
    cfg, full, ref = reference_run(ctx, 200)
    run = os.path.join(ctx.work, "cut")
    latest = partial_run(ctx, cfg, run)
    limit = 256 * 1024  # below model.safetensors (about 780 KB), above metrics.jsonl
    p = subprocess.run([ctx.rold, *train_args(ctx, cfg, run)], capture_output=True, text=True, timeout=300, env=ENV,
                       preexec_fn=fsize_limit(limit))
    line = expect_io_error(p, "training on a full disk", run + "/", "File too large")
    check(check_latest_loads(ctx, run, "after the disk-full failure") == latest,
          f"latest moved from step {latest} after the failed checkpoint")
    ctx.run(*train_args(ctx, cfg, run), rc=0)
    compare_losses(ref, run, "after disk full and a resume")
    print(f"disk full (RLIMIT_FSIZE {limit}): {line}; step {latest} still the latest checkpoint; "
          f"{len(ref)} metric lines identical after the resume")


@case
def train_read_only_run_directory_exits_3_and_resumes(ctx):
    cfg, full, ref = reference_run(ctx, 200)
    run = os.path.join(ctx.work, "cut")
    latest = partial_run(ctx, cfg, run)
    before = data_snapshot(run)
    how = read_only_how()
    p = run_read_only(ctx, run, train_args(ctx, cfg, run), how)
    line = expect_io_error(p, f"training in a read-only run directory ({how})", run + "/",
                           "Read-only file system" if how == "mount" else "Permission denied")
    check(data_snapshot(run) == before, "the refused run changed its directory")
    check(check_latest_loads(ctx, run, "after the read-only refusal") == latest, "latest moved")
    ctx.run(*train_args(ctx, cfg, run), rc=0)
    compare_losses(ref, run, "after the read-only run directory and a resume")
    print(f"read-only run directory ({how}): {line}")


class Server:
    """`rold serve` of a checkpoint root on a private domain and partition."""

    def __init__(self, ctx, root):
        self.dds = ["--domain", str(100 + os.getpid() % 120), "--partition", f"rold-faults-{os.getpid()}"]
        self.log = open(os.path.join(ctx.work, "serve.log"), "w+")
        self.p = subprocess.Popen([ctx.rold, "serve", "--checkpoints", root, *self.dds], stdout=self.log,
                                  stderr=subprocess.STDOUT, env=ENV)
        end = time.time() + 60
        while time.time() < end and self.p.poll() is None:
            with open(self.log.name) as f:
                if "serving" in f.read():
                    return
            time.sleep(0.05)
        raise Failure(f"rold serve did not start: {open(self.log.name).read()[-1500:]}")

    def stop(self):
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.log.close()


def served_checkpoint(ctx):
    """A tiny trained run under <work>/served: (root, checkpoint id, model file)."""
    cfg = train_config(ctx, 10)
    root = os.path.join(ctx.work, "served")
    ctx.run(*train_args(ctx, cfg, os.path.join(root, "r")), rc=0)
    name = open(os.path.join(root, "r", "latest")).read().strip()
    return root, f"r/{name}", os.path.join(root, "r", name, "model.safetensors")


def fetch_args(server, cid, out):
    return ["query", "fetch", cid, "--out", out, "--file", "model.safetensors", *server.dds, "--timeout-ms", "20000"]


def fetch_whole(ctx, server, cid, model, out, what):
    """The same fetch without the fault: it must complete with the served file, byte for byte."""
    r = ctx.run(*fetch_args(server, cid, out), rc=0, timeout=120)
    with open(model, "rb") as a, open(os.path.join(out, "model.safetensors"), "rb") as b:
        check(a.read() == b.read(), f"{what}: the fetched file differs from the served one")
    return r


@case
def query_fetch_disk_full_exits_3_and_resumes(ctx):
    root, cid, model = served_checkpoint(ctx)
    server = Server(ctx, root)
    try:
        out = os.path.join(ctx.work, "fetched")
        limit = 256 * 1024
        p = subprocess.run([ctx.rold, *fetch_args(server, cid, out)], capture_output=True, text=True, timeout=120,
                           env=ENV, preexec_fn=fsize_limit(limit))
        line = expect_io_error(p, "fetch onto a full disk", out + "/", "File too large")
        part = os.path.join(out, "model.safetensors.part")
        check(not os.path.exists(os.path.join(out, "model.safetensors")), "a partial model.safetensors was written")
        kept = os.path.getsize(part) if os.path.exists(part) else 0
        r = fetch_whole(ctx, server, cid, model, out, "after the disk-full failure")
    finally:
        server.stop()
    print(f"fetch on a full disk (RLIMIT_FSIZE {limit}): {line}; {kept} bytes kept in .part; "
          f"then: {r.stdout.strip()}")


@case
def query_fetch_into_a_read_only_directory_exits_3(ctx):
    root, cid, model = served_checkpoint(ctx)
    server = Server(ctx, root)
    try:
        out = os.path.join(ctx.work, "fetched")
        os.makedirs(out)
        how = read_only_how()
        p = run_read_only(ctx, out, fetch_args(server, cid, out), how)
        line = expect_io_error(p, f"fetch into a read-only directory ({how})", out + "/",
                               "Read-only file system" if how == "mount" else "Permission denied")
        check(os.listdir(out) == [], f"the refused fetch left {os.listdir(out)}")
        fetch_whole(ctx, server, cid, model, out, "after the read-only refusal")
    finally:
        server.stop()
    print(f"fetch into a read-only directory ({how}): {line}")


# ---- files changed under a running reader -------------------------------------------------------------

def record_offsets(path):
    """The offsets of the TFRecord records of a file (framing of formats.md 1)."""
    import struct
    out, off = [], 0
    with open(path, "rb") as f:
        data = f.read()
    while off + 12 <= len(data):
        (n,) = struct.unpack("<Q", data[off:off + 8])
        out.append((off, n))
        off += 12 + n + 4
    return out


@case
def training_on_shards_that_change_under_it_stops_naming_the_file(ctx):
    """A shard set copied, a long run started on it, and after its first checkpoint one byte
    flipped in every record of one shard file: the run must stop with an error naming that
    file (the reader checks each record against its checksums and the index), not train on
    the changed bytes."""
    shards = os.path.join(ctx.work, "shards")
    shutil.copytree(ctx.train_shards, shards)
    manifest = load_json(os.path.join(shards, "manifest.json"))
    subset, info = max(manifest["subsets"].items(), key=lambda kv: kv[1]["episodes"])
    victim = os.path.join(shards, info["shards"][0]["file"])
    cfg = train_config(ctx, 100000)
    run = os.path.join(ctx.work, "run")
    args = ["train", "--config", cfg, "--set", f"run={run}", "--set", f"data.shards={shards}"]
    p = subprocess.Popen([ctx.rold, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        train_test.wait_until(lambda: train_test.latest_step(run) >= 10 or p.poll() is not None, 120,
                              "the first checkpoint")
        check(p.poll() is None, "the run ended by itself")
        before = train_test.latest_step(run)
        with open(victim, "r+b") as f:
            for off, n in record_offsets(victim):
                f.seek(off + 12 + n // 2)
                b = f.read(1)[0]
                f.seek(off + 12 + n // 2)
                f.write(bytes([b ^ 0x10]))
        t0 = time.time()
        _, err = p.communicate(timeout=300)
        took = time.time() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    check(p.returncode == 2, f"the run exited {p.returncode} after its shard changed, expected 2 (data error): "
                             f"{err[-1500:]}")
    line = [x for x in err.strip().splitlines() if victim in x]
    check(line and "checksum" in line[-1], f"the error does not name {victim} and its checksum: {err[-1500:]}")
    check_latest_loads(ctx, run, "after the stop")
    print(f"shard changed after step {before}; the run stopped {took:.1f} s later: {line[-1]}")


@case
def served_checkpoint_corrupted_in_place_is_not_served(ctx):
    """`rold serve` of a checkpoint; its model file then damaged in place (one byte, same
    size): a fetch gets an error, never the changed bytes, and the serve log names the file."""
    root, cid, model = served_checkpoint(ctx)
    server = Server(ctx, root)
    try:
        out = os.path.join(ctx.work, "fetched")
        ctx.run(*fetch_args(server, cid, out), rc=0, timeout=120)  # served while intact
        os.remove(os.path.join(out, "model.safetensors"))
        with open(model, "r+b") as f:
            f.seek(5000)
            b = f.read(1)[0]
            f.seek(5000)
            f.write(bytes([b ^ 1]))
        p = ctx.run(*fetch_args(server, cid, out), timeout=120)
        check(p.returncode != 0, f"the damaged checkpoint was fetched: {p.stdout}")
        check(not os.path.exists(os.path.join(out, "model.safetensors")), "a damaged model.safetensors was written")
        err = p.stderr.strip()
        named = model in err or f"'{cid}'" in err
        check(named, f"the fetch error names neither the file nor the checkpoint: {err[-1500:]}")
        end = time.time() + 30
        while time.time() < end and model not in open(server.log.name).read():
            time.sleep(0.1)
        log = [x for x in open(server.log.name).read().splitlines() if model in x]
        check(log, f"the serve log never names {model}: {open(server.log.name).read()[-1500:]}")
    finally:
        server.stop()
    print(f"fetch of the damaged checkpoint: exit {p.returncode}: {err.splitlines()[-1]}; serve log: {log[-1]}")


if __name__ == "__main__":
    sys.exit(harness.main("faults_test.py", lambda a: make_fixture(a.rold, os.path.join(a.work, "fixture")),
                          lambda a: Ctx(a.rold, a.work, a.case)))
