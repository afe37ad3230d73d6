"""trace_lane_graph: one smooth, one-way lane per lane of the evidence, joined at junctions."""

import math
import pickle

import networkx as nx
import numpy as np
import pytest

from algt.data.synthetic.full import ANNOTATIONS_FILE, read_manifest, write_full_tiles
from algt.mapping import MapConfig, OracleDriver, gt_in_image_pixels, map_array
from algt.mapping.drive import MapRun
from algt.mapping.field import LaneField
from algt.mapping.gt import lane_points, load_tile_gt
from algt.mapping.io import load_aerial_image
from algt.mapping.quality import map_quality
from algt.mapping.trace import TraceConfig, trace_lane_graph


def _polyline_graph(lanes: list[np.ndarray]) -> nx.DiGraph:
    g = nx.DiGraph()
    for pts in lanes:
        ids = []
        for p in pts:
            key = (round(float(p[0]), 6), round(float(p[1]), 6))
            g.add_node(key, pos=np.asarray(p, dtype=np.float64))
            ids.append(key)
        g.add_edges_from(zip(ids[:-1], ids[1:]))
    return nx.convert_node_labels_to_integers(g)


def _layout():
    """East-bound lane A, west-bound lane B 30 px below, and C splitting off A into a right turn."""
    a = np.stack([np.linspace(10, 290, 29), np.full(29, 60.0)], 1)
    b = np.stack([np.linspace(290, 10, 29), np.full(29, 90.0)], 1)
    t = np.linspace(0, math.pi / 2, 12)
    c = np.stack([100 + 90 * np.sin(t), 60 + 90 * (1 - np.cos(t))], 1)  # leaves A at (100, 60) heading east
    c = np.vstack([c, np.stack([np.full(5, 190.0), np.linspace(160, 198, 5)], 1)])
    return [a, b, c]


def _noisy_evidence(field: LaneField, lanes, copies: int, rng) -> None:
    for pts in lanes:
        for _ in range(copies):
            d = np.diff(pts, axis=0)
            normal = np.stack([-d[:, 1], d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True)
            normal = np.vstack([normal, normal[-1:]])
            noisy = pts + rng.uniform(-2.5, 2.5) * normal + rng.normal(0, 1.0, pts.shape)
            field.add_segments(noisy[:-1], noisy[1:])


@pytest.fixture(scope="module")
def traced():
    rng = np.random.default_rng(0)
    gt = _polyline_graph(_layout())
    field = LaneField(300, 210)
    _noisy_evidence(field, _layout(), copies=5, rng=rng)
    field.add_segments(np.array([[40.0, 150.0]]), np.array([[250.0, 140.0]]))  # one stray prediction
    field.finalize()
    return gt, trace_lane_graph(field, TraceConfig(seed_strength=2.0, stop_strength=1.0, min_length=30.0))


def test_every_lane_once_one_way_and_on_the_lanes(traced):
    gt, pred = traced
    q = map_quality(pred, gt, lane_radius=6.0)
    assert q["off_lane"] == 0.0  # the stray single prediction is not a lane
    assert q["wrong_way"] == 0.0
    assert q["duplicated"] == 0.0  # five noisy copies of each lane, drawn once
    lane_xy, _ = lane_points(gt, 2.0)
    pred_xy, _ = lane_points(pred, 1.0)
    covered = np.min(np.linalg.norm(lane_xy[:, None] - pred_xy[None], axis=2), axis=1) < 3.0
    assert covered.mean() > 0.9


def test_lanes_are_smooth_and_evenly_spaced(traced):
    gt, pred = traced
    q = map_quality(pred, gt)
    assert q["jitter_deg_per_10px"] < 2.0 * q["gt_jitter_deg_per_10px"] + 1.0
    pos = nx.get_node_attributes(pred, "pos")
    lengths = np.array([np.hypot(*(pos[u] - pos[v])) for u, v in pred.edges])
    inner = lengths[[pred.in_degree(u) == 1 and pred.out_degree(v) == 1 for u, v in pred.edges]]
    assert abs(np.median(inner) - TraceConfig().spacing) < 1.5


def test_the_split_is_where_the_turn_leaves(traced):
    _, pred = traced
    splits = [n for n in pred.nodes if pred.out_degree(n) >= 2]
    assert len(splits) == 1
    x, y = pred.nodes[splits[0]]["pos"]
    assert abs(y - 60.0) < 4.0 and 85.0 < x < 135.0
    assert nx.is_weakly_connected(pred.subgraph(nx.node_connected_component(pred.to_undirected(), splits[0])))
    # the turn goes on from the split down to the end of C
    ends = [n for n in pred.nodes if pred.out_degree(n) == 0]
    assert any(pred.nodes[n]["pos"][1] > 185 for n in ends if nx.has_path(pred, splits[0], n))


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    out = write_full_tiles(tmp_path_factory.mktemp("full"), tiles=1, seed=0, size=512, progress=False)
    entry = read_manifest(out)[0]
    gt = gt_in_image_pixels(load_tile_gt(out / ANNOTATIONS_FILE, entry["tile_id"]), entry["tile_id"])
    return load_aerial_image(out / entry["image"]).rgb, gt


def test_oracle_driven_field_map_is_clean(tile):
    image, gt = tile
    pred = map_array(image, OracleDriver(gt), MapConfig(seeding="grid", aggregation="field"))
    q = map_quality(pred, gt)
    assert pred.number_of_nodes() > 50
    assert q["off_lane"] < 0.01 and q["wrong_way"] < 0.01 and q["duplicated"] < 0.02
    assert q["jitter_deg_per_10px"] < 2.0 * q["gt_jitter_deg_per_10px"] + 1.0


def test_resumed_field_map_equals_the_uninterrupted_one(tile, tmp_path):
    image, gt = tile
    config = MapConfig(seeding="grid", aggregation="field", batch_size=8, checkpoint_every=1)
    full = MapRun(image, OracleDriver(gt), config)
    full.run()

    class Killed(Exception):
        pass

    def kill_after(done, queued):
        if done >= 60:
            raise Killed

    with pytest.raises(Killed):
        MapRun(image, OracleDriver(gt), config, tmp_path / "state.pkl", {"image": "x"}).run(kill_after)
    assert pickle.loads((tmp_path / "state.pkl").read_bytes())["evidence"]
    resumed = MapRun(image, OracleDriver(gt), config, tmp_path / "state.pkl", {"image": "x"})
    resumed.run()
    a, b = full.lane_graph(), resumed.lane_graph()
    assert sorted(a.edges) == sorted(b.edges)
    assert np.allclose([a.nodes[n]["pos"] for n in sorted(a)], [b.nodes[n]["pos"] for n in sorted(b)])


class NoisyOracle(OracleDriver):
    """The oracle's successor graphs with a model's faults: nodes off by ~1.5 px, and every other
    pose adds a confident straight path in a random direction (a hallucination, ROI px)."""

    default_merge_radius = 10.0
    default_aggregation = "field"
    default_trace = TraceConfig(seed_strength=2.0, stop_strength=0.5)

    def __init__(self, gt):
        super().__init__(gt)
        self.rng = np.random.default_rng(0)

    def predict(self, contexts, poses):
        out = []
        for graph in super().predict(contexts, poses):
            graph = nx.convert_node_labels_to_integers(graph)
            for n in graph.nodes:
                graph.nodes[n]["pos"] = np.asarray(graph.nodes[n]["pos"], dtype=np.float64) + self.rng.normal(0, 1.5, 2)
            if self.rng.random() < 0.5:
                angle = self.rng.uniform(-math.pi, 0.0)
                start = len(graph)
                for k in range(10):
                    graph.add_node(start + k, pos=np.array([128.0, 255.0]) + 12.0 * k * np.array([math.cos(angle), math.sin(angle)]))
                    if k:
                        graph.add_edge(start + k - 1, start + k)
            out.append(graph)
        return out


def test_a_model_driver_maps_by_field_and_the_field_keeps_what_predictions_agree_on(tile):
    image, gt = tile
    run = MapRun(image, NoisyOracle(gt), MapConfig(seeding="grid"))
    assert run.config.aggregation == "field" and run.config.trace == NoisyOracle.default_trace
    assert run.config.merge_radius == 10.0
    run.run()
    field = map_quality(run.lane_graph(), gt)
    merged = map_quality(run.graph.to_networkx(), gt)
    assert merged["off_lane"] > 0.05  # the hallucinations are merged ...
    assert field["off_lane"] < 0.25 * merged["off_lane"]  # ... and the field drops what one pose alone drew
    assert field["duplicated"] < 0.5 * merged["duplicated"] + 0.01
    assert field["jitter_deg_per_10px"] < merged["jitter_deg_per_10px"]


def test_the_oracle_maps_by_merge_and_settings_given_are_kept(tile):
    image, gt = tile
    assert MapRun(image, OracleDriver(gt), MapConfig()).config.aggregation == "merge"
    assert MapRun(image, OracleDriver(gt), MapConfig()).config.trace == TraceConfig()
    given = MapConfig(aggregation="field", trace=TraceConfig(step=5.0), merge_radius=7.0)
    config = MapRun(image, NoisyOracle(gt), given).config
    assert (config.aggregation, config.trace.step, config.merge_radius) == ("field", 5.0, 7.0)
