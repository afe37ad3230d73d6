"""The benchmark's Planning task: routes planned on the predicted graph vs on the GT graph.

The official procedure (``urbanlanegraph_evaluator`` ``GraphEvaluator.generate_paths`` and
``evaluate_paths``), per tile, in pixels:

1. 100 times: a start node drawn uniformly from the GT graph and a random walk along GT
   successors (a uniformly drawn successor per step) for at most 100 steps, stopping at a node
   without successors; walks that stop before step 50 are dropped (they do not count at all);
2. for the walk's start and end positions, the 5 nearest nodes of each graph; the first pair
   (start candidate, end candidate), in order of distance, with a path in a graph gives its
   route: ``networkx.shortest_path`` (fewest edges);
3. a walk without a GT route counts as a failure (``None``); with a GT route but no predicted
   route of at least 2 nodes, MMD = MED = 5000 px; otherwise both routes are resampled to 100
   points evenly spaced *in node index* (linear interpolation) and
   MMD = mean over GT points of the distance to the nearest predicted point,
   MED = distance between the last points;
4. MMD, MED: means over the walks with a GT route; SR = walks with both routes / walks kept.

Where algt differs, and why: the official draws are unseeded (``random.choice`` and
``np.random.randint`` on the global generators, whose state depends on everything run before),
so its values cannot be reproduced; algt draws from ``numpy.random.default_rng`` seeded by
``(seed, tile id)``, so a tile's routes do not depend on the evaluation order or the number of
workers. Nearest nodes are ranked with a stable sort (the official ``np.argsort`` default is not
stable; it only matters for nodes at exactly equal distances). The official batch function
(``evaluate_paths_all``) calls a method that does not exist and never runs; algt pools tiles
like the other tasks (mean per city, then over cities). Where the official code would raise, algt
returns NaN: no walk of 50+ steps (it takes the first element of an empty list), no walk with a GT
route (same), or a GT route of a single node for which the prediction has a route
(``interp1d`` needs two points); a single-node GT route without a predicted route gets the
penalty, as in the official code. Both graphs get the Full-LGP preparation first (tile offset subtracted, predicted
nodes >= 50 px from every GT node removed): the benchmark does not say, and it keeps the three
whole-tile tasks on the same graphs.

An unusable prediction (missing, empty, without connections, invalid such as a node without
``pos``, or one whose scoring raises) is scored as an empty graph: every walk with a GT route
gets the official penalty MMD = MED = 5000 px and SR is 0 (``algt.metrics.evaluate``; the
official code itself raises on an empty prediction). It never scores MMD = MED = 0, which would
read as perfect routes; NaN is kept for tiles whose GT graph allows no walk.

An undirected prediction (``networkx.Graph``, not the benchmark's DiGraph) is routed as the
official code routes it: its ``nx.shortest_path`` on an undirected graph goes along every edge
both ways, so ``algt.metrics.evaluate`` gives it each edge in both directions, with a warning.
"""

from __future__ import annotations

import math
import zlib

import networkx as nx
import numpy as np

from ._arrays import GraphArrays

__all__ = ["PLANNING_METRIC_NAMES", "planning_metrics", "tile_rng"]

PLANNING_METRIC_NAMES = ("mmd", "med", "sr")
NUM_PATHS = 100
WALK_MAX = 100
WALK_MIN = 50
NEAREST = 5
RESAMPLE = 100
FAILED_DISTANCE = 5000.0  # pixels: MMD and MED of a walk without a predicted route


def tile_rng(seed: int, tile: str) -> np.random.Generator:
    """The generator of one tile's walks: independent of evaluation order and workers."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(str(tile).encode())]))


def _digraph(graph: GraphArrays) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(range(graph.num_nodes))
    g.add_edges_from(graph.edges.tolist())
    return g


def _nearest(pos: np.ndarray, point: np.ndarray, n: int) -> list[int]:
    d = np.sqrt(((pos - point) ** 2).sum(axis=1))
    return np.argsort(d, kind="stable")[:n].tolist()


def _route(graph: nx.DiGraph, starts: list[int], ends: list[int]) -> list[int] | None:
    for s in starts:
        for e in ends:
            try:
                return nx.shortest_path(graph, s, e)
            except nx.NetworkXNoPath:
                continue
    return None


def _resample(points: np.ndarray) -> np.ndarray:
    t = np.linspace(0, len(points) - 1, RESAMPLE)
    idx = np.arange(len(points))
    return np.column_stack([np.interp(t, idx, points[:, 0]), np.interp(t, idx, points[:, 1])])


def planning_metrics(gt: GraphArrays, pred: GraphArrays, rng: np.random.Generator,
                     num_paths: int = NUM_PATHS) -> dict[str, float]:
    """``{mmd, med, sr}`` of one tile (pixels; see the module docstring)."""
    nan = {"mmd": math.nan, "med": math.nan, "sr": math.nan}
    if gt.num_nodes == 0:
        return nan
    successors: list[list[int]] = [[] for _ in range(gt.num_nodes)]
    for u, v in gt.edges.tolist():
        successors[u].append(v)
    g_gt, g_pred = _digraph(gt), _digraph(pred)
    results: list[tuple[float, float] | None] = []  # per kept walk: (mmd, med), None = no GT route
    successes = 0
    for _ in range(num_paths):
        start = int(rng.integers(gt.num_nodes))
        node, steps = start, 0
        for steps in range(WALK_MAX):
            nxt = successors[node]
            if not nxt:
                break
            node = nxt[int(rng.integers(len(nxt)))]
        if steps < WALK_MIN:
            continue
        p0, p1 = gt.pos[start], gt.pos[node]
        route_gt = _route(g_gt, _nearest(gt.pos, p0, NEAREST), _nearest(gt.pos, p1, NEAREST))
        if route_gt is None:
            results.append(None)
            continue
        route_pred = None
        if pred.num_nodes:
            route_pred = _route(g_pred, _nearest(pred.pos, p0, NEAREST), _nearest(pred.pos, p1, NEAREST))
        if route_pred is None or len(route_pred) < 2:
            results.append((FAILED_DISTANCE, FAILED_DISTANCE))  # a one-node GT route too, as the reference
            continue
        if len(route_gt) < 2:
            return nan  # the reference's interpolation of a one-node GT route raises: no score for the tile
        a, b = _resample(gt.pos[route_gt]), _resample(pred.pos[route_pred])
        d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=-1))
        results.append((float(d.min(axis=1).mean()), float(np.linalg.norm(a[-1] - b[-1]))))
        successes += 1
    if not results:
        return nan
    scored = [r for r in results if r is not None]
    if not scored:
        return {"mmd": math.nan, "med": math.nan, "sr": 0.0}
    return {"mmd": float(np.mean([r[0] for r in scored])), "med": float(np.mean([r[1] for r in scored])),
            "sr": successes / len(results)}
