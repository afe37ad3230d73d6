"""The result order of the reference's R-tree, by an exact emulation of its insertions.

The reference evaluator (GEO/TOPO) inserts point k as the box ``(x-1, y-1, x+1, y+1)``, in order,
into a default ``rtree.index.Index()`` (libspatialindex: in-memory R*-tree, leaf and index capacity
100, tight MBRs, reinsert factor 0.3, split distribution factor 0.4, near-minimum-overlap factor
32), and breaks ties between equal distances by the order a range query returns its results. That
order is a fixed function of the tree: the query pops nodes from a stack, pushing the intersecting
children of an index node in child order and reporting a leaf's entries in entry order, so every
query returns its results in the order of one depth-first walk (children last to first). Building
the tree with libspatialindex costs ~7 µs per insert; this module replays the same insertion
algorithm in compiled code and returns each point's position in that walk.

What is replayed (libspatialindex 2.1, which the pinned rtree 1.4.1 bundles, ``RV_RSTAR``;
checked against the installed ``rtree`` in ``tests/metrics/test_rstar.py``; the golden values,
made with rtree 1.0.1, agree on every case):

- choose subtree: above the leaves' parents the child of least area enlargement (ties: least
  area); in a node whose children are leaves, the child of zero enlargement with least area if
  there is one, else among the 32 of least enlargement (stable order) the one of least overlap
  enlargement (ties: least enlargement, then least area);
- overflow (101 entries) of a non-root node, first time at its level in this insertion: the node
  keeps the 71 entries nearest to its MBR's centre (in increasing distance, a stable sort) and
  the 30 farthest are re-inserted at that level, nearest of them first; any other overflow: the
  R* split (axis of least margin sum, distribution of least overlap then least area), the left
  group keeping the node's place in its parent, the right group appended to the parent; a root
  split makes a new root. The sorts are C ``qsort`` calls, a stable merge sort on glibc <= 2.36,
  so each inherits the previous order on ties; so are the sorts here.
- MBRs are always the exact bounding boxes of their children (libspatialindex recomputes them
  whenever they may have changed), so they are recomputed or extended here, not tracked lazily.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["rtree_result_rank"]

_CAPACITY = 100  # leaf and index capacity
_REINSERT = 30  # floor(101 * 0.3)
_SPLIT_MIN = 40  # floor(101 * 0.4): smallest group of a split
_DISTRIBUTIONS = 23  # 101 - 2 * 40 + 2
_NEAR_MINIMUM_OVERLAP = 32
_EPS = np.finfo(np.float64).eps
_MAX = np.finfo(np.float64).max


@numba.njit(cache=True)
def _area(b):
    return (b[2] - b[0]) * (b[3] - b[1])


@numba.njit(cache=True)
def _combined_area(b, lx, ly, hx, hy):
    return (max(b[2], hx) - min(b[0], lx)) * (max(b[3], hy) - min(b[1], ly))


@numba.njit(cache=True)
def _intersecting_area(lx1, ly1, hx1, hy1, lx2, ly2, hx2, hy2):
    if lx1 > hx2 or hx1 < lx2:
        return 0.0
    if ly1 > hy2 or hy1 < ly2:
        return 0.0
    return (1.0 * (min(hx1, hx2) - max(lx1, lx2))) * (min(hy1, hy2) - max(ly1, ly2))


@numba.njit(cache=True)
def _recompute_mbr(tree_box, tree_count, tree_mbr, node):
    lx = _MAX
    ly = _MAX
    hx = -_MAX
    hy = -_MAX
    for c in range(tree_count[node]):
        lx = min(lx, tree_box[node, c, 0])
        ly = min(ly, tree_box[node, c, 1])
        hx = max(hx, tree_box[node, c, 2])
        hy = max(hy, tree_box[node, c, 3])
    tree_mbr[node, 0] = lx
    tree_mbr[node, 1] = ly
    tree_mbr[node, 2] = hx
    tree_mbr[node, 3] = hy


@numba.njit(cache=True)
def _least_enlargement(tree_box, tree_count, node, lx, ly, hx, hy):
    best = -1
    best_enl = _MAX
    for c in range(tree_count[node]):
        b = tree_box[node, c]
        a = _area(b)
        enl = _combined_area(b, lx, ly, hx, hy) - a
        if enl < best_enl:
            best_enl = enl
            best = c
        elif enl == best_enl and a < _area(tree_box[node, best]):
            best = c
    return best


@numba.njit(cache=True)
def _least_overlap(tree_box, tree_count, node, lx, ly, hx, hy):
    n = tree_count[node]
    enl = np.empty(n)
    orig = np.empty(n)
    best = -1
    me = _MAX
    for c in range(n):
        b = tree_box[node, c]
        orig[c] = _area(b)
        enl[c] = _combined_area(b, lx, ly, hx, hy) - orig[c]
        if enl[c] < me:
            me = enl[c]
            best = c
        elif enl[c] == me and orig[c] < orig[best]:
            best = c
    if -_EPS <= me <= _EPS:
        return best
    if n > _NEAR_MINIMUM_OVERLAP:
        order = np.argsort(enl, kind="mergesort")
        iterations = _NEAR_MINIMUM_OVERLAP
    else:
        order = np.arange(n)
        iterations = n
    least = _MAX
    for k in range(iterations):
        e = order[k]
        b = tree_box[node, e]
        clx = min(b[0], lx)
        cly = min(b[1], ly)
        chx = max(b[2], hx)
        chy = max(b[3], hy)
        dif = 0.0
        for c in range(n):
            if c == e:
                continue
            o = tree_box[node, c]
            # libspatialindex adds f - g only where f != 0; there g = 0 too (the original box
            # lies inside the combined one), so adding every term gives the same sum
            f = _intersecting_area(clx, cly, chx, chy, o[0], o[1], o[2], o[3])
            dif += f - _intersecting_area(b[0], b[1], b[2], b[3], o[0], o[1], o[2], o[3])
        if dif < least:
            least = dif
            best = e
        elif dif == least:
            if enl[e] == enl[best]:
                if orig[e] < orig[best]:
                    best = e
            elif enl[e] < enl[best]:
                best = e
    return best


@numba.njit(cache=True)
def _stable_by(order, keys):
    return order[np.argsort(keys[order], kind="mergesort")]


@numba.njit(cache=True)
def _running_boxes(boxes, order):
    """``(prefix, suffix)``: box of ``order[:k + 1]`` and of ``order[k:]`` for every k (min and max
    are exact, so these equal the split's group boxes built entry by entry)."""
    n = len(order)
    prefix = np.empty((n, 4))
    suffix = np.empty((n, 4))
    prefix[0] = boxes[order[0]]
    for k in range(1, n):
        b = boxes[order[k]]
        prefix[k, 0] = min(prefix[k - 1, 0], b[0])
        prefix[k, 1] = min(prefix[k - 1, 1], b[1])
        prefix[k, 2] = max(prefix[k - 1, 2], b[2])
        prefix[k, 3] = max(prefix[k - 1, 3], b[3])
    suffix[n - 1] = boxes[order[n - 1]]
    for k in range(n - 2, -1, -1):
        b = boxes[order[k]]
        suffix[k, 0] = min(suffix[k + 1, 0], b[0])
        suffix[k, 1] = min(suffix[k + 1, 1], b[1])
        suffix[k, 2] = max(suffix[k + 1, 2], b[2])
        suffix[k, 3] = max(suffix[k + 1, 3], b[3])
    return prefix, suffix


@numba.njit(cache=True)
def _margin(b):
    m = 0.0
    m += (b[2] - b[0]) * 2.0
    m += (b[3] - b[1]) * 2.0
    return m


@numba.njit(cache=True)
def _margin_sum(boxes, order):
    prefix, suffix = _running_boxes(boxes, order)
    total = 0.0
    for u in range(1, _DISTRIBUTIONS + 1):
        split = _SPLIT_MIN - 1 + u  # the first group holds order[:split]
        total += _margin(prefix[split - 1]) + _margin(suffix[split])
    return total


@numba.njit(cache=True)
def _rstar_split(boxes):
    """``boxes``: (101, 4). Returns the entry order and the size of the first group."""
    n = boxes.shape[0]
    low = np.arange(n)
    high = np.arange(n)
    minimum_margin = _MAX
    axis = -1
    use_high = False
    for dim in range(2):
        low = _stable_by(low, boxes[:, dim].copy())
        high = _stable_by(high, boxes[:, dim + 2].copy())
        margin_low = _margin_sum(boxes, low)
        margin_high = _margin_sum(boxes, high)
        margin = min(margin_low, margin_high)
        if margin < minimum_margin:
            minimum_margin = margin
            axis = dim
            use_high = not (margin_low < margin_high)
    order = _stable_by(low, boxes[:, axis + 2].copy() if use_high else boxes[:, axis].copy())
    prefix, suffix = _running_boxes(boxes, order)
    least_overlap = _MAX
    least_area = _MAX
    best = -1
    for u in range(1, _DISTRIBUTIONS + 1):
        split = _SPLIT_MIN - 1 + u
        a = prefix[split - 1]
        b = suffix[split]
        o = _intersecting_area(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
        if o < least_overlap:
            best = u
            least_overlap = o
            least_area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1])
        elif o == least_overlap:
            area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1])
            if area < least_area:
                best = u
                least_area = area
    return order, _SPLIT_MIN - 1 + best


@numba.njit(cache=True)
def _build(points):
    n = points.shape[0]
    max_nodes = n // 20 + 16
    tree_level = np.zeros(max_nodes, dtype=np.int64)
    tree_count = np.zeros(max_nodes, dtype=np.int64)
    tree_child = np.zeros((max_nodes, _CAPACITY + 1), dtype=np.int64)
    tree_box = np.zeros((max_nodes, _CAPACITY + 1, 4))
    tree_mbr = np.zeros((max_nodes, 4))
    num_nodes = 1
    root = 0
    tree_mbr[0, 0] = _MAX
    tree_mbr[0, 1] = _MAX
    tree_mbr[0, 2] = -_MAX
    tree_mbr[0, 3] = -_MAX
    # pending insertions (LIFO, the order of the recursive original): box, child id, level
    job_box = np.zeros((64 * _REINSERT + 64, 4))
    job_child = np.zeros(64 * _REINSERT + 64, dtype=np.int64)
    job_level = np.zeros(64 * _REINSERT + 64, dtype=np.int64)
    path = np.zeros(64, dtype=np.int64)  # root .. node
    path_slot = np.zeros(64, dtype=np.int64)  # slot of path[i + 1] in path[i]
    overflowed = np.zeros(64, dtype=np.bool_)
    scratch = np.zeros((_CAPACITY + 1, 4))
    scratch_child = np.zeros(_CAPACITY + 1, dtype=np.int64)
    for k in range(n):
        jobs = 1
        job_box[0, 0] = points[k, 0] - 1
        job_box[0, 1] = points[k, 1] - 1
        job_box[0, 2] = points[k, 0] + 1
        job_box[0, 3] = points[k, 1] + 1
        job_child[0] = k
        job_level[0] = 0
        table_size = tree_level[root]  # the overflow table covers the levels below the root
        overflowed[:] = False
        while jobs > 0:
            jobs -= 1
            lx, ly, hx, hy = job_box[jobs, 0], job_box[jobs, 1], job_box[jobs, 2], job_box[jobs, 3]
            child = job_child[jobs]
            level = job_level[jobs]
            # choose subtree
            depth = 0
            node = root
            path[0] = root
            while tree_level[node] != level:
                if tree_level[node] == 1:
                    slot = _least_overlap(tree_box, tree_count, node, lx, ly, hx, hy)
                else:
                    slot = _least_enlargement(tree_box, tree_count, node, lx, ly, hx, hy)
                path_slot[depth] = slot
                node = tree_child[node, slot]
                depth += 1
                path[depth] = node
            # insert into path[depth], splitting upwards as needed
            while True:
                node = path[depth]
                count = tree_count[node]
                if count < _CAPACITY:
                    tree_child[node, count] = child
                    tree_box[node, count, 0] = lx
                    tree_box[node, count, 1] = ly
                    tree_box[node, count, 2] = hx
                    tree_box[node, count, 3] = hy
                    tree_count[node] = count + 1
                    # extend the MBRs up the path (growth only: exact)
                    for d in range(depth, -1, -1):
                        m = path[d]
                        tree_mbr[m, 0] = min(tree_mbr[m, 0], lx)
                        tree_mbr[m, 1] = min(tree_mbr[m, 1], ly)
                        tree_mbr[m, 2] = max(tree_mbr[m, 2], hx)
                        tree_mbr[m, 3] = max(tree_mbr[m, 3], hy)
                        if d > 0:
                            p = path[d - 1]
                            s = path_slot[d - 1]
                            tree_box[p, s, 0] = tree_mbr[m, 0]
                            tree_box[p, s, 1] = tree_mbr[m, 1]
                            tree_box[p, s, 2] = tree_mbr[m, 2]
                            tree_box[p, s, 3] = tree_mbr[m, 3]
                    break
                # overflow: the node's entries plus the new one
                for c in range(_CAPACITY):
                    scratch[c] = tree_box[node, c]
                    scratch_child[c] = tree_child[node, c]
                scratch[_CAPACITY, 0] = lx
                scratch[_CAPACITY, 1] = ly
                scratch[_CAPACITY, 2] = hx
                scratch[_CAPACITY, 3] = hy
                scratch_child[_CAPACITY] = child
                node_level = tree_level[node]
                # the root never re-inserts; nor a level the root outgrew during this insertion
                reinsert = depth > 0 and node_level < table_size and not overflowed[node_level]
                if reinsert:
                    overflowed[node_level] = True
                    cx = (tree_mbr[node, 0] + tree_mbr[node, 2]) / 2.0
                    cy = (tree_mbr[node, 1] + tree_mbr[node, 3]) / 2.0
                    dist = np.empty(_CAPACITY + 1)
                    for c in range(_CAPACITY + 1):
                        dx = cx - (scratch[c, 0] + scratch[c, 2]) / 2.0
                        dy = cy - (scratch[c, 1] + scratch[c, 3]) / 2.0
                        dist[c] = 0.0 + dx * dx
                        dist[c] += dy * dy
                    order = np.argsort(dist, kind="mergesort")  # nearest first (stable)
                    kept = _CAPACITY + 1 - _REINSERT
                    for c in range(kept):
                        tree_box[node, c] = scratch[order[c]]
                        tree_child[node, c] = scratch_child[order[c]]
                    tree_count[node] = kept
                    for d in range(depth, -1, -1):
                        m = path[d]
                        _recompute_mbr(tree_box, tree_count, tree_mbr, m)
                        if d > 0:
                            p = path[d - 1]
                            s = path_slot[d - 1]
                            tree_box[p, s] = tree_mbr[m]
                    for c in range(_CAPACITY, kept - 1, -1):  # re-inserted nearest first: on top
                        e = order[c]
                        job_box[jobs] = scratch[e]
                        job_child[jobs] = scratch_child[e]
                        job_level[jobs] = node_level
                        jobs += 1
                    break
                order, first = _rstar_split(scratch)
                sibling = num_nodes
                num_nodes += 1
                tree_level[sibling] = node_level
                for c in range(first):
                    tree_box[node, c] = scratch[order[c]]
                    tree_child[node, c] = scratch_child[order[c]]
                tree_count[node] = first
                for c in range(_CAPACITY + 1 - first):
                    tree_box[sibling, c] = scratch[order[first + c]]
                    tree_child[sibling, c] = scratch_child[order[first + c]]
                tree_count[sibling] = _CAPACITY + 1 - first
                _recompute_mbr(tree_box, tree_count, tree_mbr, node)
                _recompute_mbr(tree_box, tree_count, tree_mbr, sibling)
                if depth == 0:
                    new_root = num_nodes
                    num_nodes += 1
                    tree_level[new_root] = node_level + 1
                    tree_child[new_root, 0] = node
                    tree_child[new_root, 1] = sibling
                    tree_box[new_root, 0] = tree_mbr[node]
                    tree_box[new_root, 1] = tree_mbr[sibling]
                    tree_count[new_root] = 2
                    _recompute_mbr(tree_box, tree_count, tree_mbr, new_root)
                    root = new_root
                    break
                # the left group keeps the node's place; the parent's MBRs shrink or grow: recompute
                for d in range(depth, 0, -1):
                    m = path[d]
                    p = path[d - 1]
                    tree_box[p, path_slot[d - 1]] = tree_mbr[m]
                    _recompute_mbr(tree_box, tree_count, tree_mbr, p)
                # then the right group goes into the parent
                lx, ly = tree_mbr[sibling, 0], tree_mbr[sibling, 1]
                hx, hy = tree_mbr[sibling, 2], tree_mbr[sibling, 3]
                child = sibling
                depth -= 1
    return root, tree_level, tree_count, tree_child


@numba.njit(cache=True)
def _walk_rank(n, root, tree_level, tree_count, tree_child):
    rank = np.empty(n, dtype=np.int64)
    stack = np.empty(tree_level.shape[0] + 1, dtype=np.int64)  # each node is pushed once
    stack[0] = root
    top = 1
    pos = 0
    while top > 0:
        top -= 1
        node = stack[top]
        if tree_level[node] == 0:
            for c in range(tree_count[node]):
                rank[tree_child[node, c]] = pos
                pos += 1
        else:
            for c in range(tree_count[node]):
                stack[top] = tree_child[node, c]
                top += 1
    return rank


@numba.njit(cache=True)
def rtree_result_rank_compiled(points):
    """:func:`rtree_result_rank` for numba callers: ``points`` (N, 2) float64, N >= 1."""
    n = points.shape[0]
    if n <= _CAPACITY:
        return np.arange(n)  # a single leaf: insertion order
    root, tree_level, tree_count, tree_child = _build(points)
    return _walk_rank(n, root, tree_level, tree_count, tree_child)


def rtree_result_rank(points: np.ndarray) -> np.ndarray:
    """``(N,)`` int64: the position of each point in the result order of the reference's R-tree.

    ``points``: ``(N, 2)`` pixel coordinates in insertion order (point k gets id k and the box
    ``(x-1, y-1, x+1, y+1)``). A range query of that tree returns the ids it finds in increasing
    rank.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    return rtree_result_rank_compiled(points)
