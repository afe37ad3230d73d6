"""ALGT models: ``build_model``, ``build_criterion``, ``build_postprocess`` from config sections.

Every config key, its default and its meaning live in :mod:`algt.config` (``DEFAULTS``,
``MEANINGS``; ``algt train --print-config``). The builders take a section as :func:`algt.config.load_config`
resolved it; a partial section (tests, scripts) is completed from the same defaults.

Model contract (``algt.models.algt``): ``model(images)`` with images (B, 3, H, W) float RGB in [0, 1]
(the 512x512 context crops; the central input_crop resized to input_size and ImageNet-normalised
inside, or images already in that view, ``algt.data.view.model_view``) returns
``pred_logits`` (B, Q), ``pred_points`` (B, Q, n_cp, 2) in [0, 1] of the ROI (x/256, y/256) and, when
``model.has_regressor``, ``context_mask``/``ego_mask`` logits (B, 1, s, s) over the context crop
(s = input_size or H). ``model.forward_masks(images)`` runs only the regressor;
``model.set_regressor_trainable(False)`` freezes it (no grads, eval-mode BatchNorm under train()).
``criterion(outputs, targets)`` returns ``loss`` plus the computed terms; ``postprocess(outputs)``
returns per image ``points`` (Q, m, 2) ROI px, ``scores`` (Q,), ``graph`` (DiGraph, pos in ROI px).

Targets (built by the engine): a list of B dicts with ``points`` float (K_i, n_cp, 2) in [0, 1] (GT
maximal paths via ``algt.graph.curves.encode_path`` then ``to_normalised``; K_i may be 0),
optional ``sdf_context``, ``sdf_ego_context`` float (H, W) in [0, 1]. n_cp =
``num_control_points(model_cfg)``.
"""

from __future__ import annotations

from algt.config import DEFAULTS

__all__ = ["section", "num_control_points", "build_model", "build_criterion", "build_postprocess", "inference_copy"]


def section(cfg: dict | None, name: str) -> dict:
    """The config section ``name`` (``model``, ``loss`` or ``postprocess``): ``cfg`` completed from
    :data:`algt.config.DEFAULTS`; a key the section does not have -> ValueError naming it."""
    defaults = DEFAULTS[name]
    cfg = dict(cfg or {})
    unknown = sorted(set(cfg) - set(defaults))
    if unknown:
        raise ValueError(f"unknown {name} config key(s) {unknown}; known keys: {sorted(defaults)}")
    return {**defaults, **cfg}


def num_control_points(cfg: dict | None) -> int:
    """n_cp of a model config: ``points`` (default 20) for a polyline, degree + 1 (default 11) for a Bézier."""
    from algt.graph.representation import Representation

    return Representation.from_config(section(cfg, "model")).num_control_points


def build_model(cfg: dict | None = None):
    """The ``model:`` section -> ALGT (see the table above)."""
    from algt.models import backbone, position_encoding, transformer
    from algt.models.algt import ALGT
    from algt.models.anchors import anchor_points

    cfg = section(cfg, "model")
    if cfg["refine_points"] and cfg["representation"] != "polyline":
        raise ValueError("model.refine_points moves points on the path: it needs representation: polyline "
                         "(a Bézier's control points lie off the curve)")
    return ALGT(backbone.build(cfg), transformer.build(cfg), position_encoding.build(cfg),
                num_queries=cfg["num_queries"], num_control_points=num_control_points(cfg),
                input_size=cfg["input_size"], feature_size=cfg["feature_size"], input_crop=cfg["input_crop"],
                aux_loss=bool(cfg["aux_loss"]), anchors=anchor_points(cfg["anchors"], cfg["num_queries"]),
                exist_features=cfg["exist_features"], query_groups=cfg["query_groups"],
                mask_head=bool(cfg["mask_head"]), refine_points=bool(cfg["refine_points"]))


def build_criterion(cfg: dict | None = None):
    """The ``loss:`` section -> SetCriterion (with its HungarianMatcher)."""
    from algt.models import criterion

    return criterion.build(section(cfg, "loss"))


def build_postprocess(cfg: dict | None = None):
    """A run config -> PostProcess: its ``postprocess:`` section, decoding the representation of
    its ``model:`` section (either section may be missing: the defaults). Other sections are ignored."""
    from algt.graph.representation import Representation
    from algt.models.algt import PostProcess

    cfg = dict(cfg or {})
    if cfg and not {"model", "postprocess"} & set(cfg):
        raise ValueError(f"build_postprocess takes a run config (its model: and postprocess: sections), "
                         f"got keys {sorted(cfg)}")
    return PostProcess(Representation.from_config(section(cfg.get("model"), "model")),
                       **section(cfg.get("postprocess"), "postprocess"))


def inference_copy(model):
    """A copy of ``model`` for inference only (eval mode): the modules that can fuse their
    layers for it (``fuse_for_inference``: EfficientNet-Lite0's BatchNorms folded into its convs)
    do, and the weights are channels-last. The same outputs up to float rounding; ``model`` is
    left as it was."""
    import copy

    import torch

    fused = copy.deepcopy(model).eval()
    for module in fused.modules():
        if hasattr(module, "fuse_for_inference"):
            module.fuse_for_inference()
    return fused.to(memory_format=torch.channels_last)
