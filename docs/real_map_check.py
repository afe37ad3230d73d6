"""The README's whole-area sim-to-real figure: `algt map` on the real crops of ../shared/urbanlanegraph/img/.

Each 256x256 crop (0.15 m/px) is mapped as a whole image, exactly as ``algt map CROP --checkpoint
CKPT --out DIR`` does with its defaults (consensus seeding, the lane gate of a mask model); the
figure shows the crop's own successor-graph overlay (``*-viz.png``: one start pose's lanes, not
every lane of the crop) above the mapped graph (every lane the run found, arrows = direction).

  .venv/bin/python docs/real_map_check.py runs/demo/train/checkpoint-last.pt --out docs/images/real-map-check.jpg
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from PIL import Image

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", str(REPO.parent / "shared")))
    parser.add_argument("--out", default="docs/images/real-map-check.jpg")
    args = parser.parse_args()

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from algt.inference import load_predictor
    from algt.mapping import MapConfig, ModelDriver, map_image

    img_dir = Path(args.shared) / "urbanlanegraph" / "img"
    crops = sorted(img_dir.glob("*-rgb.png"))
    if not crops:
        raise SystemExit(f"{img_dir}: no *-rgb.png crops (is the shared folder there? set ALGT_SHARED)")
    model, postprocess, _ = load_predictor(args.checkpoint, torch.device("cpu"))
    driver = ModelDriver(model, postprocess, torch.device("cpu"))
    fig, axes = plt.subplots(2, len(crops), figsize=(2.6 * len(crops), 5.6), squeeze=False)
    with tempfile.TemporaryDirectory() as tmp:
        for k, path in enumerate(crops):
            sid = path.name.removesuffix("-rgb.png")
            out = Path(tmp) / sid
            summary = map_image(path, out, driver, config=MapConfig())
            viz = path.with_name(f"{sid}-viz.png")
            axes[0, k].imshow(np.asarray(Image.open(viz if viz.is_file() else path).convert("RGB")))
            axes[0, k].set_title(sid.split("_")[0], fontsize=9)
            axes[1, k].imshow(np.asarray(Image.open(out / "overlay.png").convert("RGB")))
            axes[1, k].set_xlabel(f"{summary['nodes']} nodes, {summary['poses_driven']} poses", fontsize=8)
            print(f"{sid}: {summary['nodes']} nodes, {summary['seeds']} seeds, {summary['poses_driven']} poses")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0, 0].set_ylabel("GT successor graph", fontsize=9)
    axes[1, 0].set_ylabel("algt map", fontsize=9)
    fig.suptitle("algt map on real UrbanLaneGraph crops (model trained on synthetic data only)", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"{len(crops)} crops -> {args.out}")


if __name__ == "__main__":
    main()
