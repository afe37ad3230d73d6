"""Training configuration: every key with its default in one place (:data:`DEFAULTS`).

A run's config is ``DEFAULTS``, updated by a YAML file (``configs/*.yaml``), updated by dotted
``key=value`` overrides from the command line (``model.hidden_dim=64 train.lr=3e-4``). A YAML file
may name another with ``base: other.yaml`` (relative to itself); the base is applied first. A key
that is not in ``DEFAULTS`` is an error naming the key and the file it came from. The resolved
config is a plain dict of str/int/float/bool/None/list/dict, so that it can be stored in a
checkpoint read with ``torch.load(weights_only=True)`` and saved as YAML next to the checkpoints.

``stages`` is a list of dicts, each with the keys of :data:`STAGE_DEFAULTS`; a stage's ``losses``
overrides the ``loss`` section for that stage (e.g. ``{mask_weight: 0}`` trains the paths only).
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from algt.device import AMP_CHOICES, DEVICE_CHOICES
from algt.graph import AGGREGATION_RULES, REPRESENTATIONS

__all__ = ["DEFAULTS", "STAGE_DEFAULTS", "MEANINGS", "RESUME_FREE_KEYS", "describe", "load_config", "apply_overrides", "merge",
           "save_config", "validate", "total_steps", "check_value", "config_differences", "check_resume"]


# Every key: (default, meaning). DEFAULTS holds the defaults; ``algt train --print-config`` prints both.
# None in a model key means "the backbone's own default" (named in its meaning).
_SPEC: dict = {
    "seed": (0, "random seed of the weights' initialisation, the data order and the augmentation"),
    "model": {
        "backbone": ("pspnet+resnet50", "a name of algt.models.backbone.list_backbones()"),
        "encoder": (None, "PSPNet encoder resnet18/34/50/101/152 of pspnet* backbones (null: resnet50 for "
                          "pspnet*, resnet18 for pspnet-r18*)"),
        "output_stride": (None, "PSPNet encoder stride 8 (null: 8) or 16 (4x cheaper layer4); "
                                "efficientnet_lite0: 32 (null), 16 or 8"),
        "fusion_dim": (None, "channels of each projected feature in fused backbones (null: 256)"),
        "frozen_stages": (None, "efficientnet_lite0: stem + first k stages frozen (null: none frozen)"),
        "pretrained": (False, "ImageNet weights (torchvision download, or efficientnet_lite0's PyPI wheel)"),
        "weights_path": (None, "local state_dict of the torchvision ImageNet model, instead of downloading "
                               "(algt train --backbone-weights)"),
        "input_crop": (None, "side (px) of the central part of the 512 context the model sees (256: the ROI "
                             "alone; null: the whole context)"),
        "input_size": (None, "side the (cropped) image is resized to inside the model (null: as given); "
                             "masks come out at this size"),
        "feature_size": (None, "features adaptively pooled to this side before the transformer (null: as the "
                               "backbone gives them)"),
        "representation": ("polyline", "path representation: polyline | bezier (algt.graph.curves)"),
        "points": (None, "polyline points (null: 20) or Bezier degree (null: 10)"),
        "hidden_dim": (128, "transformer width c"),
        "enc_layers": (4, "transformer encoder layers n_enc"),
        "dec_layers": (4, "transformer decoder layers n_dec"),
        "num_queries": (10, "path queries n_Q"),
        "nheads": (8, "attention heads"),
        "dim_feedforward": (1024, "transformer feed-forward width"),
        "dropout": (0.1, "transformer dropout"),
        "aux_loss": (False, "DETR's auxiliary losses: every earlier decoder layer decoded, matched and weighted "
                            "like the last"),
        "anchors": ("none", "end-point anchor queries: none (the method) | border (each query refines a path "
                            "from the ego to a point on the ROI border; algt.models.anchors)"),
        "exist_features": ("query", "what the existence head reads: query (the decoder output, the method) | "
                                    "path (+ backbone features along the query's path) | mask (+ the mask "
                                    "head's ego-lane probability at its points; needs mask_head)"),
        "query_groups": (1, "Group DETR: G sets of n_Q queries trained side by side, group 0 decoded at "
                            "inference (1: the method)"),
        "mask_head": (False, "a light head predicting the lane masks from the encoder output (supervised by "
                             "loss.mask_weight); for backbones without the PSPNet regressor"),
        "refine_points": (False, "the last layer's polyline points moved by offsets read from the backbone's "
                                 "fine feature maps (algt.models.refine)"),
    },
    "loss": {
        "alpha": (5.0, "weight of the control points: L1 in the matching cost, MSE (or points_loss) in the loss"),
        "beta": (1.0, "weight of the existence BCE"),
        "mask_weight": (1.0, "weight of the BCE of each lane mask (regressor or mask head); 0 skips it"),
        "match_alpha": (None, "control-point weight of the matching cost alone (null: alpha)"),
        "match_beta": (None, "existence weight of the matching cost alone (null: beta)"),
        "match_anchor": (0.0, "matching cost of a GT path's end point to a query's anchor, L1 (0: off; models "
                              "with anchors)"),
        "noobject_weight": (1.0, "weight of the unmatched queries in the existence BCE (DETR's eos_coef; 1: the "
                                 "method)"),
        "points_loss": ("mse", "loss of the matched control points: mse (the method) | l1"),
        "ignore_radius": (0.0, "ROI px: unmatched queries within this distance of a GT path at every control "
                               "point are left out of the existence BCE (0: off, the method)"),
    },
    "postprocess": {
        "p_min": (0.5, "existence score a path needs to be kept"),
        "d_max": (8.0, "merge radius of the aggregation, ROI pixels (1.2 m)"),
        "curve_samples": (20, "points per decoded Bezier curve"),
        "aggregation": ("nearest", "merge rule: nearest (the method) | divergence (splits placed where the paths "
                                   "part; algt.graph.aggregate)"),
        "p_rel": (0.0, "also keep the paths scoring >= p_rel x the image's best score (0: off, the method; 1: "
                       "at least the best path)"),
    },
    "data": {
        "train_dir": (None, "directory of training samples (algt.data.sample format)"),
        "val_dir": (None, "directory of validation samples (null: no validation, unless val_samples)"),
        "stream": (False, "train on the synthetic stream instead of train_dir"),
        "stream_split": ("train", "split style of the synthetic stream: train | eval"),
        "val_samples": (0, "> 0 and no val_dir: validate on this many synthetic eval samples"),
        "batch_size": (8, "samples per step, per process"),
        "num_workers": (0, "DataLoader workers for train_dir (the stream runs in-process)"),
        "cache": (False, "keep the train_dir/val_dir items (in the model's view) in memory"),
        # the synthetic training images of algt demo's train split and of the stream (docs/real-imagery.md)
        "levers": ([], "realism levers of the synthetic training images: some of canopy, camera"),
        "lever_share": (1.0, "share of each synthetic world's training samples rendered with the levers "
                             "(the others without them)"),
        "negative_share": (0.0, "chance that a synthetic training sample is cut at a pose off every lane, "
                                "with no path to predict (0 to below 1)"),
        "augment": {
            "enabled": (True, "colour, blur and noise augmentation of the training images"),
            "brightness": (0.2, "multiplicative brightness jitter, +-"),
            "contrast": (0.2, "contrast jitter, +-"),
            "saturation": (0.2, "saturation jitter, +-"),
            "hue": (0.02, "hue jitter, fraction of the hue circle, +-"),
            "blur_prob": (0.2, "probability of a Gaussian blur"),
            "blur_sigma": (1.0, "largest blur sigma, pixels"),
            "noise_std": (0.02, "additive Gaussian noise on [0, 1] images"),
            # the real ROI-only crops are padded with black into the 512 context (algt.data.augment)
            "context_dropout": (0.0, "probability of blacking out the view outside the ROI"),
        },
    },
    "train": {
        "lr": (1e-4, "peak learning rate of the new layers"),
        "backbone_lr": (1e-5, "learning rate of the weights loaded pretrained (the ImageNet encoders)"),
        "weight_decay": (1e-4, "AdamW weight decay"),
        "warmup_steps": (100, "linear warm-up at the start of every stage, then cosine decay"),
        "min_lr_ratio": (0.01, "cosine floor, fraction of the peak learning rate"),
        "grad_clip": (0.1, "largest gradient L2 norm (0: off)"),
        "amp": ("none", "autocast: none | bf16 | fp16 (fp16 on CUDA only)"),
        "device": ("auto", "auto (CUDA when a GPU is present, else the CPU) | cpu | cuda; under torchrun each "
                           "process takes the GPU of its local rank"),
        "log_every": (10, "steps between metrics-log lines"),
        "val_every": (500, "steps between validations (0: only at the end)"),
        "ckpt_every": (500, "steps between checkpoint-last.pt writes (0: only at the end)"),
        "best_metric": ("apls", "validation metric that selects checkpoint-best.pt"),
        "best_mode": ("max", "max | min: whether a larger best_metric is better"),
        "threads": (0, "torch CPU threads (0: the usable cores divided among the processes of a node)"),
        "channels_last": (False, "channels-last weights and activations (faster convolutions on a CPU)"),
    },
}
#: The keys of one entry of ``stages`` (a list: one entry per training stage, run in order).
_STAGE_SPEC: dict = {
    "name": ("stage", "the stage's name (in logs and checkpoints)"),
    "steps": (1000, "optimisation steps of the stage"),
    "losses": ({}, "loss: keys overridden during this stage (e.g. {mask_weight: 0} trains the paths only)"),
    "freeze_regressor": (False, "freeze the PSPNet ego-lane regressor (no gradients, eval-mode BatchNorm)"),
    "lr_scale": (1.0, "factor on both learning rates during this stage"),
}


def _values(spec: Mapping) -> dict:
    return {k: _values(v) if isinstance(v, dict) else copy.deepcopy(v[0]) for k, v in spec.items()}


STAGE_DEFAULTS: dict = _values(_STAGE_SPEC)
DEFAULTS: dict = {**_values(_SPEC), "stages": [{**STAGE_DEFAULTS, "name": "paths"}]}


def _meanings(spec: Mapping, prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in spec.items():
        out.update(_meanings(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value[1]})
    return out


#: Dotted key -> its meaning (stage keys as ``stages.<key>``).
MEANINGS: dict[str, str] = {**_meanings(_SPEC), **_meanings(_STAGE_SPEC, "stages.")}


def describe(cfg: Mapping) -> str:
    """Every key of a resolved config as YAML-like lines ``key: value  # meaning (default: d)``."""
    lines = []

    def walk(values: Mapping, defaults: Mapping, prefix: str, indent: str) -> None:
        for key, value in values.items():
            dotted = f"{prefix}{key}"
            if isinstance(value, dict) and dotted != "stages.losses" and key in defaults and isinstance(defaults[key], dict):
                lines.append(f"{indent}{key}:")
                walk(value, defaults[key], dotted + ".", indent + "  ")
                continue
            default = defaults.get(key)
            note = "" if value == default else f" (default: {_yaml_value(default)})"
            lines.append(f"{indent}{key}: {_yaml_value(value)}  # {MEANINGS.get(dotted, '')}{note}")

    walk({k: v for k, v in cfg.items() if k != "stages"}, DEFAULTS, "", "")
    lines.append("stages:  # one entry per training stage, run in order")
    for stage in cfg["stages"]:
        for i, (key, value) in enumerate(stage.items()):
            default = STAGE_DEFAULTS[key]
            note = "" if value == default else f" (default: {_yaml_value(default)})"
            lines.append(f"  {'- ' if i == 0 else '  '}{key}: {_yaml_value(value)}  # {MEANINGS[f'stages.{key}']}{note}")
    return "\n".join(lines)


def _yaml_value(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix("\n...").strip()


# --------------------------------------------------------------------------- value checks
# Types come from DEFAULTS (bool, int, float = int or float, str, list, mapping); keys whose default
# is None name their type here (None stays allowed). Ranges and choices below; every failure is a
# ValueError naming the key and where the value came from (file or command-line override).

_NULLABLE_TYPES = {
    "model.encoder": str, "model.output_stride": int, "model.fusion_dim": int, "model.frozen_stages": int,
    "model.weights_path": str, "model.input_crop": int, "model.input_size": int, "model.feature_size": int,
    "model.points": int, "loss.match_alpha": float, "loss.match_beta": float,
    "data.train_dir": str, "data.val_dir": str,
}
_POSITIVE, _NON_NEGATIVE, _UNIT = (0, None, False), (0, None, True), (0, 1, True)
# key -> (low, high, low inclusive); high is always inclusive
_RANGES = {
    "seed": _NON_NEGATIVE,
    "model.hidden_dim": (1, None, True), "model.enc_layers": _NON_NEGATIVE, "model.dec_layers": (1, None, True),
    "model.num_queries": (1, None, True), "model.query_groups": (1, None, True), "model.nheads": (1, None, True),
    "model.dim_feedforward": (1, None, True), "model.dropout": (0, 0.999999, True),
    "model.points": (2, None, True), "model.input_crop": (1, 512, True), "model.input_size": (1, None, True),
    "model.feature_size": (1, None, True), "model.fusion_dim": (1, None, True),
    "loss.alpha": _NON_NEGATIVE, "loss.beta": _NON_NEGATIVE, "loss.mask_weight": _NON_NEGATIVE,
    "loss.match_alpha": _NON_NEGATIVE, "loss.match_beta": _NON_NEGATIVE, "loss.match_anchor": _NON_NEGATIVE,
    "loss.noobject_weight": _POSITIVE, "loss.ignore_radius": _NON_NEGATIVE,
    "postprocess.p_min": _UNIT, "postprocess.p_rel": _UNIT, "postprocess.d_max": _POSITIVE, "postprocess.curve_samples": (2, None, True),
    "data.val_samples": _NON_NEGATIVE, "data.batch_size": (1, None, True), "data.num_workers": _NON_NEGATIVE,
    "data.augment.brightness": _NON_NEGATIVE, "data.augment.contrast": _NON_NEGATIVE,
    "data.augment.saturation": _NON_NEGATIVE, "data.augment.hue": _UNIT, "data.augment.blur_prob": _UNIT,
    "data.augment.blur_sigma": _NON_NEGATIVE, "data.augment.noise_std": _NON_NEGATIVE,
    "data.augment.context_dropout": _UNIT,
    "data.lever_share": _UNIT,
    "train.lr": _POSITIVE, "train.backbone_lr": _NON_NEGATIVE, "train.weight_decay": _NON_NEGATIVE,
    "train.warmup_steps": _NON_NEGATIVE, "train.min_lr_ratio": _UNIT, "train.grad_clip": _NON_NEGATIVE,
    "train.log_every": _NON_NEGATIVE, "train.val_every": _NON_NEGATIVE, "train.ckpt_every": _NON_NEGATIVE,
    "train.threads": _NON_NEGATIVE,
    "stages.steps": _NON_NEGATIVE, "stages.lr_scale": _NON_NEGATIVE,
}
_CHOICES = {
    "model.representation": REPRESENTATIONS, "data.stream_split": ("train", "eval"),
    "model.anchors": ("none", "border"), "loss.points_loss": ("mse", "l1"),
    "model.exist_features": ("query", "path", "mask"), "postprocess.aggregation": AGGREGATION_RULES,
    "train.amp": AMP_CHOICES, "train.device": DEVICE_CHOICES, "train.best_mode": ("max", "min"),
}
_TYPE_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string", list: "a list",
               dict: "a mapping"}


def _kind(default: Any, key: str) -> type | None:
    if default is None:
        return _NULLABLE_TYPES.get(key)
    for kind in (bool, int, float, str, list, dict):
        if isinstance(default, kind):
            return kind
    return None


def check_value(key: str, value: Any, default: Any, where: str) -> Any:
    """``value`` of the dotted ``key`` checked against its default's type, range and choices, and
    normalised (an integral float for an int key becomes an int, an int for a float key a float).
    ``key`` of a stage field is ``stages.<field>``; raises ValueError naming ``key`` and ``where``."""
    kind = _kind(default, key)
    if value is None and (default is None or kind is None):
        return value
    what = _TYPE_NAMES.get(kind, "")
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
        if ok and not math.isfinite(value):
            raise ValueError(f"{where}: {key} must be a finite number, got {value!r}")
    elif kind is dict:
        ok = isinstance(value, Mapping)
    elif kind is not None:
        ok = isinstance(value, kind)
    else:
        ok = True
    if not ok:
        also = " or null" if default is None else ""
        raise ValueError(f"{where}: {key} must be {what}{also}, got {value!r} ({type(value).__name__})")
    choices = _CHOICES.get(key)
    if key == "train.best_metric":  # the validation metrics (imported here: algt.metrics is slow to import)
        from algt.metrics.core import METRIC_NAMES as choices
    if key == "data.levers":  # imported here: the renderer loads OpenCV
        from algt.data.synthetic.render import check_levers

        try:
            check_levers(value)
        except ValueError as err:
            raise ValueError(f"{where}: data.levers: {err}") from None
    if key == "data.negative_share":
        from algt.data.synthetic.generator import check_negative_share

        try:
            check_negative_share(value)
        except ValueError as err:
            raise ValueError(f"{where}: data.negative_share: {err}") from None
    if choices is not None and value not in choices:
        raise ValueError(f"{where}: {key} must be one of {', '.join(choices)}, got {value!r}")
    if key in _RANGES:
        low, high, low_inclusive = _RANGES[key]
        if value != value or (value < low if low_inclusive else value <= low) or (high is not None and value > high):
            bound = (f"{'>=' if low_inclusive else '>'} {low}" if high is None
                     else f"in [{low}, {high}]" if low_inclusive else f"in ({low}, {high}]")
            raise ValueError(f"{where}: {key} must be {bound}, got {value!r}")
    return value


def _check_tree(values: Mapping, defaults: Mapping, where: str, prefix: str = "") -> dict:
    """Every leaf of ``values`` (a config section or the whole config) through :func:`check_value`."""
    out = {}
    for key, value in values.items():
        dotted = f"{prefix}{key}"
        if key not in defaults:
            raise ValueError(f"{where}: unknown config key {dotted!r}")
        default = defaults[key]
        if dotted == "stages":
            out[key] = value  # checked stage by stage (_check_stage)
        elif isinstance(default, dict) and dotted != "stages.losses":
            if not isinstance(value, Mapping):
                raise ValueError(f"{where}: {dotted} must be a mapping of {sorted(default)}, got {value!r}")
            out[key] = _check_tree(value, default, where, dotted + ".")
        else:
            out[key] = check_value(dotted, value, default, where)
    return out


def _check_stage(stage: Any, where: str, loss_keys: Iterable[str]) -> dict:
    if not isinstance(stage, Mapping):
        raise ValueError(f"{where}: a stage must be a mapping with keys {sorted(STAGE_DEFAULTS)}, got {stage!r}")
    unknown = sorted(set(stage) - set(STAGE_DEFAULTS))
    if unknown:
        raise ValueError(f"{where}: unknown stage key {unknown[0]!r} (known: {sorted(STAGE_DEFAULTS)})")
    out = {**copy.deepcopy(STAGE_DEFAULTS), **copy.deepcopy(dict(stage))}
    bad = sorted(set(out["losses"] or {}) - set(loss_keys))
    if bad:
        raise ValueError(f"{where}: unknown loss key {bad[0]!r} in stage {out['name']!r} "
                         f"(known: {sorted(loss_keys)})")
    if not isinstance(out["losses"] or {}, Mapping):
        raise ValueError(f"{where}: stage {out['name']!r}: losses must be a mapping, got {out['losses']!r}")
    out["losses"] = dict(out["losses"] or {})
    if isinstance(out["steps"], float) and out["steps"].is_integer():
        out["steps"] = int(out["steps"])  # 1e3
    if not isinstance(out["steps"], int) or isinstance(out["steps"], bool) or out["steps"] < 0:
        raise ValueError(f"{where}: stage {out['name']!r} needs steps >= 0, got {out['steps']!r}")
    for key in ("name", "freeze_regressor", "lr_scale"):
        out[key] = check_value(f"stages.{key}", out[key], STAGE_DEFAULTS[key], f"{where}: stage {out['name']!r}")
    loss_defaults = DEFAULTS["loss"]
    out["losses"] = {k: check_value(f"loss.{k}", v, loss_defaults[k], f"{where}: stage {out['name']!r} losses")
                     for k, v in out["losses"].items()}
    return out


def merge(base: dict, update: Mapping, where: str, prefix: str = "") -> dict:
    """``base`` updated recursively by ``update``; a key missing in ``base`` is a ValueError."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        dotted = f"{prefix}{key}"
        if key not in out:
            raise ValueError(f"{where}: unknown config key {dotted!r}")
        if isinstance(out[key], dict) and isinstance(value, Mapping) and key != "losses":
            out[key] = merge(out[key], value, where, dotted + ".")
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> list[tuple[dict, str]]:
    """The YAML file and its ``base:`` chain, base first: [(mapping, file name), ...]."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: config file not found")
    if path.resolve() in seen:
        raise ValueError(f"{path}: 'base:' cycle through {[str(p) for p in seen]}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a config must be a mapping, got {type(data).__name__}")
    chain: list[tuple[dict, str]] = []
    base = data.pop("base", None)
    if base is not None:
        chain = _read_yaml(path.parent / base, seen + (path.resolve(),))
    return chain + [(data, str(path))]


def _parse_value(text: str) -> Any:
    value = yaml.safe_load(text) if text != "" else ""
    if isinstance(value, str):  # YAML 1.1 reads "3e-4" (no dot) as a string
        try:
            return float(value)
        except ValueError:
            pass
    return value


def apply_overrides(cfg: dict, overrides: Iterable[str], where: str = "command line") -> dict:
    """Apply ``key.sub=value`` strings (values parsed as YAML: ``3e-4``, ``true``, ``[1, 2]``)."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"{where}: override {item!r} is not of the form key=value")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        node = cfg
        for i, part in enumerate(parts):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                part = int(part)
            elif not isinstance(node, dict) or part not in node:
                if isinstance(node, dict) and "losses" == (parts[i - 1] if i else None):
                    pass  # stage loss overrides may add a key; validated below
                else:
                    raise ValueError(f"{where}: unknown config key {key!r}")
            if i == len(parts) - 1:
                node[part] = _parse_value(text)
            else:
                node = node[part]
        _check_override(cfg, parts, f"{where} override {item!r}")
    return cfg


def _check_override(cfg: dict, parts: list[str], where: str) -> None:
    """Type/range check of the value one override just set (stage entries: by the stage check)."""
    if parts[0] == "stages":
        return
    defaults: Any = DEFAULTS
    node: Any = cfg
    for part in parts[:-1]:
        if not isinstance(defaults.get(part), dict) or not isinstance(node.get(part), dict):
            return
        defaults, node = defaults[part], node[part]
    key = parts[-1]
    dotted = ".".join(parts)
    if isinstance(defaults[key], dict):
        node[key] = _check_tree(node[key], defaults[key], where, dotted + ".") if isinstance(node[key], Mapping) \
            else check_value(dotted, node[key], defaults[key], where)
    else:
        node[key] = check_value(dotted, node[key], defaults[key], where)


def validate(cfg: dict, where: str) -> dict:
    """Check the sections' keys and the stages; return ``cfg`` with every stage completed."""
    if not isinstance(cfg, Mapping):
        raise ValueError(f"{where}: a config must be a mapping, got {type(cfg).__name__}")
    cfg = merge(dict(DEFAULTS), _check_tree(cfg, DEFAULTS, where), where)
    if not isinstance(cfg["stages"], list) or not cfg["stages"]:
        raise ValueError(f"{where}: 'stages' must be a non-empty list")
    cfg["stages"] = [_check_stage(s, where, cfg["loss"]) for s in cfg["stages"]]
    if total_steps(cfg) < 1:
        raise ValueError(f"{where}: the stages have 0 steps in all; give at least one stage steps >= 1")
    return cfg


def load_config(path: str | os.PathLike | None = None, overrides: Iterable[str] = ()) -> dict:
    """DEFAULTS <- YAML ``path`` (and its bases) <- ``overrides``; validated, as plain dicts."""
    cfg = copy.deepcopy(dict(DEFAULTS))
    if path is not None:
        for data, name in _read_yaml(Path(path)):
            stages = data.pop("stages", None)
            cfg = merge(cfg, _check_tree(data, DEFAULTS, name), name)
            if stages is not None:
                cfg["stages"] = [_check_stage(s, name, cfg["loss"]) for s in (stages or [])]
    cfg = validate(cfg, str(path) if path else "defaults")
    overrides = list(overrides)
    if overrides:
        cfg = validate(apply_overrides(cfg, overrides), "command line")
    return cfg


def save_config(cfg: Mapping, path: str | os.PathLike) -> None:
    """Write the resolved config as YAML (atomically)."""
    from algt.fileio import atomic_write

    atomic_write(path, yaml.safe_dump(dict(cfg), sort_keys=False))


def total_steps(cfg: Mapping) -> int:
    """Optimisation steps of the whole run: the sum over its stages."""
    return sum(int(s["steps"]) for s in cfg["stages"])


#: Keys a resumed run may change freely: they steer logging, checkpoint cadence, the machine and
#: where initial weights would come from, never the optimisation itself.
RESUME_FREE_KEYS = ("train.log_every", "train.val_every", "train.ckpt_every", "train.device", "train.threads",
                    "data.num_workers", "data.cache", "model.pretrained", "model.weights_path")


def config_differences(old: Mapping, new: Mapping, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two resolved configs (``stages`` as a whole)."""
    out = []
    for key in sorted(set(old) | set(new), key=str):
        dotted = f"{prefix}{key}"
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        if isinstance(a, Mapping) and isinstance(b, Mapping) and dotted != "stages":
            out += config_differences(a, b, dotted + ".")
        elif a != b:
            out.append(dotted)
    return out


def check_resume(saved: Mapping, cfg: Mapping, source: str, allow_changes: bool = False) -> list[str]:
    """The keys in which ``cfg`` differs from the config ``saved`` in the checkpoint ``source``.

    A resumed run is the same run: a change of the model or the stages is always refused (the
    weights and the step count depend on them), any other change outside
    :data:`RESUME_FREE_KEYS` unless ``allow_changes``. Raises ValueError naming the keys.
    """
    changed = config_differences(saved, cfg)
    fixed = [k for k in changed if k.split(".")[0] in ("model", "stages") and k not in RESUME_FREE_KEYS]
    if fixed:
        raise ValueError(f"{source}: checkpoint was trained with another model or stages than this config "
                         f"({', '.join(fixed)}); resume with the run's config.yaml")
    refused = [k for k in changed if k not in RESUME_FREE_KEYS]
    if refused and not allow_changes:
        values = ", ".join(f"{k}: {_lookup(saved, k)!r} -> {_lookup(cfg, k)!r}" for k in refused[:4])
        raise ValueError(f"{source}: resuming would change {values}{' ...' if len(refused) > 4 else ''}; a "
                         "resumed run is the same run: resume with the run's config.yaml, or pass "
                         "--allow-config-change to continue with the changed values")
    return changed


def _lookup(cfg: Mapping, dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        node = node.get(part, "<absent>") if isinstance(node, Mapping) else "<absent>"
    return node
