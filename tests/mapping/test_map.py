"""``algt map``: global graph merging, the driving pipeline (oracle and model), resume, bad input."""

import json
import math
import pickle

import cv2
import networkx as nx
import numpy as np
import pytest
import torch

from algt.checkpoint import save_checkpoint
from algt.cli import main
from algt.config import load_config
from algt.data.synthetic.full import ANNOTATIONS_FILE, read_manifest, write_full_tiles
from algt.graph.io import load_benchmark_pickle
from algt.mapping import MapConfig, OracleDriver, map_image
from algt.mapping.drive import MapRun
from algt.mapping.graph import GlobalGraph
from algt.mapping.gt import gt_in_image_pixels, load_tile_gt
from algt.mapping.io import load_aerial_image
from algt.metrics import graph_arrays
from algt.metrics.full import evaluate_full_arrays
from helpers_engine import TINY_MODEL
from helpers_graphs import path_graph




def test_global_graph_fuses_within_radius_and_keeps_direction():
    g = GlobalGraph(merge_radius=6.0)
    g.merge(path_graph([(0, 0), (13, 0), (26, 0)]))
    mapping = g.merge(path_graph([(13, 2), (26, 2), (39, 2)]))  # overlaps the first path's end
    assert g.num_nodes == 4
    assert np.allclose(g.positions()[1], [13, 1]) and np.allclose(g.positions()[2], [26, 1])
    assert sorted(g.edges) == [(0, 1), (1, 2), (2, 3)] and mapping[0] == 1
    assert g.leaves() == [3]
    g.merge(path_graph([(50, 0), (50, 0.5)]))  # a node never fuses with another of the same merge
    assert g.num_nodes == 6
    assert g.covered(13, 0, 0.0, 8.0, 0.5) and not g.covered(13, 0, math.pi, 8.0, 0.5)
    end = GlobalGraph(merge_radius=6.0)
    end.merge(path_graph([(0, 0), (13, 0)]))  # at its leaf the lane is mapped only behind the pose: go on
    assert not end.covered(13, 0, 0.0, 16.0, 0.5) and end.covered(-2, 0, 0.0, 16.0, 0.5)
    crossing = g.merge(path_graph([(13, -13), (13, 1), (13, 15)]))  # crosses node 1 at 90 degrees
    assert crossing[1] != 1 and g.num_nodes == 9  # lanes crossing in a junction stay apart
    h = GlobalGraph.from_state(pickle.loads(pickle.dumps(g.state())))
    assert sorted(h.edges) == sorted(g.edges) and np.allclose(h.positions(), g.positions())


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    out = write_full_tiles(tmp_path_factory.mktemp("full"), tiles=1, seed=0, size=512, progress=False)
    entry = read_manifest(out)[0]
    return out, entry


def test_oracle_maps_a_tile_and_writes_every_output(tile, tmp_path):
    root, entry = tile
    gt_city = load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"])
    driver = OracleDriver(gt_in_image_pixels(gt_city, entry["tile_id"]))
    summary = map_image(root / entry["image"], tmp_path / "map", driver)
    assert summary["tile_id"] == entry["tile_id"] and summary["complete"] and summary["poses_driven"] > 20
    pred = load_benchmark_pickle(tmp_path / "map" / "full_lgp.pickle")[entry["city"]]["eval"][entry["tile_id"]]
    assert pred.number_of_nodes() == summary["nodes"] > 100
    metrics = evaluate_full_arrays(graph_arrays(gt_city), graph_arrays(pred), entry["tile_id"])
    assert metrics["geo_precision"] > 0.97 and metrics["geo_recall"] > 0.4  # the oracle: GT lanes only
    assert summary["outputs"]["geopackage"] == "graph.gpkg" and (tmp_path / "map" / "graph.gpkg").is_file()
    assert not (tmp_path / "map" / "graph.geojson").exists()  # a plain PNG is no place on Earth (test_geodata.py)
    overlay = cv2.imread(str(tmp_path / "map" / "overlay.png"))
    assert overlay.shape == (512, 512, 3)
    assert json.loads((tmp_path / "map" / "summary.json").read_text())["nodes"] == summary["nodes"]


def test_border_seeds_face_inwards_and_map_the_lanes_entering_the_image(tile):
    """seed_poses(border=True): poses every spacing px along each side, margin px in, facing in
    (and 45 degrees to either side); the oracle's map then holds the lanes near the border (without
    them a lane entering the image is seen only from its first grid pose on, margin + spacing / 2
    px in): 0.54 of the GT lane within 48 px of the border without, 0.93 with."""
    from algt.mapping.drive import seed_poses
    from algt.mapping.gt import lane_points

    grid = seed_poses(512, 400, 96, 8, 8)
    both = seed_poses(512, 400, 96, 8, 8, border=True)
    assert both[:len(grid)] == grid and len(both) - len(grid) == 3 * (2 * 5 + 2 * 4)
    for x, y, h in both[len(grid):]:
        sides = np.array([x, y, 511 - x, 399 - y])  # px to the left, top, right, bottom border
        ahead = np.array([x, y]) + 50 * np.array([math.cos(h), math.sin(h)])
        moved = np.array([ahead[0], ahead[1], 511 - ahead[0], 399 - ahead[1]])
        side = int(np.argmin(sides))
        assert sides[side] == 8 and (np.isclose(moved[side], 58) or np.isclose(moved[side], 8 + 50 / math.sqrt(2)))
    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    image = load_aerial_image(root / entry["image"]).rgb
    xy, _ = lane_points(gt, 2.0)
    near_border = xy[(np.minimum(xy, 511 - xy).min(axis=1) < 48) & (xy >= 0).all(axis=1) & (xy < 512).all(axis=1)]
    assert len(near_border) > 50
    found = {}
    for border in (False, True):
        graph = MapRun(image, OracleDriver(gt), MapConfig(border_seeds=border, seeding="grid", aggregation="field"))
        graph.run()
        lanes = graph.lane_graph()
        mapped, _ = lane_points(lanes, 2.0)
        dist = np.min(np.hypot(*(near_border[:, None, :] - mapped[None, :, :]).transpose(2, 0, 1)), axis=1)
        found[border] = float(np.mean(dist < 8.0))
    assert found[True] > found[False] + 0.2 and found[True] > 0.85, found


def test_upstream_poses_start_behind_unjoined_lane_starts_and_stop_at_the_margin():
    """MapRun._upstream: a merged start that no mapped lane leads into gets a pose upstream_step px
    behind it along its lane, moved up to the image margin near the border, none when less than a
    quarter step is left or the start is joined already."""
    image = np.zeros((200, 300, 3), dtype=np.uint8)
    run = MapRun(image, OracleDriver(path_graph([(0, 0), (1, 0)])),
                 MapConfig(seeding="grid", upstream_step=64.0, margin=8))
    far, near, edge = (run.graph.merge(path_graph([(x, y), (x + 13, y), (x + 26, y)]))[0]
                       for x, y in ((150.0, 40.0), (40.0, 80.0), (20.0, 120.0)))
    poses = run._upstream([far, near, edge])
    assert np.allclose(poses, [(86, 40, 0), (8, 80, 0)])  # 64 px back; 40 - 8 = 32 px back; edge: 12 < 16 px
    joined = run.graph.merge(path_graph([(110, 160), (123, 160)]))[0]
    run.graph.merge(path_graph([(84, 160), (97, 160), (110, 160)]))  # a lane now leads into it
    assert run._upstream([joined]) == []
    up = MapRun(np.zeros((300, 300, 3), dtype=np.uint8), OracleDriver(path_graph([(0, 0), (1, 0)])),
                MapConfig(seeding="grid", upstream_step=64.0))
    slanted = up.graph.merge(path_graph([(150, 150), (150 + 9.19, 150 - 9.19)]))[0]  # heading -45 degrees
    (x, y, h), = up._upstream([slanted])
    assert np.isclose(h, -math.pi / 4) and np.allclose([x, y], [150 - 64 / math.sqrt(2), 150 + 64 / math.sqrt(2)])


def test_upstream_poses_map_the_lanes_entering_the_image(tile):
    """With upstream_step the oracle, seeded only on the grid (no border poses), maps the lanes near
    the border that a lane entering the image hides from the grid: 0.54 of the GT lane within
    48 px of the border without, 0.87 with 64 px steps."""
    from algt.mapping.gt import lane_points

    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    image = load_aerial_image(root / entry["image"]).rgb
    xy, _ = lane_points(gt, 2.0)
    near_border = xy[(np.minimum(xy, 511 - xy).min(axis=1) < 48) & (xy >= 0).all(axis=1) & (xy < 512).all(axis=1)]
    found = {}
    for step in (0.0, 64.0):
        run = MapRun(image, OracleDriver(gt), MapConfig(border_seeds=False, seeding="grid", aggregation="field",
                                                        upstream_step=step))
        run.run()
        mapped, _ = lane_points(run.lane_graph(), 2.0)
        dist = np.min(np.hypot(*(near_border[:, None, :] - mapped[None, :, :]).transpose(2, 0, 1)), axis=1)
        found[step] = float(np.mean(dist < 8.0))
    assert found[64.0] > found[0.0] + 0.2 and found[64.0] > 0.8, found


def _lanes(*ys, x0=10.0, x1=290.0, step=13.0):
    """Straight lanes heading +x at the heights ``ys``, nodes every ``step`` px (one DiGraph)."""
    g = nx.DiGraph()
    for y in ys:
        xs = np.arange(x0, x1, step)
        first = g.number_of_nodes()
        g = nx.disjoint_union(g, path_graph([(x, y) for x in xs]))
        assert g.number_of_nodes() == first + len(xs)
    return g


def test_lateral_poses_lie_a_lane_width_beside_the_mapped_lanes_where_none_is_mapped():
    """MapRun._lateral: poses lateral_offset px to either side of each mapped lane, lateral_spacing
    px apart along it, facing its way; none within half the offset of a mapped lane, none outside
    the margin, none where a pose was driven."""
    run = MapRun(np.zeros((200, 300, 3), dtype=np.uint8), OracleDriver(path_graph([(0, 0), (1, 0)])),
                 MapConfig(seeding="grid", lateral_offset=22.0, lateral_spacing=48.0, margin=8))
    for y in (14.0, 100.0, 128.0):  # 14: its outer side is off the image; 100 and 128: 6 px between their sides
        run.graph.merge(path_graph([(x, y) for x in np.arange(20.0, 281.0, 13.0)]))
    run._mark_driven((68.0, 150.0, 0.0))
    poses = run._lateral()
    by_y = {}
    for x, y, h in poses:
        assert h == pytest.approx(0.0) and 20 <= x <= 280
        by_y.setdefault(round(y, 6), []).append(x)
    assert sorted(by_y) == [36.0, 78.0, 150.0]  # 14 + 22; 100 - 22; 128 + 22 (122 and 106 lie 6 px from a lane)
    for y, xs in by_y.items():
        gaps = np.diff(sorted(xs))
        assert np.allclose(gaps[gaps < 60], 48.0) and len(xs) >= 4, (y, xs)
    assert not any(abs(x - 68.0) < 12 for x in by_y[150.0])  # driven there already


@pytest.mark.parametrize("passes, mapped", [(0, [100]), (1, [100, 122]), (2, [100, 122, 144])])
def test_lateral_passes_map_the_inner_lanes_of_a_wide_road(passes, mapped):
    """Driven from one pose on the outer of three lanes one way (22 px apart), the oracle maps that
    lane alone; each lateral pass adds the next lane over."""
    gt = _lanes(100.0, 122.0, 144.0)
    run = MapRun(np.zeros((300, 300, 3), dtype=np.uint8), OracleDriver(gt),
                 MapConfig(seeding="grid", lateral_offset=22.0 if passes else 0.0, lateral_passes=max(passes, 1)))
    run.queue = [(20.0, 100.0, 0.0)]
    run.run()
    ys = np.array([p[1] for _, p in run.lane_graph().nodes(data="pos")])
    assert sorted({int(round(y)) for y in ys}) == mapped
    assert run.done


def test_resume_in_a_lateral_pass_gives_the_uninterrupted_graph(tmp_path):
    gt = _lanes(100.0, 122.0, 144.0)
    image = np.zeros((300, 300, 3), dtype=np.uint8)
    config = MapConfig(seeding="grid", lateral_offset=22.0, batch_size=2, checkpoint_every=1)

    def seeded(state=None):
        run = MapRun(image, OracleDriver(gt), config, state, {"image": "x"})
        if not run.resumed:
            run.queue = [(20.0, 100.0, 0.0)]
        return run
    full = seeded()
    full.run()

    class Killed(Exception):
        pass

    def kill_in_the_second_pass(done, queued):
        if run.lateral_done == 2:
            raise Killed
    state = tmp_path / "state.pkl"
    run = seeded(state)
    with pytest.raises(Killed):
        run.run(kill_in_the_second_pass)
    resumed = seeded(state)
    assert resumed.resumed and resumed.lateral_done == 2 and 0 < len(resumed.driven) < len(full.driven)
    resumed.run()
    assert len(resumed.driven) == len(full.driven) and sorted(resumed.graph.edges) == sorted(full.graph.edges)
    assert np.allclose(resumed.graph.positions(), full.graph.positions())


# while the candidates vote (200 grid + 60 border poses: the oracle's default), while driving
@pytest.mark.parametrize("kill_at", [40, 300])
def test_resume_after_kill_gives_the_uninterrupted_graph(tile, tmp_path, kill_at):
    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    image = load_aerial_image(root / entry["image"]).rgb
    config = MapConfig(batch_size=8, checkpoint_every=1)
    full = MapRun(image, OracleDriver(gt), config)
    full.run()

    class Killed(Exception):
        pass

    def kill_after(done, queued):  # done: poses voted + driven
        if done >= kill_at:
            raise Killed
    state = tmp_path / "state.pkl"
    with pytest.raises(Killed):
        MapRun(image, OracleDriver(gt), config, state, {"image": "x"}).run(kill_after)
    saved = pickle.loads(state.read_bytes())
    resumed = MapRun(image, OracleDriver(gt), config, state, {"image": "x"})
    assert resumed.resumed and [list(p) for p in resumed.queue] == saved["queue"]
    if kill_at < full.voted:
        assert 0 < resumed.voted < full.voted and resumed.candidates and not resumed.driven
    else:
        assert resumed.voted == full.voted and 0 < len(resumed.driven) < len(full.driven) and resumed.queue
        assert resumed.graph.num_nodes == len(saved["graph"]["count"]) > 0
    resumed.run()
    assert len(resumed.driven) == len(full.driven)
    assert sorted(resumed.graph.edges) == sorted(full.graph.edges)
    assert np.allclose(resumed.graph.positions(), full.graph.positions())
    with pytest.raises(ValueError, match="other inputs or settings"):
        MapRun(image, OracleDriver(gt), config, state, {"image": "y"})


def test_a_state_from_before_a_setting_existed_resumes_as_its_default(tile, tmp_path):
    """A map state written before a MapConfig (or tracer) setting was added lacks it: it resumes
    as that setting's default, and a different value is still a different run."""
    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    image = load_aerial_image(root / entry["image"]).rgb
    state = tmp_path / "state.pkl"
    MapRun(image, OracleDriver(gt), MapConfig(max_poses=16), state, {"image": "x"}).run()
    saved = pickle.loads(state.read_bytes())
    del saved["config"]["upstream_step"], saved["config"]["trace"]["max_lane_steps"], saved["lateral_done"]
    state.write_bytes(pickle.dumps(saved))
    resumed = MapRun(image, OracleDriver(gt), MapConfig(max_poses=16), state, {"image": "x"})
    assert resumed.resumed and len(resumed.driven) == 16
    with pytest.raises(ValueError, match="other inputs or settings"):
        MapRun(image, OracleDriver(gt), MapConfig(max_poses=16, upstream_step=32.0), state, {"image": "x"})


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from algt import models

    torch.set_num_threads(1)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])
    model = models.build_model(dict(cfg["model"]))
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint-last.pt"
    save_checkpoint(path, model=model, optimizer=None, scheduler=None, step=0, config=cfg)
    return path


def test_a_model_with_lane_masks_gives_them_to_the_map(tmp_path):
    """The driver passes the model's context-lane probabilities on, over the model's view; a
    consensus run stitches them into the support and gates on them (threshold 0: not at all)."""
    from algt import models
    from algt.mapping import ModelDriver

    torch.manual_seed(0)
    cfg = load_config(None, TINY_MODEL + ["model.mask_head=true", "postprocess.p_min=0.0"])
    model = models.build_model(dict(cfg["model"])).eval()
    plain = models.build_model(dict(load_config(None, TINY_MODEL)["model"])).eval()
    postprocess = models.build_postprocess({"model": dict(cfg["model"]), "postprocess": dict(cfg["postprocess"])})
    contexts = np.random.default_rng(0).integers(0, 255, (2, 512, 512, 3), dtype=np.uint8)
    assert "lane_prob" not in ModelDriver(plain, postprocess, torch.device("cpu")).predict(contexts, [(0.0, 0.0, 0.0)] * 2)[0].graph
    driver = ModelDriver(model, postprocess, torch.device("cpu"))
    contexts = np.random.default_rng(0).integers(0, 255, (2, 512, 512, 3), dtype=np.uint8)
    graphs = driver.predict(contexts, [(300.0, 300.0, 0.0)] * 2)
    prob = graphs[0].graph["lane_prob"]
    assert prob.ndim == 2 and prob.shape[0] == prob.shape[1] and 0 <= prob.min() <= prob.max() <= 1
    assert graphs[0].graph["lane_extent"] == (model.input_crop or 512)
    image = np.random.default_rng(1).integers(0, 255, (320, 320, 3), dtype=np.uint8)
    kept = {}
    for lane_min in (0.0, 1.0):  # 1: no probability reaches it, so nothing is seeded
        run = MapRun(image, driver, MapConfig(seed_spacing=160, seed_min_support=0.0, keep_min_support=0.0,
                                              leaf_min_support=0.0, max_poses=4, lane_min_prob=lane_min))
        run.run()
        assert run.support.has_lanes
        kept[lane_min] = len(run.seeds)
    assert kept[0.0] > 0 and kept[1.0] == 0


def test_cli_with_an_untrained_model_and_gsd(tile, checkpoint, tmp_path, capsys):
    """Plumbing: an untrained model drives (its graphs are noise), every output is written,
    metrics against --gt are printed; a 0.3 m/px image is upsampled to the model's 0.15."""
    root, entry = tile
    out = tmp_path / "m"
    assert main(["map", str(root / entry["image"]), "--checkpoint", str(checkpoint), "--out", str(out),
                 "--max-poses", "24", "--seeding", "grid", "--gt", str(root / ANNOTATIONS_FILE), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "GEO Precision" in printed and "APLS (all edges)" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["poses_driven"] == 24 and summary["driver"] == "model" and "full_lgp_metrics" in summary
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(root / entry["image"])), (256, 256)))
    assert main(["map", str(small), "--checkpoint", str(checkpoint), "--out", str(tmp_path / "s"),
                 "--gsd", "0.3", "--max-poses", "8", "--no-progress"]) == 0
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["model_size_px"] == [512, 512] and summary["tile_id"] == "map_0_0_0"
    # a model's default: consensus of a 5 x 5 grid of 8 headings, no border poses (ModelDriver.default_border_seeds)
    assert summary["seeding"] == "consensus" and summary["candidates_voted"] == 5 * 5 * 8
    assert summary["lane_masks"] is False  # this model predicts no lane masks
    assert summary["config"]["merge_radius"] == 10.0  # a model's predictions fuse wider than the oracle's


def test_the_merge_radius_defaults_to_the_drivers_and_an_explicit_one_wins(tile):
    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    image = load_aerial_image(root / entry["image"]).rgb

    class WideDriver(OracleDriver):
        default_merge_radius = 9.0

    assert MapRun(image, OracleDriver(gt)).graph.merge_radius == 6.0
    run = MapRun(image, WideDriver(gt))
    assert run.config.merge_radius == run.graph.merge_radius == 9.0
    assert MapRun(image, WideDriver(gt), MapConfig(merge_radius=4.0)).graph.merge_radius == 4.0
    with pytest.raises(ValueError, match="merge_radius must be > 0"):
        MapConfig(merge_radius=0.0)


def test_bad_input_gets_a_clear_error(tile, checkpoint, tmp_path, capsys):
    root, entry = tile
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    assert main(["map", str(text), "--checkpoint", str(checkpoint), "--out", str(tmp_path / "a")]) == 2
    assert "notes.png: not a readable image" in capsys.readouterr().err
    image = str(root / entry["image"])
    assert main(["map", image, "--checkpoint", str(checkpoint), "--out", str(tmp_path / "b"),
                 "--tile-id", "austin_tile"]) == 2
    assert "austin_tile" in capsys.readouterr().err
    assert main(["map", image, "--oracle", "--out", str(tmp_path / "c")]) == 2
    assert "--oracle needs --gt" in capsys.readouterr().err
    no_pos = nx.DiGraph()
    no_pos.add_edge(0, 1)
    bad_gt = tmp_path / "gt.gpickle"
    bad_gt.write_bytes(pickle.dumps(no_pos))
    assert main(["map", image, "--oracle", "--gt", str(bad_gt), "--out", str(tmp_path / "d")]) == 2
    assert "no 'pos'" in capsys.readouterr().err
    assert main(["map", image, "--checkpoint", str(checkpoint), "--out", str(tmp_path / "e"), "--gsd", "-1"]) == 2
    assert "--gsd must be a positive" in capsys.readouterr().err
    assert main(["map", image, "--checkpoint", str(checkpoint), "--out", str(tmp_path / "f"), "--merge-radius", "0"]) == 2
    assert "merge_radius must be > 0" in capsys.readouterr().err


def test_crs_coordinates_of_a_georeferenced_image():
    """The CRS path: model px -> source px (the inverse of the resize, pixel centres) -> affine
    transform of pixel corners."""
    from algt.mapping.geodata import crs_coordinates
    from algt.mapping.io import AerialImage

    image = AerialImage(np.zeros((10, 10, 3), np.uint8), scale=2.0, source_size=(5, 5),
                        transform=(0.3, 0.0, 500000.0, 0.0, -0.3, 4000000.0), crs="EPSG:32617")
    # model px at 0.15 m/px = source px x 2
    (x0, y0), (x1, y1) = crs_coordinates(image, np.array([(2.0, 4.0), (6.0, 4.0)]))
    # model px 2 -> source px centre 0.75 -> corner coordinate 1.25 -> 500000 + 0.3 * 1.25
    assert (x0, y0) == pytest.approx((500000.375, 4000000.0 - 0.3 * 2.25), rel=0, abs=1e-6)
    assert (x1, y1) == pytest.approx((500000.0 + 0.3 * 3.25, 4000000.0 - 0.3 * 2.25), rel=0, abs=1e-6)


def _write_geotiff(path, width, height, transform, crs, bands=3, dtype="uint8"):
    import rasterio

    data = (np.arange(bands * height * width) % 251).astype(dtype).reshape(bands, height, width)
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=bands, dtype=dtype,
                       crs=crs, transform=transform) as dst:
        dst.write(data)
    return data


def test_geotiff_georeference_resolution_and_crs_coordinates(tmp_path):
    """A 0.3 m/px GeoTIFF (UTM) is resampled to 0.15 m/px (twice the size) and graph coordinates
    map to its CRS: the model pixel whose corner lands on source pixel corner (10, 5) maps to the
    transform of that corner."""
    from rasterio.transform import from_origin

    from algt.mapping.geodata import crs_coordinates

    path = tmp_path / "area.tif"
    data = _write_geotiff(path, 40, 30, from_origin(500000.0, 4000000.0, 0.3, 0.3), "EPSG:32617")
    image = load_aerial_image(path)
    assert image.rgb.shape == (60, 80, 3) and image.scale == pytest.approx(2.0)
    assert image.crs == "EPSG:32617" and image.transform == pytest.approx((0.3, 0, 500000.0, 0, -0.3, 4000000.0))
    # the resampled pixels come from the file's bands (not a blank or a different band order)
    assert np.array_equal(load_aerial_image(path, gsd=0.15).rgb, np.moveaxis(data, 0, -1))
    coords = crs_coordinates(image, np.array([(19.5, 9.5), (39.5, 9.5)]))
    assert np.allclose(coords, [[500003.0, 3999998.5], [500006.0, 3999998.5]], rtol=0, atol=1e-6)


def test_geotiff_units_and_refusals(tmp_path):
    from rasterio.transform import Affine
    from rasterio.transform import from_origin

    feet = tmp_path / "feet.tif"  # NAD83 / Pennsylvania South (US survey feet), 1 ft pixels
    _write_geotiff(feet, 20, 20, from_origin(2000000.0, 300000.0, 1.0, 1.0), "EPSG:2272")
    assert load_aerial_image(feet).scale * 0.15 == pytest.approx(0.3048006, rel=1e-6)
    degrees = tmp_path / "wgs84.tif"
    _write_geotiff(degrees, 20, 20, from_origin(-80.0, 40.0, 1e-5, 1e-5), "EPSG:4326")
    with pytest.raises(ValueError, match="geographic"):
        load_aerial_image(degrees)
    assert load_aerial_image(degrees, gsd=0.3).crs == "EPSG:4326"
    rotated = tmp_path / "rotated.tif"
    _write_geotiff(rotated, 20, 20, Affine(0.2, 0.1, 500000.0, 0.1, -0.2, 4000000.0), "EPSG:32617")
    with pytest.raises(ValueError, match="rotated.tif: rotated or sheared"):
        load_aerial_image(rotated)
    grey = tmp_path / "grey.tif"
    _write_geotiff(grey, 20, 20, from_origin(500000.0, 4000000.0, 0.15, 0.15), "EPSG:32617", bands=1)
    with pytest.raises(ValueError, match="3 bands, got 1"):
        load_aerial_image(grey)
    deep = tmp_path / "deep.tif"
    _write_geotiff(deep, 20, 20, from_origin(500000.0, 4000000.0, 0.15, 0.15), "EPSG:32617", dtype="uint16")
    with pytest.raises(ValueError, match="8-bit"):
        load_aerial_image(deep)
    plain = tmp_path / "plain.tif"  # a TIFF without georeference: plain pixels, --gsd applies
    cv2.imwrite(str(plain), np.zeros((12, 16, 3), np.uint8))
    image = load_aerial_image(plain, gsd=0.3)
    assert image.transform is None and image.crs is None and image.rgb.shape == (24, 32, 3)
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a tiff")
    with pytest.raises(ValueError, match="junk.tif: not a readable image"):
        load_aerial_image(junk)


def test_map_config_takes_mapconfig_defaults_and_the_oracles_seeding():
    """``algt map``'s settings: a value None is MapConfig's default; the oracle seeds the grid
    unless told otherwise; a given value is kept and checked by MapConfig."""
    from algt.mapping import map_config

    assert map_config(seed_spacing=None, max_poses=7) == MapConfig(max_poses=7)
    assert map_config(oracle=True).seeding == "grid" and map_config().seeding == MapConfig().seeding == "consensus"
    assert map_config(oracle=True, seeding="consensus").seeding == "consensus"
    with pytest.raises(ValueError, match="lane_min_prob must be in"):
        map_config(lane_min_prob=2.0)


def test_the_run_warps_only_the_part_of_the_context_the_driver_reads(tile):
    """context_crops(extent) is the centre of the whole context crop (up to the warp's fixed-point
    rounding); a run hands its driver crops of the driver's context_extent; a model driver gives
    the same graphs from the whole crops as from their centres."""
    from algt import models
    from algt.data.extract import array_reader, ego_affine, warp_window
    from algt.mapping import ModelDriver
    from algt.mapping.drive import context_crops

    image = np.random.default_rng(3).integers(0, 255, (700, 600, 3), dtype=np.uint8)
    reader = array_reader(image)
    poses = [(100.0, 650.0, 0.3), (350.0, 20.0, -2.0), (580.0, 300.0, 3.1)]
    whole = context_crops(reader, poses)
    assert np.array_equal(whole, np.stack([warp_window(reader, ego_affine(*p)) for p in poses]))
    centre = context_crops(reader, poses, 256).astype(int)
    diff = np.abs(centre - whole[:, 128:384, 128:384].astype(int))
    assert centre.shape == (3, 256, 256, 3) and diff.max() <= 8 and (diff > 0).mean() < 0.01
    assert context_crops(reader, poses, 0).shape == (3, 0, 0, 3)

    seen = []

    class Recording(OracleDriver):
        context_extent = 128

        def predict(self, contexts, poses):
            seen.append(contexts.shape[1:])
            return super().predict(contexts, poses)

    root, entry = tile
    gt = gt_in_image_pixels(load_tile_gt(root / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    run = MapRun(load_aerial_image(root / entry["image"]).rgb, Recording(gt), MapConfig(seeding="grid", max_poses=8))
    run.run()
    assert seen and set(seen) == {(128, 128, 3)}

    torch.manual_seed(0)
    cfg = load_config(None, TINY_MODEL + ["model.input_crop=256", "postprocess.p_min=0.0"])
    model = models.build_model(dict(cfg["model"])).eval()
    postprocess = models.build_postprocess({"model": dict(cfg["model"]), "postprocess": dict(cfg["postprocess"])})
    driver = ModelDriver(model, postprocess, torch.device("cpu"))
    assert driver.context_extent == 256
    from_whole = driver.predict(whole, poses)
    from_centre = driver.predict(np.ascontiguousarray(whole[:, 128:384, 128:384]), poses)
    for a, b in zip(from_whole, from_centre):
        assert np.array_equal(a.graph["points"], b.graph["points"]) and sorted(a.edges) == sorted(b.edges)
