"""ALGT models: ``build_model``, ``build_criterion``, ``build_postprocess`` from config sections.

``model:`` section (``MODEL_DEFAULTS``; None = "the backbone's own default")

=================== ================ ===========================================================
key                 default          meaning
=================== ================ ===========================================================
backbone            pspnet+resnet50  a name of ``algt.models.backbone.list_backbones()``
encoder             None             PSPNet encoder resnet18/34/50/101/152 (pspnet* backbones;
                                     None: resnet50 for ``pspnet*``, resnet18 for ``pspnet-r18*``)
output_stride       None             PSPNet encoder stride 8 (None: 8, the baseline) or 16 (4x
                                     cheaper layer4, CPU); efficientnet_lite0: 32 (None), 16, 8
fusion_dim          None             channels of each projected feature in fused backbones (256)
frozen_stages       None             efficientnet_lite0: stem + first k stages frozen (None: -1,
                                     none); saves their backward pass on a CPU
pretrained          False            ImageNet weights (torchvision download / lite0 wheel)
weights_path        None             local state_dict of the torchvision ImageNet model
                                     (``--backbone-weights``), instead of downloading
input_crop          None             side (px) of the central part of the 512 context the model
                                     sees (256 = the ROI alone; None: the whole context)
input_size          None             side the (cropped) images are resized to inside the model
                                     (None: as given); masks come out at this size
feature_size        None             features adaptively pooled to this side before the
                                     transformer (None: as the backbone gives them)
representation      polyline         polyline | bezier
points              None             polyline points (None: 20) / Bézier degree (None: 10):
                                     ``Representation.n`` (``algt.graph.representation``)
hidden_dim          128              transformer width c
enc_layers          4                n_enc
dec_layers          4                n_dec
num_queries         10               n_Q
nheads              8                attention heads
dim_feedforward     1024             transformer feed-forward width
dropout             0.1              transformer dropout
aux_loss            False            DETR's auxiliary losses: the heads also decode every earlier
                                     decoder layer, each matched and weighted like the last
anchors             none             end-point anchors per query (``algt.models.anchors``):
                                     none (the method) | border (a reference path from the ego
                                     to a point on the ROI border, refined by the point head)
exist_features      query            what the existence head reads: query (the method: the
                                     decoder output) | path (plus the projected backbone features
                                     sampled along the query's predicted path, mean over its points)
                                     | mask (plus the mask head's ego-lane probability at each of
                                     the query's predicted points; needs ``mask_head``)
mask_head           False            a light dense head predicting the lane masks from the
                                     encoder's output (``context_mask``/``ego_mask``, supervised
                                     by ``loss.mask_weight``); backbones without the regressor
query_groups        1                Group DETR: G sets of n_Q queries trained side by side (one-to-
                                     one matching within each, self-attention within each); only
                                     group 0 is decoded at inference (1: the method)
refine_points       False            the last layer's polyline points moved by an offset read from
                                     the backbone's fine feature maps around each point
                                     (``algt.models.refine``; efficientnet_lite0, resnet*); the unrefined
                                     points are then one more auxiliary output
=================== ================ ===========================================================

``loss:`` section (``LOSS_DEFAULTS``): ``alpha`` 5.0 (control-point L1 in the matching cost,
MSE in the loss), ``beta`` 1.0 (existence), ``mask_weight`` 1.0 (BCE of each regressor mask);
a weight of 0 skips its term (stages: masks only = alpha = beta = 0; paths only = mask_weight 0).
``match_alpha`` / ``match_beta`` (None: ``alpha`` / ``beta``, the method's cost) weight the matching
cost on its own: with a large ``alpha`` (the MSE of [0, 1] points is small) the summed L1 would
otherwise outweigh the existence term and the matching would ignore which query is confident.
``match_anchor`` (0: off) adds the L1 distance from a GT path's end point to each query's anchor to
the matching cost (models with ``anchors`` only): the assignment then follows the anchors.
``noobject_weight`` (1.0: the method) weighs the unmatched queries in the existence BCE (DETR's
``eos_coef``). ``points_loss`` mse (the method) | l1 (DETR's box loss): the matched control points'
error; the MSE of [0, 1] points shrinks quadratically near the target, so a few-pixel error has
almost no gradient left (the L1 keeps a constant pull). ``ignore_radius`` (ROI px, 0: off, the
method) leaves out of the existence BCE every unmatched query whose control points all lie within
that radius of one GT path's (a near-duplicate the aggregation merges): neither target fits it.

``postprocess:`` section (``POSTPROCESS_DEFAULTS``): ``p_min`` 0.5, ``d_max`` 8.0 px
(``algt.graph.aggregate`` defaults), ``curve_samples`` 20 (points per decoded Bézier),
``aggregation`` nearest (the method's merge rule) | divergence (splits placed where the paths part,
``algt.graph.aggregate``), ``p_rel`` 0.0 (the method: off; > 0 also keeps the paths scoring >= p_rel x
the image's best score, so 1 keeps at least the best path). ``build_postprocess(cfg)`` takes the run config: its ``postprocess:``
section, decoding the representation of its ``model:`` section.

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

from algt.graph.aggregate import DEFAULT_D_MAX, DEFAULT_P_MIN

__all__ = ["MODEL_DEFAULTS", "LOSS_DEFAULTS", "POSTPROCESS_DEFAULTS", "resolve", "num_control_points", "build_model", "build_criterion", "build_postprocess"]

MODEL_DEFAULTS = {
    "backbone": "pspnet+resnet50",
    "encoder": None,
    "output_stride": None,
    "fusion_dim": None,
    "frozen_stages": None,
    "pretrained": False,
    "weights_path": None,
    "input_crop": None,
    "input_size": None,
    "feature_size": None,
    "representation": "polyline",
    "points": None,
    "hidden_dim": 128,
    "enc_layers": 4,
    "dec_layers": 4,
    "num_queries": 10,
    "nheads": 8,
    "dim_feedforward": 1024,
    "dropout": 0.1,
    "aux_loss": False,
    "anchors": "none",
    "exist_features": "query",
    "query_groups": 1,
    "mask_head": False,
    "refine_points": False,
}

LOSS_DEFAULTS = {"alpha": 5.0, "beta": 1.0, "mask_weight": 1.0, "match_alpha": None, "match_beta": None,
                 "match_anchor": 0.0, "noobject_weight": 1.0, "points_loss": "mse",
                 "ignore_radius": 0.0}

POSTPROCESS_DEFAULTS = {"p_min": DEFAULT_P_MIN, "d_max": DEFAULT_D_MAX, "curve_samples": 20, "aggregation": "nearest",
                        "p_rel": 0.0}


def resolve(cfg: dict | None, defaults: dict, section: str) -> dict:
    """defaults updated by cfg; a key not in defaults -> ValueError naming it."""
    cfg = dict(cfg or {})
    unknown = sorted(set(cfg) - set(defaults))
    if unknown:
        raise ValueError(f"unknown {section} config key(s) {unknown}; known keys: {sorted(defaults)}")
    return {**defaults, **cfg}


def num_control_points(cfg: dict | None) -> int:
    """n_cp of a model config: ``points`` (default 20) for a polyline, degree + 1 (default 11) for a Bézier."""
    from algt.graph.representation import Representation

    return Representation.from_config(resolve(cfg, MODEL_DEFAULTS, "model")).num_control_points


def build_model(cfg: dict | None = None):
    """The ``model:`` section -> ALGT (see the table above)."""
    from algt.models import backbone, position_encoding, transformer
    from algt.models.algt import ALGT
    from algt.models.anchors import anchor_points

    cfg = resolve(cfg, MODEL_DEFAULTS, "model")
    for key in ("input_crop", "input_size", "feature_size"):
        if cfg[key] is not None and (not isinstance(cfg[key], int) or cfg[key] < 1):
            raise ValueError(f"model.{key} must be a positive integer or null, got {cfg[key]!r}")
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

    return criterion.build(resolve(cfg, LOSS_DEFAULTS, "loss"))


def build_postprocess(cfg: dict | None = None):
    """A run config -> PostProcess: its ``postprocess:`` section, decoding the representation of
    its ``model:`` section (either section may be missing: the defaults). Other sections are ignored."""
    from algt.graph.representation import Representation
    from algt.models.algt import PostProcess

    cfg = dict(cfg or {})
    if cfg and not {"model", "postprocess"} & set(cfg):
        raise ValueError(f"build_postprocess takes a run config (its model: and postprocess: sections), "
                         f"got keys {sorted(cfg)}")
    return PostProcess(Representation.from_config(resolve(cfg.get("model"), MODEL_DEFAULTS, "model")),
                       **resolve(cfg.get("postprocess"), POSTPROCESS_DEFAULTS, "postprocess"))
