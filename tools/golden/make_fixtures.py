"""Writes the golden fixtures of the diffusion head (DESIGN.md section 9).

    python3 -m venv .venv && .venv/bin/pip install -r requirements.txt
    .venv/bin/python make_fixtures.py            # writes crates/diffusion/tests/fixtures/

Fixtures:
- unet_cpu_small.safetensors: a `cpu-small` ConditionalUnet1D (Da=2, G=8), its weights under
  `weights.<PyTorch state-dict key>` as int8 with a power-of-two scale in `scales.<key>` (value =
  int8 * scale, exact in f32; this keeps the file under 5 MB), inputs and the output computed in
  float64.
- schedulers.safetensors: diffusers' betas and alphas_cumprod, add_noise results, DDPM and DDIM
  steps for fixed inputs and noise, DDIM timesteps.
The Rust tests in crates/diffusion/tests/golden.rs read them; CI needs no Python.
"""
import math
import pathlib

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors.torch import save_file

from reference_unet import ConditionalUnet1D

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates" / "diffusion" / "tests" / "fixtures"


def quantize(t: torch.Tensor):
    """int8 codes and a power-of-two scale such that codes * scale represents t closely."""
    bound = t.abs().max().item()
    scale = 2.0 ** math.ceil(math.log2(max(bound, 1e-8) / 127.0))
    codes = torch.clamp(torch.round(t / scale), -127, 127).to(torch.int8)
    return codes, torch.tensor([scale], dtype=torch.float32)


def unet_fixture():
    torch.manual_seed(0)
    action_dim, global_cond_dim, horizon, batch = 2, 8, 16, 2
    model = ConditionalUnet1D(action_dim, global_cond_dim, down_dims=(64, 128, 256))
    tensors = {}
    with torch.no_grad():
        for name, p in model.state_dict().items():
            if name.endswith("block.1.weight"):  # GroupNorm gamma: move away from 1
                p.copy_(1.0 + 0.2 * torch.randn_like(p))
            elif name.endswith("block.1.bias"):  # GroupNorm beta: move away from 0
                p.copy_(0.2 * torch.randn_like(p))
            codes, scale = quantize(p)
            p.copy_(codes.float() * scale)
            tensors[f"weights.{name}"] = codes.contiguous()
            tensors[f"scales.{name}"] = scale
    sample = torch.randn(batch, horizon, action_dim)
    timesteps = torch.tensor([7.0, 63.0])
    global_cond = torch.randn(batch, global_cond_dim)
    with torch.no_grad():
        out = model.double()(sample.double(), timesteps.double(), global_cond.double()).float()
    tensors.update({
        "input.sample": sample,
        "input.timesteps": timesteps,
        "input.global_cond": global_cond,
        "output": out.contiguous(),
        "param_count": torch.tensor([sum(p.numel() for p in model.parameters())], dtype=torch.int64),
    })
    save_file(tensors, OUT / "unet_cpu_small.safetensors")


def ddpm(**kw):
    return DDPMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                         variance_type="fixed_small", **kw)


def ddim(**kw):
    return DDIMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                         set_alpha_to_one=True, steps_offset=0, **kw)


def scheduler_fixture():
    torch.manual_seed(1)
    shape = (2, 16, 2)
    t = {}
    sample = 1.5 * torch.randn(shape)
    model_output = torch.randn(shape)
    x0 = torch.rand(shape) * 2 - 1
    noise = torch.randn(shape)
    t["sample"], t["model_output"], t["x0"], t["noise"] = sample, model_output, x0, noise

    s = ddpm(prediction_type="epsilon")
    t["squaredcos.betas"] = s.betas
    t["squaredcos.alphas_cumprod"] = s.alphas_cumprod
    lin = DDPMScheduler(num_train_timesteps=100, beta_schedule="linear", beta_start=1e-4, beta_end=0.02)
    t["linear.betas"] = lin.betas
    t["linear.alphas_cumprod"] = lin.alphas_cumprod
    add_t = torch.tensor([0, 49])
    t["add_noise.timesteps"] = add_t
    t["add_noise.result"] = s.add_noise(x0, noise, add_t)

    for prediction in ("epsilon", "sample"):
        for steps in (100, 10):
            s = ddpm(prediction_type=prediction)
            s.set_timesteps(steps)
            t[f"ddpm.{prediction}.{steps}.timesteps"] = s.timesteps
            for step_t in (int(s.timesteps[0]), int(s.timesteps[len(s.timesteps) // 2]), 0):
                seed = 1000 + step_t
                variance_noise = torch.randn(shape, generator=torch.Generator().manual_seed(seed))
                out = s.step(model_output, step_t, sample, generator=torch.Generator().manual_seed(seed))
                t[f"ddpm.{prediction}.{steps}.t{step_t}.noise"] = variance_noise
                t[f"ddpm.{prediction}.{steps}.t{step_t}.prev"] = out.prev_sample

    for prediction in ("epsilon", "sample"):
        for steps in (8, 16):
            s = ddim(prediction_type=prediction)
            s.set_timesteps(steps)
            t[f"ddim.{prediction}.{steps}.timesteps"] = s.timesteps
            for step_t in (int(s.timesteps[0]), int(s.timesteps[3]), 0):
                out = s.step(model_output, step_t, sample, eta=0.0)
                t[f"ddim.{prediction}.{steps}.t{step_t}.prev"] = out.prev_sample
    s = ddim(prediction_type="epsilon")
    s.set_timesteps(8)
    eta_noise = torch.randn(shape)
    t["ddim.eta0.5.t48.noise"] = eta_noise
    t["ddim.eta0.5.t48.prev"] = s.step(model_output, 48, sample, eta=0.5, variance_noise=eta_noise).prev_sample
    save_file({k: v.contiguous() for k, v in t.items()}, OUT / "schedulers.safetensors")


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    unet_fixture()
    scheduler_fixture()
    for f in sorted(OUT.glob("*.safetensors")):
        print(f"{f.name}: {f.stat().st_size / 1e6:.2f} MB")
