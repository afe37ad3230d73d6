"""A checkpoint whose prediction is known exactly: given paths (ROI px) and scores, whatever the image.

The tiny ALGT of ``helpers_engine.TINY_MODEL`` with its weights set by hand: every residual branch
of the decoder is zero (attention output projections, feed-forward output), so a query's decoder
output is its embedding layer-normalised, independent of the image; query k's embedding is the
k-th unit vector, so after the heads' first layers (identity) and ReLU only its k-th channel is
left, and the heads' last layers read query k's existence logit and control-point logits from
column k. The model then predicts, for every image, path k with score k, to float32 precision.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from algt import models
from algt.checkpoint import save_checkpoint
from algt.config import load_config
from helpers_engine import TINY_MODEL


def _linears(module: torch.nn.Module) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def known_prediction_checkpoint(path, paths_px: list[np.ndarray], scores: list[float], *overrides: str):
    """Write ``path``: a polyline model (points = len of each path, num_queries = len(paths))."""
    n = len(paths_px[0])
    cfg = load_config(None, TINY_MODEL + [f"model.num_queries={len(paths_px)}", f"model.points={n}", *overrides])
    torch.manual_seed(0)
    model = models.build_model(dict(cfg["model"])).eval()
    dim = cfg["model"]["hidden_dim"]
    with torch.no_grad():
        for layer in model.transformer.decoder:
            for linear in (layer.self_attn.out_proj, layer.multihead_attn.out_proj, layer.linear2):
                linear.weight.zero_()
                linear.bias.zero_()
        model.query_embed.weight.copy_(torch.eye(len(paths_px), dim))
        # what is left of query k after the decoder's layer norms (three per layer and the final one)
        x = torch.eye(1, dim)[0]
        for _ in range(3 * len(model.transformer.decoder) + 1):
            x = F.layer_norm(x, (dim,))
        kept = float(x[0])  # query k's channel k; every other channel is negative (ReLU -> 0)
        *hidden, last = _linears(model.points_head)
        for linear in hidden + _linears(model.exist_head)[:-1]:
            linear.weight.copy_(torch.eye(dim))
            linear.bias.zero_()
        logits = torch.logit(torch.tensor(np.stack(paths_px) / 256.0, dtype=torch.float64))  # (Q, n, 2)
        last.weight.zero_()
        last.weight[:, : len(paths_px)] = (logits.flatten(1).T / kept).float()
        last.bias.zero_()
        exist = _linears(model.exist_head)[-1]
        exist.weight.zero_()
        exist.weight[0, : len(paths_px)] = (torch.logit(torch.tensor(scores, dtype=torch.float64)) / kept).float()
        exist.bias.zero_()
    save_checkpoint(path, model=model, optimizer=None, scheduler=None, step=0, config=cfg)
    return path
