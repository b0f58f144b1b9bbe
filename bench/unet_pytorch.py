"""PyTorch peer of `stereopolicy bench unet`: the reference ConditionalUnet1D and diffusers'
schedulers at batch 1 (the UNet forward, whole DDPM-100 and DDIM-8 sampling loops).

Alone it times --repeats rounds after a warm-up and prints medians, then one JSON line:

    python bench/unet_pytorch.py --preset cpu-small --action-dim 10 --cond-dim 274

With --interleaved (what `stereopolicy bench unet --pytorch PYTHON` runs) it prints
{"ready": true} after the warm-up, then times one round per `round` line on stdin and prints its
samples as one JSON line; `done` prints its build and exits, so the two sides' rounds alternate.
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


def rows(a):
    """(key, repeats per round, function) of every measurement."""
    torch.manual_seed(0)
    model = ConditionalUnet1D(a.action_dim, a.cond_dim, down_dims=PRESETS[a.preset]).eval()
    sample = torch.randn(1, 16, a.action_dim)
    cond = torch.randn(1, a.cond_dim)
    t = torch.tensor([50.0])
    out = [("forward", a.step_repeats, lambda: model(sample, t, cond))]
    for name, sched, steps in (
        ("ddpm-100", DDPMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2"), 100),
        ("ddim-8", DDIMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", set_alpha_to_one=True), 8),
    ):
        sched.set_timesteps(steps)

        def loop(sched=sched):
            x = torch.randn(1, 16, a.action_dim)
            for k in sched.timesteps:
                x = sched.step(model(x, k.float().reshape(1), cond), k, x).prev_sample
            return x

        out.append((name, 1, loop))
    return out


def timed_round(measures):
    """Milliseconds of each measurement's runs in one round, by key."""
    def once(fn):
        start = time.perf_counter()
        fn()
        return (time.perf_counter() - start) * 1e3
    return {key: [once(fn) for _ in range(n)] for key, n, fn in measures}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="cpu-small", choices=PRESETS)
    p.add_argument("--action-dim", type=int, default=10)
    p.add_argument("--cond-dim", type=int, default=274)
    p.add_argument("--repeats", type=int, default=5, help="rounds when run alone")
    p.add_argument("--step-repeats", type=int, default=5, help="forward timings per round")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--interleaved", action="store_true")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    info = {"torch": torch.__version__, "threads": a.threads, "mkl": torch.backends.mkl.is_available(),
            "mkldnn": torch.backends.mkldnn.is_available(), "config": torch.__config__.show()}
    with torch.inference_mode():
        measures = rows(a)
        timed_round(measures)  # warm-up
        if a.interleaved:
            print(json.dumps({"ready": True}), flush=True)
            for line in sys.stdin:
                command = line.strip()
                if command == "round":
                    print(json.dumps({"samples_ms": timed_round(measures)}), flush=True)
                elif command == "done":
                    break
                else:
                    raise SystemExit(f"unknown command {command!r} (expected round or done)")
            print(json.dumps(info), flush=True)
            return
        samples = {key: [] for key, _, _ in measures}
        for _ in range(max(a.repeats, 1)):
            for key, values in timed_round(measures).items():
                samples[key] += values
    medians = {key: sorted(v)[len(v) // 2] for key, v in samples.items()}
    for key, ms in medians.items():
        print(f"{key}: {ms:.2f} ms", file=sys.stderr)
    print(json.dumps({**info, **medians}))


if __name__ == "__main__":
    main()
