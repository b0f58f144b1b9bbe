"""Writes crates/vision/tests/fixtures/dinov2_tiny.safetensors.

    .venv/bin/python make_dinov2_fixtures.py

A tiny DINOv2 (patch 14, d 32, 2 blocks, 2 heads, position grid 4x4 = 56 px) with random
weights (`weights.<public key name>`; LayerScale and LayerNorm moved off their init), and its
patch features (computed in float64) for a 56x56 input (the stored grid: no resizing) and a
42x70 input (3x5 grid: the bicubic position-embedding resize with the hub's offset 0.1).
"""
import pathlib

import torch
from safetensors.torch import save_file

from reference_dinov2 import DinoVisionTransformer

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates" / "vision" / "tests" / "fixtures"


def main():
    torch.manual_seed(5)
    model = DinoVisionTransformer(img_size=56, patch_size=14, embed_dim=32, depth=2, num_heads=2)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "norm" in name and name.endswith("weight"):
                p.copy_(1.0 + 0.2 * torch.randn_like(p))
            elif name.endswith("gamma"):
                p.copy_(0.5 + 0.2 * torch.randn_like(p))
            else:
                p.copy_(0.2 * torch.randn_like(p))
    t = {f"weights.{k}": v.contiguous() for k, v in model.state_dict().items()}
    model = model.double()
    for name, shape in [("square", (2, 3, 56, 56)), ("resized", (1, 3, 42, 70))]:
        x = torch.randn(*shape)
        with torch.no_grad():
            t[f"{name}.input"] = x
            t[f"{name}.output"] = model.forward_patch_tokens(x.double()).float().contiguous()
    OUT.mkdir(parents=True, exist_ok=True)
    save_file(t, OUT / "dinov2_tiny.safetensors")
    print(f"{(OUT / 'dinov2_tiny.safetensors').stat().st_size / 1e3:.1f} kB")


if __name__ == "__main__":
    main()
