"""``write_overlay``: bounded memory on a large image, never an error for geometry far off the
image, and a legend and scale bar that are drawn."""

import tracemalloc

import cv2
import networkx as nx
import numpy as np

from algt.mapping.io import write_overlay
from algt.mapping.overlay import clip_segment, nice_length
from helpers_graphs import path_graph


def _is(pixels: np.ndarray, colour) -> np.ndarray:
    """Pixels of about ``colour`` (anti-aliased lines blend into the background)."""
    return (np.abs(pixels.astype(int) - colour) < 80).all(axis=-1)




def test_a_large_image_is_downscaled_before_any_copy(tmp_path):
    """A float32 copy of a 3000 x 4000 image is 144 MB, a uint8 one 36 MB; the canvas of
    max_side 400 is 0.4 MB: the overlay must allocate about the canvas."""
    rgb = np.full((3000, 4000, 3), 200, np.uint8)
    graph = path_graph([(100, 100), (3900, 2900)])
    tracemalloc.start()
    try:
        write_overlay(tmp_path / "o.png", rgb, graph, max_side=400)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8e6, f"{peak / 1e6:.0f} MB allocated for a 0.4 MB canvas"
    assert cv2.imread(str(tmp_path / "o.png")).shape == (300, 400, 3)


def test_geometry_far_off_the_image_is_clipped_or_skipped(tmp_path):
    rgb = np.zeros((200, 300, 3), np.uint8)
    far = path_graph([(1e12, 1e12), (1e12 + 50, 1e12)])  # GT shifted by 1e12 (int overflow in OpenCV)
    across = path_graph([(-1e9, 100.0), (1e9, 100.0)])  # a line through the image from far outside
    bad = path_graph([(np.nan, 0.0), (10.0, 10.0), (np.inf, 5.0)])
    write_overlay(tmp_path / "o.png", rgb, nx.union(across, bad, rename=("a", "b")), gt=far)
    canvas = cv2.cvtColor(cv2.imread(str(tmp_path / "o.png")), cv2.COLOR_BGR2RGB)
    row = canvas[100, 60:240]
    assert _is(row, (0, 255, 255)).mean() > 0.9  # the far line's part inside is drawn
    a, b, end_inside = clip_segment(np.array([-10.0, 5.0]), np.array([10.0, 5.0]), 4, 8)
    assert list(a) == [0.0, 5.0] and list(b) == [4.0, 5.0] and not end_inside
    assert clip_segment(np.array([-10.0, -5.0]), np.array([-1.0, -1.0]), 4, 8) is None


def test_legend_and_scale_bar(tmp_path):
    rgb = np.zeros((512, 512, 3), np.uint8)
    write_overlay(tmp_path / "o.png", rgb, nx.DiGraph(), gt=path_graph([(400, 400), (450, 400)]))
    canvas = cv2.cvtColor(cv2.imread(str(tmp_path / "o.png")), cv2.COLOR_BGR2RGB)
    legend = canvas[:80, :300]
    assert _is(legend, (0, 255, 255)).sum() > 20  # the prediction's sample arrow
    assert _is(legend, (255, 0, 255)).sum() > 20  # the GT's
    assert _is(legend, (255, 255, 255)).sum() > 50  # the labels
    bar = canvas[-30:, :150]  # 512 px x 0.15 m = 76.8 m wide: a 10 m bar (66.7 px) bottom left
    white_columns = np.flatnonzero((bar == (255, 255, 255)).all(axis=2).any(axis=0))
    assert 60 <= white_columns.max() - white_columns.min() <= 75
    assert [nice_length(m) for m in (15.36, 0.9, 4.0, 730.0)] == [10.0, 0.5, 2.0, 500.0]
