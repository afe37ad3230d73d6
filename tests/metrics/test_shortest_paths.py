"""The chain-walking shortest paths equal scipy's Dijkstra bit for bit (APLS depends on them)."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from algt.metrics._arrays import undirected_csr
from algt.metrics._shortest_paths import chain_graph, distances_from


def _lane_like_graph(rng, n, extra, lattice):
    """Mostly chains (each node linked to the previous one), branches and extra links (cycles),
    plus a 5-node cycle without any hub and 3 isolated nodes."""
    edges = set()
    for v in range(1, n):
        u = v - 1 if rng.random() < 0.85 else int(rng.integers(0, v))
        edges.add((min(u, v), max(u, v)))
    for _ in range(extra):
        u, v = (int(x) for x in rng.integers(0, n, 2))
        if u != v:
            edges.add((min(u, v), max(u, v)))
    edges |= {(n + k, n + k + 1) for k in range(4)} | {(n, n + 4)}
    e = np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
    if lattice:  # equal sums along different paths, and zero-length edges
        w = rng.choice([0.0, 0.5, 1.0, 1.5, np.sqrt(2), 2 * np.sqrt(2)], len(e))
    else:
        w = rng.uniform(0, 5, len(e))
    return undirected_csr(n + 8, e[:, 0], e[:, 1], w)


@pytest.mark.parametrize("seed", range(12))
def test_equals_scipy_dijkstra_exactly(seed):
    rng = np.random.default_rng(seed)
    n = [2, 7, 60, 400, 1500][seed % 5]
    csr = _lane_like_graph(rng, n, int(rng.integers(0, n // 8 + 2)), lattice=seed % 2 == 0)
    sources = np.arange(csr.shape[0]) if n < 1000 else rng.integers(0, csr.shape[0], 300)
    got = distances_from(chain_graph(csr), sources)
    assert np.array_equal(got, dijkstra(csr, directed=True, indices=sources))


def test_a_cycle_and_a_lone_node():
    csr = undirected_csr(4, np.array([0, 1, 0]), np.array([1, 2, 2]), np.array([1.0, 2.0, 4.0]))
    got = distances_from(chain_graph(csr), np.array([0, 2, 3]))
    assert got.tolist() == [[0.0, 1.0, 3.0, np.inf], [3.0, 2.0, 0.0, np.inf], [np.inf, np.inf, np.inf, 0.0]]
