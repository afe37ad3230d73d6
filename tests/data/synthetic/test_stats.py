"""Graph statistics and the realism report."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from algt.data.synthetic.stats import compare, format_report, graph_statistics


def _turning_tree() -> nx.DiGraph:
    """A stem up from (128, 255), splitting at (128, 155) into straight-up and a 90-degree right."""
    g = nx.DiGraph()
    pts = [(128, 255 - 10 * i) for i in range(11)] + [(128, 145 - 10 * i) for i in range(5)]
    for i, p in enumerate(pts):
        g.add_node(i, pos=np.array(p, float))
    g.add_edges_from((i, i + 1) for i in range(15))
    for k in range(1, 6):
        g.add_node(100 + k, pos=np.array([128 + 10 * k, 155.0]))
    g.add_edges_from([(10, 101)] + [(100 + k, 101 + k) for k in range(1, 5)])
    return g


def test_statistics_of_a_known_tree():
    s = graph_statistics([_turning_tree()])
    assert s["nodes"].tolist() == [21] and s["paths"].tolist() == [2] and s["splits"].tolist() == [1]
    assert sorted(s["path_length_px"].tolist()) == [150.0, 150.0]
    assert sorted(np.round(s["heading_change_deg"]).tolist()) == [0.0, 90.0]


def _straight_path(length: int) -> nx.DiGraph:
    g = nx.DiGraph()
    for k in range(length):
        g.add_node(k, pos=np.array([128.0, 255.0 - 10.0 * k]))
    g.add_edges_from((k, k + 1) for k in range(length - 1))
    return g


def test_compare_gives_the_medians_and_ks_of_two_different_samples():
    real = graph_statistics([_turning_tree()] * 3)  # 21 nodes, 2 paths, 1 split each
    synth = graph_statistics([_straight_path(11), _straight_path(21), _straight_path(31), _turning_tree()])
    rows = {r["statistic"]: r for r in compare(real, synth)}
    # nodes: real {21, 21, 21}, synthetic {11, 21, 31, 21}: the empirical CDFs differ most just
    # below 21 (0 against 1/4) and at 21 (1 against 3/4): KS 1/4
    assert rows["nodes"]["ks"] == pytest.approx(0.25)
    assert rows["nodes"]["real"] == (21.0, 21.0, 21.0) and rows["nodes"]["synthetic"][0] == 21.0
    # paths: real {2, 2, 2}, synthetic {1, 1, 1, 2}: 3/4 of the synthetic graphs below every real one
    assert rows["paths"]["ks"] == pytest.approx(0.75)
    assert compare(real, real)[0]["ks"] == 0.0
    text = format_report(real, synth)
    for name in ("nodes", "paths", "splits", "path_length_px", "heading_change_deg"):
        assert name in text


def test_real_reference_numbers(real_graphs):
    s = graph_statistics(real_graphs)
    assert np.median(s["nodes"]) == 30
    assert abs(np.median(s["path_length_px"]) - 249) < 2
    assert abs(np.median(s["heading_change_deg"]) - 22) < 2
