"""PyTorch reference of the vision blocks, written for fixture generation, with torchvision's
parameter names: ResNet18 (BatchNorm replaced by GroupNorm(C/16, C) as Diffusion Policy's
`replace_bn_with_gn` does), torchvision's FeaturePyramidNetwork (no extra block), and
robomimic's SpatialSoftmax (1x1 keypoint conv, softmax over pixels, expected x/y on a [-1, 1]
grid; output (B, 2K) as [x0, y0, x1, y1, ...])."""
import torch
import torch.nn as nn
import torch.nn.functional as F


NORM = {"group": lambda c: nn.GroupNorm(c // 16, c), "batch": nn.BatchNorm2d}
norm_kind = "group"


def gn(c):
    """The norm of the network being built: GroupNorm(C/16) or BatchNorm (set `norm_kind`)."""
    return NORM[norm_kind](c)


class BasicBlock(nn.Module):
    def __init__(self, c_in, c_out, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = gn(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = gn(c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), gn(c_out))

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        identity = x if self.downsample is None else self.downsample(x)
        return F.relu(out + identity)


class ResNet18(nn.Module):
    """torchvision's ResNet18 layout; `base_width` 64 is torchvision's (ours: ResNet18Config)."""

    def __init__(self, base_width=64):
        super().__init__()
        self.conv1 = nn.Conv2d(3, base_width, 7, 2, 3, bias=False)
        self.bn1 = gn(base_width)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths = [m * base_width for m in (1, 2, 4, 8)]
        self.stage_channels = widths
        c_in = base_width
        for i, c in enumerate(widths):
            stride = 1 if i == 0 else 2
            setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(c_in, c, stride), BasicBlock(c, c, 1)))
            c_in = c

    def forward(self, x):
        """x (B, 3, H, W) -> [C2, C3, C4, C5] (strides 4, 8, 16, 32)."""
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        feats = []
        for i in range(4):
            x = getattr(self, f"layer{i + 1}")(x)
            feats.append(x)
        return feats


class FPN(nn.Module):
    def __init__(self, in_channels=(64, 128, 256, 512), width=256):
        super().__init__()
        self.inner_blocks = nn.ModuleList([nn.Sequential(nn.Conv2d(c, width, 1)) for c in in_channels])
        self.layer_blocks = nn.ModuleList([nn.Sequential(nn.Conv2d(width, width, 3, padding=1)) for _ in in_channels])

    def forward(self, feats):
        last = self.inner_blocks[-1](feats[-1])
        results = [self.layer_blocks[-1](last)]
        for i in range(len(feats) - 2, -1, -1):
            lateral = self.inner_blocks[i](feats[i])
            top_down = F.interpolate(last, size=lateral.shape[-2:], mode="nearest")
            last = lateral + top_down
            results.insert(0, self.layer_blocks[i](last))
        return results


class SpatialSoftmax(nn.Module):
    def __init__(self, channels, height, width, keypoints):
        super().__init__()
        self.keypoints = nn.Conv2d(channels, keypoints, 1)
        pos_x, pos_y = torch.meshgrid(torch.linspace(-1, 1, width), torch.linspace(-1, 1, height), indexing="xy")
        self.register_buffer("pos_x", pos_x.reshape(1, -1))
        self.register_buffer("pos_y", pos_y.reshape(1, -1))
        self.k = keypoints

    def forward(self, x):
        b = x.shape[0]
        logits = self.keypoints(x).reshape(b * self.k, -1)
        attention = torch.softmax(logits, dim=-1)
        ex = (self.pos_x.to(x.dtype) * attention).sum(1, keepdim=True)
        ey = (self.pos_y.to(x.dtype) * attention).sum(1, keepdim=True)
        return torch.cat([ex, ey], 1).reshape(b, self.k * 2)
