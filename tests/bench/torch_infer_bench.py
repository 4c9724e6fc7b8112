#!/usr/bin/python3
"""PyTorch timing of the configurations `rold bench infer --kind lpg --batch 1` measures, so
the two can be quoted side by side from one run on the same machine:
  /usr/bin/python3 tests/bench/torch_infer_bench.py [--threads 2] [--runs 20] [--presets paper tiny]
The modules are the reference implementations of tests/trainer/fixtures/make_fixtures.py
(eval mode, random weights, no autograd). Per preset it prints the median of `runs` timings
(after 3 warm-up runs) of one LPG denoising step at batch 1 and of a DDIM-50 action chunk
(50 denoiser evaluations + the ATA decode; the conditioning is embedded inside every
evaluation, as a plain PyTorch loop over the module does).
"""
import argparse
import os
import statistics
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_reference import PRESETS, config, mf, timings_ms  # noqa: E402


def median_ms(runs, f):
    return statistics.median(timings_ms(runs, f))


def ddim50(m, img, lang, z):
    ab = mf.alphas_cumprod().to(torch.float32)
    ts = list(range(980, -1, -20))
    for i, t in enumerate(ts):
        eps = m(z, torch.tensor([t]), img, None, lang)
        a, a_prev = ab[t], (ab[ts[i + 1]] if i + 1 < len(ts) else torch.tensor(1.0))
        x0 = (z - (1 - a).sqrt() * eps) / a.sqrt()
        z = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return m.autoencoder.decode(z, img, None)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--presets", nargs="+", default=["paper", "tiny"], choices=sorted(PRESETS))
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {a.runs} runs")
    for preset in a.presets:
        c = config("lpg", preset)
        m = mf.DownsampleObsLDM(c).eval()
        g = torch.Generator().manual_seed(1)
        img = torch.randn(1, c["n_img"], c["F"], generator=g)
        lang = torch.randn(1, c["T"], generator=g)
        z = torch.randn(1, c["dz"], generator=g)
        with torch.inference_mode():
            step = median_ms(a.runs, lambda: m(z, torch.tensor([500]), img, None, lang))
            chunk = median_ms(a.runs, lambda: ddim50(m, img, lang, z))
        print(f"  {preset} (d={c['d']}): one denoising step {step:8.3f} ms, DDIM-50 chunk {chunk:8.2f} ms")


if __name__ == "__main__":
    main()
