"""Where a trained model loses: its existence scores or its geometry.

For a checkpoint and a sample directory, matches every image's queries to its GT paths with the
model's own Hungarian matcher and prints

* how the existence scores separate matched from unmatched queries (mean, share >= p_min),
* the mean control-point error of the matched queries (pixels, mean |dx|, |dy| over the points),
* the official metrics (pooled per city, then over cities) of the aggregated graphs at several
  ``p_min``, and with *oracle existence*: exactly the matched queries kept, every other dropped.
  The gap between the model and its oracle-existence row is what the existence head costs; the
  gap between that row and the representation's oracle (``algt oracle``) is what the geometry costs.

  .venv/bin/python bench/diagnose_existence.py runs/demo/train/checkpoint-last.pt runs/demo/data/eval
  .venv/bin/python bench/diagnose_existence.py CKPT SAMPLES --p-min 0.3 0.5 --limit 100
  .venv/bin/python bench/diagnose_existence.py CKPT SAMPLES --p-min 0.5 --p-rel 0 0.6 --aggregation nearest divergence
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from benchlib import roc_auc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("samples", help="a sample directory (synthetic or prepared)")
    parser.add_argument("--p-min", type=float, nargs="+", default=[0.2, 0.3, 0.4, 0.5])
    parser.add_argument("--d-max", type=float, nargs="+", default=None,
                        help="merge radii (px) to try (default: the checkpoint's postprocess.d_max)")
    parser.add_argument("--aggregation", nargs="+", default=None, choices=("nearest", "divergence"),
                        help="merge rules to try (default: the checkpoint's postprocess.aggregation)")
    parser.add_argument("--p-rel", type=float, nargs="+", default=None,
                        help="relative thresholds to try (default: the checkpoint's postprocess.p_rel)")
    parser.add_argument("--limit", type=int, default=0, help="only the first N samples (0: all)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from algt import models
    from algt.checkpoint import load_checkpoint
    from algt.data.dataset import SampleDirDataset, collate_fn
    from algt.engine import pool_metrics
    from algt.graph.aggregate import aggregate_paths
    from algt.graph.curves import to_pixels
    from algt.graph.representation import Representation
    from algt.metrics import METRIC_NAMES, evaluate_graph

    ckpt = load_checkpoint(args.checkpoint)
    cfg = ckpt["config"]
    model = models.build_model(dict(cfg["model"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    matcher = models.build_criterion(dict(cfg["loss"])).matcher
    rep, n = Representation.from_config(cfg["model"]), cfg["postprocess"]["curve_samples"]
    radii = args.d_max or [cfg["postprocess"]["d_max"]]
    rules = args.aggregation or [cfg["postprocess"].get("aggregation", "nearest")]
    rels = args.p_rel or [cfg["postprocess"].get("p_rel", 0.0)]
    dataset = SampleDirDataset(args.samples, rep, with_masks=False,
                               view=(cfg["model"]["input_crop"], cfg["model"]["input_size"]))
    indices = range(min(args.limit, len(dataset)) if args.limit else len(dataset))
    loader = torch.utils.data.DataLoader(torch.utils.data.Subset(dataset, list(indices)), batch_size=16,
                                         collate_fn=collate_fn)
    records = []
    with torch.no_grad():
        for images, targets in loader:
            out = model(images)
            for b, (target, (q, g)) in enumerate(zip(targets, matcher(out, targets))):
                points = out["pred_points"][b].numpy()
                error = np.abs(points[q.numpy()] - target["points"][g.numpy()].numpy()).mean(axis=(1, 2)) * 256
                records.append({"id": target["sample_id"], "gt": target["graph"], "matched": q.numpy(),
                                "scores": out["pred_logits"][b].sigmoid().numpy(), "error": error,
                                "paths": [rep.decode(p, n) for p in to_pixels(points)]})

    matched = np.concatenate([r["scores"][r["matched"]] for r in records])
    unmatched = np.concatenate([np.delete(r["scores"], r["matched"]) for r in records])
    print(f"{len(records)} samples, {len(matched)} GT paths, {len(matched) + len(unmatched)} queries")
    print(f"existence: matched queries mean {matched.mean():.3f}, unmatched {unmatched.mean():.3f}")
    labels = np.concatenate([np.ones(len(matched), bool), np.zeros(len(unmatched), bool)])
    auc = roc_auc(labels, np.concatenate([matched, unmatched]))
    print(f"score separation: ROC AUC matched vs unmatched {auc:.3f}")
    print(f"matched control points: mean error {np.concatenate([r['error'] for r in records]).mean():.2f} px")

    def pooled(scores_of, p_min: float, d_max: float, rule: str, p_rel: float = 0.0) -> dict:
        per_sample = {r["id"]: {k: float(v) for k, v in evaluate_graph(
            r["gt"], aggregate_paths(r["paths"], scores_of(r), p_min=p_min, d_max=d_max, rule=rule,
                                     p_rel=p_rel)).items()}
            for r in records}
        return pool_metrics(per_sample)["all"]

    def oracle(r: dict) -> np.ndarray:
        s = np.zeros_like(r["scores"])
        s[r["matched"]] = 1.0
        return s

    rows = [(f"model, p_min {p:g}" + (f", p_rel {q:g}" if q else "") + f", d_max {d:g}, {a}",
             pooled(lambda r: r["scores"], p, d, a, q))
            for a in rules for d in radii for q in rels for p in args.p_min]
    rows += [(f"oracle existence, d_max {d:g}, {a}", pooled(oracle, 0.5, d, a)) for a in rules for d in radii]
    print("\n| scores | " + " | ".join(METRIC_NAMES) + " |")
    print("|---|" + "---:|" * len(METRIC_NAMES))
    for label, m in rows:
        print(f"| {label} | " + " | ".join(f"{m[k]:.3f}" for k in METRIC_NAMES) + " |")
    for p in args.p_min:
        print(f"share >= {p:g}: matched {np.mean(matched >= p):.2f}, unmatched {np.mean(unmatched >= p):.2f}")
    log = Path(args.checkpoint).parent / "metrics.jsonl"
    if log.exists():  # the run's final existence BCE against the constant-prior BCE (last 10 % of its steps)
        rows = [json.loads(line) for line in log.read_text().splitlines() if '"kind": "train"' in line]
        tail = rows[-max(len(rows) // 10, 1):]
        if tail and "exist_prior" in tail[0]:
            ratio = np.mean([r["loss_exist"] for r in tail]) / np.mean([r["exist_prior"] for r in tail])
            print(f"final loss_exist / constant-prior BCE: {ratio:.2f} (steps {tail[0]['step']}-{tail[-1]['step']})")


if __name__ == "__main__":
    main()
