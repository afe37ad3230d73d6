"""Graph IoU drawing: the batched OpenCV call draws exactly what one cv2.line per edge draws."""

import cv2
import numpy as np

from algt.metrics import GraphArrays
from algt.metrics.iou import graph_iou, render_graph


def test_batched_drawing_equals_line_per_edge():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = int(rng.integers(2, 15))
        pos = rng.uniform(-40, 300, (n, 2))  # some lines leave the canvas
        edges = rng.integers(0, n, (int(rng.integers(1, 20)), 2))  # self-loops included
        graph = GraphArrays(pos, edges)
        expected = np.zeros((256, 256), np.uint8)
        for u, v in edges.tolist():
            pu, pv = np.trunc(pos[u]).astype(int), np.trunc(pos[v]).astype(int)
            cv2.line(expected, (int(pu[0]), int(pu[1])), (int(pv[0]), int(pv[1])), 255, 10)
        assert np.array_equal(render_graph(graph), expected)


def test_iou_of_identical_and_disjoint_graphs():
    a = GraphArrays(np.array([[10.0, 10.0], [100.0, 10.0]]), np.array([[0, 1]]))
    b = GraphArrays(np.array([[10.0, 200.0], [100.0, 200.0]]), np.array([[0, 1]]))
    assert abs(graph_iou(a, a) - 1.0) < 1e-9
    assert graph_iou(a, b) == 0.0
