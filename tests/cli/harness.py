"""What the end-to-end scripts of tests/cli share: case registration, checks, the driver.

Each script runs as its own process, so CASES holds that script's cases only.
"""
import argparse
import hashlib
import os
import shutil
import subprocess
import sys

CASES = {}


def case(fn):
    CASES[fn.__name__] = fn
    return fn


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)


def snapshot(root):
    """{relative path: sha256} of every file under root, to see that a command left it as it was."""
    out = {}
    for d, _, files in os.walk(root):
        for name in files:
            p = os.path.join(d, name)
            with open(p, "rb") as f:
                out[os.path.relpath(p, root)] = hashlib.sha256(f.read()).hexdigest()
    return out


def run_rold(rold, *args, rc=None, timeout=120):
    """`rold ARGS`, its output captured; with rc, a Failure unless it exits with rc."""
    p = subprocess.run([rold, *args], capture_output=True, text=True, timeout=timeout)
    if rc is not None:
        check(p.returncode == rc, f"`rold {' '.join(args)}` exited {p.returncode}, expected {rc}\n"
                                  f"stdout: {p.stdout[-2000:]}\nstderr: {p.stderr[-2000:]}")
    return p


def main(name, make_fixture, make_ctx, failures=(), options=()):
    """  NAME --rold BIN --work DIR [options] CASE   run one case (exit 0 = pass)
         NAME --rold BIN --work DIR --make-fixture   write the shared fixture
         NAME --list                                 print the case names
    make_fixture(args) and make_ctx(args) get the parsed arguments; options are extra
    (flag, default) pairs; exceptions of the failures types fail the case like Failure."""
    ap = argparse.ArgumentParser(prog=name)
    ap.add_argument("--rold")
    ap.add_argument("--work")
    for flag, default in options:
        ap.add_argument(flag, default=default)
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--make-fixture", action="store_true", help="write the shared fixture and exit")
    ap.add_argument("case", nargs="?")
    a = ap.parse_args()
    if a.list:
        print("\n".join(CASES))
        return 0
    if not a.rold or not a.work:
        ap.error("--rold and --work are required")
    try:
        if a.make_fixture:
            make_fixture(a)
            return 0
        if a.case not in CASES:
            print(f"{name}: unknown case {a.case!r}; cases: {', '.join(CASES)}", file=sys.stderr)
            return 2
        ctx = make_ctx(a)
        CASES[a.case](ctx)
    except (Failure, *failures) as e:
        print(f"FAIL {a.case or 'fixture'}: {e}", file=sys.stderr)
        return 1
    shutil.rmtree(ctx.work, ignore_errors=True)
    print(f"ok {a.case}")
    return 0


def rank_pids(mpirun_pid):
    """{rank: pid} of the rold processes mpirun started (its children, by their environment)."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != mpirun_pid:
                continue
            with open(f"/proc/{d}/environ", "rb") as f:
                env = dict(kv.split(b"=", 1) for kv in f.read().split(b"\0") if b"=" in kv)
            if b"OMPI_COMM_WORLD_RANK" in env:
                out[int(env[b"OMPI_COMM_WORLD_RANK"])] = int(d)
        except (OSError, ValueError, IndexError):
            continue
    return out
