"""map_quality on hand-made graphs: each defect counted where it is, and only there."""

import networkx as nx
import numpy as np

from algt.mapping.quality import jitter, junction_counts, map_quality


def _chain(g: nx.DiGraph, points, start: int) -> int:
    for i, p in enumerate(points):
        g.add_node(start + i, pos=np.asarray(p, dtype=np.float64))
        if i:
            g.add_edge(start + i - 1, start + i)
    return start + len(points)


def _straight(y: float, x0: float = 0.0, x1: float = 200.0, n: int = 11):
    return [(x, y) for x in np.linspace(x0, x1, n)]


def _gt() -> nx.DiGraph:
    g = nx.DiGraph()
    _chain(g, _straight(50.0), 0)
    _chain(g, _straight(100.0)[::-1], 100)  # the other way, 50 px away
    return g


def test_a_clean_copy_has_no_defects():
    q = map_quality(_gt(), _gt())
    assert q["off_lane"] == q["wrong_way"] == q["duplicated"] == q["cross_links"] == 0.0
    assert q["jitter_deg_per_10px"] == 0.0


def test_off_lane_wrong_way_and_duplicate_edges_are_counted():
    pred = _gt()
    nxt = _chain(pred, _straight(150.0, n=3), 200)  # 2 edges far from every lane
    nxt = _chain(pred, _straight(50.0, 0, 100, n=3)[::-1], nxt)  # 2 edges against lane 1
    _chain(pred, _straight(53.0, 0, 100, n=6), nxt)  # a parallel copy of half of lane 1
    q = map_quality(pred, _gt())
    assert np.isclose(q["off_lane"], 2 / pred.number_of_edges())
    assert np.isclose(q["wrong_way"], 2 / pred.number_of_edges())
    assert 0.15 < q["duplicated"] < 0.35  # a quarter of the GT's lane points have two copies


def test_a_link_between_lanes_that_do_not_meet_is_a_cross_link():
    gt = nx.DiGraph()
    _chain(gt, _straight(50.0), 0)
    _chain(gt, _straight(75.0), 100)  # a second east-bound lane 25 px beside it, never joined
    pred = gt.copy()
    assert map_quality(pred, gt, lane_radius=15.0)["cross_links"] == 0.0
    pred.add_edge(5, 107)  # (100, 50) -> (140, 75): a lane change the GT does not have
    assert np.isclose(map_quality(pred, gt, lane_radius=15.0)["cross_links"], 1 / 21)


def test_jitter_and_junctions():
    zigzag = nx.DiGraph()
    _chain(zigzag, [(10.0 * i, 2.0 * (i % 2)) for i in range(20)], 0)
    straight = nx.DiGraph()
    _chain(straight, _straight(0.0, n=20), 0)
    assert jitter(zigzag) > 10 * max(jitter(straight), 0.1)
    split = nx.DiGraph()
    _chain(split, _straight(0.0, 0, 100, n=6), 0)
    split.add_node(10, pos=np.array([120.0, 20.0]))
    split.add_edge(5, 10)
    split.add_node(11, pos=np.array([120.0, 0.0]))
    split.add_edge(4, 11)
    counts = junction_counts(split)
    assert counts["splits_per_km"] > 0 and counts["merges_per_km"] == 0
