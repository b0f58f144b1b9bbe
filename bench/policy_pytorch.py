"""PyTorch peer of `stereopolicy bench latency` and `stereopolicy bench train-step`: the same
policies (observation encoder + ConditionalUnet1D + diffusers' schedulers) built module for module
as crates/policy, crates/stereo, crates/vision and crates/diffusion build them, timed the same way
(one warm-up, then the median of the repeats). Prints a table, and as its LAST line one JSON object.

Install (the versions of tools/golden/requirements.txt, python 3.11):

    python -m venv .venv && .venv/bin/pip install torch==2.15.0 diffusers==0.43.0

Run:

    # the paper's table 4: batch 1, To 2, T 16, Da 7, Ds 10, an external and a wrist stereo
    # view at 84x84, `paper` encoders and UNet [512, 1024, 2048]
    python bench/policy_pytorch.py latency --repeats 10 [--variants rgb,stereo] [--threads 2]
    # one optimisation step of the whole policy (UNet cpu-small, Ds 10, Da 10, To 2, T 16)
    python bench/policy_pytorch.py train --batch-size 64 --preset cpu-small --image-size 64 64 --views 1
    # each part of the stereo step alone (backbone, FPN, Stereo Transformer, UNet + loss)
    python bench/policy_pytorch.py parts --batch-size 32 --threads 1
    # latency and train: --compare target/release/stereopolicy also prints our `inspect` parameter
    # counts beside these and says where they differ

What mirrors what (the Rust file that defines it):
- ResNet18-GN with a base width (vision/resnet.rs, norm.rs): reference_vision.BasicBlock with
  GroupNorm(C/16); stem 7x7/2 + max-pool 3x3/2; stages base x [1, 2, 4, 8].
- FPN (vision/fpn.rs): reference_vision.FPN, run top-down only down to the token level
  (`level`: the top-down path to the token level and that level's output conv only); all four
  levels' convolutions exist (and count), as ours.
- Stereo Transformer (stereo/transformer.rs, layer.rs, attention.rs, rope.rs, position.rs):
  reference_stereo.Mlp / Attention / StereoLayer parameters; token MLP, sin-cos absolute
  positions on both streams, a CLS token prepended to the left stream at position (0, 0), L
  layers with RoPE100 on cross-attention only, final LayerNorm, CLS -> MLP(d, d, 128). The RoPE
  tables are computed once per forward, as our Rope2d.
- DINOv2 features on view 0 in the `paper` stereo preset (policy/encoder/dino.rs):
  reference_dinov2.DinoVisionTransformer (ViT-S/14, without the pretraining-only `mask_token`,
  which our model does not have), frozen; left and right both go through it (the pair is one
  batch of 2N, as in our encoder); ImageNet normalisation, bilinear resize to 224, patch map
  bilinear to 4x the token grid, trainable Conv2d(384, 256, 4, stride 4).
- RGB / Multi-View (policy/encoder/rgb.rs): per camera ResNet18-GN -> SpatialSoftmax(32) on C5
  -> Linear(64, 64) -> ReLU; Multi-View takes the right image as one more camera.
- Crops (policy/encoder/crop.rs): crop side round(0.9 x side); eval = center crop
  ((side - crop) // 2), train = a random offset per sample, shared by left and right of a stereo
  pair, independent per camera for RGB / Multi-View.
- Policy (policy/policy.rs): per step [features, normalised state], time-major flatten ->
  G = To x (F + Ds); the sampler prepares the observation half of every FiLM projection once per
  call and runs the cached forward at each step (diffusion/unet/model.rs `prepare_condition`,
  `forward_cached`); training uses the plain forward, loss = MSE on epsilon.
- Schedulers (diffusion/scheduler): diffusers DDPMScheduler / DDIMScheduler with
  squaredcos_cap_v2, 100 train steps, epsilon, clip_sample, fixed_small, set_alpha_to_one,
  eta 0, "leading" spacing.
"""
import argparse
import json
import math
import pathlib
import subprocess
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tools" / "golden"))
import reference_vision  # noqa: E402
from reference_dinov2 import DinoVisionTransformer  # noqa: E402
from reference_stereo import Mlp, StereoLayer  # noqa: E402
from reference_unet import ConditionalUnet1D  # noqa: E402
from reference_vision import FPN, BasicBlock, SpatialSoftmax  # noqa: E402

# crates/policy/src/encoder/config.rs `EncoderConfig::paper` / `::cpu_small` (`PAPER`, `CPU_SMALL`);
# `real` has the paper's encoder. Sin-cos absolute positions where no DINOv2 brings its own.
ENCODER_PRESETS = {
    "paper": dict(base_width=64, fpn_width=256, token_level=0, dim=256, heads=8, dino=True, keypoints=0),
    "cpu-small": dict(base_width=16, fpn_width=64, token_level=1, dim=64, heads=4, dino=False, keypoints=32),
}
ENCODER_PRESETS["real"] = ENCODER_PRESETS["paper"]
# StereoTransformerConfig::paper
TRANSFORMER = dict(layers=2, mlp_ratio=4, out_dim=128, rope_base=100.0)
RGB = dict(keypoints=32, feature_dim=64)
DINO = dict(input_size=224, channels=256, views=(0,), dim=384)  # DinoFeaturesConfig::paper
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)
UNET_PRESETS = {"paper": (512, 1024, 2048), "real": (256, 512, 1024), "cpu-small": (64, 128, 256)}
VARIANTS = ("stereo", "rgb", "multi-view")
OBS_STEPS, HORIZON = 2, 16
LATENCY_ROWS = ("encode", "step", "step-uncached", "ddpm-100", "ddim-16", "ddim-8")
SDPA = False  # --sdpa: fused attention instead of the explicit softmax(QK^T)V both sides run


def crop_size(image_size):
    """ImageConfig::new: about 90% of each side, rounded half away from zero."""
    return [max(1, math.floor(s * 0.9 + 0.5)) for s in image_size]


def c5_size(side):
    """Spatial side of ResNet18's C5 for an input side (stem /2, pool /2, three stride-2 stages)."""
    side = (side + 6 - 7) // 2 + 1
    side = (side + 2 - 3) // 2 + 1
    for _ in range(3):
        side = (side - 1) // 2 + 1
    return side


# ---------------------------------------------------------------------------------------------
# vision


def ResNet18(base_width=64):
    """torchvision's ResNet18 with GroupNorm(C/16) and a base width (ours: ResNet18Config)."""
    reference_vision.norm_kind = "group"
    return reference_vision.ResNet18(base_width)


def fpn_level(fpn, feats, level):
    """Fpn::level: the top-down path stops at `level` and only its 3x3 output conv runs."""
    n = len(feats)
    last = fpn.inner_blocks[n - 1](feats[n - 1])
    for i in range(n - 2, level - 1, -1):
        lateral = fpn.inner_blocks[i](feats[i])
        last = lateral + F.interpolate(last, size=lateral.shape[-2:], mode="nearest")
    return fpn.layer_blocks[level](last)


# ---------------------------------------------------------------------------------------------
# Stereo Transformer


def sincos_2d(h, w, d):
    """stereo/position.rs: (h*w, d); row half then column half, each [sin(p w_k), cos(p w_k)]."""
    q = d // 4
    omega = 10000.0 ** (-torch.arange(q, dtype=torch.float64) / q)
    rows = torch.arange(h, dtype=torch.float64).repeat_interleave(w)
    cols = torch.arange(w, dtype=torch.float64).repeat(h)
    y, x = rows[:, None] * omega, cols[:, None] * omega
    return torch.cat([y.sin(), y.cos(), x.sin(), x.cos()], dim=1).float()


def rope_tables(head_dim, positions, base):
    """stereo/rope.rs Rope2d for positions (N, 2) of (row, col): (cos, sin) for the row half and
    the column half, each (N, D'), D' = head_dim / 2, frequencies base^(-2i/D') repeated twice."""
    half = head_dim // 2
    inv_freq = base ** (-torch.arange(0, half, 2, dtype=torch.float64) / half)
    out = []
    for axis in (0, 1):
        angle = positions[:, axis].double()[:, None] * inv_freq[None, :]
        angle = torch.cat([angle, angle], dim=1)
        out.append((angle.cos().float(), angle.sin().float()))
    return out


def apply_rope(x, tables):
    """Rope2d::apply: x (B, H, N, D) -> rotated; first half by row, second by column."""
    half = x.shape[-1] // 2
    parts = []
    for part, (cos, sin) in zip((x[..., :half], x[..., half:]), tables):
        x1, x2 = part[..., : half // 2], part[..., half // 2:]
        parts.append(part * cos + torch.cat((-x2, x1), dim=-1) * sin)
    return torch.cat(parts, dim=-1)


def attend(attn, query, context, rope=None):
    """stereo/attention.rs on reference_stereo.Attention's weights; rope = (q tables, k tables)."""
    b, nq, d = query.shape
    q, k, v = attn.split(attn.q(query)), attn.split(attn.k(context)), attn.split(attn.v(context))
    if rope is not None:
        q, k = apply_rope(q, rope[0]), apply_rope(k, rope[1])
    if SDPA:
        out = F.scaled_dot_product_attention(q, k, v)
    else:
        out = torch.softmax(q @ k.transpose(2, 3) / math.sqrt(d // attn.heads), dim=-1) @ v
    return attn.proj(out.transpose(1, 2).reshape(b, nq, d))


def stereo_layer(layer, left, right, left_rope, right_rope):
    """stereo/layer.rs StereoLayer::forward (RoPE on cross-attention only)."""
    h = layer.norm_self(left)
    left = left + attend(layer.self_attn, h, h)
    h = layer.norm_self(right)
    right = right + attend(layer.self_attn, h, h)
    new_left = left + attend(layer.cross_attn, layer.norm_cross(left), layer.norm_other(right), (left_rope, right_rope))
    new_right = right + attend(layer.cross_attn, layer.norm_cross(right), layer.norm_other(left), (right_rope, left_rope))
    return (new_left + layer.mlp(layer.norm_mlp(new_left)), new_right + layer.mlp(layer.norm_mlp(new_right)))


class StereoTransformer(nn.Module):
    """stereo/transformer.rs with the `cls` readout."""

    def __init__(self, in_channels, dim, heads, layers, mlp_ratio, out_dim, rope_base, absolute_positions, extra_dim=0):
        super().__init__()
        self.token_mlp = Mlp(in_channels, dim, dim)
        self.cls = nn.Parameter(0.02 * torch.randn(1, 1, dim))
        self.layers = nn.ModuleList([StereoLayer(dim, heads, mlp_ratio) for _ in range(layers)])
        self.norm = nn.LayerNorm(dim)
        self.head = Mlp(dim + extra_dim, dim, out_dim)
        self.dim, self.heads, self.rope_base, self.absolute_positions = dim, heads, rope_base, absolute_positions

    def forward(self, left, right, extra=None):
        """left, right (B, C_in, h, w), extra (B, extra_dim) or None -> (B, out_dim)"""
        b, c, h, w = left.shape
        tokens = lambda x: self.token_mlp(x.reshape(b, c, h * w).transpose(1, 2))
        l, r = tokens(left), tokens(right)
        if self.absolute_positions:
            pe = sincos_2d(h, w, self.dim).to(l.device)
            l, r = l + pe, r + pe
        grid = torch.stack(torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij"), -1).reshape(-1, 2)
        l = torch.cat([self.cls.expand(b, 1, self.dim), l], dim=1)
        left_pos = torch.cat([torch.zeros(1, 2, dtype=grid.dtype), grid])  # CLS at (0, 0): not rotated
        head_dim = self.dim // self.heads
        to = lambda tables: [(cos.to(l.device), sin.to(l.device)) for cos, sin in tables]
        left_rope = to(rope_tables(head_dim, left_pos, self.rope_base))
        right_rope = to(rope_tables(head_dim, grid, self.rope_base))
        for layer in self.layers:
            l, r = stereo_layer(layer, l, r, left_rope, right_rope)
        l = self.norm(l)  # ours norms the right stream too; the CLS readout never reads it
        pooled = l[:, 0] if extra is None else torch.cat([l[:, 0], extra], 1)
        return self.head(pooled)


# ---------------------------------------------------------------------------------------------
# encoders


class DinoFeatures(nn.Module):
    """policy/encoder/dino.rs: frozen ViT-S/14 -> patch map -> bilinear to stride x grid -> conv."""

    def __init__(self, stride):
        super().__init__()
        self.vit = DinoVisionTransformer()
        del self.vit.mask_token  # pretraining only; our DinoV2 has no such parameter
        self.vit.requires_grad_(False)
        self.down = nn.Conv2d(DINO["dim"], DINO["channels"], stride, stride)
        self.stride = stride
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).reshape(1, 3, 1, 1), persistent=False)

    def forward(self, images, grid):
        """images (N, 3, h, w) in [-1, 1] -> (N, channels, gh, gw)"""
        gh, gw = grid
        with torch.no_grad():
            x = ((images.detach() + 1.0) * 0.5 - self.mean) / self.std
            size = DINO["input_size"]
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
            patches = self.vit.forward_patch_tokens(x)
            up = F.interpolate(patches, size=(gh * self.stride, gw * self.stride), mode="bilinear", align_corners=False)
        return self.down(up)


def crop_offsets(n, size, crop, gen):
    """crop.rs crop_offsets: random (row, col) per sample with a generator, centred without."""
    rng = (size[0] - crop[0], size[1] - crop[1])
    if gen is None:
        return [(rng[0] // 2, rng[1] // 2)] * n
    r = torch.randint(0, rng[0] + 1, (n,), generator=gen).tolist()
    c = torch.randint(0, rng[1] + 1, (n,), generator=gen).tolist()
    return list(zip(r, c))


def crop_frames(frames, offsets, crop):
    """crop.rs crop_frames: (B, To, C, H, W) -> (B*To, C, h, w), each frame at its offset."""
    b, to, c, h, w = frames.shape
    x = frames.reshape(b * to, c, h, w)
    if all(o == offsets[0] for o in offsets):
        r, k = offsets[0]
        return x[:, :, r:r + crop[0], k:k + crop[1]]
    return torch.cat([x[i:i + 1, :, r:r + crop[0], k:k + crop[1]] for i, (r, k) in enumerate(offsets)], 0)


class StereoViewEncoder(nn.Module):
    def __init__(self, p, view, crop):
        super().__init__()
        self.backbone = ResNet18(p["base_width"])
        self.fpn = FPN(self.backbone.stage_channels, p["fpn_width"])
        self.dino = DinoFeatures(4 << p["token_level"]) if p["dino"] and view in DINO["views"] else None
        extra = DINO["channels"] if self.dino is not None else 0
        k = p["keypoints"]
        # policy/encoder/stereo.rs: C5 keypoints of both images (shared) join the readout
        c5 = (c5_size(crop[0]), c5_size(crop[1]))
        self.keypoints = SpatialSoftmax(self.backbone.stage_channels[3], *c5, k) if k else None
        self.transformer = StereoTransformer(p["fpn_width"] + extra, p["dim"], p["heads"], **TRANSFORMER,
                                             absolute_positions=not p["dino"], extra_dim=4 * k)


class StereoEncoder(nn.Module):
    """policy/encoder/stereo.rs: one network per view, shared by its left and right image."""

    def __init__(self, preset, views, image_size):
        super().__init__()
        self.p = ENCODER_PRESETS[preset]
        self.image_size, self.crop = image_size, crop_size(image_size)
        self.views = nn.ModuleList([StereoViewEncoder(self.p, v, self.crop) for v in range(views)])
        self.feature_dim = views * TRANSFORMER["out_dim"]

    def forward(self, views, gen=None):
        """views: V of (left, right), each (B, To, 3, H, W) -> (B, To, F)"""
        feats = []
        for (left, right), net in zip(views, self.views):
            b, to, _, h, w = left.shape
            n = b * to
            offsets = crop_offsets(n, (h, w), self.crop, gen)  # the same for left and right
            pair = torch.cat([crop_frames(left, offsets, self.crop), crop_frames(right, offsets, self.crop)], 0)
            stages = net.backbone(pair)
            tokens = fpn_level(net.fpn, stages, self.p["token_level"])
            th, tw = tokens.shape[-2:]
            if net.dino is not None:
                tokens = torch.cat([tokens, net.dino(pair, (th, tw))], 1)
            points = None
            if net.keypoints is not None:
                kp = net.keypoints(stages[3])  # (2N, 2K)
                points = torch.cat([kp[:n], kp[n:]], 1)
            feats.append(net.transformer(tokens[:n], tokens[n:], points).reshape(b, to, -1))
        return torch.cat(feats, 2)


class CameraEncoder(nn.Module):
    def __init__(self, base_width, crop):
        super().__init__()
        self.backbone = ResNet18(base_width)
        c5 = self.backbone.stage_channels[3]
        self.pool = SpatialSoftmax(c5, c5_size(crop[0]), c5_size(crop[1]), RGB["keypoints"])
        self.linear = nn.Linear(2 * RGB["keypoints"], RGB["feature_dim"])

    def forward(self, x):
        return F.relu(self.linear(self.pool(self.backbone(x)[3])))


class RgbEncoder(nn.Module):
    """policy/encoder/rgb.rs: one network per camera (view-major; right after left for Multi-View)."""

    def __init__(self, preset, views, image_size, right_as_camera):
        super().__init__()
        self.crop = crop_size(image_size)
        self.right_as_camera = right_as_camera
        per_view = 2 if right_as_camera else 1
        base = ENCODER_PRESETS[preset]["base_width"]
        self.cameras = nn.ModuleList([CameraEncoder(base, self.crop) for _ in range(views * per_view)])
        self.feature_dim = views * per_view * RGB["feature_dim"]

    def forward(self, views, gen=None):
        images = []
        for left, right in views:
            images.append(left)
            if self.right_as_camera:
                images.append(right)
        feats = []
        for image, net in zip(images, self.cameras):
            b, to, _, h, w = image.shape
            offsets = crop_offsets(b * to, (h, w), self.crop, gen)  # independent per camera
            feats.append(net(crop_frames(image, offsets, self.crop)).reshape(b, to, -1))
        return torch.cat(feats, 2)


def build_encoder(variant, preset, views, image_size):
    if variant == "stereo":
        return StereoEncoder(preset, views, image_size)
    if variant in ("rgb", "multi-view"):
        return RgbEncoder(preset, views, image_size, variant == "multi-view")
    raise SystemExit(f"unknown variant {variant!r} (expected one of {', '.join(VARIANTS)})")


# ---------------------------------------------------------------------------------------------
# diffusion head and policy


class CachedUnet(ConditionalUnet1D):
    """The reference UNet plus our FiLM cache (diffusion/unet/model.rs): the observation half of
    every FiLM projection (and its bias) once per sample call, the step half at every step."""

    def blocks(self):
        """Every residual block in our traversal order: down, mid, up."""
        for level in self.down_modules:
            yield level[0]
            yield level[1]
        yield from self.mid_modules
        for level in self.up_modules:
            yield level[0]
            yield level[1]

    def prepare_condition(self, global_cond):
        e = self.diffusion_step_encoder[1].in_features
        m = F.mish(global_cond)
        return [F.linear(m, blk.cond_encoder[1].weight[:, e:], blk.cond_encoder[1].bias) for blk in self.blocks()]

    def forward_cached(self, sample, timestep, cache):
        e = self.diffusion_step_encoder[1].in_features
        m = F.mish(self.diffusion_step_encoder(timestep.expand(sample.shape[0])))
        films = iter([F.linear(m, blk.cond_encoder[1].weight[:, :e]) + c for blk, c in zip(self.blocks(), cache)])

        def res(blk, x):
            out = blk.blocks[0](x)
            film = next(films).reshape(x.shape[0], 2, blk.out_channels, 1)
            out = blk.blocks[1](film[:, 0] * out + film[:, 1])
            return out + blk.residual_conv(x)

        x = sample.moveaxis(-1, -2)
        h = []
        for r1, r2, downsample in self.down_modules:
            x = res(r2, res(r1, x))
            h.append(x)
            x = downsample(x)
        for mid in self.mid_modules:
            x = res(mid, x)
        for r1, r2, upsample in self.up_modules:
            x = torch.cat((x, h.pop()), dim=1)
            x = upsample(res(r2, res(r1, x)))
        return self.final_conv(x).moveaxis(-1, -2)


def scheduler(kind, steps):
    """SchedulerConfig::ddpm / ::ddim(steps) as diffusers configures them."""
    common = dict(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", prediction_type="epsilon",
                  clip_sample=True, clip_sample_range=1.0)
    if kind == "ddpm":
        s = DDPMScheduler(variance_type="fixed_small", **common)
    else:
        s = DDIMScheduler(set_alpha_to_one=True, steps_offset=0, timestep_spacing="leading", **common)
    s.set_timesteps(steps)
    return s


class Policy(nn.Module):
    """policy/policy.rs DiffusionPolicy (identity-initialised min-max normalizers)."""

    def __init__(self, variant, preset, views, image_size, state_dim, action_dim, unet_preset):
        super().__init__()
        self.encoder = build_encoder(variant, preset, views, image_size)
        self.global_cond_dim = OBS_STEPS * (self.encoder.feature_dim + state_dim)
        self.unet = CachedUnet(action_dim, self.global_cond_dim, down_dims=UNET_PRESETS[unet_preset])
        for name, d in (("state", state_dim), ("action", action_dim)):
            self.register_buffer(f"{name}_scale", torch.ones(d), persistent=False)
            self.register_buffer(f"{name}_offset", torch.zeros(d), persistent=False)
        self.action_dim = action_dim

    def condition(self, views, state, gen=None):
        """-> (B, To*(F + Ds)), time-major"""
        per_step = torch.cat([self.encoder(views, gen), state * self.state_scale + self.state_offset], 2)
        return per_step.reshape(per_step.shape[0], -1)

    def loss(self, views, state, actions, gen, train_sched):
        cond = self.condition(views, state, gen)
        actions = actions * self.action_scale + self.action_offset
        t = torch.randint(0, 100, (actions.shape[0],), generator=gen)
        noise = torch.randn(actions.shape, generator=gen).to(actions.device)
        noisy = train_sched.add_noise(actions, noise, t.to(actions.device))
        prediction = self.unet(noisy, t.to(actions.device).float(), cond)
        return F.mse_loss(prediction, noise)

    def sample(self, views, state, sched, gen, cache_film=True):
        cond = self.condition(views, state)
        cache = self.unet.prepare_condition(cond) if cache_film else None
        b = cond.shape[0]
        x = torch.randn((b, HORIZON, self.action_dim), generator=gen, device=cond.device)
        for t in sched.timesteps:
            tt = torch.full((b,), float(t), device=cond.device)
            out = self.unet.forward_cached(x, tt, cache) if cache_film else self.unet(x, tt, cond)
            x = sched.step(out, t, x, generator=gen).prev_sample
        return (x - self.action_offset) / self.action_scale


def counts(module):
    trainable = sum(p.numel() for p in module.parameters() if p.requires_grad)
    frozen = sum(p.numel() for p in module.parameters() if not p.requires_grad)
    return trainable, frozen


def param_report(policy):
    et, ef = counts(policy.encoder)
    ut, uf = counts(policy.unet)
    return {"encoder": et + ef, "encoder_trainable": et, "encoder_frozen": ef, "unet": ut + uf,
            "trainable": et + ut, "frozen": ef + uf, "global_cond_dim": policy.global_cond_dim}


def ours(binary, variant, preset, views, image_size, unet_preset, action_dim, cond_dim):
    """Our counts from `stereopolicy inspect` (no build: runs an existing binary)."""
    run = lambda *a: json.loads(subprocess.run([binary, "inspect", *a], check=True, capture_output=True, text=True).stdout)
    enc = run("encoder", "--variant", variant, "--preset", preset, "--views", str(views),
              "--image-size", str(image_size[0]), str(image_size[1]))
    unet = run("unet", "--preset", unet_preset, "--action-dim", str(action_dim), "--cond-dim", str(cond_dim))
    return {"encoder_trainable": enc["params"]["trainable"], "encoder_frozen": enc["params"]["frozen"],
            "unet": unet["params"]["total"], "global_cond_dim": OBS_STEPS * (enc["feature_dim_per_step"] + 10)}


def print_params(params, binary, setup):
    print("| variant | module | PyTorch | ours | |\n|---|---|---|---|---|")
    for variant, p in params.items():
        theirs = ours(binary, variant, *setup(variant, p)) if binary else {}
        for key in ("encoder_trainable", "encoder_frozen", "unet", "global_cond_dim"):
            o = theirs.get(key)
            flag = "" if o is None else ("ok" if o == p[key] else f"DIFFERS by {p[key] - o:+d}")
            print(f"| {variant} | {key} | {p[key]} | {'' if o is None else o} | {flag} |")


# ---------------------------------------------------------------------------------------------
# timing


def timed(repeats, fn, sync):
    """(median, p90) ms of `repeats` calls after one warm-up, as our bench's `timed`."""
    fn()
    sync()
    times = []
    for _ in range(max(repeats, 1)):
        start = time.perf_counter()
        fn()
        sync()
        times.append((time.perf_counter() - start) * 1e3)
    times.sort()
    return times[round((len(times) - 1) * 0.5)], times[round((len(times) - 1) * 0.9)]


def make_sync(device):
    return (lambda: torch.cuda.synchronize()) if device.type == "cuda" else (lambda: None)


def latency_rows(a, device):
    """Every variant's policy built once, and the rows to time: (key, label, timings per round,
    function). The FiLM cache is checked against the plain forward first."""
    size, views, state_dim, action_dim = a.image_size, 2, 10, 7
    unet_preset = a.preset if a.preset in UNET_PRESETS else "paper"
    gen = torch.Generator(device=device).manual_seed(0)
    rows, params = [], {}
    for variant in a.variants:
        torch.manual_seed(0)
        policy = Policy(variant, a.preset, views, size, state_dim, action_dim, unet_preset).to(device).eval()
        params[variant] = param_report(policy)
        img = lambda: torch.rand(1, OBS_STEPS, 3, *size, device=device) * 2 - 1
        obs = [(img(), img()) for _ in range(views)]
        state = torch.rand(1, OBS_STEPS, state_dim, device=device) * 2 - 1
        x = torch.randn(1, HORIZON, action_dim, device=device)
        t = torch.tensor([50.0], device=device)
        with torch.inference_mode():
            cond = policy.condition(obs, state)
            cache = policy.unet.prepare_condition(cond)
            cached, plain = policy.unet.forward_cached(x, t, cache), policy.unet(x, t, cond)
            err = (cached - plain).abs().max().item()
            assert err < 1e-3 * (1 + plain.abs().max().item()), f"FiLM cache differs from the forward by {err}"
        measures = [
            ("encode", "observation encoding", 1, lambda p=policy, o=obs, s=state: p.condition(o, s)),
            ("step", "one denoising step (FiLM cached)", a.step_repeats,
             lambda p=policy, c=cache: p.unet.forward_cached(x, t, c)),
            # The original ConditionalUnet1D's own forward (tools/golden/reference_unet.py): PyTorch's
            # speed on this machine, independent of our mirror's cached step.
            ("step-uncached", "one UNet forward (reference, uncached)", a.step_repeats,
             lambda p=policy, c=cond: p.unet(x, t, c)),
        ]
        for key, kind, steps in (("ddpm-100", "ddpm", 100), ("ddim-16", "ddim", 16), ("ddim-8", "ddim", 8)):
            sch = scheduler(kind, steps)
            measures.append((key, f"end to end, {key}", 1,
                             lambda p=policy, o=obs, s=state, sch=sch: p.sample(o, s, sch, gen,
                                                                                 cache_film=not a.no_film_cache)))
        rows += [(f"{variant}/{key}", f"{variant}: {label}", n, fn) for key, label, n, fn in measures if key in a.rows]
    return rows, params


def latency_round(rows, sync):
    """One round: every row timed its number of times, in milliseconds by key."""
    def once(fn):
        start = time.perf_counter()
        fn()
        sync()
        return (time.perf_counter() - start) * 1e3
    return {key: [once(fn) for _ in range(n)] for key, _, n, fn in rows}


def latency(a, device):
    """The latency rows alone: one warm-up round, then --repeats rounds; median and p90."""
    sync = make_sync(device)
    rows, params = latency_rows(a, device)
    samples = {key: [] for key, _, _, _ in rows}
    with torch.inference_mode():
        latency_round(rows, sync)
        for _ in range(max(a.repeats, 1)):
            for key, values in latency_round(rows, sync).items():
                samples[key] += values
    quantile = lambda v, q: sorted(v)[round((len(v) - 1) * q)]
    ms = {key: quantile(v, 0.5) for key, v in samples.items()}
    p90 = {key: quantile(v, 0.9) for key, v in samples.items()}
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} threads, {device}; batch 1, To {OBS_STEPS}, "
          f"T {HORIZON}, Da 7, Ds 10, 2 stereo views of {a.image_size[0]}x{a.image_size[1]} "
          f"(view 0 external), preset {a.preset}{', SDPA' if SDPA else ''}")
    print("| measurement | samples | median ms | p90 ms |\n|---|---|---|---|")
    for key, label, _, _ in rows:
        print(f"| {label} | {len(samples[key])} | {ms[key]:.1f} | {p90[key]:.1f} |")
    unet_preset = a.preset if a.preset in UNET_PRESETS else "paper"
    print_params(params, a.compare, lambda v, p: (a.preset, 2, a.image_size, unet_preset, 7, p["global_cond_dim"]))
    print(json.dumps({**build_info(device), "params": params, "ms": ms, "p90_ms": p90}))


def reset_peak_rss():
    """Linux: resets this process's peak RSS (VmHWM) to its current RSS, as crates/cli/src/memory.rs.
    False where /proc does not allow it (then no peak is reported)."""
    try:
        pathlib.Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_rss_mib():
    """VmHWM of this process in MiB, or None off Linux."""
    try:
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def make_train_step(a, device, variant):
    """The policy of `variant` as bench_train.rs builds it (UNet cpu-small, Ds 10, Da 10, To 2,
    T 16), AdamW (0.9, 0.999), eps 1e-8, weight decay 1e-6, lr 1e-4, a fixed random batch, and a
    function timing one step: (forward, backward, optimizer) milliseconds, each synchronised."""
    sync = make_sync(device)
    b, size, state_dim, action_dim = a.batch_size, a.image_size, 10, 10
    gen = torch.Generator().manual_seed(0)
    train_sched = DDPMScheduler(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", prediction_type="epsilon")
    torch.manual_seed(0)
    policy = Policy(variant, a.preset, a.views, size, state_dim, action_dim, "cpu-small").to(device).train()
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4,
                            betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-6)
    img = lambda: torch.rand(b, OBS_STEPS, 3, *size, device=device) * 2 - 1
    obs = [(img(), img()) for _ in range(a.views)]
    state = torch.rand(b, OBS_STEPS, state_dim, device=device) * 2 - 1
    actions = torch.rand(b, HORIZON, action_dim, device=device) * 2 - 1

    def step():
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss = policy.loss(obs, state, actions, gen, train_sched)
        loss.item()
        t1 = time.perf_counter()
        loss.backward()
        sync()
        t2 = time.perf_counter()
        opt.step()
        sync()
        t3 = time.perf_counter()
        return [(t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3]

    return policy, step, param_report(policy)


def train_interleaved(a, device):
    """One variant's training step in rounds driven by `stereopolicy bench train-step` (see
    latency_interleaved): ready after one warm-up step; each `round` line times one step and
    prints {"phases_ms": [forward, backward, optimizer]}; `done` prints the build, the parameters
    and the peak RSS of the steps."""
    if len(a.variants) != 1:
        raise SystemExit("--interleaved trains one variant per process")
    policy, step, params = make_train_step(a, device, a.variants[0])
    can_reset = reset_peak_rss()  # the step's peak, as ours: the policy is built
    step()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        command = line.strip()
        if command == "round":
            print(json.dumps({"phases_ms": step()}), flush=True)
        elif command == "done":
            break
        else:
            raise SystemExit(f"unknown command {command!r} (expected round or done)")
    print(json.dumps({**build_info(device), "params": params,
                      "peak_rss_mib": peak_rss_mib() if can_reset else None}), flush=True)


def train(a, device):
    """bench_train.rs bench_train_step alone: one warm-up, median of the repeats."""
    b, size, action_dim = a.batch_size, a.image_size, 10
    params, ms, rows, phases, peak = {}, {}, [], {}, {}
    for variant in a.variants:
        policy, step, params[variant] = make_train_step(a, device, variant)
        can_reset = reset_peak_rss()
        step()  # warm-up
        samples = [step() for _ in range(max(a.repeats, 1))]
        med_of = lambda f: sorted(f(s) for s in samples)[len(samples) // 2]
        phases[variant] = {"forward": med_of(lambda s: s[0]), "backward": med_of(lambda s: s[1]),
                           "optimizer": med_of(lambda s: s[2]), "step": med_of(sum)}
        peak[variant] = peak_rss_mib() if can_reset else None
        med = phases[variant]["step"]
        ms[variant] = med
        total = params[variant]["trainable"] + params[variant]["frozen"]
        rows.append((variant, total, med, b / (med / 1e3)))
        print(f"  {variant}: {med:.0f} ms", file=sys.stderr, flush=True)
        del policy, step
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} threads, {device}; training step, batch {b}, "
          f"{a.views} view(s) of {size[0]}x{size[1]} stereo pairs x To {OBS_STEPS}, encoder preset {a.preset}, UNet cpu-small")
    print(f"| encoder | parameters | step ms (median of {a.repeats}) | samples/s |\n|---|---|---|---|")
    for variant, total, med, sps in rows:
        print(f"| {variant} | {total} | {med:.0f} | {sps:.1f} |")
    print_params(params, a.compare, lambda v, p: (a.preset, a.views, size, "cpu-small", action_dim, p["global_cond_dim"]))
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "device": str(device),
                      "ms": ms, "samples_per_s": {v: sps for v, _, _, sps in rows}, "params": params,
                      "phases_ms": phases, "peak_rss_mib": peak}))


def parts(a, device):
    """bench_parts.rs: each part of a StereoPolicy-DP training step alone, forward then backward,
    on inputs of the step's shapes (B samples x To pairs, 2N crops); one warm-up, median of the
    repeats."""
    sync = make_sync(device)
    p = ENCODER_PRESETS[a.preset]
    if p["dino"]:
        sys.exit(f"parts times the CNN encoder; the {a.preset} preset adds DINOv2 features")
    torch.manual_seed(0)
    n, crop = a.batch_size * OBS_STEPS, crop_size(a.image_size)
    net = StereoViewEncoder(p, 1, crop).to(device).train()
    level = p["token_level"]
    cond_dim = OBS_STEPS * (TRANSFORMER["out_dim"] + 10)
    unet = CachedUnet(10, cond_dim, down_dims=UNET_PRESETS["cpu-small"]).to(device).train()
    crops = torch.rand(2 * n, 3, *crop, device=device) * 2 - 1
    with torch.no_grad():
        stages = [s.clone().requires_grad_() for s in net.backbone(crops)]
        tokens = fpn_level(net.fpn, stages, level)
    left, right = tokens[:n].clone().requires_grad_(), tokens[n:].clone().requires_grad_()
    points = None
    if net.keypoints is not None:  # the keypoints time with the transformer, as in train_parts.rs
        with torch.no_grad():
            kp = net.keypoints(stages[3])
        points = torch.cat([kp[:n], kp[n:]], 1).requires_grad_()
    cond = torch.randn(a.batch_size, cond_dim, device=device, requires_grad=True)
    noisy = torch.randn(a.batch_size, HORIZON, 10, device=device)
    noise = torch.randn(a.batch_size, HORIZON, 10, device=device)
    t = torch.tensor([float(i * 37 % 100) for i in range(a.batch_size)], device=device)
    losses = {
        "backbone": lambda: sum(s.sum() for s in net.backbone(crops)),
        "fpn": lambda: fpn_level(net.fpn, stages, level).sum(),
        "transformer": lambda: net.transformer(left, right, points).sum(),
        "unet": lambda: F.mse_loss(unet(noisy, t, cond), noise),
    }
    result = {}
    for key, loss_fn in losses.items():
        def run():
            t0 = time.perf_counter()
            loss = loss_fn()
            loss.item()
            t1 = time.perf_counter()
            loss.backward()
            sync()
            return [(t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3]
        run()
        samples = [run() for _ in range(max(a.repeats, 1))]
        med = lambda i: sorted(s[i] for s in samples)[len(samples) // 2]
        result[key] = {"forward": med(0), "backward": med(1)}
        print(f"  {key}: {med(0):.1f} + {med(1):.1f} ms", file=sys.stderr, flush=True)
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "device": str(device),
                      "parts_ms": result}))


def build_info(device):
    """What the peer ran on: torch's version and build (MKL, oneDNN), its threads."""
    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "device": str(device),
        "mkl": torch.backends.mkl.is_available(),
        "mkldnn": torch.backends.mkldnn.is_available(),
        "config": torch.__config__.show(),
        "parallel_info": torch.__config__.parallel_info(),
    }


def latency_interleaved(a, device):
    """The latency rows built once and warmed up; prints {"ready": ...}, then times one round per
    `round` line on stdin and prints its samples as one JSON line; `done` prints the build and
    parameters and exits. Our bench alternates these rounds with its own."""
    sync = make_sync(device)
    rows, params = latency_rows(a, device)
    with torch.inference_mode():
        latency_round(rows, sync)
        print(json.dumps({"ready": True}), flush=True)
        for line in sys.stdin:
            command = line.strip()
            if command == "round":
                print(json.dumps({"samples_ms": latency_round(rows, sync)}), flush=True)
            elif command == "done":
                break
            else:
                raise SystemExit(f"unknown command {command!r} (expected round or done)")
    print(json.dumps({**build_info(device), "params": params}), flush=True)


def main():
    global SDPA
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="mode", required=True)
    for name, variants, preset, size, repeats in (("latency", "rgb,stereo", "paper", (84, 84), 10),
                                                  ("train", "stereo,rgb,multi-view", "cpu-small", (64, 64), 5),
                                                  ("parts", "stereo", "cpu-small", (64, 64), 5)):
        s = sub.add_parser(name)
        s.add_argument("--variants", default=variants, type=lambda v: [x for x in v.split(",") if x])
        s.add_argument("--preset", default=preset, choices=ENCODER_PRESETS)
        s.add_argument("--image-size", nargs=2, type=int, default=list(size), metavar=("H", "W"))
        s.add_argument("--repeats", type=int, default=repeats)
        s.add_argument("--threads", type=int, default=2)
        s.add_argument("--device", default="cpu", help="cpu or cuda")
        s.add_argument("--sdpa", action="store_true", help="fused scaled_dot_product_attention (both sides run the explicit form)")
        s.add_argument("--compare", metavar="STEREOPOLICY", help="our binary: print its `inspect` counts beside these")
        if name == "latency":
            s.add_argument("--no-film-cache", action="store_true", help="sample with the reference forward at every step")
            s.add_argument("--rows", default=",".join(LATENCY_ROWS), type=lambda v: [x for x in v.split(",") if x],
                           help="which measurements (a subset of the default)")
            s.add_argument("--interleaved", action="store_true",
                           help="time one round per `round` line on stdin (stereopolicy bench latency drives it)")
            s.add_argument("--step-repeats", type=int, default=5, help="denoising-step timings per round")
        else:
            s.add_argument("--batch-size", type=int, default=64 if name == "train" else 32)
            s.add_argument("--views", type=int, default=1)
            if name == "train":
                s.add_argument("--interleaved", action="store_true",
                               help="time one step per `round` line on stdin (stereopolicy bench train-step drives it)")
    a = p.parse_args()
    for v in a.variants:
        if v not in VARIANTS:
            p.error(f"unknown variant {v!r} (expected one of {', '.join(VARIANTS)})")
    SDPA = a.sdpa
    torch.set_num_threads(a.threads)
    device = torch.device(a.device)
    if a.mode in ("latency", "train") and a.interleaved:
        {"latency": latency_interleaved, "train": train_interleaved}[a.mode](a, device)
        return
    {"latency": latency, "train": train, "parts": parts}[a.mode](a, device)


if __name__ == "__main__":
    main()
