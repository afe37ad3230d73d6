"""ALGT's training loss: matched control points, existence of every query, the regressor's masks.

Terms (each a scalar tensor; a term whose weight is 0 is not computed and not returned):

- ``loss_points``: MSE (``points_loss="mse"``, the method) or L1 (``"l1"``) between matched predicted
  and GT control points (normalised ROI coordinates), mean over the matched points' coordinates;
  0 when the batch has no GT path.
- ``loss_exist``: BCE-with-logits on existence over all B*Q queries, target 1 for matched ones;
  unmatched queries weigh ``noobject_weight`` (DETR's ``eos_coef``; 1 = the method's plain mean),
  normalised by the sum of the weights. With ``ignore_radius`` r > 0 (normalised ROI units), an
  unmatched query whose path lies within r of some GT path of its image at every control point
  (max over the points of the point-to-point distance) weighs 0: a near-duplicate of a true path,
  which the aggregation merges into it, is neither a positive nor a negative.
- ``loss_context_mask`` / ``loss_ego_mask``: BCE-with-logits of the mask logits (B, 1, s, s)
  against ``sdf_context`` / ``sdf_ego_context`` (H, W) in [0, 1], resized to s x s (bilinear,
  antialiased); only when the outputs contain the mask and every target contains its SDF.

``loss = alpha * loss_points + beta * loss_exist + mask_weight * (loss_context_mask + loss_ego_mask)``,
plus, when the outputs hold ``aux_outputs`` (the earlier decoder layers), ``alpha * loss_points_i +
beta * loss_exist_i`` for each of them, each layer matched on its own (as DETR). With
``query_groups`` G in the outputs (Group DETR), each group of Q queries is matched on its own and
each path term is the mean of the G groups' terms.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from algt.graph import ROI_SIZE
from algt.models.matcher import HungarianMatcher

__all__ = ["SetCriterion", "build"]

_MASKS = (("context_mask", "sdf_context"), ("ego_mask", "sdf_ego_context"))


class SetCriterion(nn.Module):
    def __init__(self, matcher: HungarianMatcher, alpha: float = 1.0, beta: float = 1.0, mask_weight: float = 1.0,
                 noobject_weight: float = 1.0, points_loss: str = "mse", ignore_radius: float = 0.0):
        super().__init__()
        if ignore_radius < 0:
            raise ValueError(f"ignore_radius must be >= 0, got {ignore_radius!r}")
        self.ignore_radius = ignore_radius
        if points_loss not in ("mse", "l1"):
            raise ValueError(f"points_loss must be mse or l1, got {points_loss!r}")
        self.points_loss = F.mse_loss if points_loss == "mse" else F.l1_loss
        self.noobject_weight = noobject_weight
        self.matcher = matcher
        self.alpha = alpha
        self.beta = beta
        self.mask_weight = mask_weight

    def forward(self, outputs: dict, targets: list[dict]) -> dict[str, torch.Tensor]:
        """outputs: the model's dict (``pred_logits``/``pred_points`` and/or the masks); targets: see module doc."""
        losses: dict[str, torch.Tensor] = {}
        weights: dict[str, float] = {}  # the weight of each term in losses
        path_weights = {"loss_points": self.alpha, "loss_exist": self.beta}
        if "pred_logits" in outputs and (self.alpha or self.beta):
            layers = [("", outputs)] + [(f"_{i}", aux) for i, aux in enumerate(outputs.get("aux_outputs") or [])]
            groups = int(outputs.get("query_groups", 1))
            matches = []  # per layer, the matcher's indices (of query group 0)
            for suffix, layer in layers:
                for g, group in enumerate(_split_groups(layer, groups)):
                    indices = self.matcher(group, targets)
                    if g == 0:
                        matches.append(indices)
                    for name, value in self._path_losses(group, targets, indices).items():
                        value = value / groups  # the mean over the groups
                        losses[name + suffix] = value if g == 0 else losses[name + suffix] + value
                        weights[name + suffix] = path_weights[name]
        if self.mask_weight:
            for key, target_key in _MASKS:
                if key in outputs and targets and all(target_key in t for t in targets):
                    losses[f"loss_{key}"] = self._mask_loss(outputs[key], [t[target_key] for t in targets])
                    weights[f"loss_{key}"] = self.mask_weight
        total = None
        for name, value in losses.items():
            total = weights[name] * value if total is None else total + weights[name] * value
        if total is None:
            raise ValueError("SetCriterion has nothing to compute: all weights are 0 or the outputs/targets "
                             "lack the terms they weight (masks need sdf_context/sdf_ego_context targets)")
        losses["loss"] = total
        if "pred_logits" in outputs and (self.alpha or self.beta):
            losses.update(self._diagnostics(outputs, matches))
        return losses

    @staticmethod
    @torch.no_grad()
    def _diagnostics(outputs: dict, matches: list) -> dict[str, torch.Tensor]:
        """Not losses (no weight, not in ``loss``): what the existence head is up against.

        ``exist_prior``: BCE of the best constant prediction for this batch (its positive rate p:
        ``-p log p - (1-p) log(1-p)``): a ``loss_exist`` near it means the head learnt nothing.
        ``match_agree``: share of GT paths matched to the same query by the last decoder layer and
        by the one before it (only with aux outputs): low values mean the assignment is unstable.
        """
        logits = _split_groups(outputs, int(outputs.get("query_groups", 1)))[0]["pred_logits"]
        positives = sum(len(q) for q, _ in matches[0])
        p = positives / max(logits.numel(), 1)
        prior = 0.0 if p in (0.0, 1.0) else -(p * math.log(p) + (1 - p) * math.log(1 - p))
        out = {"exist_prior": torch.tensor(prior)}
        if len(matches) > 1 and positives:
            last, before = matches[0], matches[-1]
            same = sum(int((q1[torch.argsort(g1)] == q2[torch.argsort(g2)]).sum())
                       for (q1, g1), (q2, g2) in zip(last, before))
            out["match_agree"] = torch.tensor(same / positives)
        return out

    def _path_losses(self, outputs: dict, targets: list[dict], indices: list) -> dict[str, torch.Tensor]:
        logits, points = outputs["pred_logits"], outputs["pred_points"]
        batch_idx = torch.cat([torch.full_like(q, b) for b, (q, _) in enumerate(indices)]).to(logits.device)
        query_idx = torch.cat([q for q, _ in indices]).to(logits.device)
        losses = {}
        if self.alpha:
            if len(query_idx):
                matched = points[batch_idx, query_idx].float()  # float32 also under bf16 autocast
                gt = torch.cat([t["points"][g] for t, (_, g) in zip(targets, indices)]).to(matched)
                losses["loss_points"] = self.points_loss(matched, gt)
            else:
                losses["loss_points"] = points.sum() * 0.0  # keeps the graph connected for DDP
        if self.beta:
            exist = torch.zeros_like(logits, dtype=torch.float32)
            exist[batch_idx, query_idx] = 1.0
            if self.noobject_weight == 1.0 and not self.ignore_radius:
                losses["loss_exist"] = F.binary_cross_entropy_with_logits(logits.float(), exist)
            else:
                weight = exist + (1.0 - exist) * self.noobject_weight
                if self.ignore_radius:
                    weight[self._near_duplicates(points.detach(), targets, exist)] = 0.0
                bce = F.binary_cross_entropy_with_logits(logits.float(), exist, reduction="none")
                losses["loss_exist"] = (weight * bce).sum() / weight.sum()
        return losses

    def _near_duplicates(self, points: torch.Tensor, targets: list[dict], exist: torch.Tensor) -> torch.Tensor:
        """(B, Q) bool: unmatched queries (``exist`` 0) whose control points (B, Q, n_cp, 2) all lie
        within ``ignore_radius`` of the same GT path's control points (point by point)."""
        near = torch.zeros_like(exist, dtype=torch.bool)
        for b, target in enumerate(targets):
            gt = target["points"].to(points)
            if len(gt):
                worst = torch.linalg.vector_norm(points[b][:, None] - gt[None], dim=-1).amax(-1)  # (Q, K)
                near[b] = worst.amin(-1) <= self.ignore_radius
        return near & (exist == 0)

    @staticmethod
    def _mask_loss(logits: torch.Tensor, sdfs: list[torch.Tensor]) -> torch.Tensor:
        target = torch.stack([s.to(logits.device, torch.float32) for s in sdfs])[:, None]  # (B, 1, H, W)
        if target.shape[-2:] != logits.shape[-2:]:
            target = F.interpolate(target, size=logits.shape[-2:], mode="bilinear", align_corners=False,
                                   antialias=True).clamp_(0.0, 1.0)
        return F.binary_cross_entropy_with_logits(logits.float(), target)


def _split_groups(outputs: dict, groups: int) -> list[dict]:
    """A layer's outputs over G*Q queries -> G dicts over Q queries each (Group DETR)."""
    if groups == 1:
        return [outputs]
    size = outputs["pred_logits"].shape[1] // groups
    keys = [k for k in ("pred_logits", "pred_points") if k in outputs]
    split = [{k: outputs[k][:, g * size:(g + 1) * size] for k in keys} for g in range(groups)]
    if "anchor_points" in outputs:
        for g, group in enumerate(split):
            group["anchor_points"] = outputs["anchor_points"][g * size:(g + 1) * size]
    return split


def build(cfg: dict) -> SetCriterion:
    """cfg: the ``loss`` section (alpha, beta, mask_weight; match_alpha, match_beta weight the matching cost,
    None = alpha, beta)."""
    from algt.models import matcher

    return SetCriterion(matcher.build(cfg), alpha=cfg["alpha"], beta=cfg["beta"], mask_weight=cfg["mask_weight"],
                        noobject_weight=float(cfg.get("noobject_weight", 1.0)),
                        points_loss=cfg.get("points_loss", "mse"),
                        ignore_radius=float(cfg.get("ignore_radius", 0.0)) / ROI_SIZE)
