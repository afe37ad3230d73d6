"""A checkpoint on the seven real UrbanLaneGraph ROI crops: per-crop table and figure.

Each crop's ground truth is recovered from its viz overlay (algt.data.real_crops); the crop
(256x256, no context) is padded with black into the 512 context exactly as ``algt predict
--image`` does and predicted; scores = the official successor-LGP metrics + lane-pixel P/R at
8 and 16 px. Means over all seven, over the crops used for choices (CHOICE_CROPS) and over the
others. ``--synth DIR ...`` also scores synthetic eval splits (``algt synth DIR --split eval``).

  .venv/bin/python bench/real_crops.py runs/demo-base/train/checkpoint-last.pt \
      --figure docs/images/real-crops-before.png --json runs/real-before.json --synth data/synth-heldout
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
# the crops every renderer / training choice was made on; the other three are reported, never tuned on
CHOICE_CROPS = ("austin_40_14021_51605_002_000", "detroit_165_25700_30709_029_018",
                "miami_185_41863_18400_031_010", "paloalto_43_25359_23592_001_018")
COLUMNS = ("pix_p@8", "pix_r@8", "pix_p@16", "pix_r@16", "geo_precision", "geo_recall", "topo_precision",
           "topo_recall", "apls", "sda@20", "iou")
SHORT = {"geo_precision": "GEO-P", "geo_recall": "GEO-R", "topo_precision": "TOPO-P", "topo_recall": "TOPO-R",
         "apls": "APLS", "sda@20": "SDA20", "iou": "IoU"}


def _mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if not math.isnan(r[key])]
    return float(np.mean(vals)) if vals else float("nan")


def score_real_crops(model, postprocess, img_dir: Path) -> dict:
    """``{"crops": {sid: metrics}, "graphs": {sid: (gt, pred, rgb)}, "means": {group: metrics}}``."""
    from algt.data.real_crops import list_crops, recover_graph, score_crop
    from algt.pipeline import predict_image, read_context_image

    crops, graphs = {}, {}
    for sid, rgb_path, viz_path in list_crops(img_dir):
        rgb = np.asarray(Image.open(rgb_path).convert("RGB"))
        gt = recover_graph(rgb, np.asarray(Image.open(viz_path).convert("RGB")))
        context, _ = read_context_image(str(rgb_path))
        with torch.no_grad():
            pred = predict_image(model, postprocess, context, torch.device("cpu"))["graph"]
        crops[sid] = score_crop(gt, pred)
        graphs[sid] = (gt, pred, rgb)
    groups = {"all 7": list(crops), "choice 4": [s for s in crops if s in CHOICE_CROPS],
              "other 3": [s for s in crops if s not in CHOICE_CROPS]}
    means = {g: {k: _mean([crops[s] for s in ids], k) for k in COLUMNS} for g, ids in groups.items()}
    return {"crops": crops, "graphs": graphs, "means": means}


def score_synthetic(model, postprocess, sample_dir: Path) -> dict:
    """Official pooled metrics + lane-pixel P/R on a synthetic eval split."""
    from algt.data.real_crops import lane_pixel_scores
    from algt.graph.io import load_benchmark_pickle
    from algt.pipeline import predict_directory, score_graphs

    annotations = load_benchmark_pickle(sample_dir / "annotations.pickle")
    preds = predict_directory(model, postprocess, sample_dir, progress=False)
    graphs = {sid: p["graph"] for sid, p in preds.items()}
    _, result = score_graphs(annotations, graphs)
    gts = {sid: g for splits in annotations.values() for samples in splits.values() for sid, g in samples.items()}
    pix = [lane_pixel_scores(gts[sid], graphs[sid]) for sid in graphs if sid in gts]
    out = dict(result.overall)
    out.update({k: float(np.nanmean([p[k] for p in pix])) for k in pix[0]})
    return out


def print_table(title: str, rows: dict) -> None:
    head = f"{'':34s}" + "".join(f"{SHORT.get(c, c):>9s}" for c in COLUMNS)
    print(title)
    print(head)
    for name, m in rows.items():
        print(f"{name[:34]:34s}" + "".join(f"{m.get(c, float('nan')):9.3f}" for c in COLUMNS))


def figure(graphs: dict, crops: dict, out: str, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(graphs), figsize=(2.7 * len(graphs), 3.2), squeeze=False)
    for ax, (sid, (gt, pred, rgb)) in zip(axes[0], graphs.items()):
        ax.imshow(rgb)
        for g, colour, width in ((gt, "#00ff8e", 2.5), (pred, "#ff3030", 1.4)):
            for u, v in g.edges:
                a, b = np.asarray(g.nodes[u]["pos"]), np.asarray(g.nodes[v]["pos"])
                ax.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=width)
        m = crops[sid]
        tag = " (choice)" if sid in CHOICE_CROPS else ""
        ax.set_title(f"{sid.split('_')[0]} {sid[-7:]}{tag}", fontsize=8)
        ax.set_xlabel(f"P/R@8 {m['pix_p@8']:.2f}/{m['pix_r@8']:.2f}  APLS {m['apls']:.2f}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlim(0, 255)
        ax.set_ylim(255, 0)
    fig.suptitle(title + "  (green: GT recovered from the viz overlay, red: prediction)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", str(REPO.parent / "shared")))
    parser.add_argument("--figure", default=None, help="write the GT-vs-prediction figure here")
    parser.add_argument("--title", default="real UrbanLaneGraph crops, model trained on synthetic data only")
    parser.add_argument("--synth", nargs="+", default=[], help="also score these synthetic eval splits (algt synth --split eval)")
    parser.add_argument("--json", default=None, help="write the scores here")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from algt.inference import load_predictor

    img_dir = Path(args.shared) / "urbanlanegraph" / "img"
    if not img_dir.is_dir():
        raise SystemExit(f"{img_dir}: not found (is the shared folder there? set ALGT_SHARED)")
    model, postprocess, _ = load_predictor(args.checkpoint, torch.device("cpu"))
    real = score_real_crops(model, postprocess, img_dir)
    print_table(f"{args.checkpoint}: real crops", {**real["crops"], **{f"mean {g}": m for g, m in real["means"].items()}})
    out = {"checkpoint": args.checkpoint, "crops": real["crops"], "means": real["means"]}
    for d in args.synth:
        out.setdefault("synthetic", {})[d] = score_synthetic(model, postprocess, Path(d))
        print_table(f"synthetic split {d}", {"pooled": out["synthetic"][d]})
    if args.figure:
        figure(real["graphs"], real["crops"], args.figure, args.title)
        print(f"figure -> {args.figure}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
