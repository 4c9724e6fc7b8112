#!/usr/bin/env python3
"""Partitioned `rold ingest` under mpirun on this machine (ctest label mpi).

  ingest_mpi_test.py --rold BIN --work DIR --mpirun "mpirun --oversubscribe ..." CASE
  ingest_mpi_test.py --rold BIN --work DIR --mpirun "..." --make-fixture
  ingest_mpi_test.py --list

The input is the simulated OXE corpus of `rold sim generate --preset tiny --episodes 4` (TFDS
layout, the tools/sim writer: 24 subsets, one unit each), ingested once by one process: the
reference. An N-rank ingest of the same
input into another output must give the same shard set: every .tfrecord and .index file
under the same name with the same bytes (the ranks write each unit's shards under the
unit's own names and rank 0 renames them in unit order, so boundaries and names are a
one-process ingest's), the same manifest but for created_at and its seal, and the same
statistics (sketches included) in the resume state. A job one of whose ranks is killed by
SIGKILL fails, leaves no manifest, and the same command then completes with that result.
"""
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "cli"))
import harness  # noqa: E402
from harness import Failure, case, check, rank_pids, snapshot  # noqa: E402


class Ctx:
    def __init__(self, rold, work, name, mpirun):
        check(mpirun, "--mpirun is required")
        self.rold = rold
        self.mpirun = shlex.split(mpirun)
        self.fixture = os.path.join(work, "fixture")
        self.work = os.path.join(work, name)
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(self.work)
        if not os.path.exists(os.path.join(self.fixture, "one", "manifest.json")):
            make_fixture(rold, self.fixture)
        self.sim = os.path.join(self.fixture, "sim")
        self.one = os.path.join(self.fixture, "one")

    def ingest_args(self, out):
        return ["ingest", "--registry", os.path.join(self.sim, "registry.yaml"), "--input", self.sim,
                "--output", out, "--workers", "1", "--quiet"]

    def mpi(self, n, *args):
        return [*self.mpirun, "-np", str(n), self.rold, *args]

    def run_mpi(self, n, *args, rc=None, timeout=600):
        p = subprocess.run(self.mpi(n, *args), capture_output=True, text=True, timeout=timeout)
        if rc is not None:
            check(p.returncode == rc, f"mpirun -np {n} rold {' '.join(args)} exited {p.returncode}, expected {rc}\n"
                                      f"stdout: {p.stdout[-2000:]}\nstderr: {p.stderr[-3000:]}")
        return p


def make_fixture(rold, where):
    """The simulated corpus and its one-process ingest (the reference)."""
    tmp = where + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    sim = os.path.join(where, "sim")  # its final place: the ingest fingerprint names the input's files
    shutil.rmtree(where, ignore_errors=True)
    os.makedirs(where)
    for args in (["sim", "generate", "--preset", "tiny", "--episodes", "4", "--output", sim, "--workers", "2"],
                 ["ingest", "--registry", os.path.join(sim, "registry.yaml"), "--input", sim,
                  "--output", os.path.join(tmp, "one"), "--workers", "1", "--quiet"]):
        p = subprocess.run([rold, *args], capture_output=True, text=True, timeout=600)
        check(p.returncode == 0, f"rold {' '.join(args)} exited {p.returncode}: {p.stderr[-2000:]}")
    os.replace(os.path.join(tmp, "one"), os.path.join(where, "one"))
    shutil.rmtree(tmp)


def load(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def shard_files(out):
    return {k: v for k, v in snapshot(out).items() if k.endswith((".tfrecord", ".index"))}


def state_of(out):
    m = load(os.path.join(out, "manifest.json"))
    rel = next(iter(m["subsets"].values()))["sections"]["ingest"]["state"]
    st = load(os.path.join(out, rel))
    for s in st["subsets"].values():
        s["counters"].pop("seconds", None)  # the time a unit took
    return st


def check_same_set(ctx, out, what):
    """out is the reference's shard set (docstring above)."""
    ref, got = shard_files(ctx.one), shard_files(out)
    check(sorted(got) == sorted(ref), f"{what}: other shard files:\n  {sorted(set(got) ^ set(ref))[:10]}")
    differ = [k for k in ref if ref[k] != got[k]]
    check(differ == [], f"{what}: {len(differ)} shard files differ from the one-process ingest's: {differ[:5]}")
    a, b = load(os.path.join(ctx.one, "manifest.json")), load(os.path.join(out, "manifest.json"))
    for m in (a, b):
        m.pop("created_at")
        m.pop("manifest_crc32c")
    check(a == b, f"{what}: the manifests differ beyond created_at")
    check(state_of(out) == state_of(ctx.one), f"{what}: the statistics or counts differ")
    check(not os.path.exists(os.path.join(out, "ingest-state", "units")), f"{what}: the unit records were left")
    p = harness.run_rold(ctx.rold, "verify", out)
    check(p.returncode == 0, f"{what}: rold verify exited {p.returncode}: {p.stdout[-1000:]}")


@case
def ranks_give_the_one_process_shard_set(ctx):
    """-np 2 and -np 3 against one process; -np 1 is the one-process path itself."""
    units = load(os.path.join(ctx.one, "report.json"))["units_total"]
    check(units > 3, f"the input has too few units ({units}) to spread over 3 ranks")
    for n in (1, 2, 3):
        out = os.path.join(ctx.work, f"np{n}")
        p = ctx.run_mpi(n, *ctx.ingest_args(out), rc=0)
        check(p.stdout.count("report: ") == 1, f"-np {n}: one summary expected (rank 0's): {p.stdout[-1500:]}")
        check_same_set(ctx, out, f"-np {n}")
        report = load(os.path.join(out, "report.json"))
        check(report.get("ranks", 1) == n, f"-np {n}: the report says {report.get('ranks')} ranks")
        check(not os.path.exists(os.path.join(out, ".rold.lock")), f"-np {n}: the lock file was left")
    # Run again, the job is finished: nothing is written.
    out = os.path.join(ctx.work, "np2")
    before = snapshot(out)
    ctx.run_mpi(2, *ctx.ingest_args(out), rc=0)
    check(snapshot(out) == before, "a finished partitioned ingest run again changed its output")


def records(out):
    d = os.path.join(out, "ingest-state", "units")
    try:
        return [f for f in os.listdir(d) if f.endswith(".json")]
    except OSError:
        return []


@case
def killed_rank_fails_the_job_and_the_same_command_resumes(ctx):
    """SIGKILL of rank 1 (then of rank 0) once a few units are recorded: the job fails, no
    manifest; the same command completes with the one-process shard set."""
    out = os.path.join(ctx.work, "killed")
    total = load(os.path.join(ctx.one, "report.json"))["units_total"]
    for victim in (1, 0):
        p = subprocess.Popen(ctx.mpi(3, *ctx.ingest_args(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        end = time.time() + 300
        before, pids = len(records(out)), {}
        while time.time() < end and p.poll() is None and len(pids) < 3:  # the ranks, before they write
            pids = rank_pids(p.pid)
            time.sleep(0.005)
        while time.time() < end and p.poll() is None and len(records(out)) <= before:
            time.sleep(0.002)
        if p.poll() is not None or victim not in pids:  # (the message must not wait for the job before)
            raise Failure(f"the job ended before rank {victim} could be killed (ranks seen {pids}): "
                          f"{p.communicate()[1][-1500:]}")
        os.kill(pids[victim], signal.SIGKILL)
        _, err = p.communicate(timeout=120)
        check(p.returncode != 0, f"the job exited 0 although rank {victim} was killed")
        check(not os.path.exists(os.path.join(out, "manifest.json")),
              f"killing rank {victim} left a manifest (it would name a partial set)")
        done = len(records(out))
        # rank 1 dies among the units; rank 0, on the resumed job's few remaining units, may die
        # after the last unit record and before the manifest (its commit), which is mid-run too
        check(0 < done < total or (victim == 0 and done == total),
              f"{done} of {total} unit records after killing rank {victim}")
        print(f"rank {victim} killed: the job exited {p.returncode}, {done} of {total} units recorded, no manifest")
    ctx.run_mpi(3, *ctx.ingest_args(out), rc=0)
    check_same_set(ctx, out, "resumed after SIGKILL")


if __name__ == "__main__":
    sys.exit(harness.main("ingest_mpi_test.py", lambda a: make_fixture(a.rold, os.path.join(a.work, "fixture")),
                          lambda a: Ctx(a.rold, a.work, a.case, a.mpirun), options=[("--mpirun", "")]))
