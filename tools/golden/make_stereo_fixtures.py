"""Writes the Stereo Transformer fixtures: crates/stereo/tests/fixtures/stereo_layer.safetensors.

    .venv/bin/python make_stereo_fixtures.py

- rope.*: a fixed (1, 2, 6, 8) tensor rotated at 6 grid positions.
- layer.*: one StereoLayer (d 32, 4 heads, MLP x4) with random weights (`weights.<name>`, our
  field names in PyTorch layout), left tokens with a CLS at position (0, 0) plus a 2x3 grid,
  right tokens on the same grid, and both outputs (computed in float64).
"""
import pathlib

import torch
from safetensors.torch import save_file

from reference_stereo import StereoLayer, rope_2d

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates" / "stereo" / "tests" / "fixtures"


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(2)
    t = {}
    tokens = torch.randn(1, 2, 6, 8)
    positions = torch.tensor([[0, 0], [0, 1], [0, 2], [1, 0], [3, 5], [7, 2]])
    t["rope.input"], t["rope.positions"] = tokens, positions
    t["rope.output"] = rope_2d(tokens.double(), positions).float()

    layer = StereoLayer(32, 4)
    with torch.no_grad():
        for name, p in layer.named_parameters():
            if "norm" in name:  # LayerNorm: move gamma/beta off 1/0
                p.copy_((1.0 if name.endswith("weight") else 0.0) + 0.2 * torch.randn_like(p))
    for name, p in layer.state_dict().items():
        t[f"weights.{name}"] = p.contiguous()
    grid = torch.tensor([[r, c] for r in range(2) for c in range(3)])
    left_pos = torch.cat([torch.zeros(1, 2, dtype=torch.long), grid])
    left, right = torch.randn(2, 7, 32), torch.randn(2, 6, 32)
    with torch.no_grad():
        out_l, out_r = layer.double()(left.double(), right.double(), left_pos, grid)
    t["layer.left"], t["layer.right"] = left, right
    t["layer.out_left"], t["layer.out_right"] = out_l.float().contiguous(), out_r.float().contiguous()
    save_file({k: v.contiguous() for k, v in t.items()}, OUT / "stereo_layer.safetensors")
    print(f"{(OUT / 'stereo_layer.safetensors').stat().st_size / 1e3:.1f} kB")


if __name__ == "__main__":
    main()
