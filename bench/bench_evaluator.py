"""Benchmark of algt's evaluator on the 561 real samples (example submission vs annotations).

Prints ms/sample per metric group and in total on one core (wall and CPU time; the best of
``--repeat`` passes, so that a loaded machine disturbs it less), then the wall time of
``evaluate_submission`` (conversion included) for each ``--workers`` value.

    taskset -c 1 python bench/bench_evaluator.py --workers 1     # the one-core figure
    python bench/bench_evaluator.py --workers 1 2                 # scaling (needs free cores)

Reference: the official evaluator needs 85.8 ms/sample on one core (48 s for the 561 samples);
the target is >= 20x, i.e. < 4.3 ms/sample (< 2.5 s) with ``--workers 1``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from benchlib import best_time

REFERENCE_MS = 85.8
GROUPS = ("geo_topo", "apls", "iou", "sda")


def main() -> int:
    repo = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", repo.parent / "shared"))
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeat", type=int, default=3, help="passes; the best is reported")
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

    best_wall, best_cpu, best_groups = float("inf"), float("inf"), None
    for _ in range(max(1, args.repeat)):
        timings: dict[str, float] = {}
        w0, c0 = time.perf_counter(), time.process_time()
        for a, b in pairs:
            evaluate_arrays(a, b, timings=timings)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if wall < best_wall:
            best_wall, best_groups = wall, timings
        best_cpu = min(best_cpu, cpu)
    print(f"{n} samples, one process (metrics only, graphs pre-converted), best of {args.repeat}:")
    for key in GROUPS:
        print(f"  {key:9s} {1000 * best_groups[key] / n:7.3f} ms/sample")
    print(f"  {'total':9s} {1000 * best_wall / n:7.3f} ms/sample wall ({best_wall:.2f} s), "
          f"{1000 * best_cpu / n:.3f} ms/sample CPU; reference {REFERENCE_MS} ms/sample: "
          f"x{REFERENCE_MS * n / 1000 / best_wall:.1f}")

    print("evaluate_submission (conversion included), wall:")
    base = None
    for w in args.workers:
        dt = best_time(lambda: evaluate_submission(gt, pred, workers=w), repeats=args.repeat)
        base = base or dt * w
        print(f"  --workers {w}: {dt:6.2f} s  {1000 * dt / n:6.2f} ms/sample  "
              f"efficiency {base / (dt * w):.0%}")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    print(f"  ({cores} cores usable by this process; load average {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
