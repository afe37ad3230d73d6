"""Benchmark of algt's evaluator on the 561 real samples (example submission vs annotations).

Prints ms/sample per metric group and in total on one core, then the wall time of
``evaluate_submission`` for each ``--workers`` value.

    python bench/bench_evaluator.py [--shared ../shared] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path


def main() -> int:
    repo = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", repo.parent / "shared"))
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()

    from algt.graph.io import load_benchmark_pickle
    from algt.metrics import evaluate_arrays, evaluate_submission, graph_arrays

    ulg = Path(args.shared) / "urbanlanegraph"
    gt = load_benchmark_pickle(ulg / "annotations_successor_lgp_eval.pickle")
    pred = load_benchmark_pickle(ulg / "example_submission_succ_lgp_eval.pickle")
    pairs = [(graph_arrays(g), graph_arrays(pred[c]["eval"][s]))
             for c in gt for s, g in gt[c]["eval"].items()]
    n = len(pairs)
    evaluate_arrays(*pairs[0])  # warm-up (imports)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    for a, b in pairs:
        evaluate_arrays(a, b, timings=timings)
    total = time.perf_counter() - t0
    print(f"{n} samples, one core (metrics only, graphs pre-converted):")
    for key in ("geo_topo", "apls", "iou", "sda"):
        print(f"  {key:9s} {1000 * timings[key] / n:7.3f} ms/sample")
    print(f"  {'total':9s} {1000 * total / n:7.3f} ms/sample  ({total:.2f} s)")
    print("evaluate_submission (incl. conversion):")
    base = None
    for w in args.workers:
        t0 = time.perf_counter()
        evaluate_submission(gt, pred, workers=w)
        dt = time.perf_counter() - t0
        base = base or dt
        print(f"  --workers {w}: {dt:6.2f} s  {1000 * dt / n:6.2f} ms/sample  speed-up x{base / dt:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
