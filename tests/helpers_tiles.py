"""A small world for the tiling tests: a blank GeoTIFF and a GT of lanes that cross tile borders.

The oracle driver maps the GT whatever the pixels show, so a blank image keeps the tests fast and
the expected graph exact: every lane is a chain of nodes ``spacing`` px apart.
"""

from __future__ import annotations

import math
from pathlib import Path

import networkx as nx
import numpy as np

from algt.graph.io import save_graph_pickle


def lanes_gt(width: int, height: int, spacing: float = 10.0) -> tuple[nx.DiGraph, list[list[int]]]:
    """Lanes crossing a ``width`` x ``height`` px image in every direction: east- and westbound
    horizontal ones, a southbound vertical one, a diagonal and an arc. Returns the graph (node
    ``pos`` px) and each lane's node list in driving order."""
    m = 40.0
    curves = [
        lambda s: (m + s * (width - 2 * m), 0.35 * height),  # eastbound
        lambda s: (width - m - s * (width - 2 * m), 0.35 * height + 23),  # westbound, one lane width over
        lambda s: (0.55 * width, m + s * (height - 2 * m)),  # southbound
        lambda s: (m + s * (width - 2 * m), height - m - s * (height - 2 * m)),  # diagonal, north-east
        lambda s: (width / 2 + 0.4 * width * math.cos(math.pi * (1 + s)),  # an arc over the top
                   0.9 * height + 0.75 * height * math.sin(math.pi * (1 + s))),
    ]
    graph, lanes = nx.DiGraph(), []
    for curve in curves:
        dense = np.array([curve(s) for s in np.linspace(0, 1, 2000)])
        length = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
        nodes = []
        for d in np.arange(0, length[-1], spacing):
            n = graph.number_of_nodes()
            graph.add_node(n, pos=np.array([np.interp(d, length, dense[:, 0]), np.interp(d, length, dense[:, 1])]))
            if nodes:
                graph.add_edge(nodes[-1], n)
            nodes.append(n)
        lanes.append(nodes)
    return graph, lanes


def write_lanes_world(out_dir: Path, width: int, height: int, sparse: bool = False,
                      lanes_box: tuple[int, int, int, int] | None = None) -> tuple[Path, Path]:
    """``(image, gt)``: a grey GeoTIFF (tiled; ``sparse``: no pixel block written, GDAL reads zeros)
    named ``map_0_0_0.tif`` (offset 0: GT px = image px) and its GT ``.gpickle``: the lanes of
    :func:`lanes_gt` over the whole image or only over ``lanes_box`` ``(x, y, width, height)``."""
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    out_dir.mkdir(parents=True, exist_ok=True)
    image = out_dir / "map_0_0_0.tif"
    profile = {"driver": "GTiff", "width": width, "height": height, "count": 3, "dtype": "uint8",
               "crs": "EPSG:32617", "transform": from_origin(500000.0, 4000000.0, 0.15, 0.15),
               "tiled": True, "blockxsize": 256, "blockysize": 256, "compress": "deflate"}
    if sparse:
        profile["sparse_ok"] = True
    with rasterio.open(image, "w", **profile) as dst:
        if not sparse:
            for y in range(0, height, 1024):
                h = min(1024, height - y)
                dst.write(np.full((3, h, width), 90, dtype=np.uint8), window=Window(0, y, width, h))
    x, y, w, h = lanes_box or (0, 0, width, height)
    gt, _ = lanes_gt(w, h)
    for n in gt:
        gt.nodes[n]["pos"] = gt.nodes[n]["pos"] + (x, y)
    gt_path = out_dir / "gt.gpickle"
    save_graph_pickle(gt, gt_path)
    return image, gt_path
