"""RGBD-3DDA's lifting and head as the paper's appendix describes them, written independently of
crates/policy/src/encoder/rgbd_3dda.rs.

Each token of an (N, C, th, tw) feature grid of `stride` pixels is lifted to the world point of
its centre pixel (u = j * stride + stride // 2, v likewise, sampled at the pixel centre + 0.5):
z-depth back-projected through the intrinsics with OpenCV camera axes, then through
world_from_camera. Tokens with no depth return (0) are left out of the max-pool. `mlp` is an
nn.Sequential of Linear, GELU per layer over (feature, xyz); `projection` a Linear.
"""
import torch
import torch.nn as nn


def lift(depth, intrinsics, world_from_camera, grid, stride):
    """depth (N, H, W) metres -> xyz (N, th*tw, 3), valid (N, th*tw)"""
    n, h, w = depth.shape
    th, tw = grid
    fx, fy, cx, cy = intrinsics
    rows = torch.clamp(torch.arange(th) * stride + stride // 2, max=h - 1)
    cols = torch.clamp(torch.arange(tw) * stride + stride // 2, max=w - 1)
    v, u = torch.meshgrid(rows, cols, indexing="ij")
    d = depth[:, v, u].reshape(n, -1)
    x = (u.reshape(-1).to(depth.dtype) + 0.5 - cx) / fx * d
    y = (v.reshape(-1).to(depth.dtype) + 0.5 - cy) / fy * d
    camera = torch.stack([x, y, d, torch.ones_like(d)], -1)  # (N, T, 4)
    world = camera @ world_from_camera.to(depth.dtype).T
    valid = (d > 0).to(depth.dtype)
    return world[..., :3] * valid[..., None], valid


class LiftedTokenHead(nn.Module):
    def __init__(self, in_channels, widths, out_channels):
        super().__init__()
        layers, width = [], in_channels + 3
        for wd in widths:
            layers += [nn.Linear(width, wd), nn.GELU()]
            width = wd
        self.mlp = nn.Sequential(*layers)
        self.projection = nn.Linear(width, out_channels)

    def forward(self, features, xyz, valid):
        """features (N, C, th, tw), xyz (N, T, 3), valid (N, T) -> (N, out)"""
        n, c = features.shape[:2]
        tokens = torch.cat([features.reshape(n, c, -1).transpose(1, 2), xyz], -1)
        h = self.mlp(tokens).masked_fill(valid[..., None] == 0, float("-inf"))
        pooled = torch.max(h, 1)[0]
        any_valid = valid.max(1)[0][:, None]
        pooled = torch.where(any_valid > 0, pooled, torch.zeros_like(pooled))
        return self.projection(pooled)
