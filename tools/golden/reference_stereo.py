"""PyTorch reference of the Stereo Transformer pieces (our design, DESIGN.md 4.1), written for
fixture generation. Module attribute names equal the Rust field names, so a state dict loads
through burn-store's PyTorch adapter without remapping.

RoPE2D follows CroCo (naver/croco models/pos_embed.py, RoPE2D with freq=100): rotate-half
layout within each half of the head dimension; first half by row, second half by column.
"""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def rope_1d(x, pos, base):
    """x (..., N, D'), pos (N) -> rotated; frequencies base^(-2i/D'), pairs (i, i + D'/2)."""
    d = x.shape[-1]
    inv_freq = 1.0 / (base ** (torch.arange(0, d, 2, dtype=torch.float64) / d))
    freqs = pos.double()[:, None] * inv_freq[None, :]
    freqs = torch.cat((freqs, freqs), dim=-1)
    cos, sin = freqs.cos().to(x.dtype), freqs.sin().to(x.dtype)
    x1, x2 = x[..., : d // 2], x[..., d // 2:]
    return x * cos + torch.cat((-x2, x1), dim=-1) * sin


def rope_2d(tokens, positions, base=100.0):
    """tokens (B, H, N, D), positions (N, 2) of (row, col)."""
    half = tokens.shape[-1] // 2
    y = rope_1d(tokens[..., :half], positions[:, 0], base)
    x = rope_1d(tokens[..., half:], positions[:, 1], base)
    return torch.cat((y, x), dim=-1)


class Attention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v, self.proj = (nn.Linear(dim, dim) for _ in range(4))

    def split(self, x):
        b, n, d = x.shape
        return x.reshape(b, n, self.heads, d // self.heads).transpose(1, 2)

    def forward(self, query, context, rope=None):
        b, nq, d = query.shape
        q, k, v = self.split(self.q(query)), self.split(self.k(context)), self.split(self.v(context))
        if rope is not None:
            q_pos, k_pos = rope
            q, k = rope_2d(q, q_pos), rope_2d(k, k_pos)
        w = torch.softmax(q @ k.transpose(2, 3) / math.sqrt(d // self.heads), dim=-1)
        return self.proj((w @ v).transpose(1, 2).reshape(b, nq, d))


class Mlp(nn.Module):
    def __init__(self, dim, hidden, out):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(dim, hidden), nn.Linear(hidden, out)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class StereoLayer(nn.Module):
    def __init__(self, dim, heads, mlp_ratio=4):
        super().__init__()
        self.norm_self, self.norm_cross, self.norm_other, self.norm_mlp = (nn.LayerNorm(dim) for _ in range(4))
        self.self_attn, self.cross_attn = Attention(dim, heads), Attention(dim, heads)
        self.mlp = Mlp(dim, dim * mlp_ratio, dim)

    def forward(self, left, right, left_pos, right_pos):
        h = self.norm_self(left)
        left = left + self.self_attn(h, h)
        h = self.norm_self(right)
        right = right + self.self_attn(h, h)
        new_left = left + self.cross_attn(self.norm_cross(left), self.norm_other(right), (left_pos, right_pos))
        new_right = right + self.cross_attn(self.norm_cross(right), self.norm_other(left), (right_pos, left_pos))
        return (new_left + self.mlp(self.norm_mlp(new_left)), new_right + self.mlp(self.norm_mlp(new_right)))
