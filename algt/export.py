"""Deployment: a trained checkpoint as an ONNX or TorchScript file, and the ONNX file run with
onnxruntime in place of the torch model (``algt export``, ``algt predict model.onnx``).

What is exported is the network: ``(B, 3, 512, 512)`` float32 RGB context crops in [0, 1] ->
the tensors of ``ALGT.forward`` that the postprocess reads (``pred_logits`` (B, Q),
``pred_points`` (B, Q, n, 2) normalised ROI coordinates, and ``context_mask`` / ``ego_mask``
(B, 1, s, s) logits for a model with lane masks); the batch size is dynamic. Decoding the paths
and aggregating them into a graph (numpy, scipy) stays in Python: :class:`OnnxModel` returns the
same outputs as the torch model, so :func:`algt.engine.predict_batch`, :class:`algt.Predictor`
and :class:`algt.mapping.ModelDriver` use it unchanged. The file carries the model and
postprocess config (ONNX metadata ``algt``, TorchScript extra file ``algt.json``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["EXPORT_FORMATS", "export_checkpoint", "OnnxModel", "load_onnx"]

EXPORT_FORMATS = ("onnx", "torchscript")
OUTPUT_NAMES = ("pred_logits", "pred_points", "context_mask", "ego_mask")  # those the model has, in this order
METADATA_KEY = "algt"


def _network(model):
    """The model's forward as a tuple of output tensors (what ONNX and TorchScript can hold)."""
    import torch

    from algt.graph import CONTEXT_SIZE

    with torch.no_grad():
        present = model(torch.zeros(1, 3, CONTEXT_SIZE, CONTEXT_SIZE))
    names = [n for n in OUTPUT_NAMES if n in present]

    class Network(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.model = model

        def forward(self, images):
            out = self.model(images)
            return tuple(out[n] for n in names)

    return Network().eval(), names


def export_checkpoint(checkpoint: str | os.PathLike, out: str | os.PathLike, fmt: str = "onnx") -> dict:
    """Write the network of ``checkpoint`` to ``out`` as ``fmt`` (``onnx`` or ``torchscript``).

    Returns the metadata stored in the file: ``{"model": ..., "postprocess": ..., "outputs": [...],
    "input_crop", "input_size"}``. ONNX uses the torch.export-based exporter (the TorchScript-based
    one has no antialiased resize); TorchScript is a trace (the model has no data-dependent
    control flow at inference).
    """
    import torch

    from algt.checkpoint import config_section, load_checkpoint
    from algt.fileio import check_output_path
    from algt.graph import CONTEXT_SIZE
    from algt.inference import load_predictor

    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {EXPORT_FORMATS}")
    out = check_output_path(out)
    model, _, _ = load_predictor(str(checkpoint), torch.device("cpu"))
    ckpt = load_checkpoint(str(checkpoint), map_location="cpu")
    network, names = _network(model)
    meta = {"model": {**config_section(ckpt, checkpoint, "model"), "pretrained": False, "weights_path": None},
            "postprocess": config_section(ckpt, checkpoint, "postprocess"), "outputs": names,
            "input_crop": model.input_crop, "input_size": model.input_size}
    example = torch.rand(2, 3, CONTEXT_SIZE, CONTEXT_SIZE)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        if fmt == "onnx":
            _export_onnx(network, example, names, meta, tmp)
        else:
            with torch.no_grad():
                traced = torch.jit.trace(network, example, check_trace=False)
            torch.jit.save(traced, str(tmp), _extra_files={"algt.json": json.dumps(meta)})
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return meta


def _export_onnx(network, example, names: list[str], meta: dict, path: Path) -> None:
    import logging
    import warnings

    import onnx
    import torch

    batch = torch.export.Dim("batch", min=1, max=1024)
    optimizer_log = logging.getLogger("onnxscript")
    level = optimizer_log.level
    optimizer_log.setLevel(logging.ERROR)  # its notes on ops it does not fold
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # the exporter's notes on its own internals
            program = torch.onnx.export(network, (example,), dynamo=True, input_names=["images"],
                                        output_names=names, dynamic_shapes={"images": {0: batch}}, verbose=False)
    finally:
        optimizer_log.setLevel(level)
    proto = program.model_proto
    onnx.helper.set_model_props(proto, {METADATA_KEY: json.dumps(meta)})
    onnx.save(proto, str(path))


class OnnxModel:
    """An exported ONNX network run by onnxruntime (CPU), called like the torch model:
    ``(B, 3, 512, 512)`` float tensor in [0, 1] -> ``{name: tensor}`` (module docstring)."""

    def __init__(self, path: str | os.PathLike, threads: int | None = None):
        import onnxruntime as ort

        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ValueError(f"{path}: not a readable ONNX model ({exc})".splitlines()[0]) from exc
        props = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in props:
            raise ValueError(f"{path}: an ONNX model without algt metadata (not written by 'algt export')")
        self.meta = json.loads(props[METADATA_KEY])
        self.names = [o.name for o in self.session.get_outputs()]
        self.input_crop, self.input_size = self.meta["input_crop"], self.meta["input_size"]

    def eval(self):
        return self

    def __call__(self, images) -> dict:
        import torch

        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"ALGT expects images (B, 3, H, W) RGB in [0, 1], got shape {tuple(images.shape)}")
        feed = {"images": np.ascontiguousarray(images.detach().cpu().float().numpy())}
        return {n: torch.from_numpy(v) for n, v in zip(self.names, self.session.run(self.names, feed))}


def load_onnx(path: str | os.PathLike, p_min: float | None = None, d_max: float | None = None,
              threads: int | None = None):
    """An ``algt export`` ONNX file -> ``(OnnxModel, postprocess, config)`` like
    :func:`algt.inference.load_predictor`."""
    from algt.inference import build_postprocess

    model = OnnxModel(path, threads)
    cfg = {"model": model.meta["model"], "postprocess": model.meta["postprocess"]}
    return model, build_postprocess(cfg["model"], cfg["postprocess"], p_min, d_max), cfg
