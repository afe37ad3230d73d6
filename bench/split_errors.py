"""Where a trained model loses SDA: missed, extra and misplaced split nodes.

For a checkpoint and a sample directory, aggregates every image's proposals with the checkpoint's
postprocess (or ``--p-min`` / ``--p-rel``) and prints

* how many images have how many GT and predicted splits (``(GT, predicted): images``),
* the distances (pixels) of the GT/predicted split pairs of SDA's minimum-cost assignment
  (quartiles, 90th percentile) and the totals of true positives, false positives and misses at 50 px,
* the pooled metrics with leaf branches shorter than each ``--prune-spurs`` length (pixels, from
  a split to a leaf) removed: a test of whether the extra splits are short spurs.

  .venv/bin/python bench/split_errors.py runs/demo/train/checkpoint-last.pt TUNE [--prune-spurs 20 40]
"""

from __future__ import annotations

import argparse
from collections import Counter

import networkx as nx
import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def prune_spurs(graph: nx.DiGraph, min_length: float) -> nx.DiGraph:
    """``graph`` without the leaf branches (chains from a split node to a leaf) shorter than
    ``min_length`` px, repeated until none is left."""
    graph = graph.copy()
    while True:
        removed = False
        for leaf in [v for v in graph if graph.out_degree(v) == 0 and graph.in_degree(v) == 1]:
            chain, length, v = [leaf], 0.0, leaf
            while True:
                (u,) = graph.predecessors(v)
                length += float(np.hypot(*np.subtract(graph.nodes[u]["pos"][:2], graph.nodes[v]["pos"][:2])))
                if graph.out_degree(u) >= 2 or graph.in_degree(u) != 1:
                    break
                chain.append(u)
                v = u
            if graph.out_degree(u) >= 2 and length < min_length:
                graph.remove_nodes_from(chain)
                removed = True
        if not removed:
            return graph


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("samples", help="a sample directory (synthetic or prepared)")
    parser.add_argument("--p-min", type=float, default=None)
    parser.add_argument("--p-rel", type=float, default=None)
    parser.add_argument("--prune-spurs", type=float, nargs="*", default=[], help="spur lengths (px) to try")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from algt.data.loaders import sample_dir_loader
    from algt.engine import pool_metrics, predict_loader
    from algt.graph.paths import split_nodes
    from algt.inference import load_predictor
    from algt.metrics import METRIC_NAMES, evaluate_graph

    model, postprocess, _ = load_predictor(args.checkpoint, torch.device("cpu"), args.p_min)
    if args.p_rel is not None:
        postprocess.p_rel = args.p_rel
    loader = sample_dir_loader(args.samples, view=(model.input_crop, model.input_size), batch_size=16)
    pairs = list(predict_loader(model, postprocess, loader, torch.device("cpu")))

    def splits(graph: nx.DiGraph) -> np.ndarray:
        return np.array([graph.nodes[v]["pos"][:2] for v in split_nodes(graph)], float).reshape(-1, 2)

    counts, distances, tp = Counter(), [], 0
    n_gt = n_pred = 0
    for target, pred in pairs:
        gt, pr = splits(target["graph"]), splits(pred["graph"])
        counts[(len(gt), len(pr))] += 1
        n_gt, n_pred = n_gt + len(gt), n_pred + len(pr)
        if len(gt) and len(pr):
            cost = np.linalg.norm(gt[:, None] - pr[None], axis=-1)
            rows, cols = linear_sum_assignment(cost)
            distances += list(cost[rows, cols])
            tp += int(np.sum(cost[rows, cols] < 50))
    print(f"{len(pairs)} images, postprocess p_min {postprocess.p_min:g}, p_rel {postprocess.p_rel:g}, "
          f"d_max {postprocess.d_max:g}, {postprocess.aggregation}")
    print("(GT splits, predicted splits): images  " +
          ", ".join(f"{k}: {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])))
    if distances:
        q = np.percentile(distances, [25, 50, 75, 90])
        print(f"paired split distance (px): quartiles {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f}, 90th {q[3]:.1f}")
    print(f"at 50 px: {tp} true positives, {n_pred - tp} false positives, {n_gt - tp} misses ({n_gt} GT splits)")

    for length in [0.0] + list(args.prune_spurs):
        per_sample = {t["sample_id"]: {k: float(v) for k, v in evaluate_graph(
            t["graph"], prune_spurs(p["graph"], length) if length else p["graph"]).items()} for t, p in pairs}
        m = pool_metrics(per_sample)["all"]
        label = f"spurs < {length:g} px pruned" if length else "as predicted"
        print(f"{label:24s} " + " ".join(f"{k} {m[k]:.3f}" for k in METRIC_NAMES))


if __name__ == "__main__":
    main()
