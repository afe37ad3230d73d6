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


def _two_lanes_and_a_lane_change():
    """East-bound lanes A (y = 60) and B (y = 82, a lane width below) and a diagonal link that
    leaves A at x = 100 and joins B at x = 170 (a lane change, which no lane graph has)."""
    a = np.stack([np.linspace(10, 290, 29), np.full(29, 60.0)], 1)
    b = np.stack([np.linspace(10, 290, 29), np.full(29, 82.0)], 1)
    link = np.stack([np.linspace(100, 170, 8), np.linspace(60, 82, 8)], 1)
    return a, b, link


@pytest.mark.parametrize("gap, detour, linked", [
    (TraceConfig().lane_change_gap, 0.0, False),  # removed
    (0.0, 0.0, True),  # gap 0: the tracer joins the link to both lanes
    (TraceConfig().lane_change_gap, TraceConfig().lane_change_detour, True),  # the only link between A and B stays
])
def test_a_lane_change_between_parallel_lanes_is_not_traced(gap, detour, linked):
    a, b, link = _two_lanes_and_a_lane_change()
    field = LaneField(300, 140)
    _noisy_evidence(field, [a, b, link], copies=5, rng=np.random.default_rng(1))
    field.finalize()
    pred = trace_lane_graph(field, TraceConfig(seed_strength=2.0, stop_strength=1.0, min_length=30.0,
                                               lane_change_gap=gap, lane_change_detour=detour))
    on_a = [n for n in pred.nodes if abs(pred.nodes[n]["pos"][1] - 60.0) < 3 and pred.nodes[n]["pos"][0] < 80]
    on_b = [n for n in pred.nodes if abs(pred.nodes[n]["pos"][1] - 82.0) < 3 and pred.nodes[n]["pos"][0] > 200]
    assert on_a and on_b
    assert nx.has_path(pred, on_a[0], on_b[0]) is linked
    xs_a = [pred.nodes[n]["pos"][0] for n in pred.nodes if abs(pred.nodes[n]["pos"][1] - 60.0) < 3]
    assert max(xs_a) > 270  # lane A itself runs on through the split


def _graph(lanes: list[np.ndarray], joins: list[tuple[int, int, int, int]]) -> nx.DiGraph:
    """Lanes as node chains (node ``(lane, k)``), plus edges ``(lane, k) -> (lane2, k2)``."""
    g = nx.DiGraph()
    for i, pts in enumerate(lanes):
        for k, p in enumerate(pts):
            g.add_node((i, k), pos=np.asarray(p, dtype=np.float64))
        g.add_edges_from(((i, k), (i, k + 1)) for k in range(len(pts) - 1))
    g.add_edges_from(((i, k), (j, m)) for i, k, j, m in joins)
    return g


@pytest.mark.parametrize("linked_downstream", [True, False])
def test_lane_change_removal_keeps_the_junctions_of_a_road(linked_downstream):
    from algt.mapping.trace import _remove_lane_changes

    a = np.stack([np.linspace(0, 300, 26), np.full(26, 60.0)], 1)  # east, nodes every 12 px
    b = np.stack([np.linspace(0, 300, 26), np.full(26, 84.0)], 1)  # east, a lane width below A
    south = np.stack([np.full(16, 250.0), np.linspace(100, 280, 16)], 1)  # a road crossing below
    turn = np.stack([[120 + 60 * math.sin(t), 60 + 60 * (1 - math.cos(t))]
                     for t in np.linspace(0, math.pi / 2, 8)[1:-1]], 0)  # A -> the crossing road
    bubble = np.stack([np.linspace(156, 204, 5), np.full(5, 66.0)], 1)  # leaves A and comes back to it
    link = np.stack([np.linspace(70, 134, 5), np.linspace(62, 82, 5)], 1)  # from A to B
    lanes = [a, b, south, turn, bubble, link]
    joins = [(0, 10, 3, 0), (3, 5, 2, 3),  # the turn: a split on A, a merge into the crossing road
             (0, 13, 4, 0), (4, 4, 0, 17),  # the bubble
             (0, 5, 5, 0), (5, 4, 1, 11)]  # the lane change
    if linked_downstream:
        joins.append((1, 24, 0, 25))  # B also joins A at the end: A and B stay linked without the lane change
    g = _graph(lanes, joins)
    assert g.out_degree((0, 5)) == 2 and g.in_degree((1, 11)) == 2
    if not linked_downstream:  # the lane change is the only link between A and B: it stays, unless the detour is off
        _remove_lane_changes(g, TraceConfig())
        assert g.has_node((5, 2)) and g.has_edge((0, 5), (5, 0))
        _remove_lane_changes(g, TraceConfig(lane_change_detour=0.0))
    else:
        _remove_lane_changes(g, TraceConfig())
    assert not g.has_node((5, 2)) and not g.has_edge((0, 5), (5, 0))  # the lane change is gone
    assert g.has_edge((0, 10), (3, 0)) and g.has_edge((3, 5), (2, 3))  # the turn into the crossing road stays
    assert g.has_edge((0, 13), (4, 0)) and g.has_edge((4, 4), (0, 17))  # a lane that leaves and rejoins stays
    assert nx.has_path(g, (0, 0), (0, 25)) and nx.has_path(g, (1, 0), (1, 24))  # both lanes run on


@pytest.mark.parametrize("setting, message", [
    ({"lane_change_gap": -1.0}, "lane_change_gap must be a finite number >= 0"),
    ({"lane_change_angle": float("nan")}, "lane_change_angle must be a finite number >= 0"),
    ({"lane_change_detour": -5.0}, "lane_change_detour must be a finite number >= 0"),
    ({"step": 0.0}, "step must be a finite number > 0"),
    ({"seed_strength": 1.0, "stop_strength": 2.0}, "must not exceed seed_strength"),
])
def test_bad_tracer_settings_are_refused_by_name(setting, message):
    with pytest.raises(ValueError, match=message):
        TraceConfig(**setting)
