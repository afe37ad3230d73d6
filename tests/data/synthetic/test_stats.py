"""Graph statistics and the realism report."""

from __future__ import annotations

import networkx as nx
import numpy as np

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


def test_compare_identical_is_zero_ks_and_report_lists_all():
    s = graph_statistics([_turning_tree()] * 3)
    rows = compare(s, s)
    assert all(r["ks"] == 0.0 for r in rows)
    text = format_report(s, s)
    for name in ("nodes", "paths", "splits", "path_length_px", "heading_change_deg"):
        assert name in text


def test_real_reference_numbers(real_graphs):
    s = graph_statistics(real_graphs)
    assert np.median(s["nodes"]) == 30
    assert abs(np.median(s["path_length_px"]) - 249) < 2
    assert abs(np.median(s["heading_change_deg"]) - 22) < 2
