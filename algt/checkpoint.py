"""Full training checkpoints: written atomically, read with ``torch.load(weights_only=True)``.

A checkpoint is a dict of ``model``, ``optimizer``, ``scheduler`` (state dicts), ``step`` (int),
``config`` (the resolved config, plain dicts/lists/str/numbers), ``rng`` (python, numpy and torch
generator states as tensors and lists), ``rng_ranks`` (every process's ``rng``, in rank order,
where the writer gathered them: ``checkpoint-last.pt`` of a run; None otherwise), ``metrics``
(the last validation, plain floats), ``weights_sha256``: the SHA-256 of the model weights
(:func:`weights_digest`), and ``checkpoint_sha256``: the SHA-256 of everything else it carries
(:func:`content_digest`: optimizer and scheduler state, RNG states, config, step). Both are
checked on every load, so that a damaged file (a flipped byte in Adam's ``exp_avg_sq`` as much
as in a weight) is an error naming it instead of a silently different model or resumed run.
"""

from __future__ import annotations

import hashlib
import io
import os
import random
import warnings
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from algt.fileio import atomic_write

__all__ = ["rng_state", "set_rng_state", "weights_digest", "content_digest", "save_checkpoint", "load_checkpoint",
           "load_weights", "config_section"]


def rng_state() -> dict:
    """Python, numpy and torch (CPU and CUDA) RNG states in weights_only-loadable form."""
    version, state, gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    out = {
        "python": [version, list(state), gauss],
        "numpy": [np_name, torch.from_numpy(np_keys.astype(np.int64)), int(np_pos), int(np_has_gauss), float(np_gauss)],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_state(state: Mapping) -> None:
    version, py_state, gauss = state["python"]
    random.setstate((version, tuple(py_state), gauss))
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = state["numpy"]
    np.random.set_state((np_name, np_keys.numpy().astype(np.uint32), np_pos, np_has_gauss, np_gauss))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def weights_digest(state_dict: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 (hex) of a state dict: every entry's name, dtype, shape and raw bytes, by name."""
    digest = hashlib.sha256()
    for name in sorted(state_dict):
        tensor = state_dict[name]
        digest.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        raw = tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8)
        digest.update(raw.numpy().data)
    return digest.hexdigest()


_DIGESTS = ("weights_sha256", "checkpoint_sha256")


def content_digest(payload: Mapping) -> str:
    """SHA-256 (hex) of a checkpoint's whole content but its two digests: every tensor's dtype,
    shape and bytes and every other value's ``repr``, walked in the stored order (containers
    keep it through ``torch.save`` / ``torch.load``)."""
    digest = hashlib.sha256()

    def walk(obj):
        if isinstance(obj, torch.Tensor):
            digest.update(f"T{obj.dtype}{tuple(obj.shape)}\0".encode())
            digest.update(obj.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().data)
        elif isinstance(obj, Mapping):
            digest.update(f"{{{len(obj)}\0".encode())
            for key, value in obj.items():
                walk(key)
                walk(value)
        elif isinstance(obj, (list, tuple)):  # torch.load may give either back
            digest.update(f"[{len(obj)}\0".encode())
            for value in obj:
                walk(value)
        else:
            digest.update(f"{type(obj).__name__}:{obj!r}\0".encode())

    walk({k: v for k, v in payload.items() if k not in _DIGESTS})
    return digest.hexdigest()


def save_checkpoint(path: str | os.PathLike, *, model: torch.nn.Module, optimizer, scheduler, step: int,
                    config: Mapping, metrics: Mapping | None = None, best: Mapping | None = None,
                    rng_ranks: list | None = None) -> None:
    """Write a full checkpoint to ``path`` atomically (never a half-written file).

    ``rng_ranks``: the RNG states of every process of a distributed run (:func:`rng_state` on each),
    so that each rank resumes its own stream."""
    weights = model.state_dict()
    payload = {
        "model": weights,
        "weights_sha256": weights_digest(weights),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "step": int(step),
        "config": dict(config),
        "rng": rng_state(),
        "rng_ranks": list(rng_ranks) if rng_ranks is not None else None,
        "metrics": {k: float(v) for k, v in (metrics or {}).items()},
        "best": dict(best or {}),
    }
    payload["checkpoint_sha256"] = content_digest(payload)
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` (weights only: no code is run)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # truncated file, not a torch file, unsafe content
        raise ValueError(f"{path}: not a readable algt checkpoint ({type(exc).__name__}: {exc})") from exc
    missing = [k for k in ("model", "step", "config") if not isinstance(ckpt, dict) or k not in ckpt]
    if missing:
        raise ValueError(f"{path}: not an algt checkpoint (missing {', '.join(missing)})")
    stored = ckpt.get("weights_sha256")
    if stored is None:
        warnings.warn(f"{path}: checkpoint has no weights hash (written by an older algt): its "
                      "integrity cannot be checked", stacklevel=2)
    elif weights_digest(ckpt["model"]) != stored:
        raise ValueError(f"{path}: damaged checkpoint: the model weights do not match the SHA-256 "
                         "stored with them (re-copy the file or use another checkpoint)")
    stored = ckpt.get("checkpoint_sha256")  # absent in checkpoints of older algt: weights only
    if stored is not None and content_digest(ckpt) != stored:
        raise ValueError(f"{path}: damaged checkpoint: its optimizer, scheduler, RNG or config state does "
                         "not match the SHA-256 stored with it (re-copy the file or use another checkpoint)")
    return ckpt


def config_section(ckpt: Mapping, path: str | os.PathLike, name: str) -> dict:
    """``ckpt["config"][name]`` as a dict, or a ValueError naming ``path`` when it is absent."""
    cfg = ckpt.get("config")
    section = cfg.get(name) if isinstance(cfg, Mapping) else None
    if not isinstance(section, Mapping):
        raise ValueError(f"{path}: checkpoint config has no {name!r} section (not written by 'algt train', "
                         "or by an incompatible version)")
    from algt.config import DEFAULTS, check_value

    defaults = DEFAULTS.get(name, {})
    out = dict(section)
    for key, value in out.items():  # the types and ranges of 'algt train' (keys it does not know pass)
        if key in defaults and not isinstance(defaults[key], Mapping):
            out[key] = check_value(f"{name}.{key}", value, defaults[key], f"{path} (its config)")
    return out


def load_weights(model: torch.nn.Module, ckpt: Mapping, path: str | os.PathLike) -> None:
    """``model.load_state_dict(ckpt["model"])``; weights that do not fit the model are a
    ValueError naming ``path`` and the first differences (not a load_state_dict traceback)."""
    weights = ckpt["model"]
    own = model.state_dict()
    missing = [k for k in own if k not in weights]
    unexpected = [k for k in weights if k not in own]
    shapes = [f"{k} {tuple(weights[k].shape)} vs {tuple(own[k].shape)}" for k in own
              if k in weights and tuple(weights[k].shape) != tuple(own[k].shape)]
    problems = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("shape (stored vs model)", shapes)):
        if items:
            problems.append(f"{len(items)} {label}: {', '.join(items[:3])}{', ...' if len(items) > 3 else ''}")
    if problems:
        raise ValueError(f"{path}: the weights do not fit the model of the checkpoint's own config "
                         f"({'; '.join(problems)})")
    try:
        model.load_state_dict(weights)
    except RuntimeError as exc:
        raise ValueError(f"{path}: the weights do not fit the model ({' '.join(str(exc).split())})") from exc
