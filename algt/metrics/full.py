"""The benchmark's Full-LGP task: the successor metrics on whole-tile lane graphs.

A Full-LGP sample is one 5000x5000 px tile of a city, id ``city_i_X_Y`` (``X, Y``: the tile's
offset in city pixels); its GT and predicted graphs are in city pixels. The official procedure,
reproduced here: remove the predicted nodes whose distance to the nearest GT node is >= 50 px
(with their edges; node and edge order otherwise kept), subtract ``(X, Y)`` from every node of
both graphs, then score with :func:`algt.metrics.evaluate_arrays` on a 5000x5000 area with lane
width 10. The Full-LGP table reports the successor metrics without SDA.
"""

from __future__ import annotations

import re

import numpy as np
from scipy.spatial import cKDTree

from ._arrays import GraphArrays
from .core import METRIC_NAMES, evaluate_arrays

__all__ = ["FULL_METRIC_NAMES", "FULL_AREA_SIZE", "FILTER_DISTANCE", "MAX_TILE_NODES", "parse_tile_id", "tile_id",
           "prepare_full_lgp", "evaluate_full_arrays"]

#: The Full-LGP metrics: the successor ones without SDA.
FULL_METRIC_NAMES = tuple(m for m in METRIC_NAMES if not m.startswith("sda"))
FULL_AREA_SIZE = (5000, 5000)  # pixels (rows, cols)
FILTER_DISTANCE = 50.0  # pixels: predicted nodes at least this far from every GT node are removed
#: The most nodes one graph of a whole tile may have (GT or prediction, before the filter):
#: bounds the time and memory of one tile's scoring (docs/reliability.md).
MAX_TILE_NODES = 50000

_TILE_ID = re.compile(r"^(?P<city>[A-Za-z]+)_(?P<index>\d+)_(?P<x>-?\d+)_(?P<y>-?\d+)$")


def parse_tile_id(tile: str) -> tuple[str, int, int, int]:
    """``"city_i_X_Y"`` -> ``(city, i, X, Y)``; ValueError naming the id otherwise."""
    match = _TILE_ID.match(str(tile))
    if match is None:
        raise ValueError(f"tile id {tile!r} is not of the Full-LGP form city_i_X_Y "
                         f"(e.g. paloalto_3_28329_15882: tile 3 at offset x=28329, y=15882 px)")
    return match["city"], int(match["index"]), int(match["x"]), int(match["y"])


def tile_id(city: str, index: int, x: int, y: int) -> str:
    """The Full-LGP id of tile ``index`` of ``city`` at offset ``(x, y)`` city pixels."""
    return f"{city}_{int(index)}_{int(x)}_{int(y)}"


def prepare_full_lgp(gt: GraphArrays, pred: GraphArrays, tile: str) -> tuple[GraphArrays, GraphArrays]:
    """The official Full-LGP preparation of one tile (see the module docstring).

    Args:
        gt, pred: graphs in city pixels.
        tile: the tile id ``city_i_X_Y``.

    Returns:
        ``(gt, pred)`` in tile pixels, ``pred`` without the nodes >= 50 px from every GT node.
    """
    _, _, x, y = parse_tile_id(tile)
    offset = np.array([x, y], dtype=np.float64)
    if pred.num_nodes and gt.num_nodes:
        # cdist then a minimum in the reference; the nearest distance is the same number
        nearest, _ = cKDTree(gt.pos).query(pred.pos, k=1)
        keep = nearest < FILTER_DISTANCE
        if not keep.all():
            index = np.cumsum(keep) - 1
            kept_edges = keep[pred.edges[:, 0]] & keep[pred.edges[:, 1]]
            pred = GraphArrays(pred.pos[keep], index[pred.edges[kept_edges]].reshape(-1, 2))
    # the reference subtracts in place from float64 arrays: x - X exactly as here
    return GraphArrays(gt.pos - offset, gt.edges), GraphArrays(pred.pos - offset, pred.edges)


def evaluate_full_arrays(gt: GraphArrays, pred: GraphArrays, tile: str, timings: dict | None = None,
                         apls_search: str = "reference") -> dict[str, float]:
    """Full-LGP metrics ``{topo/geo precision/recall, apls, iou}`` of one tile (city pixels).

    ``apls_search="all"``: APLS without the reference's restricted search on targets of more
    than 1000 nodes (see :func:`algt.metrics.apls.apls`), which makes the official APLS fail
    (0) on most whole tiles."""
    gt, pred = prepare_full_lgp(gt, pred, tile)
    metrics = evaluate_arrays(gt, pred, area_size=FULL_AREA_SIZE, lane_width=10, timings=timings,
                              apls_search=apls_search)
    return {m: metrics[m] for m in FULL_METRIC_NAMES}
