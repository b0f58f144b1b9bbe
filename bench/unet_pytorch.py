"""PyTorch peer of `stereopolicy bench unet`: the reference ConditionalUnet1D and diffusers'
schedulers, timed the same way (batch 1, one warm-up, median of repeats). Prints one JSON line.

    python bench/unet_pytorch.py --preset cpu-small --action-dim 10 --cond-dim 274
"""
import argparse
import json
import pathlib
import sys
import time

import torch
from diffusers import DDIMScheduler, DDPMScheduler

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tools" / "golden"))
from reference_unet import ConditionalUnet1D  # noqa: E402

PRESETS = {"paper": (512, 1024, 2048), "real": (256, 512, 1024), "cpu-small": (64, 128, 256)}


def median_ms(repeats, fn):
    fn()
    times = []
    for _ in range(max(repeats, 1)):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return sorted(times)[len(times) // 2]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="cpu-small", choices=PRESETS)
    p.add_argument("--action-dim", type=int, default=10)
    p.add_argument("--cond-dim", type=int, default=274)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = ConditionalUnet1D(a.action_dim, a.cond_dim, down_dims=PRESETS[a.preset]).eval()
    sample = torch.randn(1, 16, a.action_dim)
    cond = torch.randn(1, a.cond_dim)
    t = torch.tensor([50.0])
    out = {"torch": torch.__version__, "threads": a.threads}
    with torch.inference_mode():
        out["forward"] = median_ms(a.repeats, lambda: model(sample, t, cond))
        for name, sched, steps, reps in (
            ("ddpm-100", DDPMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2"), 100, max(a.repeats // 5, 3)),
            ("ddim-8", DDIMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", set_alpha_to_one=True), 8, a.repeats),
        ):
            sched.set_timesteps(steps)

            def loop():
                x = torch.randn(1, 16, a.action_dim)
                for k in sched.timesteps:
                    x = sched.step(model(x, k.float().reshape(1), cond), k, x).prev_sample
                return x

            out[name] = median_ms(reps, loop)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
