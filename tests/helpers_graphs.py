"""Small graphs for the tests (``from helpers_graphs import path_graph``)."""

import networkx as nx
import numpy as np


def path_graph(points) -> nx.DiGraph:
    """A directed chain 0 -> 1 -> ... through ``points`` (node ``pos``, float64 [x, y] px)."""
    g = nx.DiGraph()
    for i, p in enumerate(points):
        g.add_node(i, pos=np.array(p, dtype=np.float64))
    g.add_edges_from((i, i + 1) for i in range(len(points) - 1))
    return g
