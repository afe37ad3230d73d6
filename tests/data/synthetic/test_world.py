"""World geometry and lane graph (no rendering: fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from algt.data.extract import SampleRejected, array_reader, extract_sample, node_heading
from algt.data.synthetic.world import EGO_MARGIN_PX, NODE_SPACING_PX, build_world


@pytest.fixture(scope="module")
def world():
    return build_world(np.random.default_rng(11))


def test_node_spacing_is_about_two_metres(world):
    g = world.lane_graph
    lengths = [np.linalg.norm(g.nodes[u]["pos"] - g.nodes[v]["pos"]) for u, v in g.edges]
    assert abs(np.median(lengths) - NODE_SPACING_PX) < 1.5
    assert np.percentile(lengths, 99) < 2.0 * NODE_SPACING_PX
    assert min(lengths) > 3.0


def test_lane_graph_has_splits_and_no_dead_ends_inside(world):
    g = world.lane_graph
    assert sum(1 for n in g if g.out_degree(n) >= 2) > 20
    lo, hi = EGO_MARGIN_PX, world.size - EGO_MARGIN_PX
    inside = [n for n, p in g.nodes(data="pos") if lo <= p[0] < hi and lo <= p[1] < hi]
    dead = [n for n in inside if g.out_degree(n) == 0]
    assert len(dead) <= 0.01 * len(inside)
    assert all(isinstance(p, np.ndarray) and p.dtype == np.float64 for _, p in g.nodes(data="pos"))


def test_connectors_turn_smoothly(world):
    worst = []
    for lane in world.connectors:
        d = np.diff(lane.points, axis=0)
        if len(d) >= 2:
            worst.append(np.abs(np.angle(np.exp(1j * np.diff(np.arctan2(d[:, 1], d[:, 0]))))).max())
    worst = np.asarray(worst)
    assert worst.max() < math.radians(75)  # sharp left turns onto acute roads
    assert np.mean(worst > math.radians(40)) < 0.05


def test_exact_pose_puts_ego_at_roi_bottom_centre_facing_up(world):
    g = world.lane_graph
    blank = array_reader(np.zeros((4, 4, 3), np.uint8))
    done = 0
    for node in world.ego_candidates[::90]:
        x, y = g.nodes[node]["pos"]
        try:
            sample = extract_sample("t", g, node, (x, y, node_heading(g, node)), blank,
                                    array_reader(np.zeros((4, 4), np.uint8)))
        except SampleRejected:
            continue
        ego = sample.graph.nodes[0]["pos"]
        assert np.allclose(ego, [128, 255], atol=1e-6)
        succ = next(iter(sample.graph.successors(0)))
        step = sample.graph.nodes[succ]["pos"] - ego
        assert step[1] < 0 and abs(step[0]) < 0.2 * abs(step[1])  # up, along the lane
        done += 1
    assert done >= 8


def test_exit_ramps_diverge_from_one_lane_and_merge_into_another(world):
    g = world.lane_graph
    ramps = [lane for r in world.roads for lane in r.ramps.values()]
    assert ramps, "seed 11 should have highway-style exits"
    for ramp in ramps:
        first, last = ramp.nodes[0], ramp.nodes[-1]
        assert g.out_degree(first) >= 2 and g.in_degree(last) >= 2  # a diverge and a merge
        assert all(g.has_edge(u, v) for u, v in zip(ramp.nodes[:-1], ramp.nodes[1:]))
        assert np.allclose(g.nodes[first]["pos"], ramp.points[0]) and np.allclose(g.nodes[last]["pos"], ramp.points[-1])
        d = np.diff(ramp.points, axis=0)
        turn = np.abs(np.angle(np.exp(1j * np.diff(np.arctan2(d[:, 1], d[:, 0])))))
        assert turn.max() < math.radians(40)  # a smooth curve, not a corner
        assert 40 < math.degrees(abs(np.angle(np.exp(1j * (np.arctan2(d[-1, 1], d[-1, 0])
                                                          - np.arctan2(d[0, 1], d[0, 0])))))) < 140
