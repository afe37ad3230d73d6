"""LaneField: votes by position and direction, smoothed into a field in units of predictions."""

import math

import numpy as np
import pytest

from algt.mapping.field import LaneField
from helpers_graphs import path_graph


def _lane(field: LaneField, y: float, copies: int = 1, x0: float = 20.0, x1: float = 180.0) -> None:
    for _ in range(copies):
        field.add_segments(np.array([[x0, y]]), np.array([[x1, y]]))


def test_one_prediction_gives_about_one_vote_on_its_line_and_none_across_or_against():
    field = LaneField(200, 100)
    _lane(field, 40.0)
    field.finalize()
    on = field.strength(np.array([[100.0, 40.0]]), 0.0)[0]
    assert 0.75 < on < 1.2  # units: predictions through here (a line between cell centres peaks lower)
    assert field.strength(np.array([[100.0, 52.0]]), 0.0)[0] < 0.05 * on  # 12 px across
    assert field.strength(np.array([[100.0, 40.0]]), math.pi)[0] < 0.01 * on  # against the lane
    assert field.strength(np.array([[100.0, 40.0]]), math.pi / 2)[0] < 0.05 * on  # a crossing direction


def test_votes_add_up_and_the_ridge_and_direction_are_found():
    field = LaneField(200, 100)
    _lane(field, 40.0, copies=3)
    field.add_graph(path_graph([(20, 43.0), (180, 43.0)]))  # one more, 3 px off
    field.finalize()
    assert 2.6 < field.strength(np.array([[100.0, 40.5]]), 0.0)[0] < 3.6  # 3 on the line, a part of the 4th
    x, y = field.ridge(100.0, 47.0, 0.0, search=8)
    assert abs(y - 40.75) < 0.5 and abs(x - 100.0) < 1e-9  # the weighted centre line, moved across only
    assert abs(field.direction(100.0, 41.0, 0.2)) < 0.05  # within 3 degrees from a guess 11 degrees off


def test_peaks_strongest_first_and_the_lane_gate():
    field = LaneField(200, 100)
    _lane(field, 30.0, copies=2)
    _lane(field, 70.0, copies=1)
    keep = np.ones(field.shape, dtype=bool)
    keep[: field.shape[0] // 2] = False  # no lanes in the top half
    field.finalize(keep)
    xy, heading, strength = field.peaks(0.5)
    assert len(xy) and np.all(np.diff(strength) <= 0)
    assert np.all(xy[:, 1] > 50) and np.allclose(heading, 0.0)


def test_finalized_field_takes_no_more_votes_and_bad_settings_are_refused():
    field = LaneField(50, 50)
    field.finalize()
    with pytest.raises(RuntimeError):
        field.add_segments(np.zeros((1, 2)), np.ones((1, 2)))
    with pytest.raises(ValueError):
        LaneField(50, 50, cell=0)

