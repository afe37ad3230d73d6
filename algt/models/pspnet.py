"""PSPNet ego-lane regression (the UrbanLaneGraph baseline's regressor) and its two-stage stack.

``PSPNet``: dilated ResNet encoder (output stride 8) -> pyramid pooling over bins 1, 2, 3, 6 ->
1x1 bottleneck (the *features*) -> upsampling decoder (3x3 conv, BN, PReLU at 1/8, 1/4, 1/2 of
the input, 2x bilinear between) -> 1x1 conv to one channel -> bilinear to the input resolution:
regression-mask logits.

``EgoLaneRegressor``: the context net (RGB -> all-lane centre-line mask) and the ego net
(RGB + sigmoid(context mask), 4 channels -> ego successor mask). Its features (F1 of the method)
are the ego net's pyramid-pooled encoder features.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from algt.models.resnet import resnet_trunk

__all__ = ["PyramidPooling", "PSPNet", "EgoLaneRegressor", "build"]

PYRAMID_BINS = (1, 2, 3, 6)
DECODER_CHANNELS = (256, 64, 64)


class PyramidPooling(nn.Module):
    """x (B, C, h, w) -> (B, C + len(bins) * C // len(bins), h, w): x and its bin-pooled summaries upsampled."""

    def __init__(self, in_channels: int, bins=PYRAMID_BINS):
        super().__init__()
        branch = in_channels // len(bins)
        # No BatchNorm in the branches: the 1x1 bin has one value per channel and image, which
        # BatchNorm cannot normalise at batch size 1.
        self.branches = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), nn.Conv2d(in_channels, branch, 1), nn.ReLU(inplace=True)) for b in bins
        )
        self.out_channels = in_channels + branch * len(bins)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        pooled = [F.interpolate(b(x), size=size, mode="bilinear", align_corners=False) for b in self.branches]
        return torch.cat([x, *pooled], dim=1)


class PSPNet(nn.Module):
    """images (B, in_channels, H, W), ImageNet-normalised -> mask logits (B, 1, H, W)."""

    def __init__(self, encoder: str = "resnet50", in_channels: int = 3, output_stride: int = 8,
                 pretrained: bool = False, weights_path=None):
        super().__init__()
        self.encoder, enc_channels = resnet_trunk(encoder, output_stride, in_channels, pretrained, weights_path)
        self.pyramid = PyramidPooling(enc_channels)
        self.num_channels = 512 if enc_channels >= 2048 else 256
        self.bottleneck = nn.Sequential(
            nn.Conv2d(self.pyramid.out_channels, self.num_channels, 1, bias=False),
            nn.BatchNorm2d(self.num_channels), nn.ReLU(inplace=True),
        )
        # The convolutions run at 1/8, 1/4 and 1/2 of the input and the logits are upsampled the
        # last 2x: the SDF targets are smooth (20 px fall-off), and a conv at full resolution
        # would cost as much as the whole encoder on CPU.
        layers: list[nn.Module] = [nn.Dropout2d(0.1)]
        layers += [nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)
                   for _ in range({8: 0, 16: 1, 32: 2}[output_stride])]
        prev = self.num_channels
        for i, ch in enumerate(DECODER_CHANNELS):
            if i:
                layers.append(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False))
            layers += [nn.Conv2d(prev, ch, 3, padding=1, bias=False), nn.BatchNorm2d(ch), nn.PReLU()]
            prev = ch
        self.decoder = nn.Sequential(*layers)
        self.head = nn.Conv2d(prev, 1, 1)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> features (B, num_channels, H/os, W/os)."""
        return self.bottleneck(self.pyramid(self.encoder(x)))

    def decode(self, features: torch.Tensor, size) -> torch.Tensor:
        """features -> mask logits (B, 1, *size)."""
        logits = self.head(self.decoder(features))
        if logits.shape[-2:] != tuple(size):
            logits = F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
        return logits

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x), x.shape[-2:])


class EgoLaneRegressor(nn.Module):
    """Stacked context and ego PSPNets.

    ``forward(x)`` with x (B, 3, H, W) ImageNet-normalised returns ``features`` (B, C, H/8, W/8),
    ``context_mask`` and ``ego_mask`` logits (B, 1, H, W); ``with_ego_mask=False`` skips the ego
    net's decoder (its mask is then absent).
    """

    def __init__(self, encoder: str = "resnet50", output_stride: int = 8, pretrained: bool = False, weights_path=None):
        super().__init__()
        self.context_net = PSPNet(encoder, 3, output_stride, pretrained, weights_path)
        self.ego_net = PSPNet(encoder, 4, output_stride, pretrained, weights_path)
        self.num_channels = self.ego_net.num_channels

    def forward(self, x: torch.Tensor, with_ego_mask: bool = True) -> dict[str, torch.Tensor]:
        context = self.context_net(x)
        features = self.ego_net.encode(torch.cat([x, context.sigmoid()], dim=1))
        out = {"features": features, "context_mask": context}
        if with_ego_mask:
            out["ego_mask"] = self.ego_net.decode(features, x.shape[-2:])
        return out


def build(cfg: dict) -> EgoLaneRegressor:
    return EgoLaneRegressor(cfg.get("encoder") or "resnet50", cfg.get("output_stride") or 8,
                            cfg.get("pretrained", False), cfg.get("weights_path"))
