"""Shortest-path distances from many sources on lane graphs, equal to scipy's Dijkstra bit for bit.

APLS needs the distances from every node to every node of graphs of up to tens of thousands of
nodes, most of them inside chains (degree 2: the points along a lane). Dijkstra pays heap
operations on every node; here only the *hubs* (degree != 2, plus one node per cycle without
any) enter the heap, and a settled hub relaxes each chain leaving it by walking it, adding the
edge weights one by one, exactly as Dijkstra would reach each chain node from that side.

Why the distances are the same floats as ``scipy.sparse.csgraph.dijkstra``: Dijkstra's result
does not depend on its processing order (each node ends at the minimum, over its neighbours, of
``dist[neighbour] + weight``, with the same additions), and a chain node has two neighbours, so
its distance is the smaller of the sums walked from its two sides. A walk stops at the first
chain node whose distance is already no larger than the walk's: from there on the values set
from the other side are smaller still (additions of non-negative weights are monotone), which
is also why Dijkstra would not improve them. ``tests/metrics/test_shortest_paths.py`` checks
equality with ``np.array_equal`` against scipy.
"""

from __future__ import annotations

from typing import NamedTuple

import heapq

import numba
import numpy as np

__all__ = ["ChainGraph", "chain_graph", "distances_from"]


class ChainGraph(NamedTuple):
    """A CSR graph cut into chains between hubs.

    Chain ``c`` leaves hub ``chain_hub[c]``, passes the chain nodes
    ``chain_nodes[node_offset[c]:node_offset[c + 1]]`` and ends at hub ``chain_end[c]``; its
    ``L + 1`` edge weights, in walking order, are ``chain_weights[node_offset[c] + c:][:L + 1]``.
    Hub ``h``'s chains are ``hub_first[h]`` .. ``hub_first[h] + hub_count[h] - 1``; every chain
    node lies on ``node_chain[v]`` at position ``node_position[v]``. Each chain appears twice,
    once per end.
    """

    num_nodes: int
    is_hub: np.ndarray
    node_offset: np.ndarray
    chain_hub: np.ndarray
    chain_end: np.ndarray
    chain_nodes: np.ndarray
    chain_weights: np.ndarray
    hub_first: np.ndarray
    hub_count: np.ndarray
    node_chain: np.ndarray
    node_position: np.ndarray


@numba.njit(cache=True)
def _build(indptr, indices, weights):
    n = len(indptr) - 1
    degree = indptr[1:] - indptr[:-1]
    is_hub = degree != 2
    nnz = len(indices)
    node_offset = np.zeros(nnz + 3, dtype=np.int64)
    chain_hub = np.empty(nnz + 2, dtype=np.int64)
    chain_end = np.empty(nnz + 2, dtype=np.int64)
    chain_nodes = np.empty(2 * n + 2, dtype=np.int64)  # every chain node is on two chains
    chain_weights = np.empty(2 * n + nnz + 4)
    hub_first = np.zeros(n, dtype=np.int64)
    hub_count = np.zeros(n, dtype=np.int64)
    node_chain = np.full(n, -1, dtype=np.int64)
    node_position = np.zeros(n, dtype=np.int64)
    chains = 0
    entries = 0
    for phase in range(2):
        for h in range(n):
            if phase == 0 and not is_hub[h]:
                continue
            if phase == 1:  # a cycle of chain nodes only: its first node becomes a hub
                if is_hub[h] or node_chain[h] >= 0:
                    continue
                is_hub[h] = True
            hub_first[h] = chains
            hub_count[h] = degree[h]
            for slot in range(indptr[h], indptr[h + 1]):
                node_offset[chains] = entries
                w = entries + chains  # this chain's first weight
                prev = h
                k = slot
                cur = indices[k]
                chain_weights[w] = weights[k]
                while not is_hub[cur]:
                    chain_nodes[entries] = cur
                    if node_chain[cur] < 0:
                        node_chain[cur] = chains
                        node_position[cur] = entries - node_offset[chains]
                    entries += 1
                    k = indptr[cur]
                    if indices[k] == prev:
                        k += 1
                    w += 1
                    chain_weights[w] = weights[k]
                    prev = cur
                    cur = indices[k]
                chain_hub[chains] = h
                chain_end[chains] = cur
                chains += 1
    node_offset[chains] = entries
    return (is_hub, node_offset[:chains + 1].copy(), chain_hub[:chains].copy(), chain_end[:chains].copy(),
            chain_nodes[:entries].copy(),
            chain_weights[:entries + chains].copy(), hub_first, hub_count, node_chain, node_position)


def chain_graph(csr) -> ChainGraph:
    """:class:`ChainGraph` of a symmetric scipy CSR matrix (distinct neighbours, no self-loops,
    non-negative weights: the form ``algt.metrics._arrays.undirected_csr`` builds)."""
    parts = _build(csr.indptr.astype(np.int64), csr.indices.astype(np.int64), csr.data.astype(np.float64))
    return ChainGraph(int(csr.shape[0]), *parts)


@numba.njit(cache=True)
def _relax_chain(c, start_value, node_offset, chain_end, chain_nodes, chain_weights, dist, heap):
    """Walk chain ``c`` from its start hub at distance ``start_value``; push its end hub onto
    ``heap`` when improved."""
    lo = node_offset[c]
    hi = node_offset[c + 1]
    w = lo + c
    acc = start_value
    for q in range(lo, hi):
        acc += chain_weights[w + q - lo]
        v = chain_nodes[q]
        if acc >= dist[v]:
            return  # the other side is nearer from here on
        dist[v] = acc
    acc += chain_weights[w + hi - lo]
    e = chain_end[c]
    if acc < dist[e]:
        dist[e] = acc
        heapq.heappush(heap, (acc, e))


@numba.njit(cache=True)
def _distances(num_nodes, is_hub, node_offset, chain_hub, chain_end, chain_nodes, chain_weights, hub_first,
               hub_count, node_chain, node_position, sources):
    out = np.full((len(sources), num_nodes), np.inf)
    settled = np.zeros(num_nodes, dtype=np.bool_)
    settled_list = np.empty(num_nodes, dtype=np.int64)
    for r in range(len(sources)):
        dist = out[r]
        s = sources[r]
        dist[s] = 0.0
        heap = [(0.0, s)]
        if not is_hub[s]:
            heap.pop()  # (typed by its first item)
            # walk the source's chain both ways, then go on from its two hubs
            c = node_chain[s]
            lo = node_offset[c]
            hi = node_offset[c + 1]
            p = lo + node_position[s]
            w = lo + c  # chain_weights[w + q - lo]: the weight of the edge into chain_nodes[q]
            acc = 0.0
            for q in range(p + 1, hi):
                acc += chain_weights[w + q - lo]
                dist[chain_nodes[q]] = acc
            acc += chain_weights[w + hi - lo]
            e = chain_end[c]
            if acc < dist[e]:
                dist[e] = acc
                heapq.heappush(heap, (acc, e))
            acc = 0.0
            for q in range(p - 1, lo - 1, -1):
                acc += chain_weights[w + q + 1 - lo]
                if acc < dist[chain_nodes[q]]:
                    dist[chain_nodes[q]] = acc
            acc += chain_weights[w]
            h = chain_hub[c]
            if acc < dist[h]:
                dist[h] = acc
                heapq.heappush(heap, (acc, h))
        num_settled = 0
        while heap:
            d, h = heapq.heappop(heap)
            if settled[h] or d > dist[h]:
                continue
            settled[h] = True
            settled_list[num_settled] = h
            num_settled += 1
            for c in range(hub_first[h], hub_first[h] + hub_count[h]):
                _relax_chain(c, d, node_offset, chain_end, chain_nodes, chain_weights, dist, heap)
        for k in range(num_settled):
            settled[settled_list[k]] = False
    return out


def distances_from(graph: ChainGraph, sources: np.ndarray) -> np.ndarray:
    """``(len(sources), N)`` float64 shortest-path distances (inf where unreachable), equal to
    ``scipy.sparse.csgraph.dijkstra(csr, directed=True, indices=sources)`` bit for bit."""
    return _distances(*graph, np.asarray(sources, dtype=np.int64))
