"""GEO and TOPO precision/recall of the UrbanLaneGraph evaluator, exactly and compiled.

What the reference computes (all lengths in pixels):

1. Each graph becomes a "key graph": every node is keyed by its int-truncated position (nodes in
   the same pixel merge), direction is kept only to decide the edge order.
2. The key graph is densified: per undirected key edge, ``L = max(2, int(len) // 2 + 1)`` points
   including both ends; consecutive points are linked; points outside ``[0, 4096)`` are dropped.
   Points are identified by value and numbered in order of first appearance.
3. GEO: candidate pairs (pred point, GT point) with squared distance < 64 are sorted by squared
   distance (a stable sort of: pred points in order, each one's GT points in the result order of
   an R-tree of all GT points) and matched greedily one to one.
   precision = matched / pred points, recall = matched / GT points.
4. TOPO: at the 0th, 10th, 20th, ... accepted GEO match, the points reachable from each of the
   two matched points by a stack-based search (accumulated length < 400 before expanding a
   point) are collected into Python sets; the two sets, in the sets' iteration order, are matched
   the same greedy way (GT points in set order, each one's pred points in the result order of an
   R-tree of the pred set inserted in its set order), giving (p, r).
   TOPO = GEO x mean(p), GEO x mean(r).

The number of matches depends on those orders wherever squared distances tie, which is common
(node keys are int-truncated, so interpolated points sit on a lattice). Both orders are replayed
exactly in compiled code: the R-tree by :mod:`._rstar` (libspatialindex's R*-tree insertions) and
the sets by :mod:`._pyset` (CPython's set table, from each point's ``hash((x, y))``); the stack
search and the greedy matches are plain loops compiled with numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from ._arrays import GraphArrays
from ._pyset import set_iteration_order
from ._rstar import rtree_result_rank, rtree_result_rank_compiled

__all__ = ["PointGraph", "densify", "densify_many", "geo_topo_metrics"]

MATCH_RADIUS = 8  # pixels
TOPO_RADIUS = 400.0  # pixels of accumulated path length
TOPO_EVERY = 10  # a TOPO evaluation at every 10th accepted GEO match
_BOUND = 4096  # the reference drops interpolated points outside [0, 4096)


@dataclass
class PointGraph:
    """Densified, undirected point graph of one lane graph (pixels).

    ``xy[i]`` is the i-th distinct point in order of first appearance; ``segments`` lists the
    linked point pairs in the order the reference adds them (with repeats and self-pairs).
    """

    xy: np.ndarray
    segments: np.ndarray

    @property
    def num_points(self) -> int:
        return int(self.xy.shape[0])

    def adjacency(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indptr, neighbours, lengths)``: CSR of each point's neighbours in the order the
        reference's adjacency lists hold them (first link first, no repeats) with the link
        lengths by the reference's formula (pixels)."""
        n = self.num_points
        a, b = self.segments[:, 0], self.segments[:, 1]
        # the reference appends b to a's list, then a to b's list, segment by segment
        src = np.stack([a, b], axis=1).reshape(-1)
        dst = np.stack([b, a], axis=1).reshape(-1)
        _, first = np.unique(src * n + dst, return_index=True)
        first = np.sort(first)
        src, dst = src[first], dst[first]
        by_src = np.argsort(src, kind="stable")
        src, dst = src[by_src], dst[by_src]
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
        d = self.xy[src] - self.xy[dst]
        return indptr, dst.astype(np.int64), np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)

    def hashes(self) -> np.ndarray:
        """``(N,)`` int64: ``hash((x, y))`` of every point, the key of the reference's sets."""
        return np.array([hash(p) for p in zip(self.xy[:, 0].tolist(), self.xy[:, 1].tolist())],
                        dtype=np.int64)


def _key_edges(graph: GraphArrays) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Undirected key edges in the order the reference densifies them."""
    if graph.num_edges == 0:
        return []
    keys = [tuple(k) for k in np.trunc(graph.pos).astype(np.int64).tolist()]
    neighbors: dict[tuple, list] = {}
    for u, v in graph.edges.tolist():
        lst = neighbors.setdefault(keys[u], [])
        if keys[v] not in lst:
            lst.append(keys[v])
    seen = set()
    order = []
    for a, nbs in neighbors.items():
        for b in nbs:
            if (a, b) in seen or (b, a) in seen:
                continue
            seen.add((a, b))
            order.append((a, b))
    return order


def densify(graph: GraphArrays) -> PointGraph:
    """The reference's interpolated point graph (pixels), see the module docstring."""
    return densify_many([graph])[0]


def densify_many(graphs: list[GraphArrays]) -> list[PointGraph]:
    """:func:`densify` of several graphs with one set of array operations (they are small)."""
    key_edges = [_key_edges(g) for g in graphs]
    empty = PointGraph(np.zeros((0, 2)), np.zeros((0, 2), dtype=np.int64))
    if not any(key_edges):
        return [empty for _ in graphs]
    ends = np.array([e for edges in key_edges for e in edges], dtype=np.float64)  # (K, 2 ends, 2)
    graph_of_edge = np.repeat(np.arange(len(graphs)), [len(e) for e in key_edges])
    p1, p2 = ends[:, 0], ends[:, 1]
    diff = p1 - p2
    counts = np.maximum(2, np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2).astype(np.int64) // 2 + 1)
    # only the steps that can land inside [0, _BOUND)^2 are interpolated: memory follows the
    # points kept, not the edge lengths (an edge to x = 1e9 would otherwise make 5e8 points)
    first_step, window = _step_windows(p1, p2, counts)
    edge_of = np.repeat(np.arange(len(counts)), window)
    starts = np.cumsum(window) - window
    step = first_step[edge_of] + (np.arange(len(edge_of)) - starts[edge_of])
    a = 1.0 - step / (counts[edge_of] - 1).astype(np.float64)
    xy = p1[edge_of] * a[:, None] + p2[edge_of] * (1.0 - a)[:, None]
    xy = xy + 0.0  # no negative zeros: points are compared by value
    inside = np.all((xy >= 0) & (xy < _BOUND), axis=1)
    # segment k links point k-1 and k of the same edge; both ends must be inside (the first
    # step of a window is either step 0 or a point outside, so k-1 is always in the window)
    seg_valid = (step > first_step[edge_of]) & inside & np.roll(inside, 1)
    seg_end = np.flatnonzero(seg_valid)
    flat = np.stack([seg_end - 1, seg_end], axis=1).reshape(-1)
    graph_of_flat = graph_of_edge[edge_of[flat]]
    # distinct (graph, x, y), numbered per graph in order of first appearance; graphs come in
    # order, so one global numbering by first appearance is graph by graph
    order = np.lexsort((xy[flat, 1], xy[flat, 0], graph_of_flat))
    sorted_xy = xy[flat[order]]
    new = np.ones(len(order), dtype=bool)
    new[1:] = np.any(sorted_xy[1:] != sorted_xy[:-1], axis=1) | \
        (graph_of_flat[order[1:]] != graph_of_flat[order[:-1]])
    inverse = np.empty(len(order), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    first = order[new]
    by_first = np.argsort(first)
    rank = np.empty(len(first), dtype=np.int64)
    rank[by_first] = np.arange(len(first))
    ids = rank[inverse].reshape(-1, 2)
    points = xy[flat[first[by_first]]]
    point_counts = np.bincount(graph_of_flat[first], minlength=len(graphs))
    seg_counts = np.bincount(graph_of_flat[::2], minlength=len(graphs))
    out = []
    p_off = s_off = 0
    for n_points, n_segs in zip(point_counts.tolist(), seg_counts.tolist()):
        if n_segs == 0:
            out.append(empty)
        else:
            out.append(PointGraph(points[p_off:p_off + n_points], ids[s_off:s_off + n_segs] - p_off))
        p_off += n_points
        s_off += n_segs
    return out


def _step_windows(p1: np.ndarray, p2: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per key edge ``p1 -> p2`` (K, 2) densified into ``counts`` points: ``(first step, number of
    steps)`` of a window of consecutive steps holding every point inside ``[0, _BOUND)^2``.

    The window comes from the parameter interval where the line is inside the box, widened by a
    tolerance far above the interpolation's rounding error and by 2 steps on each side; the
    caller still tests each interpolated point exactly, so the window only saves work.
    """
    n = (counts - 1).astype(np.float64)  # point k sits at t = k / n along p1 -> p2
    d = p2 - p1
    tol = 1e-9 * (1.0 + np.abs(p1) + np.abs(p2))
    inside_start = (p1 >= -tol) & (p1 < _BOUND + tol)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (-tol - p1) / d
        tb = (_BOUND + tol - p1) / d
    moving = d != 0
    t_lo = np.where(moving, np.minimum(ta, tb), np.where(inside_start, -np.inf, np.inf)).max(axis=1)
    t_hi = np.where(moving, np.maximum(ta, tb), np.where(inside_start, np.inf, -np.inf)).min(axis=1)
    first = np.clip(np.floor(np.clip(t_lo, 0.0, 1.0) * n) - 2, 0, n).astype(np.int64)
    last = np.clip(np.ceil(np.clip(t_hi, 0.0, 1.0) * n) + 2, 0, n).astype(np.int64)
    length = np.where(t_lo <= t_hi, last - first + 1, 0)
    return first, np.maximum(length, 0)


def _candidate_pairs(pred_xy: np.ndarray, gt_xy: np.ndarray):
    """All (pred point, GT point, squared distance) with squared distance < 64 (pixels^2)."""
    found = cKDTree(pred_xy).sparse_distance_matrix(cKDTree(gt_xy), MATCH_RADIUS + 1e-6,
                                                    output_type="ndarray")
    # (every later sort has a total key, so the order found here does not matter)
    i, j = found["i"].astype(np.int64), found["j"].astype(np.int64)
    # the reference's formula, so that ties and the strict bound are bit-identical
    r = (gt_xy[j, 0] - pred_xy[i, 0]) ** 2 + (gt_xy[j, 1] - pred_xy[i, 1]) ** 2
    keep = r < MATCH_RADIUS * MATCH_RADIUS
    return i[keep], j[keep], r[keep]




@numba.njit(cache=True)
def _greedy_count(a, b, num_a, num_b):
    """Accepted positions of the greedy one-to-one matching of pairs ``(a[k], b[k])`` given in
    priority order: a pair is accepted iff neither end was taken by an earlier accepted pair."""
    taken_a = np.zeros(num_a, dtype=np.bool_)
    taken_b = np.zeros(num_b, dtype=np.bool_)
    accepted = np.empty(len(a), dtype=np.int64)
    count = 0
    for k in range(len(a)):
        if taken_a[a[k]] or taken_b[b[k]]:
            continue
        taken_a[a[k]] = True
        taken_b[b[k]] = True
        accepted[count] = k
        count += 1
    return accepted[:count]


@numba.njit(cache=True)
def _search(source, indptr, neighbours, lengths, visited, popped):
    """The reference's stack search from ``source``: fills ``popped`` with the points in the order
    they are first popped (= added to its ``visited`` set) and returns how many. ``visited`` is
    all False on entry and is left True on the points found."""
    stack_point = np.empty(64, dtype=np.int64)
    stack_depth = np.empty(64)
    stack_point[0] = source
    stack_depth[0] = 0.0
    top = 1
    count = 0
    while top > 0:
        top -= 1
        cur = stack_point[top]
        depth = stack_depth[top]
        if not visited[cur]:
            visited[cur] = True
            popped[count] = cur
            count += 1
        if depth >= TOPO_RADIUS:
            continue
        for k in range(indptr[cur], indptr[cur + 1]):
            nb = neighbours[k]
            if visited[nb]:
                continue
            if top == len(stack_point):
                grown_point = np.empty(2 * top, dtype=np.int64)
                grown_point[:top] = stack_point
                grown_depth = np.empty(2 * top)
                grown_depth[:top] = stack_depth
                stack_point, stack_depth = grown_point, grown_depth
            stack_point[top] = nb
            stack_depth[top] = depth + lengths[k]
            top += 1
    return count


@numba.njit(cache=True)
def _topo_scores(src_pred, src_gt, pred_graph, gt_graph, pred_xy, pair_start, pair_pred, pair_r_rank):
    """TOPO ``(p, r)`` of every source pair, the reference's ``match`` of two reach sets.

    ``*_graph``: ``(indptr, neighbours, lengths, hashes)`` of a point graph; ``pair_*``: every
    candidate pair (squared distance < 64) grouped by GT point (CSR ``pair_start``), with the
    rank of its squared distance among all distinct ones.
    """
    pred_indptr, pred_nb, pred_len, pred_hash = pred_graph
    gt_indptr, gt_nb, gt_len, gt_hash = gt_graph
    n_pred = len(pred_indptr) - 1
    n_gt = len(gt_indptr) - 1
    visited_pred = np.zeros(n_pred, dtype=np.bool_)
    visited_gt = np.zeros(n_gt, dtype=np.bool_)
    popped_pred = np.empty(n_pred, dtype=np.int64)
    popped_gt = np.empty(n_gt, dtype=np.int64)
    rank_pred = np.zeros(n_pred, dtype=np.int64)
    taken_pred = np.zeros(n_pred, dtype=np.bool_)
    taken_gt = np.zeros(n_gt, dtype=np.bool_)
    keys = np.empty(len(pair_pred), dtype=np.int64)
    ps = np.empty(len(src_pred))
    rs = np.empty(len(src_pred))
    for e in range(len(src_pred)):
        m_pred = _search(src_pred[e], pred_indptr, pred_nb, pred_len, visited_pred, popped_pred)
        m_gt = _search(src_gt[e], gt_indptr, gt_nb, gt_len, visited_gt, popped_gt)
        set_pred = set_iteration_order(pred_hash, popped_pred[:m_pred])
        set_gt = set_iteration_order(gt_hash, popped_gt[:m_gt])
        rank = rtree_result_rank_compiled(pred_xy[set_pred])
        by_rank = np.empty(m_pred, dtype=np.int64)
        for k in range(m_pred):
            rank_pred[set_pred[k]] = rank[k]
            by_rank[rank[k]] = set_pred[k]
        # The reference sorts its pairs stably by distance, listed GT point by GT point in set
        # order, each one's pred points in R-tree order: one integer key per pair gives that
        # order (distance rank, GT set position, pred R-tree rank), distinct keys, so any sort
        # (the caller checks that the keys fit in int64).
        count = 0
        for k in range(m_gt):
            g = set_gt[k]
            for c in range(pair_start[g], pair_start[g + 1]):
                b = pair_pred[c]
                if visited_pred[b]:
                    keys[count] = (pair_r_rank[c] * m_gt + k) * m_pred + rank_pred[b]
                    count += 1
        ordered = np.sort(keys[:count])
        matched = 0
        for q in range(count):
            rest = ordered[q] % (m_gt * m_pred)
            g = set_gt[rest // m_pred]
            b = by_rank[rest % m_pred]
            if taken_gt[g] or taken_pred[b]:
                continue
            taken_gt[g] = True
            taken_pred[b] = True
            matched += 1
        ps[e] = matched / m_pred
        rs[e] = matched / m_gt
        for k in range(m_pred):
            visited_pred[popped_pred[k]] = False
            taken_pred[popped_pred[k]] = False
        for k in range(m_gt):
            visited_gt[popped_gt[k]] = False
            taken_gt[popped_gt[k]] = False
    return ps, rs


def geo_topo_metrics(gt: GraphArrays, pred: GraphArrays) -> dict[str, float]:
    """``geo_precision, geo_recall, topo_precision, topo_recall`` exactly as the reference.

    All four are 0 when either densified graph has no point (the reference divides by zero and
    catches it); TOPO is NaN when no point pair is within 8 px.
    """
    pg_pred, pg_gt = densify_many([pred, gt])
    n_pred, n_gt = pg_pred.num_points, pg_gt.num_points
    if n_pred == 0 or n_gt == 0:
        return {"geo_precision": 0.0, "geo_recall": 0.0, "topo_precision": 0.0, "topo_recall": 0.0}
    i, j, r = _candidate_pairs(pg_pred.xy, pg_gt.xy)
    # GEO order: squared distance, then pred point, then GT point in the GT R-tree's order
    order = np.lexsort((rtree_result_rank(pg_gt.xy)[j], i, r))
    accepted = _greedy_count(i[order], j[order], n_pred, n_gt)
    matched = len(accepted)
    geo_precision = matched / n_pred
    geo_recall = matched / n_gt
    if matched == 0:
        nan = float("nan")
        return {"geo_precision": 0.0, "geo_recall": 0.0, "topo_precision": nan, "topo_recall": nan}
    sources = order[accepted[::TOPO_EVERY]]
    by_gt = np.argsort(j, kind="stable")
    pair_start = np.zeros(n_gt + 1, dtype=np.int64)
    np.cumsum(np.bincount(j, minlength=n_gt), out=pair_start[1:])
    r_rank = np.unique(r, return_inverse=True)[1].astype(np.int64)
    if (int(r_rank.max()) + 1) * n_gt * n_pred >= 2 ** 62:  # _topo_scores' sort keys
        raise ValueError(f"GEO/TOPO: graphs of {n_pred} and {n_gt} densified points are beyond "
                         "this implementation's limit (their pair keys would overflow int64)")
    ps, rs = _topo_scores(i[sources], j[sources], (*pg_pred.adjacency(), pg_pred.hashes()),
                          (*pg_gt.adjacency(), pg_gt.hashes()), np.ascontiguousarray(pg_pred.xy),
                          pair_start, i[by_gt], r_rank[by_gt])
    return {
        "geo_precision": geo_precision,
        "geo_recall": geo_recall,
        # np.mean's arithmetic, without its overhead
        "topo_precision": float(geo_precision * (np.add.reduce(ps) / len(ps))),
        "topo_recall": float(geo_recall * (np.add.reduce(rs) / len(rs))),
    }
