"""The README's sim-to-real figure: a checkpoint on the real ROI crops of ../shared/urbanlanegraph/img/.

Each 256x256 crop is padded to a 512 context exactly as ``algt predict --image`` does, predicted,
and drawn in the qualitative-grid layout: the crop's own ground-truth overlay (``*-viz.png``; these
samples are not in the shared annotations) / prediction / raw proposals with opacity = score.

  .venv/bin/python docs/real_smoke_check.py runs/demo/train/checkpoint-last.pt --out docs/images/real-smoke-check.png
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import networkx as nx
import numpy as np
import torch
from PIL import Image

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", str(REPO.parent / "shared")))
    parser.add_argument("--out", default="docs/images/real-smoke-check.png")
    args = parser.parse_args()

    from algt.inference import load_predictor
    from algt.pipeline import predict_image, read_context_image
    from algt.report import qualitative_grid

    img_dir = Path(args.shared) / "urbanlanegraph" / "img"
    crops = sorted(img_dir.glob("*-rgb.png"))
    if not crops:
        raise SystemExit(f"{img_dir}: no *-rgb.png crops (is the shared folder there? set ALGT_SHARED)")
    model, postprocess, _ = load_predictor(args.checkpoint, torch.device("cpu"))
    items = []
    for path in crops:
        sid = path.name.removesuffix("-rgb.png")
        context, _ = read_context_image(str(path))
        pred = predict_image(model, postprocess, context, torch.device("cpu"))
        viz = path.with_name(f"{sid}-viz.png")
        gt_image = np.asarray(Image.open(viz).convert("RGB")) if viz.is_file() else None
        items.append({"rgb_context": context, "gt": nx.DiGraph(), "gt_image": gt_image, "graph": pred["graph"],
                      "proposals": pred["points"], "scores": pred["scores"], "label": sid.split("_")[0]})
    qualitative_grid(items, args.out, title="real UrbanLaneGraph ROI crops (model trained on synthetic data only)")
    print(f"{len(items)} crops -> {args.out}")


if __name__ == "__main__":
    main()
