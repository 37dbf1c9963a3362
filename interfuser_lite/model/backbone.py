"""ResNet backbones written out (He et al. 2016), no torchvision: BasicBlock, Bottleneck, ResNet.

Three variants, chosen by name in ModelConfig:
- "lite": a stem (3x3 conv, stride 2) and one stride-2 stage per entry of `lite_widths`,
  BasicBlocks; with three stages the output stride is 16 (112 px -> 7x7, 64 px -> 4x4).
- "resnet18": the paper's LiDAR backbone, BasicBlocks [2, 2, 2, 2], 512 channels, stride 32.
- "resnet50": the paper's camera backbone, Bottlenecks [3, 4, 6, 3], 2048 channels, stride 32.
All return the last stage's feature map (B, C, H / stride, W / stride) (the paper's
"output of stage 4"); there is no pooling or classifier.
"""
from __future__ import annotations

import torch
import torch.nn as nn


def skip_projection(c_in: int, c_out: int, stride: int) -> nn.Module | None:
    """A 1x1 conv + BN on the skip path when the block changes the shape (ResNet option B);
    None (the identity) when it does not."""
    if stride == 1 and c_in == c_out:
        return None
    return nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm2d(c_out))


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection; `expansion` = 1 (ResNet-18/34)."""

    expansion = 1

    def __init__(self, c_in: int, c_mid: int, stride: int = 1):
        super().__init__()
        c_out = c_mid * self.expansion
        self.conv1 = nn.Conv2d(c_in, c_mid, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_mid)
        self.conv2 = nn.Conv2d(c_mid, c_out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = skip_projection(c_in, c_out, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3 (carrying the stride, as in torchvision's "ResNet v1.5"), 1x1 expand x4."""

    expansion = 4

    def __init__(self, c_in: int, c_mid: int, stride: int = 1):
        super().__init__()
        c_out = c_mid * self.expansion
        self.conv1 = nn.Conv2d(c_in, c_mid, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_mid)
        self.conv2 = nn.Conv2d(c_mid, c_mid, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_mid)
        self.conv3 = nn.Conv2d(c_mid, c_out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = skip_projection(c_in, c_out, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """Stem + stages of residual blocks. forward: (B, 3, H, W) -> (B, out_channels, H/s, W/s).

    stem "imagenet": 7x7 conv stride 2 + 3x3 max-pool stride 2 (stride 4, the standard ResNet);
    stem "small": one 3x3 conv stride 2 (a 112 px image has no pixels to spare).
    Stage k has `blocks[k]` blocks of width `widths[k]`; the first block of every stage but
    the first after an "imagenet" stem halves the resolution.
    """

    def __init__(
        self,
        block: type[BasicBlock] | type[Bottleneck],
        blocks: tuple[int, ...],
        widths: tuple[int, ...],
        stem: str = "imagenet",
        stem_channels: int = 64,
        in_channels: int = 3,
    ):
        super().__init__()
        if stem == "imagenet":
            self.stem = nn.Sequential(
                nn.Conv2d(in_channels, stem_channels, 7, stride=2, padding=3, bias=False),
                nn.BatchNorm2d(stem_channels),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(3, stride=2, padding=1),
            )
            strides = [1] + [2] * (len(blocks) - 1)
            self.stride = 4 * 2 ** (len(blocks) - 1)
        elif stem == "small":
            self.stem = nn.Sequential(
                nn.Conv2d(in_channels, stem_channels, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(stem_channels),
                nn.ReLU(inplace=True),
            )
            strides = [2] * len(blocks)
            self.stride = 2 * 2 ** len(blocks)
        else:
            raise ValueError(f"stem must be 'imagenet' or 'small', got {stem!r}")
        stages = []
        c_in = stem_channels
        for n, width, stride in zip(blocks, widths, strides):
            layers = []
            for b in range(n):
                layers.append(block(c_in, width, stride if b == 0 else 1))
                c_in = width * block.expansion
            stages.append(nn.Sequential(*layers))
        self.stages = nn.Sequential(*stages)
        self.out_channels = c_in
        for m in self.modules():  # He init for convolutions, as in the ResNet paper
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


def make_backbone(name: str, lite_widths=(32, 64, 96), lite_blocks=(1, 1, 1), lite_stem=24) -> ResNet:
    """Build a backbone by ModelConfig name: "lite", "resnet18" or "resnet50"."""
    if name == "lite":
        return ResNet(BasicBlock, tuple(lite_blocks), tuple(lite_widths), stem="small", stem_channels=lite_stem)
    if name == "resnet18":
        return ResNet(BasicBlock, (2, 2, 2, 2), (64, 128, 256, 512))
    if name == "resnet50":
        return ResNet(Bottleneck, (3, 4, 6, 3), (64, 128, 256, 512))
    raise ValueError(f"unknown backbone {name!r}; choose 'lite', 'resnet18' or 'resnet50'")
