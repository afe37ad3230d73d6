"""Big images in tiles: the plan, windowed reading, the stitch (continuity across core borders),
resume after a kill, and bounded memory on a large image."""

import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import time

import cv2
import networkx as nx
import numpy as np
import pytest

from algt.graph.io import load_graph_pickle
from algt.mapping import MapConfig, OracleDriver
from algt.mapping.io import load_aerial_image
from algt.mapping.tiling import TILES_DIR, TileGraph, map_tiled, model_size, open_windowed, plan_tiles, stitch_tiles
from helpers_tiles import lanes_gt, write_lanes_world

WIDTH, HEIGHT, TILE = 768, 384, 384  # two tiles side by side, core border at x = 384


def test_plan_cores_partition_the_image_and_windows_overlap_by_the_context_radius():
    plan = plan_tiles(1000, 700, 300, 256)
    assert plan.grid == (4, 3) and len(plan.tiles) == 12
    hits = np.zeros((700, 1000), dtype=int)
    for t in plan.tiles:
        x0, y0, x1, y1 = t.core
        hits[y0:y1, x0:x1] += 1
        assert t.window == (max(x0 - 256, 0), max(y0 - 256, 0), min(x1 + 256, 1000), min(y1 + 256, 700))
        assert x1 - x0 <= 300 and y1 - y0 <= 300
    assert (hits == 1).all()  # every pixel in exactly one core
    t = plan.tiles[5]
    x0, y0, x1, y1 = t.core
    points = np.array([[x0, y0], [x1 - 0.01, y1 - 0.01], [x1, y0], [-5.0, 2000.0]])
    assert plan.owner(points).tolist() == [5, 5, 6, 8]  # outside the image: the nearest border tile
    with pytest.raises(ValueError, match="tile-size"):
        plan_tiles(1000, 700, 100)


def test_windows_read_exactly_the_pixels_of_the_whole_image(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (300, 420, 3), dtype=np.uint8)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 3)  # smooth, so resampled windows can be compared
    path = tmp_path / "a.tif"
    with rasterio.open(path, "w", driver="GTiff", width=420, height=300, count=3, dtype="uint8",
                       crs="EPSG:32617", transform=from_origin(0, 0, 0.15, 0.15), tiled=True,
                       blockxsize=64, blockysize=64) as dst:
        dst.write(np.moveaxis(rgb, -1, 0))
    with open_windowed(path) as image:
        assert (image.width, image.height) == (420, 300) and image.info.crs == "EPSG:32617"
        assert np.array_equal(image.read((37, 11, 250, 290)), rgb[11:290, 37:250])
        with pytest.raises(ValueError, match="not inside"):
            image.read((0, 0, 421, 10))
    # a coarser GeoTIFF (0.3 m/px) is resampled per window: windows agree with each other and with
    # the whole image resampled at once (OpenCV), to within interpolation rounding
    coarse = tmp_path / "coarse.tif"
    with rasterio.open(coarse, "w", driver="GTiff", width=420, height=300, count=3, dtype="uint8",
                       crs="EPSG:32617", transform=from_origin(0, 0, 0.3, 0.3)) as dst:
        dst.write(np.moveaxis(rgb, -1, 0))
    whole = load_aerial_image(coarse).rgb.astype(int)
    assert model_size(coarse) == (840, 600) == whole.shape[1::-1]
    with open_windowed(coarse) as image:
        left, right = image.read((0, 0, 500, 600)).astype(int), image.read((300, 0, 840, 600)).astype(int)
    assert np.abs(left[:, 300:] - right[:, :200]).max() <= 1
    assert np.abs(left[2:-2, 2:-2] - whole[2:-2, 2:498]).mean() < 1.0
    png = tmp_path / "b.png"
    cv2.imwrite(str(png), rgb[..., ::-1])
    assert model_size(png, gsd=0.075) == (210, 150)
    with open_windowed(png) as image:
        assert np.array_equal(image.read((5, 6, 100, 80)), rgb[6:80, 5:100])


def _lane_tile_graph(plan, t, lanes, phase):
    """A lane chain every 13 px as one tile would map it: only inside its window, its nodes at
    its own arc-length phase and 0.8 px off the lane (two tiles never agree exactly)."""
    pos, edges = [], []
    x0, y0, x1, y1 = plan.tiles[t].window
    for a, b in lanes:
        a, b = np.asarray(a, float), np.asarray(b, float)
        d = (b - a) / np.hypot(*(b - a))
        normal = np.array([-d[1], d[0]])
        previous = None
        for s in np.arange(phase, np.hypot(*(b - a)), 13.0):
            p = a + s * d + 0.8 * (1 if t % 2 else -1) * normal
            if not (x0 <= p[0] < x1 and y0 <= p[1] < y1):
                previous = None
                continue
            pos.append(p)
            if previous is not None:
                edges.append((previous, len(pos) - 1))
            previous = len(pos) - 1
    return TileGraph(np.array(pos).reshape(-1, 2), np.array(edges, dtype=np.int64).reshape(-1, 2))


def test_stitch_joins_each_lane_once_across_core_borders_and_corners():
    plan = plan_tiles(1024, 1024, 512, 256)  # 2 x 2 tiles, core borders x = 512 and y = 512
    lanes = [((10, 300), (1014, 300)),  # eastbound across x = 512
             ((1014, 323), (10, 323)),  # westbound, one lane width over
             ((700, 10), (700, 1014)),  # southbound across y = 512
             ((20, 20), (1004, 1004))]  # diagonal through the corner of all four cores
    tiles = [_lane_tile_graph(plan, t, lanes, phase=3.0 * t) for t in range(4)]
    graph, stats = stitch_tiles(plan, tiles)
    assert stats.unmatched == 0 and stats.exits == stats.joined > 0
    components = list(nx.weakly_connected_components(graph))
    assert len(components) == len(lanes)  # no gap: one piece per lane
    for nodes in components:
        chain = graph.subgraph(nodes)
        assert max(d for _, d in chain.in_degree()) == 1 and max(d for _, d in chain.out_degree()) == 1
        order = list(nx.topological_sort(chain))  # no duplicate: one simple path start to end
        xy = np.array([graph.nodes[n]["pos"] for n in order])
        steps = np.hypot(*np.diff(xy, axis=0).T)
        assert steps.min() > 3 and steps.max() < 20
        start = min(lanes, key=lambda lane: np.hypot(*(xy[0] - lane[0])))
        assert np.hypot(*(xy[0] - start[0])) < 20 and np.hypot(*(xy[-1] - np.asarray(start[1]))) < 20


def test_stitch_keeps_a_lane_past_the_border_where_the_neighbour_missed_it():
    plan = plan_tiles(1024, 512, 512, 256)  # core border x = 512; tile 0's window reaches x = 768
    both = [((10, 100), (1014, 100))]
    only_left = [((10, 300), (1014, 300)), ((1014, 400), (10, 400))]  # tile 1 did not map these two lanes
    tiles = [_lane_tile_graph(plan, 0, both + only_left, 0.0), _lane_tile_graph(plan, 1, both, 5.0)]
    graph, stats = stitch_tiles(plan, tiles)
    assert stats.unmatched == 1 and stats.filled > 0  # the eastbound one, filled; the westbound enters
    pieces = sorted((sorted(graph.nodes[n]["pos"][0] for n in c), graph.nodes[min(c)]["pos"][1])
                    for c in nx.weakly_connected_components(graph))
    assert len(pieces) == 3  # each lane in one piece: no gap at x = 512
    (xs_both, _), (xs_east, _), (xs_west, _) = sorted(pieces, key=lambda piece: piece[1])
    assert xs_both[0] < 20 and xs_both[-1] > 1000  # mapped on both sides: joined
    assert xs_east[0] < 20 and 750 < xs_east[-1] < 768  # tile 0's lane kept to its window's end
    assert xs_west[0] < 20 and 750 < xs_west[-1] < 768  # entering tile 0: kept from its window's edge on
    steps = [np.hypot(*(graph.nodes[u]["pos"] - graph.nodes[v]["pos"])) for u, v in graph.edges]
    assert max(steps) < 20 and all(d <= 1 for _, d in graph.out_degree()) and all(d <= 1 for _, d in graph.in_degree())


@pytest.fixture(scope="module")
def lanes_world(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiles")
    image, gt_path = write_lanes_world(root, WIDTH, HEIGHT)
    return root, image, load_graph_pickle(gt_path)


CONFIG = MapConfig(seeding="grid", seed_headings=4)  # four headings find these lanes (faster)


@pytest.fixture(scope="module")
def tiled(lanes_world):
    root, image, gt = lanes_world
    summary = map_tiled(image, root / "fresh", OracleDriver(gt), config=CONFIG, tile_size=TILE, progress=False)
    return summary, _stitched(root / "fresh")


def _stitched(out_dir) -> nx.DiGraph:
    from algt.graph.io import load_benchmark_pickle

    return load_benchmark_pickle(out_dir / "full_lgp.pickle")["map"]["eval"]["map_0_0_0"]


def _border_crossings(graph, x_border):
    """``(y, direction)`` where the edges of ``graph`` cross the vertical line ``x = x_border``."""
    out = []
    for u, v in graph.edges:
        p, q = np.asarray(graph.nodes[u]["pos"]), np.asarray(graph.nodes[v]["pos"])
        if (p[0] < x_border) != (q[0] < x_border):
            t = (x_border - p[0]) / (q[0] - p[0])
            out.append((p[1] + t * (q[1] - p[1]), np.sign(q[0] - p[0])))
    return out


def test_tiled_oracle_map_runs_on_across_the_tile_border_without_gap_or_duplicate(lanes_world, tiled):
    _, _, gt = lanes_world
    summary, graph = tiled
    assert summary["tiling"]["grid"] == [2, 1] and summary["complete"]
    assert summary["tiling"]["stitch"]["unmatched"] == 0
    expected = sorted(_border_crossings(gt, TILE))
    found = sorted(_border_crossings(graph, TILE))
    assert len(expected) == 4  # eastbound, westbound, diagonal, arc
    assert len(found) == len(expected)  # every lane crosses once: no gap, no duplicate
    for (y_gt, d_gt), (y, d) in zip(expected, found):
        assert abs(y - y_gt) < 4 and d == d_gt
    # no lane ends at the border: the starts and ends of the stitched lanes are the GT's lane ends
    ends = np.array([gt.nodes[n]["pos"] for n in gt if gt.in_degree(n) == 0 or gt.out_degree(n) == 0])
    for n in graph:
        if graph.in_degree(n) == 0 or graph.out_degree(n) == 0:
            p = np.asarray(graph.nodes[n]["pos"])
            assert abs(p[0] - TILE) > 40 or np.hypot(*(ends - p).T).min() < 40, f"a lane ends at the border: {p}"
    # the stitched lanes lie on the GT lanes and cover most of them (map_array on the whole image:
    # 1.00 on the GT, 0.65 covered on 2026-12-21; the lane ends at the image margin are not mapped)
    gt_xy = np.array([gt.nodes[n]["pos"] for n in gt])
    xy = np.array([graph.nodes[n]["pos"] for n in graph])
    from scipy.spatial import cKDTree

    assert (cKDTree(gt_xy).query(xy)[0] < 6).mean() > 0.97
    assert (cKDTree(xy).query(gt_xy)[0] < 10).mean() > 0.75


# the resume test compares two runs, not their quality: a small overlap keeps it fast
RESUME = {"config": MapConfig(seeding="grid", seed_headings=4), "tile_size": 256, "overlap": 64,
          "progress": False}


def _map_in_child(image, out_dir, gt):
    map_tiled(image, out_dir, OracleDriver(gt), **RESUME)


def test_resume_after_a_kill_gives_the_graph_of_an_uninterrupted_run(lanes_world, tmp_path):
    root, image, gt = lanes_world
    # 3 x 2 tiles: time to kill between the first and the last
    reference = map_tiled(image, tmp_path / "fresh", OracleDriver(gt), **RESUME)
    out = tmp_path / "killed"
    child = multiprocessing.get_context("fork").Process(target=_map_in_child, args=(image, out, gt))
    child.start()
    deadline = time.time() + 120
    while not list((out / TILES_DIR).glob("tile-*.pkl")) and time.time() < deadline and child.is_alive():
        time.sleep(0.02)
    os.kill(child.pid, signal.SIGKILL)
    child.join()
    written = len(list((out / TILES_DIR).glob("tile-*.pkl")))
    assert not (out / "summary.json").exists() and 1 <= written < reference["tiling"]["tiles"]
    resumed = map_tiled(image, out, OracleDriver(gt), **RESUME)
    assert resumed["tiling"]["tiles_resumed"] == written and resumed["resumed"]
    a, b = _stitched(tmp_path / "fresh"), _stitched(out)
    assert list(a.nodes) == list(b.nodes) and sorted(a.edges) == sorted(b.edges)
    assert all(np.array_equal(a.nodes[n]["pos"], b.nodes[n]["pos"]) for n in a) and a.number_of_nodes() > 50
    with pytest.raises(ValueError, match="other inputs or settings"):  # another run's tiles are not mixed in
        map_tiled(image, out, OracleDriver(gt), **{**RESUME, "overlap": 96})


_MEMORY_CHILD = r"""
import json, resource, sys
import numpy as np
from algt.graph.io import load_graph_pickle
from algt.mapping import MapConfig, OracleDriver
from algt.mapping.io import load_aerial_image
from algt.mapping.tiling import map_tiled
image, gt, out, budget_mb = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
driver = OracleDriver(load_graph_pickle(gt))
vm = int(open("/proc/self/status").read().split("VmSize:")[1].split()[0]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + int(budget_mb * 2**20),) * 2)
config = MapConfig(seeding="grid", seed_headings=4)
summary = map_tiled(image, out, driver, config=config, tile_size=1024, progress=False)
result = {"tiles": summary["tiling"]["tiles"], "nodes": summary["nodes"]}
try:
    load_aerial_image(image)  # the whole image: must not fit in the same budget
    result["whole_image"] = "loaded"
except MemoryError:
    result["whole_image"] = "MemoryError"
print(json.dumps(result))
"""


def test_memory_stays_bounded_on_an_image_that_does_not_fit_the_budget(tmp_path):
    # 16000 px: 768 MB of RGB; the budget above the imports is 600 MB of address space, twice what
    # the engine takes on one 1536 px window (300 MB on 2026-12-21: its lane field)
    side = 16000
    # lanes in a 600 px square across the windows of 2 x 2 tiles (the oracle has nothing to map elsewhere)
    image, gt = write_lanes_world(tmp_path, side, side, sparse=True, lanes_box=(9800, 2800, 600, 600))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "2", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", _MEMORY_CHILD, str(image), str(gt), str(tmp_path / "out"), "600"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["tiles"] == 256 and result["nodes"] > 150  # mapped, the lanes across four tiles
    assert result["whole_image"] == "MemoryError"  # the budget is real: the image itself does not fit
