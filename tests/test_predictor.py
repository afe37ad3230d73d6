"""``algt.Predictor``: checkpoint -> networkx graphs from Python, in the pixels of the input image,
from the default pose or any pose; ``map`` is :func:`algt.mapping.map_array`'s graph."""

import subprocess
import sys

import cv2
import networkx as nx
import numpy as np
import pytest

import algt
from helpers_predict import known_prediction_checkpoint

YS = np.arange(250.0, 39.0, -30.0)
A = np.stack([np.full(8, 128.0), YS], axis=1)  # straight ahead of the ego (ROI (128, 255)), score 0.9
C = np.stack([np.full(8, 40.0), YS], axis=1)  # 88 px to its left, score 0.3
PATHS, SCORES = [A, C], [0.9, 0.3]


@pytest.fixture(scope="module")
def predictor(tmp_path_factory):
    path = known_prediction_checkpoint(tmp_path_factory.mktemp("known") / "ckpt.pt", PATHS, SCORES,
                                       "postprocess.p_min=0.2")
    return algt.Predictor.from_checkpoint(path, device="cpu")


def _positions(graph: nx.DiGraph) -> np.ndarray:
    return np.array(sorted(tuple(np.round(p, 3)) for _, p in graph.nodes(data="pos")))


def test_import_algt_is_light():
    code = "import sys, algt; assert 'torch' not in sys.modules; assert algt.Predictor.__name__ == 'Predictor'"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_default_pose_on_a_context_crop_gives_the_roi_graph_shifted(predictor):
    pred = predictor.predict(np.zeros((512, 512, 3), np.uint8))
    assert isinstance(pred.graph, nx.DiGraph) and pred.pose == (256.0, 383.0, 0.0)
    np.testing.assert_allclose(_positions(pred.graph), _positions(pred.roi_graph) + 128, atol=1e-3)
    np.testing.assert_allclose(sorted(map(tuple, _positions(pred.graph))), sorted(map(tuple, np.concatenate(
        [A, C]) + 128)), atol=1e-3)
    np.testing.assert_allclose(pred.scores, SCORES, atol=1e-4)
    np.testing.assert_allclose(pred.paths[0], A + 128, atol=1e-3)
    assert all(0.29 < s < 0.91 for _, s in pred.graph.nodes(data="score"))


def test_any_pose_on_a_large_image_rotates_and_places_the_graph(predictor):
    """Heading 90 (east): 'ahead' is +x, 'left' is -y; ROI (u, v) is (255 - v) px ahead of the
    ego and (u - 128) px to its right."""
    rgb = np.zeros((700, 1000, 3), np.uint8)
    x0, y0 = 600.0, 300.0
    pred = predictor.predict(rgb, pose=(x0, y0, 90.0))
    expect = lambda p: np.column_stack([x0 + 255 - p[:, 1], y0 + p[:, 0] - 128])  # noqa: E731
    np.testing.assert_allclose(pred.paths[0], expect(A), atol=1e-3)
    np.testing.assert_allclose(pred.paths[1], expect(C), atol=1e-3)
    np.testing.assert_allclose(_positions(pred.graph), sorted(map(tuple, np.round(np.concatenate(
        [expect(A), expect(C)]), 3))), atol=1e-3)
    ahead = max(pred.graph.edges, key=lambda e: pred.graph.nodes[e[1]]["pos"][0])  # edges point east
    assert pred.graph.nodes[ahead[1]]["pos"][0] > pred.graph.nodes[ahead[0]]["pos"][0]
    with pytest.raises(ValueError, match="finite"):
        predictor.predict(rgb, pose=(np.nan, 1.0, 0.0))


def test_a_file_at_another_resolution_gives_its_own_pixels(predictor, tmp_path):
    """A 0.3 m/px PNG is resampled x2 for the model; poses and results are in the file's pixels."""
    cv2.imwrite(str(tmp_path / "half.png"), np.zeros((300, 400, 3), np.uint8))
    pred = predictor.predict(tmp_path / "half.png", pose=(200.0, 150.0, 0.0), gsd=0.3)
    # model px: ego (400.5 - 0.5 * ...) -> ROI (128, 255); back: source = (model + 0.5) / 2 - 0.5
    ego_model = np.array([(200.0 + 0.5) * 2 - 0.5, (150.0 + 0.5) * 2 - 0.5])
    model_a = ego_model + (A - [128.0, 255.0])
    np.testing.assert_allclose(pred.paths[0], (model_a + 0.5) / 2 - 0.5, atol=1e-3)


def test_map_is_map_array_in_input_pixels(predictor):
    from algt.mapping import MapConfig, ModelDriver, map_array

    rgb = np.full((160, 200, 3), 80, np.uint8)
    config = MapConfig(seed_spacing=64, seed_headings=2, max_poses=12, batch_size=8, seeding="grid")
    graph = predictor.map(rgb, config)
    reference = map_array(rgb, ModelDriver(predictor.model, predictor.postprocess, predictor.device), config)
    assert graph.number_of_nodes() == reference.number_of_nodes() > 0
    np.testing.assert_allclose(_positions(graph), _positions(reference))
    assert sorted(graph.edges) == sorted(reference.edges)
