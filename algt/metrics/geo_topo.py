"""GEO and TOPO precision/recall of the UrbanLaneGraph evaluator, vectorised.

What the reference computes (all lengths in pixels):

1. Each graph becomes a "key graph": every node is keyed by its int-truncated position (nodes in
   the same pixel merge), direction is kept only to decide the edge order.
2. The key graph is densified: per undirected key edge, ``L = max(2, int(len) // 2 + 1)`` points
   including both ends; consecutive points are linked; points outside ``[0, 4096)`` are dropped.
   Points are identified by value and numbered in order of first appearance.
3. GEO: candidate pairs (pred point, GT point) with squared distance < 64 are sorted by squared
   distance (stable: pred point order, then GT point order) and matched greedily one to one.
   precision = matched / pred points, recall = matched / GT points.
4. TOPO: at the 0th, 10th, 20th, ... accepted GEO match, the points reachable from each of the
   two matched points by a stack-based search (accumulated length < 400 before expanding a
   point) are matched the same greedy way, giving (p, r). TOPO = GEO x mean(p), GEO x mean(r).

Speed: candidate pairs come from KD-trees once; the inner matches reuse them. The greedy matching
is a plain loop. The reference breaks ties among equal distances by its R-tree's result order and
(TOPO) by Python set iteration order; both are costly to reproduce, so every possible outcome of
the conflicting ties is followed first (:func:`_greedy_outcomes`) and the exact orders are only
rebuilt when the outcomes differ. On tree-shaped point graphs the stack search is equivalent to
a Dijkstra condition (see :func:`reach_sets`); point graphs with cycles use an exact emulation
of the reference's stack order.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ._arrays import GraphArrays, undirected_csr

__all__ = ["PointGraph", "densify", "densify_many", "geo_topo_metrics", "greedy_match", "reach_sets"]

MATCH_RADIUS = 8  # pixels
TOPO_RADIUS = 400.0  # pixels of accumulated path length
TOPO_EVERY = 10  # a TOPO evaluation at every 10th accepted GEO match
_BOUND = 4096  # the reference drops interpolated points outside [0, 4096)
_REACH_CHUNK = 64  # sources per Dijkstra block in reach_sets (bounds memory)
_TOPO_BLOCK_ENTRIES = 2 ** 27  # TOPO sources x points per block of reach sets (bools: 128 MiB)
_VISIT_CACHE_ENTRIES = 2 ** 22  # memoised visit orders per point graph (8 bytes each: 32 MiB)


@dataclass
class PointGraph:
    """Densified, undirected point graph of one lane graph (pixels).

    ``xy[i]`` is the i-th distinct point in order of first appearance; ``segments`` lists the
    linked point pairs in the order the reference adds them (with repeats and self-pairs).
    """

    xy: np.ndarray
    segments: np.ndarray
    _adjacency: list | None = field(default=None, repr=False)
    _points: list | None = field(default=None, repr=False)
    _index: dict | None = field(default=None, repr=False)
    _visits: dict = field(default_factory=dict, repr=False)  # source -> visit_order(source)
    _visit_entries: int = field(default=0, repr=False)

    @property
    def num_points(self) -> int:
        return int(self.xy.shape[0])

    def visit_order(self, source: int) -> list[int]:
        """Points in the iteration order of the reference's ``list(visited)`` set (memoised per
        source: the reach sets and the exact tie orders of one TOPO evaluation ask for the same
        sources)."""
        cached = self._visits.get(source)
        if cached is None:
            cached = self._visit_order(source)
            if self._visit_entries + len(cached) <= _VISIT_CACHE_ENTRIES:  # memory stays bounded
                self._visits[source] = cached
                self._visit_entries += len(cached)
        return cached

    def _visit_order(self, source: int) -> list[int]:
        if self._adjacency is None:
            xs = self.xy[:, 0].tolist()
            ys = self.xy[:, 1].tolist()
            adjacency: dict[int, list[int]] = {}
            for a, b in self.segments.tolist():
                lst = adjacency.setdefault(a, [])
                if b not in lst:
                    lst.append(b)
                lst = adjacency.setdefault(b, [])
                if a not in lst:
                    lst.append(a)
            # neighbours with the link length, the reference's formula
            self._adjacency = [
                [(nb, math.sqrt((xs[i] - xs[nb]) ** 2 + (ys[i] - ys[nb]) ** 2)) for nb in adjacency.get(i, [])]
                for i in range(self.num_points)
            ]
            self._points = list(zip(xs, ys))
            self._index = {p: k for k, p in enumerate(self._points)}
        adjacency = self._adjacency
        visited = bytearray(self.num_points)
        popped = []
        stack = [(source, 0.0)]
        while stack:
            cur, depth = stack.pop()
            if not visited[cur]:
                visited[cur] = 1
                popped.append(cur)
            if depth >= TOPO_RADIUS:
                continue
            for nb, length in adjacency[cur]:
                if not visited[nb]:
                    stack.append((nb, depth + length))
        # The reference returns list() of a set of (x, y) tuples: its order follows the tuples'
        # hashes and insertion history, which a set built the same way (one add per point, in
        # visit order; set() of a list adds one by one) reproduces.
        points = self._points
        index = self._index
        return [index[p] for p in set([points[k] for k in popped])]


def reach_sets(graphs: list[PointGraph], sources: list[np.ndarray]) -> list[np.ndarray]:
    """Per graph, ``(len(sources[g]), N_g)`` bool: the points the reference's stack search visits.

    All graphs go into one block-diagonal csgraph and one Dijkstra call (the graphs are small, so
    call overhead dominates). On a tree component the search reaches every point by its unique
    path, and a point is visited iff its parent was expanded, i.e. the parent's path length is
    < 400; Dijkstra sums the same edge lengths in the same order, so the comparison is exact.
    Sources in a component with a cycle use the exact emulation :meth:`PointGraph.visit_order`.
    """
    offsets = np.cumsum([0] + [g.num_points for g in graphs])
    n = int(offsets[-1])
    seg = np.concatenate([g.segments + o for g, o in zip(graphs, offsets)])
    seg = seg[seg[:, 0] != seg[:, 1]]
    # distinct undirected links lo < hi, with their lengths (pixels)
    codes = np.unique(np.minimum(seg[:, 0], seg[:, 1]) * n + np.maximum(seg[:, 0], seg[:, 1]))
    lo, hi = codes // n, codes % n
    xy = np.concatenate([g.xy for g in graphs])
    d = xy[lo] - xy[hi]
    weight = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    src = np.concatenate([np.asarray(s, dtype=np.int64) + o for s, o in zip(sources, offsets)])
    if len(src) == 0:
        return [np.zeros((0, g.num_points), dtype=bool) for g in graphs]
    adjacency = undirected_csr(n, lo, hi, weight)
    # a component is a tree iff it has one link fewer than points
    _, component = connected_components(adjacency, directed=False)
    links_per_component = np.bincount(component[lo], minlength=component.max() + 1)
    points_per_component = np.bincount(component, minlength=component.max() + 1)
    cyclic = (links_per_component > points_per_component - 1)[component[src]]
    # only points within 400 px + one link of the source can be visited: the search stops there
    limit = TOPO_RADIUS + (float(weight.max()) if len(weight) else 0.0) + 1.0
    visited = np.zeros((len(src), n), dtype=bool)
    for r0 in range(0, len(src), _REACH_CHUNK):
        rows = src[r0:r0 + _REACH_CHUNK]
        dist, pred = dijkstra(adjacency, directed=True, indices=rows, return_predecessors=True,
                              limit=limit)
        expanded = (dist < TOPO_RADIUS).ravel()
        parent = np.maximum(pred, 0) + (np.arange(len(rows)) * n)[:, None]
        block = (pred >= 0) & expanded[parent]
        block[np.arange(len(rows)), rows] = True
        visited[r0:r0 + len(rows)] = block
    out = []
    row = 0
    for g, s, o in zip(graphs, sources, offsets):
        block = visited[row:row + len(s), o:o + g.num_points]
        for k in np.flatnonzero(cyclic[row:row + len(s)]).tolist():
            block[k] = False
            block[k, g.visit_order(int(s[k]))] = True
        out.append(block)
        row += len(s)
    return out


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


def greedy_match(a: np.ndarray, b: np.ndarray, num_a: int, num_b: int) -> np.ndarray:
    """Greedy one-to-one matching of candidate pairs given in priority order.

    Returns the positions (ascending) of the accepted pairs: a pair is accepted iff neither of its
    ends was taken by an earlier accepted pair. (A plain loop over a few hundred pairs beats
    numpy rounds of "locally first" pairs here.)
    """
    taken_a = bytearray(num_a)
    taken_b = bytearray(num_b)
    accepted = []
    for k, x, y in zip(range(len(a)), a.tolist(), b.tolist()):
        if taken_a[x] or taken_b[y]:
            continue
        taken_a[x] = 1
        taken_b[y] = 1
        accepted.append(k)
    return np.array(accepted, dtype=np.int64)


def _greedy_pass(a: np.ndarray, b: np.ndarray, r: np.ndarray, num_a: int, num_b: int,
                 check_b: bool) -> tuple[np.ndarray, tuple[int, int] | None]:
    """Greedy matching in the given order, up to the first group of ties whose order can matter.

    Pairs are in priority order (``r`` ascending). A pair is *live* when neither end was taken
    before its group of equal ``r``. While the live pairs of a group are disjoint (on side ``a``,
    and on side ``b`` when ``check_b``), every order of the group accepts exactly them, so the
    result agrees with any other tie order. Returns the accepted positions and ``None``, or, at
    the first group where two live pairs share a point, the positions accepted before it and
    the group as ``(start, stop)``.
    """
    m = len(a)
    if m == 0:
        return np.zeros(0, dtype=np.int64), None
    new_group = np.empty(m, dtype=bool)
    new_group[0] = True
    np.not_equal(r[1:], r[:-1], out=new_group[1:])
    group_of = np.cumsum(new_group).tolist()
    taken_a = [0] * num_a  # group (1-based) that took the point, 0 = free
    taken_b = [0] * num_b
    seen_a = [0] * num_a  # last group with a live pair on the point
    seen_b = [0] * num_b
    accepted = []
    for k, x, y, g in zip(range(m), a.tolist(), b.tolist(), group_of):
        ta, tb = taken_a[x], taken_b[y]
        if (ta and ta != g) or (tb and tb != g):
            continue  # not live
        if seen_a[x] == g or (check_b and seen_b[y] == g):
            start = bisect.bisect_left(group_of, g)  # group_of is a non-decreasing list
            stop = bisect.bisect_right(group_of, g)
            return np.array([p for p in accepted if p < start], dtype=np.int64), (start, stop)
        seen_a[x] = g
        seen_b[y] = g
        if not (ta or tb):
            taken_a[x] = g
            taken_b[y] = g
            accepted.append(k)
    return np.array(accepted, dtype=np.int64), None


def _maximal_matchings(a: list[int], b: list[int], limit: int) -> list[list[int]] | None:
    """Every maximal one-to-one subset (indices) of the pairs ``(a[k], b[k])``; None if > limit.

    These are exactly the outcomes of the greedy pass over the pairs in all possible orders (a
    superset of the outcomes of the orders the reference can produce).
    """
    k = len(a)
    clashes = [[y for y in range(k) if y != x and (a[x] == a[y] or b[x] == b[y])] for x in range(k)]
    out: list[list[int]] = []

    def walk(idx, chosen):
        if len(out) > limit:
            return
        if idx == k:
            if all(any(y in chosen for y in clashes[x]) for x in range(k) if x not in chosen):
                out.append(list(chosen))
            return
        blocked = any(y in chosen for y in clashes[idx])
        if not blocked:
            chosen.append(idx)
            walk(idx + 1, chosen)
            chosen.pop()
        # leaving idx out can only be maximal if a chosen pair blocks it, now or later
        if blocked or any(y > idx for y in clashes[idx]):
            walk(idx + 1, chosen)

    walk(0, [])
    return None if len(out) > limit else out


def _greedy_outcomes(a: np.ndarray, b: np.ndarray, r: np.ndarray, num_a: int, num_b: int,
                     check_b: bool, summarize, limit: int = 64):
    """``summarize(accepted)`` under the true tie order, when no tie order can change it.

    ``accepted`` (positions, ascending) is the greedy result for one order of the pairs among each
    group of equal ``r``. Pairs are given sorted by ``r``; within a group the true order is unknown
    (it comes from the reference's R-tree and set iteration). Every outcome of every conflicting
    group is followed (depth first, at most ``limit`` branches); returns ``(True, summary,
    accepted)`` (``accepted`` of one branch) when all branches agree, ``(False, None, None)`` when
    they differ or there are too many.
    ``check_b=False`` means pairs that differ on side ``a`` are already in their true order.
    """
    results = set()
    first = None
    stack = [(np.arange(len(a)), np.zeros(0, dtype=np.int64))]
    branches = 0
    while stack:
        pos, prefix = stack.pop()
        aa, bb, rr = a[pos], b[pos], r[pos]
        acc, conflict = _greedy_pass(aa, bb, rr, num_a, num_b, check_b)
        if conflict is None:
            accepted = np.concatenate([prefix, pos[acc]])
            results.add(summarize(accepted))
            if len(results) > 1:
                return False, None, None
            first = accepted if first is None else first
            continue
        start, stop = conflict
        fixed = acc
        used_a = np.zeros(num_a, dtype=bool)
        used_a[aa[fixed]] = True
        used_b = np.zeros(num_b, dtype=bool)
        used_b[bb[fixed]] = True
        group = np.arange(start, stop)
        group = group[~(used_a[aa[group]] | used_b[bb[group]])]
        if len(group) > 12:
            return False, None, None
        options = _maximal_matchings(aa[group].tolist(), bb[group].tolist(), limit)
        branches += len(options) if options is not None else limit
        if options is None or branches > limit:
            return False, None, None
        rest = np.arange(stop, len(pos))
        for option in options:
            chosen = group[option]
            ua, ub = used_a.copy(), used_b.copy()
            ua[aa[chosen]] = True
            ub[bb[chosen]] = True
            keep = rest[~(ua[aa[rest]] | ub[bb[rest]])]
            stack.append((pos[keep], np.concatenate([prefix, pos[fixed], pos[chosen]])))
    return True, results.pop(), np.sort(first)


def _rtree_rank(points: np.ndarray) -> np.ndarray:
    """Rank of each point in the result order of the reference's R-tree over ``points``.

    The reference inserts point k as the box (x-1, y-1, x+1, y+1), in order, into a default
    ``rtree.index.Index``. A range query walks that tree depth first in a fixed child order, so
    the results of every query come in one global order: the order of a query covering all.
    """
    if len(points) <= 100:
        # the tree is a single leaf (capacity 100) until the 101st insert: insertion order
        return np.arange(len(points))
    import rtree  # its result order breaks ties in the reference

    idx = rtree.index.Index()
    for k, (x, y) in enumerate(points.tolist()):
        idx.insert(k, (x - 1, y - 1, x + 1, y + 1))
    lo = points.min(axis=0) - 2
    hi = points.max(axis=0) + 2
    rank = np.empty(len(points), dtype=np.int64)
    rank[np.fromiter(idx.intersection((lo[0], lo[1], hi[0], hi[1])), dtype=np.int64)] = \
        np.arange(len(points))
    return rank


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


class _PairIndex:
    """Candidate pairs grouped by their pred point, to pick the pairs inside two reach sets
    without a pass over all pairs (reach sets are small, the pairs of a whole tile many)."""

    def __init__(self, pred_of_pair: np.ndarray, num_pred: int):
        self.order = np.argsort(pred_of_pair, kind="stable")
        counts = np.bincount(pred_of_pair, minlength=num_pred)
        self.start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.count = counts

    def select(self, set_pred: np.ndarray, set_gt: np.ndarray, gt_of_pair: np.ndarray) -> np.ndarray:
        """Positions (ascending) of the pairs with the pred point in ``set_pred`` and the GT
        point in ``set_gt``: ``np.flatnonzero(set_pred[i] & set_gt[j])``."""
        points = np.flatnonzero(set_pred)
        counts = self.count[points]
        total = int(counts.sum())
        if total == 0:
            return np.zeros(0, dtype=np.int64)
        offsets = np.repeat(self.start[points] - np.cumsum(counts) + counts, counts) + np.arange(total)
        positions = np.sort(self.order[offsets])
        return positions[set_gt[gt_of_pair[positions]]]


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
    # GEO order: squared distance, then pred point, then GT point (the R-tree's order on ties)
    order = np.lexsort((j, i, r))
    i_o, j_o, r_o = i[order], j[order], r[order]
    def geo_summary(acc):
        acc = np.sort(acc)
        return len(acc), i_o[acc[::TOPO_EVERY]].tobytes(), j_o[acc[::TOPO_EVERY]].tobytes()

    exact, _, accepted = _greedy_outcomes(i_o, j_o, r_o, n_pred, n_gt, False, geo_summary)
    if not exact:
        order = np.lexsort((_rtree_rank(pg_gt.xy)[j], i, r))
        i_o, j_o = i[order], j[order]
        accepted = greedy_match(i_o, j_o, n_pred, n_gt)
    src_pred, src_gt = i_o[accepted], j_o[accepted]
    matched = len(src_pred)
    geo_precision = matched / n_pred
    geo_recall = matched / n_gt
    if matched == 0:
        nan = float("nan")
        return {"geo_precision": 0.0, "geo_recall": 0.0, "topo_precision": nan, "topo_recall": nan}

    src_pred, src_gt = src_pred[::TOPO_EVERY], src_gt[::TOPO_EVERY]
    # inner matches: squared distance, then GT point, then pred point
    inner = np.lexsort((i, j, r))
    ii, jj, rr = i[inner], j[inner], r[inner]
    by_pred_inner = _PairIndex(ii, n_pred)
    by_pred = _PairIndex(i, n_pred)
    cache: dict[bytes, tuple[float, float] | None] = {}
    tree_ranks: dict[bytes, np.ndarray] = {}
    ps, rs = [], []
    # the reach sets of a block of sources at a time: (sources x points) bools, bounded memory
    block = max(1, _TOPO_BLOCK_ENTRIES // (n_pred + n_gt))
    for b0 in range(0, len(src_pred), block):
        _topo_block(src_pred[b0:b0 + block], src_gt[b0:b0 + block], pg_pred, pg_gt, (i, j, r), (ii, jj, rr),
                    by_pred, by_pred_inner, cache, tree_ranks, ps, rs)
    return {
        "geo_precision": geo_precision,
        "geo_recall": geo_recall,
        # np.mean's arithmetic, without its overhead
        "topo_precision": float(geo_precision * (np.add.reduce(np.array(ps)) / len(ps))),
        "topo_recall": float(geo_recall * (np.add.reduce(np.array(rs)) / len(rs))),
    }


def _topo_block(src_pred, src_gt, pg_pred, pg_gt, pairs, inner_pairs, by_pred, by_pred_inner, cache, tree_ranks,
                ps, rs) -> None:
    """The TOPO (precision, recall) of each source pair of a block, appended to ``ps`` / ``rs``
    (``cache`` / ``tree_ranks`` are shared by every block of one evaluation)."""
    i, j, r = pairs
    ii, jj, rr = inner_pairs
    n_pred, n_gt = pg_pred.num_points, pg_gt.num_points
    reach_pred, reach_gt = reach_sets([pg_pred, pg_gt], [src_pred, src_gt])
    sizes = zip(reach_pred.sum(axis=1).tolist(), reach_gt.sum(axis=1).tolist())
    keys = np.concatenate([np.packbits(reach_pred, axis=1), np.packbits(reach_gt, axis=1)], axis=1)
    for row, (n_set_pred, n_set_gt) in enumerate(sizes):
        set_pred, set_gt = reach_pred[row], reach_gt[row]
        key = keys[row].tobytes()
        if key not in cache:
            sel = by_pred_inner.select(set_pred, set_gt, jj)
            a, b, d = jj[sel], ii[sel], rr[sel]
            exact, count, _ = _greedy_outcomes(a, b, d, n_gt, n_pred, True, len)
            # None: the count depends on the reference's set and R-tree order
            cache[key] = (count / n_set_pred, count / n_set_gt) if exact else None
        result = cache[key]
        if result is None:
            # the reference's order: squared distance, GT point in its set order, pred point in
            # the R-tree order of the pred set; the R-tree only where the GT order does not settle it
            order_gt = pg_gt.visit_order(int(src_gt[row]))
            pos_gt = np.zeros(n_gt, dtype=np.int64)
            pos_gt[order_gt] = np.arange(len(order_gt))
            sel = by_pred.select(set_pred, set_gt, j)
            a, b, d = j[sel], i[sel], r[sel]
            order = np.lexsort((b, pos_gt[a], d))
            a, b, d = a[order], b[order], d[order]
            exact, count, _ = _greedy_outcomes(a, b, d, n_gt, n_pred, False, len)
            if not exact:
                order_pred = pg_pred.visit_order(int(src_pred[row]))
                inserted = pg_pred.xy[order_pred]
                tree_key = inserted.tobytes()  # rows often share the insertion order
                if tree_key not in tree_ranks:
                    tree_ranks[tree_key] = _rtree_rank(inserted)
                rank_pred = np.zeros(n_pred, dtype=np.int64)
                rank_pred[order_pred] = tree_ranks[tree_key]
                order = np.lexsort((rank_pred[b], pos_gt[a], d))
                count = len(greedy_match(a[order], b[order], n_gt, n_pred))
            result = (count / n_set_pred, count / n_set_gt)
        ps.append(result[0])
        rs.append(result[1])
