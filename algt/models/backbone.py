"""Backbone registry (timm-style): ``create_backbone(name, **kwargs)``, ``list_backbones()``.

Every backbone takes ImageNet-normalised images (B, 3, S, S) and returns a dict with ``features``
(B, num_channels, h, w) and, when it contains the ego-lane regressor (``backbone.regressor`` is
not None), the ``context_mask`` and ``ego_mask`` logits (B, 1, S, S).

============================ ===================================================== ============
name                         features                                              stride
============================ ===================================================== ============
``pspnet``                   F1: the ego-lane regressor's ego-net features            8
                             (encoder ``resnet50`` unless ``encoder`` says else)
``pspnet-r18``               the same on ResNet-18                                   8
``resnet18``, ``resnet50``   torchvision ResNet layer4                               32
``vit_b_16``                 torchvision ViT-B/16 patch tokens (``image_size``)      16
``efficientnet_lite0``       EfficientNet-Lite0 head features (1280 channels)     32/16/8
``pspnet+resnet50``          F1 and F2 each projected by a 1x1 conv to               8
                             ``fusion_dim`` channels, F2 pooled to F1's size,
                             concatenated (2 * fusion_dim channels)
``pspnet-r18+resnet18``      the same, small                                         8
``pspnet-r18+efficientnet_lite0`` the same with the pretrained-in-wheel F2            8
============================ ===================================================== ============

Keyword options: ``pretrained`` (ImageNet weights via torchvision / the lite0 wheel),
``frozen_stages`` (``efficientnet_lite0``: stem + first k stages frozen),
``weights_path`` (a local state_dict of the torchvision ImageNet model instead of downloading;
a fused backbone loads it into every encoder it fits, so all its encoders must share the
architecture), ``image_size`` (vit_b_16 only: the input side in pixels), ``encoder`` (PSPNet-based
only), ``output_stride`` (PSPNet-based and ``efficientnet_lite0``), ``fusion_dim`` (fused only).
An option a backbone does not take is a ValueError.
"""

from __future__ import annotations

import inspect
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from algt.graph import CONTEXT_SIZE
from algt.models.efficientnet_lite import EfficientNetLite0
from algt.models.pspnet import EgoLaneRegressor
from algt.models.resnet import resnet_trunk
from algt.models.weights import imagenet_state_dict, load_checked

__all__ = ["Backbone", "register_backbone", "create_backbone", "list_backbones", "build", "IMAGENET_MEAN", "IMAGENET_STD"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

_REGISTRY: dict[str, Callable[..., "Backbone"]] = {}


class Backbone(nn.Module):
    """Base: ``num_channels``, ``regressor`` (an EgoLaneRegressor or None) and ``fine_channels``:
    the channels of the early, fine feature maps the backbone returns as ``fine_features`` (a list,
    finest first) when called with ``return_fine=True``; () where it has none to give."""

    num_channels: int
    fine_channels: tuple[int, ...] = ()

    def __init__(self):
        super().__init__()
        self.regressor: EgoLaneRegressor | None = None


class RegressorBackbone(Backbone):
    def __init__(self, regressor: EgoLaneRegressor):
        super().__init__()
        self.regressor = regressor
        self.num_channels = regressor.num_channels

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.regressor(x)


class ResNetBackbone(Backbone):
    def __init__(self, name: str, pretrained: bool = False, weights_path=None):
        super().__init__()
        self.body, self.num_channels = resnet_trunk(name, 32, 3, pretrained, weights_path)
        # layer1 and layer2 outputs (strides 4 and 8): 64/128 channels (ResNet-18/34), 256/512 (bottleneck)
        self.fine_channels = (self.num_channels // 8, self.num_channels // 4)

    def forward(self, x: torch.Tensor, return_fine: bool = False) -> dict[str, torch.Tensor]:
        if not return_fine:
            return {"features": self.body(x)}
        fine = []
        for name, module in self.body.named_children():
            x = module(x)
            if name in ("layer1", "layer2"):
                fine.append(x)
        return {"features": x, "fine_features": fine}


class ViTBackbone(Backbone):
    """torchvision ViT-B/16; the class token is dropped, patch tokens form a (S/16 x S/16) map."""

    def __init__(self, image_size: int = 224, pretrained: bool = False, weights_path=None):
        super().__init__()
        from torchvision.models import vision_transformer as tv_vit

        if image_size % 16:
            raise ValueError(f"vit_b_16 needs an image size divisible by 16, got {image_size}")
        self.vit = tv_vit.vit_b_16(weights=None, image_size=image_size)
        if pretrained or weights_path is not None:
            weights = tv_vit.ViT_B_16_Weights.DEFAULT
            state = imagenet_state_dict(weights, weights_path, "vit_b_16")
            if image_size != 224:
                state = tv_vit.interpolate_embeddings(image_size, 16, state)
            load_checked(self.vit, state, str(weights_path or weights.url))
        self.vit.heads = nn.Identity()  # classifier unused: no dangling parameters under DDP
        self.num_channels = self.vit.hidden_dim

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        b, _, h, w = x.shape
        tokens = self.vit._process_input(x)
        tokens = torch.cat([self.vit.class_token.expand(b, -1, -1), tokens], dim=1)
        tokens = self.vit.encoder(tokens)[:, 1:]
        return {"features": tokens.transpose(1, 2).reshape(b, self.num_channels, h // 16, w // 16)}


class EfficientNetLite0Backbone(Backbone):
    def __init__(self, pretrained: bool = False, weights_path=None, output_stride: int = 32, frozen_stages: int = -1):
        super().__init__()
        self.body = EfficientNetLite0(pretrained, weights_path, output_stride, frozen_stages)
        self.num_channels = self.body.num_channels
        # inputs arrive ImageNet-normalised; the lite weights expect (x - 0.5) / 0.5
        mean, std = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        self.register_buffer("scale", 2 * std, persistent=False)
        self.register_buffer("shift", 2 * mean - 1, persistent=False)

    @property
    def fine_channels(self) -> tuple[int, ...]:
        return self.body.fine_channels

    def forward(self, x: torch.Tensor, return_fine: bool = False) -> dict[str, torch.Tensor]:
        if not return_fine:
            return {"features": self.body(x * self.scale + self.shift)}
        features, fine = self.body(x * self.scale + self.shift, return_fine=True)
        return {"features": features, "fine_features": fine}


class FusedBackbone(Backbone):
    """F1 (the regressor's) and F2, each 1x1-projected to ``fusion_dim``, F2 pooled to F1's size, concatenated."""

    def __init__(self, first: RegressorBackbone, second: Backbone, fusion_dim: int = 256):
        super().__init__()
        self.first, self.second = first, second
        self.regressor = first.regressor
        self.project_first = nn.Conv2d(first.num_channels, fusion_dim, 1)
        self.project_second = nn.Conv2d(second.num_channels, fusion_dim, 1)
        self.num_channels = 2 * fusion_dim

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        out = dict(self.first(x))
        f1 = self.project_first(out["features"])
        f2 = F.adaptive_avg_pool2d(self.project_second(self.second(x)["features"]), f1.shape[-2:])
        out["features"] = torch.cat([f1, f2], dim=1)
        return out


def register_backbone(name: str):
    def decorator(factory):
        if name in _REGISTRY:
            raise ValueError(f"backbone {name!r} registered twice")
        _REGISTRY[name] = factory
        return factory
    return decorator


def list_backbones() -> list[str]:
    return sorted(_REGISTRY)


def create_backbone(name: str, **kwargs) -> Backbone:
    """Instantiate a registered backbone; options it does not take raise ValueError naming them."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown backbone {name!r}; choose one of {list_backbones()}")
    factory = _REGISTRY[name]
    accepted = inspect.signature(factory).parameters
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown:
        raise ValueError(f"backbone {name!r} does not take option(s) {unknown}; it takes {sorted(accepted)}")
    return factory(**kwargs)


@register_backbone("pspnet")
def pspnet(pretrained=False, weights_path=None, encoder="resnet50", output_stride=8):
    return RegressorBackbone(EgoLaneRegressor(encoder, output_stride, pretrained, weights_path))


@register_backbone("pspnet-r18")
def pspnet_r18(pretrained=False, weights_path=None, encoder="resnet18", output_stride=8):
    return pspnet(pretrained, weights_path, encoder, output_stride)


@register_backbone("resnet18")
def resnet18(pretrained=False, weights_path=None):
    return ResNetBackbone("resnet18", pretrained, weights_path)


@register_backbone("resnet50")
def resnet50(pretrained=False, weights_path=None):
    return ResNetBackbone("resnet50", pretrained, weights_path)


@register_backbone("vit_b_16")
def vit_b_16(pretrained=False, weights_path=None, image_size=224):
    return ViTBackbone(image_size, pretrained, weights_path)


@register_backbone("efficientnet_lite0")
def efficientnet_lite0(pretrained=False, weights_path=None, output_stride=32, frozen_stages=-1):
    return EfficientNetLite0Backbone(pretrained, weights_path, output_stride, frozen_stages)


@register_backbone("pspnet+resnet50")
def pspnet_resnet50(pretrained=False, weights_path=None, encoder="resnet50", output_stride=8, fusion_dim=256):
    return FusedBackbone(pspnet(pretrained, weights_path, encoder, output_stride),
                         resnet50(pretrained, weights_path), fusion_dim)


@register_backbone("pspnet-r18+resnet18")
def pspnet_r18_resnet18(pretrained=False, weights_path=None, encoder="resnet18", output_stride=8, fusion_dim=256):
    return FusedBackbone(pspnet(pretrained, weights_path, encoder, output_stride),
                         resnet18(pretrained, weights_path), fusion_dim)


@register_backbone("pspnet-r18+efficientnet_lite0")
def pspnet_r18_efficientnet_lite0(pretrained=False, weights_path=None, encoder="resnet18", output_stride=8,
                                  fusion_dim=256):
    # one weights_path cannot serve a ResNet and EfficientNet: it goes to the ResNet, lite0 uses its wheel
    return FusedBackbone(pspnet(pretrained, weights_path, encoder, output_stride),
                         efficientnet_lite0(pretrained or weights_path is not None), fusion_dim)


def build(cfg: dict) -> Backbone:
    """cfg: the model section; None-valued backbone options mean "the backbone's own default"."""
    name = cfg["backbone"]
    options = {"pretrained": cfg["pretrained"], "weights_path": cfg["weights_path"]}
    if name == "vit_b_16":
        options["image_size"] = cfg["input_size"] or CONTEXT_SIZE
    for key in ("encoder", "output_stride", "fusion_dim", "frozen_stages"):
        if cfg.get(key) is not None:
            options[key] = cfg[key]
    return create_backbone(name, **options)
