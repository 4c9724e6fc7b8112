#!/usr/bin/python3
"""PyTorch timing of the training step `rold bench train` measures, so the two can be quoted
side by side from one run on the same machine:
  /usr/bin/python3 tests/bench/torch_train_bench.py [--threads 2] [--runs 20] \
      [--configs KIND:PRESET:BATCH ...] [--rold build/tools/rold]
Without --rold it times the PyTorch step of each configuration. With --rold PATH it runs, per
configuration, `PATH bench train --preset P --kind K --batch B --steps RUNS` and then the
PyTorch step, and prints a table (rold samples/s, torch samples/s, rold/torch) and, for every
preset and batch timed for both dp and lpg, the dp/lpg step-time ratio of each side.
Default configurations: ata:paper:512 lpg:paper:512 ata:tiny:256 lpg:tiny:256 dp:paper:32
lpg:paper:32.

The modules are the reference implementations of tests/trainer/fixtures/make_fixtures.py with
the configuration of ModelConfig::preset_config (trainer/src/models.cc), and the step is that
of bench_train (tools/bench/src/model.cc) with the StepOptions defaults (trainer/include/rold/
trainer/train.h, optim.h):
  zero grads; train-mode forward (dropout 0.1) of the kind's loss on a fixed random batch
    (inputs normal * 0.5, t[b] = (37 b) % 1000, as model.cc's Batch), backward;
    ata: mse(decode(mean + exp(logvar / 2) noise), actions) + 0.01 KL
    lpg: mse(eps_pred(sqrt(ab) z + sqrt(1 - ab) eps, t), eps) on the given z (frozen ATA unused)
    dp:  the same noise mse on the action chunk;
  global gradient-norm clipping to 1.0; AdamW (betas 0.9 / 0.999, eps 1e-8, weight decay 0,
  i.e. plain Adam) at the rate of rold's schedule (linear warm-up over 10 steps to 1e-4, cosine
  to 0 at 100000). The reported figure is the median of `runs` wall-time step timings after
  3 warm-up steps (the upper median for even counts, as rold's median_ms).
Both sides run without OPENBLAS_CORETYPE (this script re-executes itself without it, before
loading torch, and removes it from rold's environment). Other variables pass through to both,
e.g. OMP_WAIT_POLICY=PASSIVE, which keeps torch's OpenMP workers from spinning against
OpenBLAS's own threads (Debian's torch: OpenMP + OpenBLAS pthreads); the header prints it.
Timings need a quiet machine: torch's OpenMP loops slow down many-fold when the cores are busy.
"""
import os
import sys

if "OPENBLAS_CORETYPE" in os.environ:  # must happen before libopenblas is loaded by torch
    os.environ.pop("OPENBLAS_CORETYPE")
    os.execv(sys.executable, [sys.executable] + sys.argv)

import argparse  # noqa: E402
import gc  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402

import torch  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_reference import PRESETS, config, mf, timings_ms  # noqa: E402

KINDS = {"ata": mf.DownsampleCVAE, "lpg": mf.DownsampleObsLDM, "dp": mf.DiffusionPolicy}
DEFAULT_CONFIGS = ["ata:paper:512", "lpg:paper:512", "ata:tiny:256", "lpg:tiny:256",
                   "dp:paper:32", "lpg:paper:32"]
# StepOptions defaults, with bench_train's warm-up of 10 steps.
PEAK_LR, MIN_LR, WARMUP, TOTAL, CLIP_NORM = 1e-4, 0.0, 10, 100000, 1.0


def cosine_lr(step, warmup=WARMUP, total=TOTAL, peak=PEAK_LR, min_lr=MIN_LR):
    if warmup > 0 and step < warmup:
        return peak * step / warmup
    if total <= warmup:
        return peak
    p = min(max((step - warmup) / (total - warmup), 0.0), 1.0)
    return min_lr + 0.5 * (peak - min_lr) * (1.0 + math.cos(math.pi * p))


def median_ms(runs, f):
    t = timings_ms(runs, f)
    return sorted(t)[len(t) // 2]  # the upper median, as rold's


def batch(c, B):
    """model.cc's Batch (tools/bench): every input normal * 0.5, t[b] = (37 b) % 1000."""
    g = torch.Generator().manual_seed(1)

    def r(*shape):
        return torch.randn(*shape, generator=g) * 0.5

    x = dict(actions=r(B, c["h"], c["A"]), img=r(B, c["n_img"], c["F"]),
             state=r(B, c["S"]) if c["S"] > 0 else None, lang=r(B, c["T"]), noise=r(B, c["dz"]),
             z=r(B, c["dz"]), eps=r(B, c["dz"]), eps_act=r(B, c["h"], c["A"]),
             t=torch.tensor([float((b * 37) % 1000) for b in range(B)]))
    x["mask"] = torch.ones_like(x["actions"])  # rold: mask nullptr, every dimension real
    x["ab"] = mf.alphas_cumprod()[x["t"].long()].to(torch.float32)[:, None]
    return x


def torch_train(kind, preset, B, runs):
    """(trainable parameters, ms per step) of one PyTorch training step."""
    c = config(kind, preset)
    torch.manual_seed(1)
    m = KINDS[kind](c).train()
    params = [p for p in m.parameters() if p.requires_grad]  # the LPG's autoencoder is frozen
    n_params = sum(p.numel() for p in params)
    opt = torch.optim.AdamW(params, lr=PEAK_LR, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
    x = batch(c, B)
    ab = x["ab"]

    def loss():
        if kind == "ata":
            return m.loss(x["actions"], x["mask"], x["img"], x["state"], x["noise"])
        if kind == "lpg":
            z_t = ab.sqrt() * x["z"] + (1 - ab).sqrt() * x["eps"]
            return ((m(z_t, x["t"], x["img"], x["state"], x["lang"]) - x["eps"]) ** 2).mean()
        a = ab[:, :, None]
        x_t = a.sqrt() * x["actions"] + (1 - a).sqrt() * x["eps_act"]
        return ((m(x_t, x["t"], x["img"], x["state"], x["lang"]) - x["eps_act"]) ** 2).mean()

    steps = [0]

    def step():
        opt.zero_grad(set_to_none=True)
        loss().backward()
        torch.nn.utils.clip_grad_norm_(params, CLIP_NORM)
        steps[0] += 1  # rold: step s uses the rate of s + 1 so the first step moves
        for group in opt.param_groups:
            group["lr"] = cosine_lr(steps[0])
        opt.step()

    return n_params, median_ms(runs, step)


ROLD_HEAD = re.compile(r"rold bench train: (\w+) (\w+), batch (\d+), median of (\d+) runs")
ROLD_PARAMS = re.compile(r"^\s*(\d+) trainable parameters", re.M)
ROLD_STEP = re.compile(r"([\d.]+) ms per step,\s*([\d.]+) samples/s")


def rold_train(rold, kind, preset, B, runs):
    """(trainable parameters, ms per step, samples/s) from `rold bench train`."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    cmd = [rold, "bench", "train", "--preset", preset, "--kind", kind, "--batch", str(B),
           "--steps", str(runs)]
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sys.stdout.write(p.stdout)
    head, n, s = ROLD_HEAD.search(p.stdout), ROLD_PARAMS.search(p.stdout), ROLD_STEP.search(p.stdout)
    if p.returncode != 0 or not (head and n and s):
        sys.exit(f"{' '.join(cmd)}: exit {p.returncode}, unexpected output")
    if head.groups() != (kind, preset, str(B), str(runs)):
        sys.exit(f"{' '.join(cmd)}: output is for {head.groups()}")
    return int(n.group(1)), float(s.group(1)), float(s.group(2))


def parse_config(s):
    try:
        kind, preset, b = s.split(":")
        B = int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{s}' is not KIND:PRESET:BATCH")
    if kind not in KINDS or preset not in PRESETS or B < 1:
        raise argparse.ArgumentTypeError(
            f"'{s}': kind in {sorted(KINDS)}, preset in {sorted(PRESETS)}, batch >= 1")
    return kind, preset, B


def main():
    ap = argparse.ArgumentParser(
        description="PyTorch timing of the `rold bench train` step, optionally side by side with rold.")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    ap.add_argument("--runs", type=int, default=20, help="timed steps per figure (both sides)")
    ap.add_argument("--configs", nargs="+", type=parse_config, metavar="KIND:PRESET:BATCH",
                    default=[parse_config(s) for s in DEFAULT_CONFIGS])
    ap.add_argument("--rold", metavar="PATH", help="rold binary: also run `rold bench train`")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {a.runs} runs "
          f"after 3 warm-ups (wall time), OPENBLAS_CORETYPE unset, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}; load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    rows = []
    for kind, preset, B in a.configs:
        r = rold_train(a.rold, kind, preset, B, a.runs) if a.rold else None
        n, ms = torch_train(kind, preset, B, a.runs)
        gc.collect()  # the previous model's memory, before the next configuration
        print(f"torch train: {kind} {preset}, batch {B}, median of {a.runs} runs (wall time)\n"
              f"  {n} trainable parameters\n  {ms:8.2f} ms per step, {B * 1e3 / ms:8.1f} samples/s",
              flush=True)
        if r and r[0] != n:
            print(f"  WARNING: rold has {r[0]} trainable parameters, torch {n}", flush=True)
        rows.append((kind, preset, B, n, ms, r))
    print(f"load average at the end {os.getloadavg()[0]:.2f} (other work on the machine skews both sides)")
    if not a.rold:
        return
    print(f"\n{'config':<16} {'params':>9} {'rold ms':>10} {'torch ms':>10} {'rold samples/s':>15} "
          f"{'torch samples/s':>16} {'rold/torch':>10}")
    for kind, preset, B, n, ms, (rn, rms, rsps) in rows:
        tsps = B * 1e3 / ms
        same = "" if rn == n else f"  (params differ: rold {rn})"
        print(f"{kind + ':' + preset + ':' + str(B):<16} {n:>9} {rms:>10.2f} {ms:>10.2f} {rsps:>15.1f} "
              f"{tsps:>16.1f} {rsps / tsps:>10.2f}{same}")
    ms_of = {(k, p, B): (r[1], ms) for k, p, B, _, ms, r in rows}
    for (k, p, B), (rdp, tdp) in ms_of.items():
        if k == "dp" and ("lpg", p, B) in ms_of:
            rlpg, tlpg = ms_of[("lpg", p, B)]
            print(f"dp/lpg training step time, {p} batch {B}: rold {rdp / rlpg:.2f} "
                  f"({rdp:.2f} / {rlpg:.2f} ms), torch {tdp / tlpg:.2f} ({tdp:.2f} / {tlpg:.2f} ms)")


if __name__ == "__main__":
    main()
