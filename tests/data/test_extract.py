"""Off-lane poses and the samples cut there (algt.data.extract)."""

from __future__ import annotations

import itertools

import numpy as np

from algt.data.extract import array_reader, extract_offlane_sample, offlane_poses


def test_offlane_poses_keep_their_distance_from_every_lane():
    lanes = np.zeros((400, 400), np.uint8)
    lanes[200, :] = 255  # one horizontal lane
    lanes[:, 100] = 255  # and one vertical
    poses = list(itertools.islice(offlane_poses(lanes, np.random.default_rng(0), margin_px=20), 300))
    xy = np.array([p[:2] for p in poses])
    distance = np.minimum(np.abs(xy[:, 1] - 200), np.abs(xy[:, 0] - 100))
    assert distance.min() >= 29.5  # 30 px, up to the pixel the pose lies in
    assert xy.min() >= 19.5 and xy.max() <= 380.5  # inside the margin
    assert (xy[:, 1] < 200).any() and (xy[:, 1] > 200).any() and (xy[:, 0] < 100).any()  # every free region
    headings = np.array([p[2] for p in poses])
    assert headings.min() < -2.5 and headings.max() > 2.5  # any direction
    again = list(itertools.islice(offlane_poses(lanes, np.random.default_rng(0), margin_px=20), 300))
    assert again == poses  # deterministic


def test_no_offlane_pose_where_lanes_cover_the_world():
    lanes = np.zeros((300, 300), np.uint8)
    lanes[::40, :] = 255  # lanes 40 px apart: nowhere 30 px from all of them
    assert next(offlane_poses(lanes, np.random.default_rng(0)), None) is None


def test_an_offlane_sample_has_no_successor_graph_and_no_ego_lane():
    lanes = np.zeros((1200, 1200), np.uint8)
    lanes[600, :] = 255
    rgb = np.full((1200, 1200, 3), 90, np.uint8)
    drivable = (lanes > 0).astype(np.uint8) * 255
    sample = extract_offlane_sample("x_0", (600.0, 500.0, 0.0), array_reader(rgb), array_reader(drivable),
                                    array_reader(lanes))
    assert sample.graph.number_of_nodes() == 0 and not sample.sdf_ego_context.any()
    # facing +x from 100 px above the lane: the lane runs up the context, 100 px right of the ego
    assert sample.sdf_context[383, 356] == 255 and sample.sdf_context[383, 256] == 0
    assert sample.rgb_context[383, 256].tolist() == [90, 90, 90]
