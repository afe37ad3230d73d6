"""A small city in exactly the raw UrbanLaneGraph layout, drawn with cv2 (test helper).

Two one-lane roads (one driving up the image, one driving up-right at 45 degrees), each with a
bypass lane every 400 px that splits off to the right and merges back, so most poses see a split
ahead. Tiles of ``tiles/<split>/``:

* ``<city>_0_0_0``: the two roads (node ``pos`` in global pixels, ~13 px spacing);
* ``<city>_1_0_2000``: no nodes;
* ``<city>_2_2000_0``: a pure cycle (no start node);
* ``<city>_3_2000_2000``: an entry lane into a ring (the walk would loop forever);
* ``<city>_4_0_4000``: not a pickle.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import networkx as nx
import numpy as np

SIZE = 3000
SPACING = 13.0
LANE_RGB = (230, 230, 230)
BACKGROUND_RGB = (40, 60, 40)
LANE_WIDTH = 9  # px, RGB
DRIVABLE_WIDTH = 15  # px


def _polyline_nodes(points: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """Points every ~``spacing`` px along a polyline (first and last point kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(round(s[-1] / spacing)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _road(graph: nx.DiGraph, start, direction, length: float, side) -> list[np.ndarray]:
    """A lane from ``start`` along unit ``direction``, with bypasses on ``side``; returns polylines."""
    start, d, n = (np.asarray(v, dtype=np.float64) for v in (start, direction, side))
    main = _polyline_nodes(np.stack([start, start + length * d]))
    ids = []
    for p in main:
        ids.append(graph.number_of_nodes())
        graph.add_node(ids[-1], pos=p.copy())
    graph.add_edges_from(zip(ids[:-1], ids[1:]))
    polylines = [main]
    s_main = np.arange(len(main)) * (length / (len(main) - 1))
    for s0 in np.arange(200.0, length - 400.0, 400.0):
        i0, i1 = int(np.argmin(abs(s_main - s0))), int(np.argmin(abs(s_main - s0 - 300.0)))
        a, b = main[i0], main[i1]
        shape = np.stack([a, a + 80 * d + 60 * n, a + 220 * d + 60 * n, b])
        pts = _polyline_nodes(shape)[1:-1]
        chain = [ids[i0]]
        for p in pts:
            chain.append(graph.number_of_nodes())
            graph.add_node(chain[-1], pos=p.copy())
        chain.append(ids[i1])
        graph.add_edges_from(zip(chain[:-1], chain[1:]))
        polylines.append(np.concatenate([[a], pts, [b]]))
    return polylines


def _ring(graph: nx.DiGraph, centre, radius: float, with_entry: bool) -> list[np.ndarray]:
    angles = np.linspace(0, 2 * np.pi, int(2 * np.pi * radius / SPACING), endpoint=False)
    pts = np.asarray(centre) + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    ids = []
    for p in pts:
        ids.append(graph.number_of_nodes())
        graph.add_node(ids[-1], pos=p.copy())
    graph.add_edges_from(zip(ids, ids[1:] + ids[:1]))
    lines = [np.concatenate([pts, pts[:1]])]
    if with_entry:
        entry = _polyline_nodes(np.stack([pts[0] + [300.0, 0.0], pts[0]]))[:-1]
        chain = []
        for p in entry:
            chain.append(graph.number_of_nodes())
            graph.add_node(chain[-1], pos=p.copy())
        graph.add_edges_from(zip(chain, chain[1:] + [ids[0]]))
        lines.append(np.concatenate([entry, pts[:1]]))
    return lines


def make_city(root: Path, city: str = "testville", split: str = "eval") -> dict:
    """Draw the city under ``root/city``; return ``{"roads": DiGraph, "root": root}``."""
    city_dir = root / city
    tiles = city_dir / "tiles" / split
    tiles.mkdir(parents=True)

    roads = nx.DiGraph()
    lines = _road(roads, (1500.0, 2950.0), (0.0, -1.0), 2900.0, (1.0, 0.0))
    diag = np.array([1.0, -1.0]) / np.sqrt(2.0)
    lines += _road(roads, (250.0, 2750.0), diag, 3300.0, (diag[1] * -1, diag[0]))
    cycle, looped = nx.DiGraph(), nx.DiGraph()
    ring_lines = _ring(cycle, (2500.0, 500.0), 150.0, with_entry=False)
    ring_lines += _ring(looped, (2500.0, 2500.0), 150.0, with_entry=True)

    def draw(canvas, polylines, colour, width):
        for pts in polylines:
            cv2.polylines(canvas, [np.round(pts).astype(np.int32)], False, colour, width, cv2.LINE_AA)

    rgb = np.empty((SIZE, SIZE, 3), np.uint8)
    rgb[:] = BACKGROUND_RGB
    draw(rgb, lines + ring_lines, LANE_RGB, LANE_WIDTH)
    centerlines = np.zeros((SIZE, SIZE), np.uint8)
    draw(centerlines, lines + ring_lines, 255, 1)
    drivable = np.zeros((SIZE, SIZE), np.uint8)
    cv2.rectangle(drivable, (1700, 2600), (1900, 2800), 255, -1)  # a parking lot
    draw(drivable, lines + ring_lines, 128, DRIVABLE_WIDTH)
    direction = np.zeros((SIZE, SIZE, 3), np.uint8)
    intersections = np.zeros((SIZE, SIZE), np.uint8)

    cv2.imwrite(str(city_dir / f"{city}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(city_dir / f"{city}_centerlines.png"), centerlines)
    cv2.imwrite(str(city_dir / f"{city}_drivable.png"), drivable)
    cv2.imwrite(str(city_dir / f"{city}_direction.png"), direction)
    cv2.imwrite(str(city_dir / f"{city}_intersections.png"), intersections)

    for name, graph in [(f"{city}_0_0_0", roads), (f"{city}_1_0_2000", nx.DiGraph()),
                        (f"{city}_2_2000_0", cycle), (f"{city}_3_2000_2000", looped)]:
        (tiles / f"{name}.gpickle").write_bytes(pickle.dumps(graph, protocol=4))
    (tiles / f"{city}_4_0_4000.gpickle").write_bytes(b"this is not a pickle")
    return {"roads": roads, "rgb": rgb, "root": root, "city": city, "split": split}
