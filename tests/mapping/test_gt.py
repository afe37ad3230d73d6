import math

import networkx as nx
import numpy as np

from algt.mapping.gt import lane_points


def test_lane_points_lie_on_the_edges_with_their_directions():
    g = nx.DiGraph()
    g.add_node(0, pos=np.array([0.0, 0.0]))
    g.add_node(1, pos=np.array([10.0, 0.0]))
    g.add_node(2, pos=np.array([10.0, -4.0]))
    g.add_edges_from([(0, 1), (1, 2)])
    xy, heading = lane_points(g)
    assert xy.shape == (11 + 5, 2) and heading.shape == (16,)
    assert np.allclose(xy[:11], np.c_[np.arange(11.0), np.zeros(11)])  # every px, both ends
    assert np.allclose(heading[:11], 0.0) and np.allclose(heading[11:], -math.pi / 2)  # y points down: "up"
    assert np.allclose(xy[11:, 0], 10.0) and np.allclose(xy[[11, -1], 1], [0.0, -4.0])
    coarse, _ = lane_points(g, step=5.0)
    assert len(coarse) == 3 + 2
    empty_xy, empty_heading = lane_points(nx.DiGraph())
    assert empty_xy.shape == (0, 2) and empty_heading.shape == (0,)
