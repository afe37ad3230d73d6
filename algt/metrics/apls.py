"""APLS (average path length similarity) as the UrbanLaneGraph evaluator computes it.

Reference behaviour (lengths in metres, 0.15 m per pixel):

* both graphs are made undirected; every edge gets its straight-line length in metres, except an
  edge present in both directions, which keeps its *pixel* length (a reference quirk: the pixel
  length set before the undirected conversion survives the merge of the two directions); an
  edge's geometry runs from its endpoint earlier in node order to the later one;
* no midpoints are added (the curvature test never passes);
* every node of one graph is inserted, in node order, into the other graph at the nearest
  *current* edge (edges already split by earlier insertions count as their pieces) if it is
  within 5 m: the edge is split at the projection, or, when the projection lands on an edge end,
  that end node takes the inserted node's name (a node renamed twice loses its first name).
  Among edges at exactly the same distance the first one in networkx's edge order wins (see
  *Edge order* below). When the target graph has more than 1000 nodes, only the edges touching
  one of the 20 target nodes nearest to the inserted point (by their original names; a renamed
  node no longer counts) are searched, and a point without any such edge makes the reference
  fail (APLS 0);
* per direction, over the ordered node pairs (a, b) of the source graph connected in it:
  ``C = 1 - mean(min(1, |L_src - L_other| / L_src))`` with all-pairs Dijkstra lengths, skipping
  pairs shorter than 20 m; a missing path counts 1, and a start node that failed to snap counts 1
  for every pair it starts, whatever its length; no pair at all gives C = 0;
* APLS = harmonic mean of the two directions, 0 if either is <= 0.

An insertion target without edges makes the reference raise, and its caller then reports 0.
Geometry operations follow GEOS (shapely) formula by formula so that snapping decisions match.

Edge order, and why the reference is not deterministic. networkx yields the edges of an
undirected graph node by node (in node order), each node's edges to later nodes in the order of
its adjacency; the pieces of a split edge are appended at the end of their endpoints'
adjacencies. The reference's graphs are undirected *views* of DiGraphs (``nx.to_undirected``),
whose neighbour iteration is a Python set union of the successor and predecessor names
(networkx ``UnionAtlas.__iter__``), and it names every node ``str(pos)`` plus the first 6
decimal digits of ``uuid.uuid4()`` (``utils.prepare_graph_apls``). ``uuid4`` reads
``os.urandom``: neither the reference's ``random.seed(0)`` nor ``PYTHONHASHSEED`` fixes those
digits, so the initial order of each node's edges to later nodes is a fresh random draw on every
run, and nothing recorded with the golden values can recover it. It matters only where unsplit
edges of one node are at exactly the same distance from an inserted point and would insert it
differently, i.e. for geometrically identical edges (two lanes leaving one node through
coincident first nodes, common in crops of lane graphs): the reference then gives one of a few
values (``../shared/golden/full_public.json`` case 11 gives 0.992290, 0.992151 or 0.992430 from
run to run). algt follows the reference's order dynamics exactly, with the initial order of each
node's edges fixed to the graph's edge order (``order_seed=None``, the default: reproducible) or
drawn at random (``order_seed=k``); :func:`apls_values` enumerates every value the reference can
give (exhaustively, over the orders of the edges that ever tie), and :func:`order_sensitive`
says cheaply whether a pair of graphs has such edges.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.spatial import KDTree

from ._arrays import GraphArrays, undirected_csr
from ._shortest_paths import chain_graph, distances_from

__all__ = ["apls", "apls_values", "order_sensitive", "MetricGraph", "TooManyOrders"]

#: Distance blocks are computed at most this many float64 entries at a time (32 MiB): memory
#: stays bounded whatever the graph sizes (a 5000-node prediction would need ~1 GB at once).
BLOCK_ENTRIES = 2 ** 22

METRES_PER_PIXEL = 0.15
SNAP_DISTANCE = 5.0  # metres
MIN_PATH_LENGTH = 20.0  # metres
_COINCIDENT_BUFFER = 0.05  # metres: an end node this close to the projection takes the name
_KD_MIN_NODES = 1000  # the reference restricts the edge search on targets with more nodes
_KD_NEIGHBOURS = 20
_TIE_TOLERANCE = 1e-9  # metres: candidates for the exact nearest-piece search


class ReferenceFailure(Exception):
    """The reference raises here (and its caller reports APLS 0)."""


class MetricGraph:
    """Undirected graph in metres, with the reference's edge lengths and edge order.

    Attributes:
        xy: ``(N, 2)`` node positions in metres.
        edges: ``(E, 2)`` undirected edges ``(lo, hi)``, ``lo <= hi`` (the geometry runs from
            node ``lo`` to node ``hi``), in order of first appearance in the directed edge list.
        length: ``(E,)`` reference edge lengths (metres; pixels for an edge in both directions).
    """

    def __init__(self, graph: GraphArrays):
        self.xy = np.column_stack([graph.pos[:, 0] * METRES_PER_PIXEL, graph.pos[:, 1] * METRES_PER_PIXEL]) \
            if graph.num_nodes else np.zeros((0, 2))
        n = graph.num_nodes
        edges = graph.edges
        if len(edges):
            lo = np.minimum(edges[:, 0], edges[:, 1])
            hi = np.maximum(edges[:, 0], edges[:, 1])
            code = lo * n + hi
            _, first, counts = np.unique(code, return_index=True, return_counts=True)
            order = np.argsort(first)
            first, counts = first[order], counts[order]
            self.edges = np.column_stack([lo[first], hi[first]])
            # a DiGraph holds each (u, v) once, so a repeated pair is an edge in both directions
            twice = (counts > 1) & (self.edges[:, 0] != self.edges[:, 1])
            a, b = self.xy[self.edges[:, 0]], self.xy[self.edges[:, 1]]
            d = b - a
            length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
            pix = graph.pos[self.edges[:, 0]] - graph.pos[self.edges[:, 1]]
            pixel_length = np.sqrt(pix[:, 0] * pix[:, 0] + pix[:, 1] * pix[:, 1])
            self.length = np.where(twice, pixel_length, length)
        else:
            self.edges = np.zeros((0, 2), dtype=np.int64)
            self.length = np.zeros(0)

    @property
    def num_nodes(self) -> int:
        return int(self.xy.shape[0])


def _point_segment_distance(px, py, ax, ay, bx, by):
    """GEOS ``Distance::pointToSegment`` for arrays of segments (metres)."""
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        r = ((px - ax) * dx + (py - ay) * dy) / len2
        s = ((ay - py) * dx - (ax - px) * dy) / len2
        perp = np.abs(s) * np.sqrt(len2)
    da = np.sqrt((px - ax) ** 2 + (py - ay) ** 2)
    db = np.sqrt((px - bx) ** 2 + (py - by) ** 2)
    out = np.where(r >= 1, db, perp)
    out = np.where(r <= 0, da, out)
    return np.where(len2 == 0, da, out)


def _point_segment_distance_scalar(px: float, py: float, ax: float, ay: float, bx: float,
                                   by: float) -> float:
    """:func:`_point_segment_distance` for one segment, same operations, on Python floats."""
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    if len2 == 0.0:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    r = ((px - ax) * dx + (py - ay) * dy) / len2
    if r <= 0.0:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    if r >= 1.0:
        return math.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
    s = ((ay - py) * dx - (ax - px) * dy) / len2
    return abs(s) * math.sqrt(len2)


def _project(px, py, ax, ay, bx, by):
    """GEOS ``project`` of a point onto the line A->B: measure from A (metres) and line length."""
    dx, dy = bx - ax, by - ay
    seg_len = math.sqrt(dx * dx + dy * dy)
    if px == ax and py == ay:
        factor = 0.0
    elif px == bx and py == by:
        factor = 1.0
    else:
        len2 = dx * dx + dy * dy
        num = (px - ax) * dx + (py - ay) * dy
        if len2 == 0.0:
            factor = math.nan if num == 0 else math.copysign(math.inf, num)
        else:
            factor = num / len2
    if factor <= 0.0:
        measure = 0.0
    elif factor <= 1.0:
        measure = 0.0 + factor * seg_len
    else:
        measure = 0.0 + seg_len
    return measure, seg_len


class _SnappedGraph:
    """A target graph into which the source nodes are inserted one by one.

    Node ``k`` is original target node ``k`` for ``k < N`` and the ``(k - N)``-th inserted node
    otherwise, so node index = position in the reference's node order. Each original edge keeps
    its chain of pieces from its geometry start; piece ``i`` of edge ``e`` joins ``chain[i]`` and
    ``chain[i + 1]`` and has an order key ``(min(ends), seq)``: the reference's edge order sorts
    by the earlier end's position, then by the position in that node's adjacency (``seq``, a
    counter that grows as pieces are appended).
    """

    def __init__(self, target: MetricGraph, initial_seq: list[int] | None = None, restricted: bool = True,
                 ties: set | None = None):
        self.target = target
        self.ties = ties
        n = target.num_nodes
        self.xs = target.xy[:, 0].tolist()
        self.ys = target.xy[:, 1].tolist()
        # name of each node: ("t", i) original target node, ("s", j) inserted source node j
        self.names: list = [("t", i) for i in range(n)]
        n_edges = len(target.edges)
        self.edge_ends = target.edges.tolist()
        self.initial_seq = list(range(n_edges)) if initial_seq is None else list(initial_seq)
        self.next_seq = n_edges
        self.chains: dict[int, list[int]] = {}  # split edge -> node chain from geometry start
        self.seqs: dict[int, list[int]] = {}  # split edge -> seq of each piece
        self.use_kd = restricted and n > _KD_MIN_NODES
        if self.use_kd:
            self.kdtree = KDTree(target.xy)
            incident: list[list[int]] = [[] for _ in range(n)]
            for e, (u, v) in enumerate(self.edge_ends):
                incident[u].append(e)
                if v != u:
                    incident[v].append(e)
            self.incident = incident

    def _pieces(self, edge: int):
        """``(chain, seqs)`` of an edge (unsplit: its two ends and its initial seq)."""
        chain = self.chains.get(edge)
        if chain is None:
            return self.edge_ends[edge], [self.initial_seq[edge]]
        return chain, self.seqs[edge]

    def _best_piece(self, px: float, py: float, pieces):
        """The first of ``pieces`` (``(edge, i)``) in (distance, edge order): ``(d, edge, i)``."""
        xs, ys = self.xs, self.ys
        best = None
        keyed = []
        for edge, i in pieces:
            chain, seqs = self._pieces(edge)
            a, b = chain[i], chain[i + 1]
            d = _point_segment_distance_scalar(px, py, xs[a], ys[a], xs[b], ys[b])
            key = (d, min(a, b), seqs[i])
            if best is None or key < best[0]:
                best = (key, edge, i)
            if self.ties is not None:
                keyed.append((key, edge))
        if self.ties is not None:
            self._record_tie(px, py, best[0], keyed)
        return best[0][0], best[1], best[2]

    def _record_tie(self, px: float, py: float, best_key, keyed) -> None:
        """Record the unsplit original edges tied with the winner on (distance, earlier end) when
        they would insert the point differently: only their initial order (random, in the
        reference) decided the choice. Ties between edges that all rename the same end node
        (a point on a shared vertex) decide nothing and are not recorded."""
        tied = sorted({edge for key, edge in keyed
                       if key[:2] == best_key[:2] and edge not in self.chains})
        if len(tied) < 2:
            return
        outcomes = set()
        for edge in tied:
            a, b = self.edge_ends[edge]
            measure, length = _project(px, py, self.xs[a], self.ys[a], self.xs[b], self.ys[b])
            if measure <= 0.0 or measure >= length:
                outcomes.add(("name", self._end_taking_name(a, b, measure)))
            else:
                outcomes.add(("split", edge))
        if len(outcomes) > 1:
            self.ties.add(tuple(tied))

    def _end_taking_name(self, a: int, b: int, measure: float) -> int | None:
        """The end node of piece a-b that takes an inserted node's name when its projection lands
        on an end (``measure <= 0``: at a, else at b); the reference tests the end earlier in
        node order first. None: no end is within the coincidence buffer (unreachable with exact
        end coordinates)."""
        xs, ys = self.xs, self.ys
        qx, qy = (xs[a], ys[a]) if measure <= 0.0 else (xs[b], ys[b])
        for node in ((a, b) if a <= b else (b, a)):
            if abs(qx - xs[node]) <= _COINCIDENT_BUFFER and abs(qy - ys[node]) <= _COINCIDENT_BUFFER:
                return node
        return None

    def candidates_near(self, px: float, py: float):
        """Pieces the reference searches on a large target: those touching a nearby named node."""
        _, idx = self.kdtree.query([px, py], k=_KD_NEIGHBOURS, distance_upper_bound=10000000)
        pieces = set()
        for i in np.atleast_1d(idx).tolist():
            if i >= self.target.num_nodes or self.names[i] != ("t", i):
                continue
            for edge in self.incident[i]:
                chain, _ = self._pieces(edge)
                if chain[0] == i:
                    pieces.add((edge, 0))
                if chain[-1] == i:
                    pieces.add((edge, len(chain) - 2))
        if not pieces:
            raise ReferenceFailure("no edge touches the nearest target nodes")
        return sorted(pieces)

    def insert(self, j: int, px: float, py: float, edges) -> None:
        """Insert source node j at (px, py); ``edges``: original edges that may hold the nearest
        piece (small targets) or None (large targets: the reference's restricted search)."""
        if edges is None:
            pieces = self.candidates_near(px, py)
        else:
            pieces = [(e, i) for e in edges for i in range(len(self._pieces(e)[0]) - 1)]
        dist, edge, i = self._best_piece(px, py, pieces)
        if dist > SNAP_DISTANCE:
            return
        chain, seqs = self._pieces(edge)
        xs, ys = self.xs, self.ys
        a, b = chain[i], chain[i + 1]
        measure, length = _project(px, py, xs[a], ys[a], xs[b], ys[b])
        if measure <= 0.0 or measure >= length:
            # the projection is an end of the piece: the end node near it takes the name
            node = self._end_taking_name(a, b, measure)
            if node is not None:
                self.names[node] = ("s", j)
                return
            # (unreachable with exact end coordinates) the reference leaves an isolated node
            xs.append(xs[a] if measure <= 0.0 else xs[b])
            ys.append(ys[a] if measure <= 0.0 else ys[b])
            self.names.append(("s", j))
            return
        frac = measure / length
        if frac <= 0.0:
            cx, cy = xs[a], ys[a]
        elif frac >= 1.0:
            cx, cy = xs[b], ys[b]
        else:
            cx = (xs[b] - xs[a]) * frac + xs[a]
            cy = (ys[b] - ys[a]) * frac + ys[a]
        new = len(xs)
        xs.append(cx)
        ys.append(cy)
        self.names.append(("s", j))
        if edge not in self.chains:
            self.chains[edge] = list(chain)
            self.seqs[edge] = list(seqs)
            chain, seqs = self.chains[edge], self.seqs[edge]
        # the pieces a-new and new-b are appended to the adjacencies of a and of b
        chain.insert(i + 1, new)
        seqs[i:i + 1] = [self.next_seq, self.next_seq + 1]
        self.next_seq += 2

    def lengths(self):
        """Final node count and undirected edges ``(u, v, length)`` after all insertions."""
        t = self.target
        us, vs, ws = [t.edges[:, 0]], [t.edges[:, 1]], [t.length]
        if self.chains:
            split = np.array(list(self.chains), dtype=np.int64)
            keep = np.ones(len(t.edges), dtype=bool)
            keep[split] = False
            us, vs, ws = [t.edges[keep, 0]], [t.edges[keep, 1]], [t.length[keep]]
            xs, ys = np.array(self.xs), np.array(self.ys)
            starts, ends = [], []
            for e in split.tolist():
                chain = self.chains[e]
                starts.extend(chain[:-1])
                ends.extend(chain[1:])
            c0, c1 = np.array(starts, dtype=np.int64), np.array(ends, dtype=np.int64)
            dx = xs[c1] - xs[c0]
            dy = ys[c1] - ys[c0]
            us.append(c0)
            vs.append(c1)
            ws.append(np.sqrt(dx * dx + dy * dy))
        return len(self.xs), np.concatenate(us), np.concatenate(vs), np.concatenate(ws)


def _nearest_edge_candidates(source: MetricGraph, target: MetricGraph):
    """Per source node, the original target edges within the tie tolerance of its nearest one
    (empty where the nearest is beyond the snap distance). Computed in ``(rows, edges)`` blocks
    of at most :data:`BLOCK_ENTRIES` entries."""
    e = target.edges
    ax, ay = target.xy[e[:, 0], 0], target.xy[e[:, 0], 1]
    bx, by = target.xy[e[:, 1], 0], target.xy[e[:, 1], 1]
    out = []
    block = max(1, BLOCK_ENTRIES // max(1, len(e)))
    for r0 in range(0, source.num_nodes, block):
        px, py = source.xy[r0:r0 + block, 0:1], source.xy[r0:r0 + block, 1:2]
        dist = _point_segment_distance(px, py, ax[None], ay[None], bx[None], by[None])
        nearest = dist.min(axis=1)
        near = dist <= (nearest + _TIE_TOLERANCE)[:, None]
        for row in range(dist.shape[0]):
            out.append(np.flatnonzero(near[row]).tolist()
                       if nearest[row] <= SNAP_DISTANCE + _TIE_TOLERANCE else [])
    return out


def _snap(source: MetricGraph, target: MetricGraph, initial_seq: list[int] | None = None,
          restricted: bool = True, ties: set | None = None):
    """Insert all source nodes into target.

    ``initial_seq``: the initial order key of each target edge (default: edge order); ``ties``: a
    set that receives every group of unsplit target edges whose order decided an insertion.
    Returns the snapped graph ``(n, u, v, length)`` and, per source node j, its node index there
    (-1 where it did not snap). Raises :class:`ReferenceFailure` where the reference raises.
    """
    snapped = _SnappedGraph(target, initial_seq, restricted, ties)
    if source.num_nodes:
        sx, sy = source.xy[:, 0].tolist(), source.xy[:, 1].tolist()
        if snapped.use_kd:
            for j in range(source.num_nodes):
                snapped.insert(j, sx[j], sy[j], None)
        else:
            for j, edges in enumerate(_nearest_edge_candidates(source, target)):
                if edges:
                    snapped.insert(j, sx[j], sy[j], edges)
    where = np.full(source.num_nodes, -1, dtype=np.int64)
    for node, name in enumerate(snapped.names):
        if name[0] == "s":
            where[name[1]] = node
    return snapped.lengths(), where


def _csr(n: int, u: np.ndarray, v: np.ndarray, w: np.ndarray):
    keep = u != v
    return undirected_csr(n, u[keep], v[keep], w[keep])


def _path_similarity(native, prime, where: np.ndarray) -> float:
    """One direction's C (see the module docstring).

    ``native``: CSR of the source graph; ``prime``: CSR of the graph the source nodes were
    inserted into; ``where[j]``: source node j's index there (-1: not snapped). Shortest paths
    (:mod:`._shortest_paths`: scipy's Dijkstra values, walking the lanes' chains instead of
    heaping every node) are computed in blocks of source rows, ``(rows, nodes)`` distance blocks of at most
    :data:`BLOCK_ENTRIES` entries, so memory stays bounded whatever the graph sizes.
    """
    n = native.shape[0]
    rows_per_block = max(1, BLOCK_ENTRIES // max(n, prime.shape[0], 1))
    native_chains, prime_chains = chain_graph(native), chain_graph(prime)
    present = where >= 0
    idx = np.maximum(where, 0)
    total = 0.0
    count = 0
    for r0 in range(0, n, rows_per_block):
        rows = np.arange(r0, min(n, r0 + rows_per_block))
        dist_native = distances_from(native_chains, rows)
        reachable = np.isfinite(dist_native)
        reachable[np.arange(len(rows)), rows] = False
        # start nodes that failed to snap: every reachable end counts 1
        n_missing = int(reachable[~present[rows]].sum())
        total += n_missing
        count += n_missing
        snapped_rows = rows[present[rows]]
        if not len(snapped_rows):
            continue
        native_rows = dist_native[present[rows]]
        considered = np.isfinite(native_rows) & (native_rows >= MIN_PATH_LENGTH)
        dist_prime = distances_from(prime_chains, where[snapped_rows])
        other = dist_prime[:, idx]
        other[:, ~present] = np.inf
        with np.errstate(invalid="ignore", divide="ignore"):
            diff = np.minimum(1.0, np.abs(native_rows - other) / native_rows)
        diff = np.where(np.isfinite(other), diff, 1.0)
        total += float(diff[considered].sum())
        count += int(considered.sum())
    if count == 0:
        return 0.0
    return 1.0 - total / count


def order_sensitive(gt: GraphArrays, pred: GraphArrays) -> bool:
    """True if either graph has geometrically identical edges (same end positions, as undirected
    segments): only then can the reference's random edge order change its APLS."""
    for graph in (gt, pred):
        if graph.num_edges < 2:
            continue
        a, b = graph.pos[graph.edges[:, 0]], graph.pos[graph.edges[:, 1]]
        swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
        lo = np.where(swap[:, None], b, a)
        hi = np.where(swap[:, None], a, b)
        distinct_nodes = graph.edges[:, 0] != graph.edges[:, 1]
        segments = np.column_stack([lo, hi])[distinct_nodes]
        if len(np.unique(segments, axis=0)) < len(segments):
            return True
    return False


def _metric_graphs(gt: GraphArrays, pred: GraphArrays):
    """``(g_gt, g_pred)``, or None where the reference scores 0 before any snapping."""
    g_gt, g_pred = MetricGraph(gt), MetricGraph(pred)
    if g_pred.num_nodes and gt.num_nodes and len(g_pred.edges) == 0:
        return None  # reference: argmin of an empty sequence inserting GT nodes into pred
    if g_gt.num_nodes == 0 or g_pred.num_nodes == 0 or len(g_gt.edges) == 0:
        return None
    return g_gt, g_pred


def _native(g: MetricGraph):
    return _csr(g.num_nodes, g.edges[:, 0], g.edges[:, 1], g.length)


def _direction(source: MetricGraph, target: MetricGraph, initial_seq, restricted: bool,
               ties: set | None = None) -> float | None:
    """C of ``source`` snapped onto ``target`` (None where the reference raises)."""
    try:
        snapped, where = _snap(source, target, initial_seq, restricted, ties)
    except ReferenceFailure:
        return None
    return _path_similarity(_native(source), _csr(*snapped), where)


def _harmonic(c_gt_onto_pred: float | None, c_pred_onto_gt: float | None) -> float:
    if c_gt_onto_pred is None or c_pred_onto_gt is None:
        return 0.0
    if c_gt_onto_pred <= 0 or c_pred_onto_gt <= 0 or math.isnan(c_gt_onto_pred) or math.isnan(c_pred_onto_gt):
        return 0.0
    return float(2.0 / (1.0 / c_gt_onto_pred + 1.0 / c_pred_onto_gt))


def apls(gt: GraphArrays, pred: GraphArrays, order_seed: int | None = None, search: str = "reference") -> float:
    """APLS of ``pred`` against ``gt``; 0 where the reference fails.

    ``order_seed``: None = the fixed initial edge order (the graphs' edge order), an int = a
    random initial order of each node's edges, one of the orders the reference itself draws (it
    changes the result only where :func:`order_sensitive` is true; :func:`apls_values` gives
    every value the reference can produce).
    ``search``: ``"reference"`` (the official search, restricted on targets of more than 1000
    nodes, failing there when a point's 20 nearest nodes have no edge left) or ``"all"`` (every
    insertion searches all edges, the definition without that shortcut; equal to the reference
    on targets of up to 1000 nodes). The official evaluator does not compute APLS at all for GT
    graphs of 2000+ nodes (its sampling branch raises on Python 3.11 and it reports 0); algt
    computes the all-nodes definition there.
    """
    restricted = _check_search(search)
    graphs = _metric_graphs(gt, pred)
    if graphs is None:
        return 0.0
    g_gt, g_pred = graphs
    seq_pred = seq_gt = None
    if order_seed is not None:
        seq_pred = np.random.default_rng(order_seed).permutation(len(g_pred.edges)).tolist()
        seq_gt = np.random.default_rng(order_seed + 1).permutation(len(g_gt.edges)).tolist()
    return _harmonic(_direction(g_gt, g_pred, seq_pred, restricted),  # GT nodes into pred
                     _direction(g_pred, g_gt, seq_gt, restricted))  # pred nodes into GT


def _check_search(search: str) -> bool:
    if search not in ("reference", "all"):
        raise ValueError(f"unknown APLS search {search!r}: expected 'reference' or 'all'")
    return search == "reference"


class TooManyOrders(RuntimeError):
    """The initial orders that matter exceed the enumeration budget."""


def _orders(target: MetricGraph, involved: dict[int, list[int]]):
    """Every initial edge order that permutes, at each node, its involved edges among their own
    order slots (the other edges keep theirs)."""
    nodes = sorted(involved)
    groups = [sorted(involved[n]) for n in nodes]
    for perms in itertools.product(*(itertools.permutations(g) for g in groups)):
        seq = list(range(len(target.edges)))
        for group, perm in zip(groups, perms):
            for slot, edge in zip(group, perm):
                seq[edge] = slot
        yield seq


def _direction_values(source: MetricGraph, target: MetricGraph, restricted: bool, max_orders: int) -> set:
    """Every C the reference can produce for ``source`` snapped onto ``target``.

    The reference's initial order of a node's edges to later nodes is random (see the module
    docstring); it decides an insertion only where unsplit edges of one node tie on distance. The
    orders are enumerated exhaustively over the edges found in such ties, grown until no order
    reveals a new tie (a tie never met in any of them cannot change the result)."""
    involved: dict[int, set[int]] = {}
    done: set[tuple] = set()
    values: set = set()
    while True:
        grown = False
        groups = {n: list(e) for n, e in involved.items()}
        count = math.prod(math.factorial(len(g)) for g in groups.values())
        if count > max_orders:
            raise TooManyOrders(f"{count} initial edge orders decide APLS here (budget {max_orders})")
        for seq in _orders(target, groups):
            key = tuple(seq)
            if key in done:
                continue
            done.add(key)
            ties: set = set()
            values.add(_direction(source, target, seq, restricted, ties))
            for tied in ties:
                node = int(target.edges[tied[0], 0])
                have = involved.setdefault(node, set())
                if not have.issuperset(tied):
                    have.update(tied)
                    grown = True
        if not grown:
            return values


def apls_values(gt: GraphArrays, pred: GraphArrays, search: str = "reference",
                max_orders: int = 4096) -> list[float]:
    """Every APLS value the official evaluator can give for this pair, sorted (one value where
    its random edge order does not matter; values within 1e-12 merged).

    Each direction is enumerated over the initial edge orders that can change it (the orders of
    the GT and of the predicted graph are independent draws in the reference); raises
    :class:`TooManyOrders` if one direction has more than ``max_orders`` such orders."""
    restricted = _check_search(search)
    graphs = _metric_graphs(gt, pred)
    if graphs is None:
        return [0.0]
    g_gt, g_pred = graphs
    onto_pred = _direction_values(g_gt, g_pred, restricted, max_orders)
    onto_gt = _direction_values(g_pred, g_gt, restricted, max_orders)
    values = sorted({_harmonic(a, b) for a in onto_pred for b in onto_gt})
    merged = [values[0]]
    for v in values[1:]:
        if v - merged[-1] > 1e-12:
            merged.append(v)
    return merged
