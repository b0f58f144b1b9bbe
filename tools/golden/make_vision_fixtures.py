"""Writes crates/vision/tests/fixtures/vision.safetensors.

    .venv/bin/python make_vision_fixtures.py

ResNet18-GN + FPN on a 64x64 input, SpatialSoftmax on the C5 map, and ResNet18 with BatchNorm in
eval mode (as loaded from a pretrained torchvision checkpoint, running statistics included). Weights come from
hash_weights.value (regenerated bit for bit by the Rust test from the key names and shapes kept
in the file's metadata), so the fixture holds only inputs and outputs (computed in float64).
"""
import json
import pathlib

import torch
from safetensors.torch import save_file

import reference_vision
from hash_weights import value
from reference_vision import FPN, ResNet18, SpatialSoftmax

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates" / "vision" / "tests" / "fixtures"


def fill(module, prefix):
    """Hash weights for every float parameter and buffer (BatchNorm running stats too)."""
    shapes = {}
    with torch.no_grad():
        for name, p in module.state_dict().items():
            if not (name in dict(module.named_parameters()) or "running_" in name):
                continue  # num_batches_tracked, SpatialSoftmax's fixed grid
            key = prefix + name
            p.copy_(torch.from_numpy(value(key, tuple(p.shape))))
            shapes[key] = list(p.shape)
    return shapes


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    resnet, fpn, ssm = ResNet18(), FPN(), SpatialSoftmax(512, 2, 2, 32)
    reference_vision.norm_kind = "batch"
    resnet_bn = ResNet18().eval()  # pretrained-style: BatchNorm at its running statistics
    shapes = {**fill(resnet, "resnet."), **fill(fpn, "fpn."), **fill(ssm, "spatial_softmax."), **fill(resnet_bn, "resnet_bn.")}
    torch.manual_seed(3)
    image = torch.rand(1, 3, 64, 64) * 2 - 1
    t = {"input": image}
    with torch.no_grad():
        resnet, fpn, ssm = resnet.double(), fpn.double(), ssm.double()
        feats = resnet(image.double())
        for i, f in enumerate(feats):
            t[f"resnet.c{i + 2}"] = f.float()
        for i, p in enumerate(fpn(feats)):
            t[f"fpn.p{i + 2}"] = p.float()
        t["spatial_softmax.output"] = ssm(feats[-1]).float()
        t["resnet_bn.c5"] = resnet_bn.double()(image.double())[-1].float()
    save_file({k: v.contiguous() for k, v in t.items()}, OUT / "vision.safetensors", metadata={"weights": json.dumps(shapes)})
    print(f"{(OUT / 'vision.safetensors').stat().st_size / 1e6:.2f} MB, {sum(1 for _ in shapes)} weight tensors")


if __name__ == "__main__":
    main()
