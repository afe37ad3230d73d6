"""The ALGT model (backbone -> DETR path predictor) and its post-processing.

``ALGT.forward(images)``: images (B, 3, H, W) float RGB in [0, 1]: the 512x512 context crops, which
the model turns into its view (:func:`algt.data.view.model_view`: the central ``input_crop`` px, resized to
``input_size``), or images already in that view (side = the view's side, e.g. from a dataset built
with the same view). ImageNet-normalised inside. Returns

- ``pred_logits`` (B, Q): existence logits (sigmoid -> probability the query is a real path),
- ``pred_points`` (B, Q, n_cp, 2): control points in normalised ROI coordinates
  (x / 256, y / 256), in [0, 1],
- with the ego-lane regressor (``model.has_regressor``): ``context_mask`` and ``ego_mask``
  (B, 1, s, s) logits over the model's view of the context, s = its side;
- with end-point anchors (``model.anchors``, :mod:`algt.models.anchors`): ``anchor_points``
  (Q, 2), each query's anchor in normalised ROI coordinates (the matcher's anchor cost reads it),
- with ``aux_loss``: ``aux_outputs``, a list (one per decoder layer but the last) of dicts with
  that layer's ``pred_logits`` and ``pred_points`` (DETR's auxiliary decoding losses).

With ``mask_head`` (a model without the regressor): ``context_mask`` and ``ego_mask`` logits
(B, 1, 4h, 4w), h x w = the feature grid, predicted from the transformer encoder's output by a
light dense head (:class:`MaskHead`), so that the criterion's mask terms supervise the features
with the lane masks densely (the regressor's targets, at a quarter of the view's side for an 8x8 grid).

With ``refine_points`` (:mod:`algt.models.refine`) the last layer's ``pred_points`` are moved by
offsets read from the backbone's fine feature maps around each point; in training mode the
unrefined points follow as the last entry of ``aux_outputs`` (with the same logits).

With ``query_groups`` G > 1 (Group DETR) the model trains G independent sets of Q queries (each
with the same anchors, its own embeddings, self-attention only within its group) and, in training
mode only, returns all of them: ``pred_logits`` (B, G*Q), ``pred_points`` (B, G*Q, n_cp, 2) and
``query_groups`` G; the criterion matches each group on its own. Inference decodes group 0 alone.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import MLP

from algt.data.view import model_view
from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE
from algt.graph.aggregate import aggregate_paths
from algt.graph.curves import to_pixels
from algt.graph.representation import Representation
from algt.models.backbone import IMAGENET_MEAN, IMAGENET_STD, Backbone
from algt.models.anchors import reference_paths
from algt.models.position_encoding import PositionEncodingSine, encode_points
from algt.models.refine import PointRefiner
from algt.models.transformer import Transformer

__all__ = ["ALGT", "PostProcess"]


class ALGT(nn.Module):
    def __init__(self, backbone: Backbone, transformer: Transformer, position_encoding: PositionEncodingSine,
                 num_queries: int = 10, num_control_points: int = 20, input_size: int | None = None,
                 feature_size: int | None = None, input_crop: int | None = None, aux_loss: bool = False,
                 anchors: torch.Tensor | None = None, exist_features: str = "query", query_groups: int = 1,
                 mask_head: bool = False, refine_points: bool = False):
        super().__init__()
        dim = transformer.decoder_norm.normalized_shape[0]
        self.backbone = backbone
        self.transformer = transformer
        self.position_encoding = position_encoding
        self.input_size = input_size
        self.input_crop = input_crop
        self.aux_loss = aux_loss
        self.feature_size = feature_size
        self.num_control_points = num_control_points
        self.input_proj = nn.Conv2d(backbone.num_channels, dim, kernel_size=1)
        if query_groups < 1:
            raise ValueError(f"query_groups must be >= 1, got {query_groups!r}")
        self.num_queries, self.query_groups = num_queries, query_groups
        self.query_embed = nn.Embedding(num_queries * query_groups, dim)  # group g: rows g*Q .. (g+1)*Q-1
        if exist_features not in ("query", "path", "mask"):
            raise ValueError(f"exist_features must be query, path or mask, got {exist_features!r}")
        if exist_features == "mask" and not mask_head:
            raise ValueError("exist_features: mask reads the mask head's ego mask: set model.mask_head: true")
        self.exist_features = exist_features
        extra = {"query": 0, "path": dim, "mask": num_control_points}[exist_features]
        self.exist_head = MLP(dim + extra, [dim, 1])
        self.points_head = MLP(dim, [dim, dim, num_control_points * 2])
        self.has_anchors = anchors is not None
        if self.has_anchors:  # algt.models.anchors: a reference path per query, refined by the point head
            if anchors.shape != (num_queries, 2):
                raise ValueError(f"anchors must be ({num_queries}, 2), got {tuple(anchors.shape)}")
            self.register_buffer("anchors", anchors.clone(), persistent=False)
            reference = reference_paths(anchors, num_control_points).clamp(1e-3, 1 - 1e-3)
            self.register_buffer("reference_logits", torch.logit(reference), persistent=False)
            self.anchor_embed = MLP(dim, [dim, dim])
            last = [m for m in self.points_head if isinstance(m, nn.Linear)][-1]
            nn.init.zeros_(last.weight)  # predictions start on the reference paths
            nn.init.zeros_(last.bias)
        if mask_head and backbone.regressor is not None:
            raise ValueError("model.mask_head is for backbones without the ego-lane regressor (which predicts the masks)")
        self.mask_head = MaskHead(dim) if mask_head else None
        self.refiner = PointRefiner(backbone.fine_channels, dim, num_control_points) if refine_points else None
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._regressor_trainable = True

    @property
    def has_regressor(self) -> bool:
        return self.backbone.regressor is not None

    def _prepare(self, images: torch.Tensor) -> torch.Tensor:
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"ALGT expects images (B, 3, H, W) RGB in [0, 1], got shape {tuple(images.shape)}")
        if not images.is_floating_point():
            raise ValueError(f"ALGT expects float images in [0, 1], got dtype {images.dtype}")
        if images.shape[-2] != images.shape[-1]:
            raise ValueError(f"ALGT expects square images, got shape {tuple(images.shape)}")
        return (model_view(images, self.input_crop, self.input_size) - self.mean) / self.std

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        x = self._prepare(images)
        out = self.backbone(x, return_fine=True) if self.refiner is not None else self.backbone(x)
        features = out.pop("features")
        fine_features = out.pop("fine_features", None)
        if self.feature_size and tuple(features.shape[-2:]) != (self.feature_size, self.feature_size):
            features = F.adaptive_avg_pool2d(features, self.feature_size)
        src = self.input_proj(features)  # (B, c, h, w)
        pos = self.position_encoding(src)
        batch = src.shape[0]
        groups = self.query_groups if self.training else 1
        queries = self.query_embed.weight[: groups * self.num_queries]
        if self.has_anchors:
            anchor_codes = self.anchor_embed(encode_points(self.anchors, queries.shape[-1]).to(queries))
            queries = queries + anchor_codes.repeat(groups, 1)
        queries = queries.unsqueeze(0).expand(batch, -1, -1)
        query_mask = None
        if groups > 1:  # block-diagonal: a query attends to its own group only
            group_of = torch.arange(groups * self.num_queries, device=queries.device) // self.num_queries
            query_mask = group_of[:, None] != group_of[None, :]
        # (n_dec, B, G*Q, c) with aux (every decoder layer), else (1, B, G*Q, c); the heads are shared
        aux = self.aux_loss and self.training  # inference decodes the last layer only
        hs, memory = self.transformer(src.flatten(2).transpose(1, 2), pos.flatten(2).transpose(1, 2), queries,
                                      all_layers=aux, query_mask=query_mask, return_memory=True)
        if self.mask_head is not None:
            grid = memory.transpose(1, 2).reshape(src.shape)  # (B, c, h, w)
            out["context_mask"], out["ego_mask"] = self.mask_head(grid).split(1, dim=1)
        points = self.points_head(hs).view(*hs.shape[:-1], self.num_control_points, 2)
        if self.has_anchors:
            points = points + self.reference_logits.to(points).repeat(groups, 1, 1)
        points = points.sigmoid()
        unrefined = None
        if self.refiner is not None:  # the last layer's points moved by the fine features
            unrefined = points[-1]
            refined = self.refiner(fine_features, hs[-1], self._roi_to_grid(unrefined))
            points = torch.cat([points[:-1], self._grid_to_roi(refined).clamp(0, 1).unsqueeze(0)])
        if self.exist_features == "path":
            hs = torch.cat([hs, self._sample_along(src, points.detach()).mean(-1)], dim=-1)
        elif self.exist_features == "mask":  # the ego-lane probability under each of the path's points
            ego = out["ego_mask"].detach().sigmoid()
            hs = torch.cat([hs, self._sample_along(ego, points.detach())[..., 0, :]], dim=-1)
        logits = self.exist_head(hs).squeeze(-1)
        out["pred_logits"], out["pred_points"] = logits[-1], points[-1]
        extra = {"anchor_points": self.anchors.repeat(groups, 1)} if self.has_anchors else {}
        if groups > 1:
            extra["query_groups"] = groups
        out.update(extra)
        if aux:
            out["aux_outputs"] = [{"pred_logits": a, "pred_points": b, **extra}
                                  for a, b in zip(logits[:-1], points[:-1])]
        if self.refiner is not None and self.training:  # the decoder's own last-layer points stay supervised
            out.setdefault("aux_outputs", []).append({"pred_logits": logits[-1], "pred_points": unrefined, **extra})
        return out

    def _roi_to_grid(self, points: torch.Tensor) -> torch.Tensor:
        """Normalised ROI coordinates (..., 2) -> grid_sample's [-1, 1] over the model's view (the central
        ``input_crop`` px of the 512 px context, whose centre is the ROI's; align_corners=False)."""
        crop = min(self.input_crop or CONTEXT_SIZE, CONTEXT_SIZE)
        return ((points * ROI_SIZE + ROI_OFFSET - (CONTEXT_SIZE - crop) / 2) / crop) * 2 - 1

    def _grid_to_roi(self, grid: torch.Tensor) -> torch.Tensor:
        crop = min(self.input_crop or CONTEXT_SIZE, CONTEXT_SIZE)
        return ((grid + 1) / 2 * crop + (CONTEXT_SIZE - crop) / 2 - ROI_OFFSET) / ROI_SIZE

    def _sample_along(self, grid_map: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """``grid_map`` (B, C, h, w) over the model's view, sampled (bilinear) at ``points`` (L, B, Q, n, 2),
        normalised ROI coordinates -> (L, B, Q, C, n). The map covers the model's view: the central
        ``input_crop`` px of the 512 px context, whose centre is the ROI's."""
        grid = self._roi_to_grid(points)
        layers, batch, queries, n, _ = grid.shape
        grid = grid.permute(1, 0, 2, 3, 4).reshape(batch, layers * queries * n, 1, 2).to(grid_map.dtype)
        sampled = F.grid_sample(grid_map, grid, mode="bilinear", padding_mode="border", align_corners=False)
        sampled = sampled.view(batch, -1, layers, queries, n)  # (B, C, L, Q, n)
        return sampled.permute(2, 0, 3, 1, 4)

    def forward_masks(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Only the ego-lane regressor: ``context_mask`` and ``ego_mask`` logits (B, 1, s, s)."""
        if not self.has_regressor:
            raise ValueError("this ALGT backbone has no ego-lane regressor (choose a pspnet backbone)")
        out = self.backbone.regressor(self._prepare(images))
        del out["features"]
        return out

    def set_regressor_trainable(self, trainable: bool) -> None:
        """Freeze (False: no gradients, BatchNorm/Dropout in eval mode even under ``train()``) or unfreeze the regressor."""
        if not self.has_regressor:
            raise ValueError("this ALGT backbone has no ego-lane regressor to freeze or unfreeze")
        self._regressor_trainable = trainable
        self.backbone.regressor.requires_grad_(trainable)
        self.backbone.regressor.train(self.training and trainable)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.has_regressor and not self._regressor_trainable:
            self.backbone.regressor.eval()
        return self


class MaskHead(nn.Module):
    """(B, c, h, w) features -> (B, 2, 4h, 4w) logits (context lanes, ego lanes): a 3x3 conv, ReLU,
    and a 1x1 conv giving each cell its 4x4 block of pixels (pixel shuffle)."""

    def __init__(self, dim: int, upscale: int = 4):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.ReLU(inplace=True),
                                  nn.Conv2d(dim, 2 * upscale * upscale, 1), nn.PixelShuffle(upscale))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.body(features)


class PostProcess(nn.Module):
    """Model outputs -> per image ``{"points": [(m, 2) px], "scores": (Q,), "graph": DiGraph}``.

    ``points`` are every query's decoded path in ROI pixels (a polyline's points, or the Bézier
    curve sampled at ``curve_samples`` points), ``scores`` the existence probabilities, ``graph``
    the paths with score >= p_min (or >= p_rel x the image's best score) aggregated (merge radius
    d_max px, ``aggregation`` rule) by ``aggregate_paths``. ``representation``: the model's
    (``Representation.from_config(model_cfg)``).
    """

    def __init__(self, representation: Representation, *, p_min: float, d_max: float, curve_samples: int,
                 aggregation: str, p_rel: float):
        super().__init__()
        self.representation = representation
        self.p_min, self.d_max, self.curve_samples, self.aggregation = p_min, d_max, curve_samples, aggregation
        self.p_rel = p_rel

    @torch.no_grad()
    def forward(self, outputs: dict[str, torch.Tensor]) -> list[dict]:
        scores = outputs["pred_logits"].float().sigmoid().cpu().numpy()
        params = to_pixels(outputs["pred_points"].float().cpu().numpy())  # (B, Q, n_cp, 2)
        decoded = self.representation.decode(params, self.curve_samples)  # (B, Q, m, 2), the whole batch at once
        results = []
        for image_scores, paths in zip(scores, decoded):
            graph: nx.DiGraph = aggregate_paths(list(paths), image_scores, p_min=self.p_min, d_max=self.d_max,
                                                rule=self.aggregation, p_rel=self.p_rel)
            results.append({"points": paths, "scores": image_scores, "graph": graph})
        return results
