import numpy as np
import pytest

from algt.graph.curves import fit_bezier, resample_polyline
from algt.graph.representation import Representation
from algt.models import num_control_points

PATH = np.array([[128.0, 255.0], [128.0, 180.0], [150.0, 120.0], [220.0, 90.0]])


def test_defaults_and_sizes_follow_the_representation():
    assert Representation("polyline") == Representation("polyline", 20)
    assert Representation("bezier") == Representation("bezier", 10)
    assert Representation("polyline", 12).num_control_points == 12
    assert Representation("bezier", 4).num_control_points == 5  # n is the degree
    # a model config's representation: model.points is the same n
    assert num_control_points({"representation": "bezier", "points": None}) == 11
    assert Representation.from_config({"representation": "bezier", "points": 6}) == Representation("bezier", 6)
    with pytest.raises(ValueError, match="spline"):
        Representation("spline")


def test_encode_and_decode_match_the_curves():
    poly = Representation("polyline", 7)
    assert np.array_equal(poly.encode(PATH), resample_polyline(PATH, 7))
    assert np.array_equal(poly.decode(poly.encode(PATH)), resample_polyline(PATH, 7))  # points as they are
    bez = Representation("bezier", 3)
    control = bez.encode(PATH)
    assert np.array_equal(control, fit_bezier(PATH, 3))
    curve = bez.decode(control, samples=9)
    assert curve.shape == (9, 2) and np.allclose(curve[[0, -1]], PATH[[0, -1]])  # end points kept
