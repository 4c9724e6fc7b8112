#!/usr/bin/python3
"""`rold tsne` against scikit-learn's Barnes-Hut TSNE on the same latents, in the same run.

  tsne_vs_sklearn.py --rold BIN --latents latents.csv [--sizes 2000 10000] [--seeds 1 2 3]
                     [--threads 2] [--work DIR] [--json out.json]

Not run by ctest; needs python3 with numpy, scipy and scikit-learn (Debian: python3-sklearn).
For every size N it takes N rows of the CSV (all of them when N equals the row count, else a
fixed random subset; fewer rows than N is an error), and for every seed runs
  - `rold tsne SUBSET.csv --seed S --threads T` (time: the run_tsne seconds rold prints), and
  - sklearn.manifold.TSNE(method="barnes_hut", perplexity=30, n_iter=1000, init="random",
    learning_rate="auto", angle=0.5, n_jobs=T, random_state=S) (time: fit_transform),
one after the other on the same float32 points. sklearn's gradient threads come from OpenMP,
not n_jobs (n_jobs is only its kNN), so OMP_NUM_THREADS is set to T before numpy is loaded.

Both final embeddings are scored by ONE evaluator, written here in float64 and independent of
both programs' approximations: P as both optimise it (exact kNN with k = min(N - 1,
floor(3 * perplexity + 1)), per-point Gaussian bandwidth by bisection to the perplexity,
p_ij = (p_j|i + p_i|j) / sum), and Q exact over all N^2 pairs (in row blocks; O(N^2) is a
few seconds for N = 10000). Medians over the seeds are printed as a table.
"""
import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rold", required=True, help="the rold binary")
    ap.add_argument("--latents", required=True, help="latents.csv as written by `rold latents`")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 10000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--threads", type=int, default=2, help="threads for both")
    ap.add_argument("--perplexity", type=float, default=30.0)
    ap.add_argument("--work", help="directory for subsets and coordinates (default: a temp dir)")
    ap.add_argument("--json", help="also write every run and the medians here")
    return ap.parse_args()


def read_latents(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, rows = rows[0], [r for r in rows[1:] if r]
    first_z = header.index("z0")
    return header, rows, first_z


def write_subset(path, header, rows, first_z, z):
    # z as float32 printed with 9 significant digits: rold's strtof reads back these exact values.
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r, zr in zip(rows, z):
            w.writerow(r[:first_z] + ["%.9g" % v for v in zr])


def shared_p(x, perplexity):
    """Symmetric sparse P (scipy CSR) from exact kNN, as both t-SNEs define it, in float64."""
    import numpy as np
    import scipy.sparse as sp

    x = x.astype(np.float64)
    n = x.shape[0]
    k = min(n - 1, int(3.0 * perplexity + 1))
    sq = (x * x).sum(1)
    nn = np.empty((n, k), dtype=np.int64)
    d2 = np.empty((n, k))
    for lo in range(0, n, 1024):
        hi = min(n, lo + 1024)
        d = sq[lo:hi, None] + sq[None, :] - 2.0 * x[lo:hi] @ x.T
        d[np.arange(hi - lo), np.arange(lo, hi)] = np.inf
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        # Exact squared distances of the chosen neighbours (the Gram form above loses digits).
        nn[lo:hi] = part
        d2[lo:hi] = ((x[lo:hi, None, :] - x[part]) ** 2).sum(-1)
    d2 -= d2.min(1, keepdims=True)  # shift per row: same normalised p, no underflow
    target = np.log(perplexity)
    beta = np.ones(n)
    lo_b = np.zeros(n)
    hi_b = np.full(n, np.inf)
    for _ in range(200):
        p = np.exp(-d2 * beta[:, None])
        s = p.sum(1)
        h = np.log(s) + beta * (d2 * p).sum(1) / s
        active = np.abs(h - target) >= 1e-5
        if not active.any():
            break
        up = active & (h > target)
        down = active & ~(h > target)
        lo_b[up] = beta[up]
        beta[up] = np.where(np.isinf(hi_b[up]), beta[up] * 2.0, (beta[up] + hi_b[up]) / 2.0)
        hi_b[down] = beta[down]
        beta[down] = (beta[down] + lo_b[down]) / 2.0
    p = np.exp(-d2 * beta[:, None])
    p /= p.sum(1, keepdims=True)
    cond = sp.csr_matrix((p.ravel(), nn.ravel(), np.arange(0, n * k + 1, k)), shape=(n, n))
    joint = (cond + cond.T).tocsr()
    joint /= joint.sum()
    return joint


def exact_kl(joint, y):
    """KL(P || Q) with Q exact over all pairs: q_ij = (1 + |yi - yj|^2)^-1 / Z."""
    import numpy as np

    y = y.astype(np.float64)
    n = y.shape[0]
    z = 0.0
    for lo in range(0, n, 1024):
        hi = min(n, lo + 1024)
        dx = y[lo:hi, 0, None] - y[None, :, 0]
        dy = y[lo:hi, 1, None] - y[None, :, 1]
        z += (1.0 / (1.0 + dx * dx + dy * dy)).sum() - (hi - lo)  # minus the diagonal's ones
    coo = joint.tocoo()
    dist2 = ((y[coo.row] - y[coo.col]) ** 2).sum(1)
    return float((coo.data * np.log(coo.data * z * (1.0 + dist2))).sum())


def run_rold(rold, subset, work, n, seed, threads, perplexity):
    import numpy as np

    coords = os.path.join(work, "rold_%d_seed%d.csv" % (n, seed))
    cmd = [rold, "tsne", subset, "--out", os.path.join(work, "rold_%d_seed%d.png" % (n, seed)),
           "--coords", coords, "--seed", str(seed), "--threads", str(threads),
           "--perplexity", str(perplexity)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit("rold tsne failed (%d): %s\n%s" % (out.returncode, " ".join(cmd), out.stderr))
    m = re.search(r"KL ([-0-9.eE+]+), ([0-9.]+) s", out.stdout)
    if not m:
        sys.exit("cannot read KL and time from rold's output: %r" % out.stdout)
    y = np.loadtxt(coords, delimiter=",", skiprows=1, usecols=(0, 1))
    return y, float(m.group(2)), float(m.group(1))


def run_sklearn(x, seed, threads, perplexity):
    from sklearn.manifold import TSNE

    t = TSNE(n_components=2, method="barnes_hut", perplexity=perplexity, n_iter=1000, init="random",
             learning_rate="auto", n_jobs=threads, angle=0.5, random_state=seed)
    t0 = time.perf_counter()
    y = t.fit_transform(x)
    return y, time.perf_counter() - t0, float(t.kl_divergence_)


def main():
    args = parse_args()
    os.environ["OMP_NUM_THREADS"] = str(args.threads)  # before numpy / sklearn load OpenMP
    try:
        import numpy as np
        import scipy  # noqa: F401
        import sklearn
    except ImportError as e:
        sys.exit("tsne_vs_sklearn.py needs numpy, scipy and scikit-learn (Debian: apt-get install "
                 "python3-sklearn); run it with /usr/bin/python3: %s" % e)
    header, rows, first_z = read_latents(args.latents)
    z_all = np.array([[float(v) for v in r[first_z:]] for r in rows], dtype=np.float32)
    work = args.work or tempfile.mkdtemp(prefix="tsne-vs-sklearn-")
    os.makedirs(work, exist_ok=True)
    print("latents %s: %d rows, dim %d; sklearn %s, numpy %s; %d threads each; work %s"
          % (args.latents, len(rows), z_all.shape[1], sklearn.__version__, np.__version__, args.threads, work))
    runs, table = [], []
    for n in args.sizes:
        if n > len(rows):
            sys.exit("size %d needs %d rows, %s has %d" % (n, n, args.latents, len(rows)))
        pick = np.arange(len(rows)) if n == len(rows) else np.sort(
            np.random.default_rng(0).choice(len(rows), size=n, replace=False))
        x = z_all[pick]
        subset = os.path.join(work, "latents_%d.csv" % n)
        write_subset(subset, header, [rows[i] for i in pick], first_z, x)
        joint = shared_p(x, args.perplexity)
        for seed in args.seeds:
            y_r, t_r, kl_r_own = run_rold(args.rold, subset, work, n, seed, args.threads, args.perplexity)
            y_s, t_s, kl_s_own = run_sklearn(x, seed, args.threads, args.perplexity)
            r = {"n": n, "seed": seed, "rold_s": t_r, "sklearn_s": t_s, "kl_rold": exact_kl(joint, y_r),
                 "kl_sklearn": exact_kl(joint, y_s), "kl_rold_own": kl_r_own, "kl_sklearn_own": kl_s_own}
            runs.append(r)
            print("  N %5d seed %d: rold %6.2f s KL %.4f (own %.4f) | sklearn %6.2f s KL %.4f (own %.4f)"
                  % (n, seed, t_r, r["kl_rold"], kl_r_own, t_s, r["kl_sklearn"], kl_s_own), flush=True)
        mine = [r for r in runs if r["n"] == n]
        med = {key: statistics.median(r[key] for r in mine) for key in ("rold_s", "sklearn_s", "kl_rold", "kl_sklearn")}
        med["n"] = n
        med["speedup"] = statistics.median(r["sklearn_s"] / r["rold_s"] for r in mine)
        table.append(med)
    print("\nmedians over seeds %s (KL: shared evaluator, exact Q)" % " ".join(map(str, args.seeds)))
    print("%6s %9s %11s %9s %9s %11s" % ("N", "rold s", "sklearn s", "speed-up", "KL rold", "KL sklearn"))
    for m in table:
        print("%6d %9.2f %11.2f %8.1fx %9.4f %11.4f"
              % (m["n"], m["rold_s"], m["sklearn_s"], m["speedup"], m["kl_rold"], m["kl_sklearn"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"runs": runs, "medians": table, "threads": args.threads}, f, indent=1)


if __name__ == "__main__":
    main()
