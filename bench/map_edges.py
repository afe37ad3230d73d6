"""Where the edges of an `algt map` run lie: on a GT lane in their direction, only against it, or off.

Reads the run's resumable state (``DIR/map-state.pkl``: the merged graph in image pixels) and the
tile's GT, and prints the share of mapped edges whose midpoint lies within ``--radius`` px of a GT
lane point whose direction is within 30 degrees of the edge's ("with"), of one only in the opposite
direction ("against"), or of neither ("off"). GEO/TOPO are blind to direction (the reference
densifies every key edge both ways), so "against" edges on a real lane cost only APLS; "off" edges
cost GEO and TOPO precision.

    .venv/bin/python bench/map_edges.py runs/map DATA/annotations_full_lgp.pickle austin_0_39178_3232
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from algt.graph import wrap_angle  # noqa: E402
from algt.graph.io import safe_load_pickle  # noqa: E402
from algt.mapping.graph import GlobalGraph  # noqa: E402
from algt.mapping.gt import gt_in_image_pixels, lane_points, load_tile_gt  # noqa: E402


def near_lane(tree: cKDTree, lane_heading: np.ndarray, xy: np.ndarray, heading: np.ndarray,
              radius: float, max_angle: float = math.radians(30)) -> np.ndarray:
    """Whether each point ``xy`` (N, 2) has a lane point within ``radius`` px heading like ``heading``."""
    out = np.zeros(len(xy), dtype=bool)
    for i, found in enumerate(tree.query_ball_point(xy, radius)):
        if found:
            diff = wrap_angle(lane_heading[found] - heading[i])
            out[i] = bool(np.any(np.abs(diff) < max_angle))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="an algt map output directory (with map-state.pkl)")
    parser.add_argument("gt", help="annotations_full_lgp.pickle or the tile's .gpickle")
    parser.add_argument("tile", help="tile id city_i_X_Y")
    parser.add_argument("--radius", type=float, default=6.0, help="px (default 6)")
    args = parser.parse_args()
    state = safe_load_pickle(Path(args.run) / "map-state.pkl")
    graph = GlobalGraph.from_state(state["graph"])
    edges = np.array(sorted(graph.edges), dtype=np.int64).reshape(-1, 2)
    if not len(edges):
        sys.exit(f"{args.run}: the mapped graph has no edges")
    xy = graph.positions()
    p, q = xy[edges[:, 0]], xy[edges[:, 1]]
    mid, heading = (p + q) / 2, np.arctan2(q[:, 1] - p[:, 1], q[:, 0] - p[:, 0])
    lane_xy, lane_heading = lane_points(gt_in_image_pixels(load_tile_gt(args.gt, args.tile), args.tile))
    tree = cKDTree(lane_xy)
    along = near_lane(tree, lane_heading, mid, heading, args.radius)
    against = ~along & near_lane(tree, lane_heading, mid, heading + math.pi, args.radius)
    off = ~(along | against)
    print(f"{len(edges)} mapped edges within {args.radius:g} px of a GT lane: with its direction "
          f"{along.mean():.1%}, only against it {against.mean():.1%}, off every lane {off.mean():.1%}")


if __name__ == "__main__":
    main()
