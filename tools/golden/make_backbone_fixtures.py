"""Writes crates/vision/tests/fixtures/backbones.safetensors: the pretrained backbones of the
backbone study run by their publishers' own packages from PyPI, for parity with our code.

    .venv/bin/pip install torchvision==0.29.2 timm==1.0.31 transformers==5.27.1 open_clip_torch==4.3.0
    .venv/bin/python tools/golden/make_backbone_fixtures.py

Each model is built by its package with its real widths (the deep ones with fewer blocks, said
per case), its state dict filled with hash weights (tools/golden/hash_weights.py: the Rust test
regenerates them bit for bit from the names and shapes stored in the metadata `weights.<case>`,
so no weights are committed), evaluated in float64 on an input regenerated the same way
(`10 * value("<case>.input", (n,))`, uniform in [-1, 1), reshaped). Stored per case:
`<case>.output` (float32 of the float64 result); of the ViTs' token outputs every `STRIDE`-th
token is kept (each depends on all the others through attention), to keep the file small.

- resnet18: torchvision.models.resnet18, eval mode (BatchNorm at its running statistics), the
  outputs of layer1..layer4 (`<case>.output.c2` .. `c5`) for a 64x64 input.
- edgenext: timm `edgenext_small` (EdgeNeXt-S, the paper's fig. 7 CNN), eval mode, the four
  stage outputs (`<case>.output.c2` .. `c5`, strides 4..32) for a 64x64 input.
- dinov2-hub: timm `vit_small_patch14_dinov2` (the facebookresearch key names), ViT-S/14 with all
  12 blocks, at img_size 112 (an 8x8 grid, native: timm resamples position embeddings otherwise);
  output the normed patch tokens (`forward_features` without the CLS token).
- dinov2-hf: transformers Dinov2Model, ViT-S/14 with all 12 blocks and the public 37x37 position
  grid (518 px), on a 224x224 input (16x16: its bicubic `interpolate_pos_encoding`); also the
  patch tokens after blocks 3, 6 and 9 through the final LayerNorm (`<case>.taps.<k>`, from
  `output_hidden_states`), what DINOv2's `get_intermediate_layers(norm=True)` returns.
- dinov2-hf-base: transformers Dinov2Model, ViT-B/14 widths, 2 blocks, 112x112 input (8x8).
- openclip: a whole open_clip CLIP model (keys under `visual.` and a tiny text tower), its image
  tower ViT-B/16 widths with 2 blocks at its native 224 px; output the `tokens` of
  `output_tokens=True` (after ln_post).
- siglip: a whole transformers SiglipModel file (as the published So400m file is: `vision_model.`
  and a tiny `text_model.`), read by SiglipVisionModel; So400m/14 widths (1152, MLP 4304, 16
  heads) with 2 blocks and its 27x27 grid (384 px), at 384 (native) and at 224
  (`interpolate_pos_encoding`); output `last_hidden_state`.

The transformers models are saved with `save_pretrained` and loaded back with `from_pretrained`,
so their keys are those of the files users have, mapped by the package itself.
"""
import json
import pathlib
import tempfile

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from hash_weights import value

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates" / "vision" / "tests" / "fixtures"


def fill(model):
    """Every state-dict tensor (parameters and buffers) set to its hash weights."""
    shapes = {}
    with torch.no_grad():
        for name, tensor in model.state_dict().items():
            if not tensor.is_floating_point():
                continue
            shape = tuple(tensor.shape)
            tensor.copy_(torch.from_numpy(value(name, shape)).to(tensor.dtype))
            shapes[name] = list(shape)
    return shapes


STRIDE = 8
# Intermediate blocks whose normed patch tokens the ViT token trunk reads (`Vit::forward_taps`).
TAPS = (3, 6, 9)


def published(model, load):
    """The transformers `model` as its `save_pretrained` file names it (the names of the files on
    the Hub, not the module's: transformers 5 renames DINOv2's attention and drops SigLIP's
    `vision_model.` at load), that file's tensors set to hash weights of those names, loaded back
    by the package's own `load(folder)`."""
    folder = tempfile.mkdtemp()
    model.save_pretrained(folder)
    path = f"{folder}/model.safetensors"
    with safe_open(path, "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    shapes = {k: list(t.shape) for k, t in tensors.items() if t.is_floating_point()}
    for k, shape in shapes.items():
        tensors[k] = torch.from_numpy(value(k, tuple(shape)))
    save_file(tensors, path, metadata={"format": "pt"})
    return shapes, load(folder).eval()


def image(case, shape):
    n = int(np.prod(shape))
    return torch.from_numpy(10.0 * value(f"{case}.input", (n,))).float().reshape(shape)


def resnet18():
    import torchvision

    model = torchvision.models.resnet18(weights=None).eval()
    shapes = fill(model)
    x = image("resnet18", (2, 3, 64, 64))
    m = model.double()
    with torch.no_grad():
        h = m.maxpool(m.relu(m.bn1(m.conv1(x.double()))))
        outputs = {}
        for i, layer in enumerate([m.layer1, m.layer2, m.layer3, m.layer4]):
            h = layer(h)
            outputs[f"c{i + 2}"] = h
    return shapes, {f"output.{k}": v for k, v in outputs.items()}


def edgenext():
    import timm

    model = timm.create_model("edgenext_small", pretrained=False).eval()
    shapes = fill(model)
    x = image("edgenext", (2, 3, 64, 64))
    m = model.double()
    with torch.no_grad():
        h = m.stem(x.double())
        outputs = {}
        for i, stage in enumerate(m.stages):
            h = stage(h)
            outputs[f"c{i + 2}"] = h
    return shapes, {f"output.{k}": v for k, v in outputs.items()}


def dinov2_hub():
    import timm

    model = timm.create_model("vit_small_patch14_dinov2", pretrained=False, img_size=112).eval()
    shapes = fill(model)
    x = image("dinov2-hub", (1, 3, 112, 112))
    with torch.no_grad():
        tokens = model.double().forward_features(x.double())
    return shapes, {"output": tokens[:, 1::STRIDE]}


def dinov2_hf(case, hidden, heads, layers, size):
    from transformers import Dinov2Config, Dinov2Model

    config = Dinov2Config(
        hidden_size=hidden,
        num_hidden_layers=layers,
        num_attention_heads=heads,
        mlp_ratio=4,
        image_size=518,
        patch_size=14,
        layer_norm_eps=1e-6,
        attn_implementation="eager",
    )
    shapes, model = published(Dinov2Model(config), Dinov2Model.from_pretrained)
    x = image(case, (1, 3, size, size))
    model = model.double()
    with torch.no_grad():
        out = model(pixel_values=x.double(), output_hidden_states=True)
        # hidden_states[k]: after the first k blocks, before the final LayerNorm
        taps = {f"taps.{k}": model.layernorm(out.hidden_states[k])[:, 1::STRIDE] for k in TAPS if k < layers}
    return shapes, {"output": out.last_hidden_state[:, 1::STRIDE], **taps}


def openclip():
    import open_clip
    from open_clip.model import CLIPTextCfg, CLIPVisionCfg

    vision = CLIPVisionCfg(layers=2, width=768, head_width=64, patch_size=16, image_size=224)
    text = CLIPTextCfg(context_length=8, vocab_size=64, width=64, heads=2, layers=1)
    model = open_clip.CLIP(embed_dim=512, vision_cfg=vision, text_cfg=text).eval()
    shapes = fill(model)
    model.visual.output_tokens = True
    x = image("openclip", (1, 3, 224, 224))
    with torch.no_grad():
        _, tokens = model.visual.double()(x.double())
    return shapes, {"output": tokens[:, ::STRIDE]}


def siglip():
    from transformers import SiglipConfig, SiglipModel, SiglipVisionModel

    vision = dict(
        hidden_size=1152,
        intermediate_size=4304,
        num_hidden_layers=2,
        num_attention_heads=16,
        image_size=384,
        patch_size=14,
    )
    text = dict(hidden_size=64, intermediate_size=128, num_hidden_layers=1, num_attention_heads=2, vocab_size=64)
    config = SiglipConfig(vision_config=vision, text_config=text, attn_implementation="eager")
    shapes, model = published(SiglipModel(config), SiglipVisionModel.from_pretrained)
    model = model.double()
    tensors = {}
    for name, size, interpolate in [("native", 384, False), ("resized", 224, True)]:
        x = image(f"siglip.{name}", (1, 3, size, size))
        with torch.no_grad():
            out = model(pixel_values=x.double(), interpolate_pos_encoding=interpolate).last_hidden_state
        tensors[f"{name}.output"] = out[:, ::STRIDE]
    return shapes, tensors


def main():
    cases = {
        "resnet18": resnet18,
        "edgenext": edgenext,
        "dinov2-hub": dinov2_hub,
        "dinov2-hf": lambda: dinov2_hf("dinov2-hf", 384, 6, 12, 224),
        "dinov2-hf-base": lambda: dinov2_hf("dinov2-hf-base", 768, 12, 2, 112),
        "openclip": openclip,
        "siglip": siglip,
    }
    tensors, metadata = {}, {}
    for case, make in cases.items():
        shapes, outputs = make()
        metadata[f"weights.{case}"] = json.dumps(shapes)
        for key, t in outputs.items():
            tensors[f"{case}.{key}"] = t.float().contiguous()
        print(case, {k: tuple(v.shape) for k, v in outputs.items()}, f"{sum(np.prod(s) for s in shapes.values()) / 1e6:.1f}M weights")
    versions = {}
    for package in ["torch", "torchvision", "timm", "transformers", "open_clip"]:
        versions[package] = __import__(package).__version__
    metadata["versions"] = json.dumps(versions)
    metadata["stride"] = str(STRIDE)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "backbones.safetensors"
    save_file(tensors, path, metadata=metadata)
    print(f"{path}: {path.stat().st_size / 1e6:.2f} MB", versions)


if __name__ == "__main__":
    main()
