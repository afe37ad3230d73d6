"""Full-LGP evaluation speed and memory: the golden cases and larger synthetic tiles.

Prints, per case: nodes, ms per metric group (GEO/TOPO, APLS, IoU, SDA), total, and the APLS
time of a previous algt implementation (``--baseline REV``, read with ``git show REV:algt/metrics/apls.py``)
with the ratio; then peak traced memory of APLS on each larger tile. Larger tiles are crops of
synthetic worlds (GT) against a jittered copy with 5 % of the edges dropped (prediction).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_full_lgp.py [--sizes 1200 3000] [--baseline a6318c9]
        [--official-geotopo urbanlanegraph_evaluator.metrics.geotopo | PATH.py]

``--official-geotopo``: time the official GEO/TOPO on every case too (the module of the official
evaluator's ``Evaluator(gt, pred).topoMetric()``, installed from the benchmark's repository, or a
file with that interface), print the speed-up of algt's GEO/TOPO and check that the four values
agree (1e-9). Its input is built the way the official ``nx_to_geo_topo_format`` does (node keys =
int-truncated positions, successor lists without repeats).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import networkx as nx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from algt.data.synthetic.world import build_world  # noqa: E402
from benchlib import best_time  # noqa: E402
from algt.fileio import atomic_write  # noqa: E402
from algt.graph.io import graph_from_json  # noqa: E402
from algt.metrics._arrays import GraphArrays, graph_arrays  # noqa: E402
from algt.metrics.apls import apls  # noqa: E402
from algt.metrics.core import evaluate_arrays  # noqa: E402
from algt.metrics.full import FULL_AREA_SIZE, prepare_full_lgp  # noqa: E402
from algt.metrics.geo_topo import geo_topo_metrics  # noqa: E402


def load_baseline(rev: str):
    """The ``apls`` function of algt at git revision ``rev`` (None if unavailable)."""
    try:
        text = subprocess.run(["git", "show", f"{rev}:algt/metrics/apls.py"], cwd=REPO, check=True,
                              capture_output=True, text=True).stdout
    except (subprocess.CalledProcessError, FileNotFoundError):
        return None
    path = Path(tempfile.mkdtemp()) / "apls_baseline.py"
    atomic_write(path, text.replace("from ._arrays import", "from algt.metrics._arrays import"))
    spec = importlib.util.spec_from_file_location("apls_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.apls


def load_official_geotopo(name: str):
    """The official GEO/TOPO ``Evaluator`` class from a module name or a .py file."""
    if name.endswith(".py"):
        spec = importlib.util.spec_from_file_location("official_geotopo", name)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        module = importlib.import_module(name)
    return module.Evaluator


def neighbour_dict(graph: GraphArrays) -> dict:
    """The official GEO/TOPO input: ``{(int x, int y): [successor keys]}`` in edge order."""
    keys = [tuple(k) for k in np.trunc(graph.pos).astype(np.int64).tolist()]
    out: dict = {}
    for u, v in graph.edges.tolist():
        successors = out.setdefault(keys[u], [])
        if keys[v] not in successors:
            successors.append(keys[v])
    return out


def synthetic_tile(num_nodes: int, seed: int = 0) -> tuple[GraphArrays, GraphArrays]:
    """A GT crop of about ``num_nodes`` nodes from a synthetic world and a perturbed prediction."""
    world = build_world(np.random.default_rng(seed))
    g = world.lane_graph
    pos = np.array([g.nodes[n]["pos"] for n in g])
    centre = pos.mean(axis=0)
    order = np.argsort(np.max(np.abs(pos - centre), axis=1))  # nearest first (square crop)
    nodes = list(g.nodes)
    sub = nx.convert_node_labels_to_integers(nx.DiGraph(g.subgraph([nodes[k] for k in order[:num_nodes]])))
    gt = graph_arrays(sub)
    rng = np.random.default_rng(seed + 1)
    keep = rng.random(gt.num_edges) > 0.05
    pred = GraphArrays(gt.pos + rng.normal(0.0, 1.5, gt.pos.shape), gt.edges[keep])
    return gt, pred


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--golden", default=str(REPO.parent / "shared" / "golden" / "full_public.json"))
    parser.add_argument("--sizes", type=int, nargs="*", default=[1200, 3000])
    parser.add_argument("--baseline", default="a6318c9", help="git revision of the previous APLS")
    parser.add_argument("--official-geotopo", default=None,
                        help="module or .py file of the official GEO/TOPO Evaluator (times it too)")
    args = parser.parse_args()
    baseline = load_baseline(args.baseline)
    official = load_official_geotopo(args.official_geotopo) if args.official_geotopo else None

    rows = []
    if Path(args.golden).is_file():
        for case in json.loads(Path(args.golden).read_text()):
            gt, pred = prepare_full_lgp(graph_arrays(graph_from_json(case["gt"])),
                                        graph_arrays(graph_from_json(case["pred"])), case["sample_id"])
            rows.append((case["id"], gt, pred))
    else:
        print(f"(no golden cases at {args.golden})")
    for size in args.sizes:
        gt, pred = synthetic_tile(size)
        rows.append((f"synthetic-{size}", gt, pred))

    if rows:  # load (in a fresh install: compile, ~15 s once) the metric kernels before timing
        geo_topo_metrics(rows[0][1], rows[0][2])
    print(f"{'case':28s} {'nodes':>11s} {'GEO/TOPO':>9s} {'APLS':>8s} {'IoU':>6s} {'SDA':>5s} {'total':>8s}"
          f" {'APLS ' + args.baseline:>13s} {'ratio':>6s}   (ms)")
    total_new = total_old = 0.0
    for name, gt, pred in rows:
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        evaluate_arrays(gt, pred, area_size=FULL_AREA_SIZE, timings=timings)
        total = time.perf_counter() - t0
        t_new = best_time(apls, gt, pred)
        t_old = best_time(baseline, gt, pred) if baseline is not None else float("nan")
        total_new += t_new
        total_old += t_old
        print(f"{name:28s} {gt.num_nodes:5d}/{pred.num_nodes:5d} {1e3 * timings['geo_topo']:9.1f} "
              f"{1e3 * t_new:8.1f} {1e3 * timings['iou']:6.1f} {1e3 * timings['sda']:5.1f} {1e3 * total:8.1f} "
              f"{1e3 * t_old:13.1f} {t_old / t_new:6.2f}")
    print(f"APLS over all cases: {total_new:.2f} s (baseline {args.baseline}: {total_old:.2f} s, "
          f"ratio {total_old / total_new:.2f})")
    if official is not None:
        compare_geotopo(rows, official)
    print("peak traced memory of APLS (tracemalloc):")
    for name, gt, pred in rows:
        if not name.startswith("synthetic"):
            continue
        tracemalloc.start()
        apls(gt, pred)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"  {name}: {peak / 2**20:.1f} MiB")


def compare_geotopo(rows, official) -> None:
    """algt's GEO/TOPO against the official ``Evaluator`` on every case: times, speed-up, values."""
    names = ("geo_precision", "geo_recall", "topo_precision", "topo_recall")
    print(f"GEO/TOPO vs the official Evaluator ({official.__module__}):")
    print(f"  {'case':28s} {'nodes':>11s} {'algt s':>8s} {'official s':>10s} {'speed-up':>8s}  values equal")
    total_algt = total_official = 0.0
    for name, gt, pred in rows:
        t0 = time.perf_counter()
        mine = geo_topo_metrics(gt, pred)
        t_algt = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            theirs = official(neighbour_dict(gt), neighbour_dict(pred)).topoMetric()
        except Exception as exc:  # noqa: BLE001 -- the official evaluator reports 0 then
            theirs = (0.0, 0.0, 0.0, 0.0)
            print(f"  ({name}: the official code raised {type(exc).__name__}: {exc})")
        t_official = time.perf_counter() - t0
        equal = all((math.isnan(float(b)) and math.isnan(mine[k])) or abs(float(b) - mine[k]) <= 1e-9
                    for k, b in zip(names, theirs))
        total_algt += t_algt
        total_official += t_official
        print(f"  {name:28s} {gt.num_nodes:5d}/{pred.num_nodes:5d} {t_algt:8.2f} {t_official:10.2f} "
              f"{t_official / t_algt:8.1f}  {equal}")
    print(f"  all cases: algt {total_algt:.1f} s, official {total_official:.1f} s, "
          f"speed-up {total_official / total_algt:.1f}")


if __name__ == "__main__":
    main()
