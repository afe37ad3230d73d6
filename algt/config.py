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

__all__ = ["DEFAULTS", "STAGE_DEFAULTS", "RESUME_FREE_KEYS", "load_config", "apply_overrides", "merge",
           "save_config", "validate", "total_steps", "check_value", "config_differences", "check_resume"]


def _defaults() -> dict:
    from algt.models import LOSS_DEFAULTS, MODEL_DEFAULTS, POSTPROCESS_DEFAULTS

    return {
        "seed": 0,
        "model": copy.deepcopy(dict(MODEL_DEFAULTS)),
        "loss": copy.deepcopy(dict(LOSS_DEFAULTS)),
        "postprocess": copy.deepcopy(dict(POSTPROCESS_DEFAULTS)),  # decodes the model's representation
        "data": {
            "train_dir": None,        # directory of samples (algt.data.sample format)
            "val_dir": None,          # directory of samples for validation (None: no validation)
            "stream": False,          # train on the synthetic stream instead of train_dir
            "stream_split": "train",
            "val_samples": 0,         # >0 and no val_dir: validate on this many synthetic eval samples
            "batch_size": 8,          # per process
            "num_workers": 0,         # DataLoader workers for train_dir (the stream runs in-process)
            "cache": False,           # keep train_dir/val_dir items (in the model's view) in memory
            "augment": {
                "enabled": True,
                "brightness": 0.2,    # multiplicative jitter, +-
                "contrast": 0.2,
                "saturation": 0.2,
                "hue": 0.02,          # fraction of the hue circle, +-
                "blur_prob": 0.2,
                "blur_sigma": 1.0,    # pixels, max
                "noise_std": 0.02,    # additive Gaussian noise on [0, 1] images
                "context_dropout": 0.0,  # black out the view outside the ROI, as the real ROI-only input (algt.data.augment)
            },
        },
        "train": {
            "lr": 1e-4,
            "backbone_lr": 1e-5,      # learning rate of the (pretrained) backbone parameters
            "weight_decay": 1e-4,
            "warmup_steps": 100,      # linear warm-up at the start of every stage, then cosine
            "min_lr_ratio": 0.01,     # cosine floor as a fraction of the peak learning rate
            "grad_clip": 0.1,         # max gradient L2 norm (0: off)
            "amp": "none",            # none | bf16 | fp16 (fp16 on CUDA only)
            "device": "auto",         # auto | cpu | cuda
            "log_every": 10,          # steps between metrics-log lines
            "val_every": 500,         # steps between validations (0: only at the end)
            "ckpt_every": 500,        # steps between checkpoint-last.pt writes (0: only at the end)
            "best_metric": "apls",    # validation metric that selects checkpoint-best.pt
            "best_mode": "max",       # max | min
            "threads": 0,             # torch.set_num_threads (0: the usable cores / processes per node)
            "channels_last": False,   # channels-last weights and activations (faster convolutions on a CPU)
        },
        "stages": [
            {"name": "paths", "steps": 1000, "losses": {}, "freeze_regressor": False, "lr_scale": 1.0},
        ],
    }


STAGE_DEFAULTS = {"name": "stage", "steps": 1000, "losses": {}, "freeze_regressor": False, "lr_scale": 1.0}


class _LazyDefaults(Mapping):
    """:data:`DEFAULTS` is built on first use (it needs ``algt.models``, which imports torch)."""

    _value: dict | None = None

    def _get(self) -> dict:
        if self._value is None:
            self._value = _defaults()
        return self._value

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self):
        return len(self._get())

    def __repr__(self):
        return repr(self._get())


DEFAULTS: Mapping[str, Any] = _LazyDefaults()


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
    "train.lr": _POSITIVE, "train.backbone_lr": _NON_NEGATIVE, "train.weight_decay": _NON_NEGATIVE,
    "train.warmup_steps": _NON_NEGATIVE, "train.min_lr_ratio": _UNIT, "train.grad_clip": _NON_NEGATIVE,
    "train.log_every": _NON_NEGATIVE, "train.val_every": _NON_NEGATIVE, "train.ckpt_every": _NON_NEGATIVE,
    "train.threads": _NON_NEGATIVE,
    "stages.steps": _NON_NEGATIVE, "stages.lr_scale": _NON_NEGATIVE,
}
_CHOICES = {
    "model.representation": ("polyline", "bezier"), "data.stream_split": ("train", "eval"),
    "model.anchors": ("none", "border"), "loss.points_loss": ("mse", "l1"),
    "model.exist_features": ("query", "path", "mask"), "postprocess.aggregation": ("nearest", "divergence"),
    "train.amp": ("none", "bf16", "fp16"), "train.device": ("auto", "cpu", "cuda"), "train.best_mode": ("max", "min"),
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
