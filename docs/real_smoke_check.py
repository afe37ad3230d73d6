"""The README's sim-to-real figures: a checkpoint on the real ROI crops of ../shared/urbanlanegraph/img/.

``--task successor`` (default): each 256x256 crop is padded to a 512 context exactly as ``algt
predict --image`` does, predicted, and drawn in the qualitative-grid layout: the crop's own
ground-truth overlay (``*-viz.png``; these samples are not in the shared annotations) / prediction
/ raw proposals with opacity = score.

``--task map``: each crop (0.15 m/px) is mapped as a whole image, exactly as ``algt map CROP
--checkpoint CKPT --out DIR`` does with its defaults; the crop's successor-graph overlay (one
start pose's lanes, not every lane of the crop) above the mapped graph (arrows = direction).

  .venv/bin/python docs/real_smoke_check.py runs/demo/train/checkpoint-last.pt --out docs/images/real-smoke-check.png
  .venv/bin/python docs/real_smoke_check.py runs/demo/train/checkpoint-last.pt --task map --out docs/images/real-map-check.jpg
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import networkx as nx
import numpy as np
import torch
from PIL import Image

REPO = Path(__file__).resolve().parents[1]


def successor_figure(model, postprocess, crops: list[Path], out: str) -> None:
    from algt.pipeline import predict_image, read_context_image
    from algt.report import qualitative_grid

    items = []
    for path in crops:
        sid = path.name.removesuffix("-rgb.png")
        context, _ = read_context_image(str(path))
        pred = predict_image(model, postprocess, context, torch.device("cpu"))
        viz = path.with_name(f"{sid}-viz.png")
        gt_image = np.asarray(Image.open(viz).convert("RGB")) if viz.is_file() else None
        items.append({"rgb_context": context, "gt": nx.DiGraph(), "gt_image": gt_image, "graph": pred["graph"],
                      "proposals": pred["points"], "scores": pred["scores"], "label": sid.split("_")[0]})
    qualitative_grid(items, out, title="real UrbanLaneGraph ROI crops (model trained on synthetic data only)")


def map_figure(model, postprocess, crops: list[Path], out: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from algt.mapping import ModelDriver, map_image

    driver = ModelDriver(model, postprocess, torch.device("cpu"))
    fig, axes = plt.subplots(2, len(crops), figsize=(2.6 * len(crops), 5.6), squeeze=False)
    with tempfile.TemporaryDirectory() as tmp:
        for k, path in enumerate(crops):
            sid = path.name.removesuffix("-rgb.png")
            summary = map_image(path, Path(tmp) / sid, driver)
            viz = path.with_name(f"{sid}-viz.png")
            axes[0, k].imshow(np.asarray(Image.open(viz if viz.is_file() else path).convert("RGB")))
            axes[0, k].set_title(sid.split("_")[0], fontsize=9)
            axes[1, k].imshow(np.asarray(Image.open(Path(tmp) / sid / "overlay.png").convert("RGB")))
            axes[1, k].set_xlabel(f"{summary['nodes']} nodes, {summary['poses_driven']} poses", fontsize=8)
            print(f"{sid}: {summary['nodes']} nodes, {summary['seeds']} seeds, {summary['poses_driven']} poses")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0, 0].set_ylabel("GT successor graph", fontsize=9)
    axes[1, 0].set_ylabel("algt map", fontsize=9)
    fig.suptitle("algt map on real UrbanLaneGraph crops (model trained on synthetic data only)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--task", choices=("successor", "map"), default="successor")
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", str(REPO.parent / "shared")))
    parser.add_argument("--out", default=None,
                        help="default docs/images/real-smoke-check.png (successor) or real-map-check.jpg (map)")
    args = parser.parse_args()

    from algt.inference import load_predictor

    img_dir = Path(args.shared) / "urbanlanegraph" / "img"
    crops = sorted(img_dir.glob("*-rgb.png"))
    if not crops:
        raise SystemExit(f"{img_dir}: no *-rgb.png crops (is the shared folder there? set ALGT_SHARED)")
    model, postprocess, _ = load_predictor(args.checkpoint, torch.device("cpu"))
    if args.task == "successor":
        out = args.out or "docs/images/real-smoke-check.png"
        successor_figure(model, postprocess, crops, out)
    else:
        out = args.out or "docs/images/real-map-check.jpg"
        map_figure(model, postprocess, crops, out)
    print(f"{len(crops)} crops -> {out}")


if __name__ == "__main__":
    main()
