"""The GT graph of one Full-LGP tile: read from an annotations pickle or a single graph pickle,
moved to its image's pixels, sampled along its lanes."""

from __future__ import annotations

import math
import os
from pathlib import Path

import networkx as nx
import numpy as np

from algt.graph.io import GraphFileError, load_graph_pickle, node_positions, safe_load_pickle
from algt.metrics.full import parse_tile_id

__all__ = ["gt_in_image_pixels", "lane_points", "load_tile_gt"]


def load_tile_gt(path: str | os.PathLike, tile: str) -> nx.DiGraph:
    """``tile``'s graph (city pixels) from ``{city: {split: {tile_id: graph}}}`` or a ``.gpickle``.

    Raises FileNotFoundError / GraphFileError (a ValueError) naming the file and the tile.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: GT file not found")
    if path.suffix == ".gpickle":
        return _checked(load_graph_pickle(path), f"{path}")
    data = safe_load_pickle(path)
    if isinstance(data, nx.Graph):
        return _checked(data, f"{path}")
    if not isinstance(data, dict):
        raise GraphFileError(f"{path}: expected a Full-LGP annotations dict or a graph, got {type(data).__name__}")
    for splits in data.values():
        if isinstance(splits, dict):
            for graphs in splits.values():
                if isinstance(graphs, dict) and tile in graphs:
                    graph = graphs[tile]
                    if not isinstance(graph, nx.Graph):
                        raise GraphFileError(f"{path}: tile {tile!r} is not a graph")
                    return _checked(graph, f"{path} tile {tile}")
    raise GraphFileError(f"{path}: no graph for tile {tile!r} (give --tile-id, or the right --gt)")


def _checked(graph: nx.Graph, source: str) -> nx.Graph:
    if not isinstance(graph, nx.Graph):
        raise GraphFileError(f"{source}: expected a networkx graph, got {type(graph).__name__}")
    node_positions(graph, source)  # raises naming the node without a usable pos
    return graph


def lane_points(graph: nx.DiGraph, step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Points along every edge of ``graph`` about ``step`` px apart, ends included: ``(P, 2)``
    positions (the graph's pixels) and ``(P,)`` directions (rad, ``atan2(dy, dx)`` of the edge)."""
    pts, heading = [np.zeros((0, 2))], [np.zeros(0)]
    for u, v in graph.edges:
        p = np.asarray(graph.nodes[u]["pos"][:2], dtype=np.float64)
        q = np.asarray(graph.nodes[v]["pos"][:2], dtype=np.float64)
        k = max(int(np.hypot(*(q - p)) / step), 1)
        pts.append(p + np.linspace(0.0, 1.0, k + 1)[:, None] * (q - p))
        heading.append(np.full(k + 1, math.atan2(q[1] - p[1], q[0] - p[0])))
    return np.concatenate(pts), np.concatenate(heading)


def gt_in_image_pixels(graph: nx.DiGraph, tile: str) -> nx.DiGraph:
    """A Full-LGP GT graph (city pixels) moved to image pixels of its tile: its ``pos`` minus the
    tile id's offset ``(X, Y)`` of ``city_i_X_Y``; edges as they are (a MultiDiGraph's as pairs)."""
    if not graph.is_directed():
        raise ValueError(f"the GT graph of tile {tile} is undirected: lane graphs are directed (a DiGraph)")
    _, _, x, y = parse_tile_id(tile)
    out = nx.DiGraph()
    for n, pos in graph.nodes(data="pos"):
        out.add_node(n, pos=np.asarray(pos[:2], dtype=np.float64) - [x, y])
    out.add_edges_from(graph.edges())
    return out
