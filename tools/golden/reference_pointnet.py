"""Point-cloud encoders as their reference code builds them (crates/vision/src/point_net.rs).

DP3's PointNetEncoderXYZ (use_layernorm=True, final_norm="layernorm"): an nn.Sequential `mlp` of
Linear, LayerNorm, ReLU per layer over 3-64-128-256, max over the points, `final_projection`
= Sequential(Linear(256, out), LayerNorm(out)). PCD-PointNet: `mlp` of Linear, GELU per layer
over 6-256-256-256, max over the points, `final_projection` = Linear(256, 128).
"""
import torch
import torch.nn as nn


class PointNetEncoderXYZ(nn.Module):
    def __init__(self, in_channels=3, widths=(64, 128, 256), out_channels=64):
        super().__init__()
        layers, width = [], in_channels
        for w in widths:
            layers += [nn.Linear(width, w), nn.LayerNorm(w), nn.ReLU()]
            width = w
        self.mlp = nn.Sequential(*layers)
        self.final_projection = nn.Sequential(nn.Linear(width, out_channels), nn.LayerNorm(out_channels))

    def forward(self, x):
        """x (B, N, 3) -> (B, out)"""
        return self.final_projection(torch.max(self.mlp(x), 1)[0])


class PcdPointNet(nn.Module):
    def __init__(self, in_channels=6, widths=(256, 256, 256), out_channels=128):
        super().__init__()
        layers, width = [], in_channels
        for w in widths:
            layers += [nn.Linear(width, w), nn.GELU()]
            width = w
        self.mlp = nn.Sequential(*layers)
        self.final_projection = nn.Linear(width, out_channels)

    def forward(self, x):
        """x (B, N, 6) -> (B, out)"""
        return self.final_projection(torch.max(self.mlp(x), 1)[0])
