"""Loading a trained model for inference (``algt predict``, ``algt map``, :class:`algt.Predictor`):
a checkpoint written by ``algt train``, or an ONNX file written by ``algt export`` (run with
onnxruntime, :mod:`algt.export`)."""

from __future__ import annotations

__all__ = ["load_predictor", "build_postprocess"]


def _check_overrides(p_min: float | None, d_max: float | None) -> None:
    if p_min is not None and not 0.0 <= p_min <= 1.0:
        raise ValueError(f"--p-min must be in [0, 1] (a score), got {p_min}")
    if d_max is not None and not d_max > 0.0:
        raise ValueError(f"--d-max must be > 0 (pixels), got {d_max}")


def build_postprocess(model_cfg: dict, post_cfg: dict, p_min: float | None = None, d_max: float | None = None):
    """The postprocess of a model config and postprocess config, with ``p_min`` / ``d_max`` overrides."""
    from algt import models

    _check_overrides(p_min, d_max)
    post_cfg = dict(post_cfg)
    if p_min is not None:
        post_cfg["p_min"] = p_min
    if d_max is not None:
        post_cfg["d_max"] = d_max
    return models.build_postprocess({"model": model_cfg, "postprocess": post_cfg})


def load_predictor(checkpoint: str, device, p_min: float | None = None, d_max: float | None = None):
    """Checkpoint (or ``algt export`` ONNX file, run on the CPU) -> (model in eval mode on
    ``device``, postprocess, resolved config)."""
    import torch

    from algt import models
    from algt.checkpoint import config_section, load_checkpoint, load_weights

    _check_overrides(p_min, d_max)  # checked before the checkpoint is read
    if str(checkpoint).lower().endswith(".onnx"):
        from algt.export import load_onnx

        return load_onnx(checkpoint, p_min, d_max)
    ckpt = load_checkpoint(checkpoint, map_location=device)
    cfg = ckpt["config"]
    model_cfg = {**config_section(ckpt, checkpoint, "model"), "pretrained": False,
                 "weights_path": None}  # the weights are in the checkpoint
    post_cfg = config_section(ckpt, checkpoint, "postprocess")
    try:
        model = models.build_model(model_cfg)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{checkpoint}: its model config cannot build a model ({type(exc).__name__}: {exc})") from exc
    load_weights(model, ckpt, checkpoint)
    # channels-last weights: 1.4x faster CPU convolutions at batch 16, the same outputs up to float
    # rounding (docs/performance.md)
    model.to(device, memory_format=torch.channels_last).eval()
    return model, build_postprocess(model_cfg, post_cfg, p_min, d_max), cfg
