"""What the PyTorch benches share: the reference modules (make_fixtures, imported as mf), the
configuration of ModelConfig::preset_config (trainer/src/models.cc) as their dict, and the
timing loop."""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "trainer", "fixtures"))
import make_fixtures as mf  # noqa: E402,F401

PRESETS = {"paper": (512, 8), "small": (256, 8), "tiny": (128, 4)}


def config(kind, preset):
    """ModelConfig::preset_config(preset, kind) as make_fixtures' dict."""
    d, H = PRESETS[preset]
    return dict(mf.BASE, kind=kind, preset=preset, d=d, heads=H, enc_layers=3, cond_layers=3,
                dec_layers=6, den_layers=6, dz=32, h=16, A=7, F=512, T=768, S=0, n_img=1,
                task_aware=False, obs_agnostic=False, dropout=0.1, kl_weight=0.01)


def timings_ms(runs, f):
    """Wall times (ms) of `runs` calls of f, after 3 warm-up calls."""
    for _ in range(3):
        f()
    t = []
    for _ in range(runs):
        a = time.perf_counter()
        f()
        t.append((time.perf_counter() - a) * 1e3)
    return t
