"""``algt prepare`` on a small city drawn in the raw UrbanLaneGraph layout."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
import pytest
from PIL import Image

from algt.cli import main
from algt.data.rasters import DiskRaster, png_to_npy
from algt.data.sample import list_samples, read_sample
from algt.data.urbanlanegraph import prepare_city, random_walk, walk_attempts
from algt.graph.io import load_benchmark_pickle
from urbanlanegraph_city import LANE_RGB, make_city

CAP = 24  # sample attempts per run: keeps the module at a few seconds


def _files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def city(tmp_path_factory):
    return make_city(tmp_path_factory.mktemp("ulg"))


@pytest.fixture(scope="module")
def prepared(city, tmp_path_factory):
    out = tmp_path_factory.mktemp("prepared")
    stats = prepare_city(city["root"], out, city["city"], "eval", seed=3, max_samples=CAP,
                         cache_dir=out.parent / (out.name + "-cache"))
    return out, stats


def test_samples_have_the_ego_at_the_bottom_centre_facing_along_its_lane(prepared):
    out, stats = prepared
    ids = list_samples(out)
    assert len(ids) == stats.written >= 10
    angles = []
    for sid in ids:
        graph = read_sample(out, sid).graph
        start = np.asarray(graph.nodes[0]["pos"])
        assert np.linalg.norm(start - [128, 255]) < 25  # pose noise sigma 5 px
        succ = next(iter(graph.successors(0)))
        d = np.asarray(graph.nodes[succ]["pos"]) - start
        angles.append(abs(math.atan2(d[0], -d[1])))  # 0 = straight up
    angles = np.array(angles)
    assert angles.max() < 1.3 and np.median(angles) < 0.4  # heading noise sigma 0.3 rad


def test_roi_is_the_context_centre_and_gt_nodes_lie_on_visible_lanes(prepared):
    out, _ = prepared
    bright = np.mean(LANE_RGB)
    on_lane = []
    for sid in list_samples(out):
        roi = cv2.cvtColor(cv2.imread(str(out / f"{sid}-rgb.png")), cv2.COLOR_BGR2RGB)
        context = cv2.cvtColor(cv2.imread(str(out / f"{sid}-rgb-context.png")), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(roi, context[128:384, 128:384])
        sample = read_sample(out, sid)
        drivable = sample.drivable[128:384, 128:384]
        for _, (x, y) in sample.graph.nodes(data="pos"):
            assert 0 <= x < 256 and 0 <= y < 256
            col, row = int(round(min(x, 255))), int(round(min(y, 255)))
            on_lane.append(roi[row, col].mean() > 0.8 * bright and drivable[row, col] == 128)
        assert sample.sdf_context[128 + 255 - 5:, 128 + 118:128 + 138].max() > 200  # ego on a centre line
    assert np.mean(on_lane) > 0.97


def test_skipped_tiles_and_loops_are_counted_with_their_reasons(prepared):
    _, stats = prepared
    assert stats.tiles == 5
    assert stats.skipped_tiles == {
        "tile graph has no nodes": 1,
        "tile graph has no start node (in-degree 0), only cycles": 1,
        "unreadable tile graph": 1,
    }
    assert stats.walks == 3 and stats.looped_walks == 1
    assert stats.attempts == CAP
    assert stats.written + sum(stats.rejected.values()) == CAP
    assert any("no split" in reason for reason in stats.rejected)


def test_annotations_hold_every_eval_sample(prepared, city):
    out, _ = prepared
    ann = load_benchmark_pickle(out / "annotations.pickle")
    assert list(ann) == [city["city"]]
    samples = ann[city["city"]]["eval"]
    assert sorted(samples) == list_samples(out)
    sid = sorted(samples)[0]
    expected = read_sample(out, sid).graph
    assert list(samples[sid].edges) == list(expected.edges)
    np.testing.assert_array_equal([p for _, p in samples[sid].nodes(data="pos")],
                                  [p for _, p in expected.nodes(data="pos")])


def test_interrupted_run_resumes_to_the_same_bytes_and_workers_do_not_change_them(prepared, city, tmp_path):
    out, _ = prepared
    reference = _files(out)
    resumed = tmp_path / "resumed"
    shutil.copytree(out, resumed)
    ids = list_samples(resumed)
    for sid in ids[::3]:  # a kill leaves samples without their graph file (written last)
        (resumed / f"{sid}-graph.gpickle").unlink()
        (resumed / f"{sid}-drivable.png").unlink()
    (resumed / "annotations.pickle").unlink()
    (resumed / f".{ids[0]}-rgb.png.k1ll3d.tmp").write_bytes(b"half a png")  # a write cut by the kill
    stats = prepare_city(city["root"], resumed, city["city"], "eval", seed=3, max_samples=CAP, workers=2,
                         cache_dir=out.parent / (out.name + "-cache"))
    assert stats.existing == len(ids) - len(ids[::3]) and stats.written == len(ids[::3])
    assert _files(resumed) == reference


def test_another_seed_gives_other_poses(prepared, city, tmp_path):
    out, _ = prepared
    prepare_city(city["root"], tmp_path, city["city"], "eval", seed=4, max_samples=8,
                 cache_dir=out.parent / (out.name + "-cache"))
    sid = list_samples(tmp_path)[0]
    assert (tmp_path / f"{sid}-rgb.png").read_bytes() != (out / f"{sid}-rgb.png").read_bytes()


def test_missing_and_corrupt_city_files_are_clear_errors(city, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(city["root"] / city["city"], root / city["city"])
    args = ["prepare", str(root), str(tmp_path / "out"), "--city", city["city"], "--split", "eval"]
    drivable = root / city["city"] / f"{city['city']}_drivable.png"

    drivable.unlink()
    assert main(args) == 2
    assert f"{drivable}: missing city drivable image" in capsys.readouterr().err

    png = (root / city["city"] / f"{city['city']}_centerlines.png").read_bytes()
    drivable.write_bytes(png[: len(png) // 2])  # truncated
    assert main(args) == 2
    err = capsys.readouterr().err
    assert str(drivable) in err and "corrupt or truncated PNG" in err

    drivable.write_bytes(b"not an image at all")
    assert main(args) == 2
    assert f"{drivable}: not a readable image" in capsys.readouterr().err
    assert not list((tmp_path / "out").glob("*.png"))  # nothing half-prepared
    assert not [p for p in (tmp_path / "out" / ".cache").iterdir() if "drivable" in p.name]

    assert main(args[:-1] + ["train"]) == 2
    assert "no tile directory for split 'train'" in capsys.readouterr().err


@pytest.mark.parametrize("mode", ["RGB", "RGBA", "L", "1"])
def test_png_to_npy_decodes_exactly(tmp_path, mode):
    rng = np.random.default_rng(0)
    h, w = 301, 517
    if mode == "1":
        array = rng.random((h, w)) > 0.5
    else:
        array = rng.integers(0, 256, (h, w) + {"RGB": (3,), "RGBA": (4,), "L": ()}[mode], dtype=np.uint8)
    Image.fromarray(array).save(tmp_path / "a.png")
    assert Image.open(tmp_path / "a.png").mode == mode
    raster = DiskRaster(png_to_npy(tmp_path / "a.png", tmp_path / "a.npy"))
    expected = array.astype(np.uint8) * 255 if mode == "1" else array
    window = raster.window(-5, -7, w + 3, h + 2)
    inner = window[7:7 + h, 5:5 + w]
    np.testing.assert_array_equal(inner[..., :expected.shape[2]] if expected.ndim == 3 else inner, expected)
    assert window[:7].max() == 0 and window[:, :5].max() == 0 and window[-2:].max() == 0
    rgb = raster.rgb_reader()(10, 20, 40, 25)
    assert rgb.shape == (5, 30, 3)


def test_walks_end_at_dead_ends_and_revisits():
    ring = nx.DiGraph([(0, 1), (1, 2), (2, 3), (3, 1)])
    walk, looped = random_walk(ring, 0, np.random.default_rng(0))
    assert walk == [0, 1, 2, 3] and looped
    line = nx.path_graph(120, create_using=nx.DiGraph)
    walk, looped = random_walk(line, 0, np.random.default_rng(0))
    assert walk == list(range(120)) and not looped
    attempts = walk_attempts(walk)  # last 50 dropped, every second node, each with a next node
    assert attempts[0] == (0, 0) and attempts[-1] == (34, 68) and len(attempts) == 35
    assert walk_attempts(walk[:50]) == []


def test_zero_samples_written_is_an_error(city, tmp_path, capsys):
    root = tmp_path / "root"
    shutil.copytree(city["root"], root)
    for tile in (root / city["city"] / "tiles" / city["split"]).glob("*.gpickle"):
        if "_1_0_2000" not in tile.name:  # keep only the tile whose graph is empty
            tile.unlink()
    rc = main(["prepare", str(root), str(tmp_path / "out"), "--city", city["city"], "--split", "eval"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"algt prepare: error: {root}: no sample was written for {city['city']}/eval")
    assert len(err.splitlines()) == 1
