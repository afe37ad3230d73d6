import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from shapely.geometry import LineString, Point

from algt.graph.curves import (
    arc_length,
    decode_path,
    encode_path,
    evaluate_bezier,
    fit_bezier,
    num_control_points,
    resample_polyline,
    to_normalised,
    to_pixels,
)

coords = st.floats(min_value=0.0, max_value=256.0, allow_nan=False)
polylines = arrays(np.float64, st.tuples(st.integers(2, 30), st.just(2)), elements=coords).filter(
    lambda p: np.all(np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-3)
)


@st.composite
def monotone_polylines(draw):
    """Polylines heading forward (|turn| < 80 deg from +x): arc position is unique along them."""
    steps = draw(st.lists(st.floats(0.5, 30.0), min_size=1, max_size=25))
    angles = draw(st.lists(st.floats(-1.4, 1.4), min_size=len(steps), max_size=len(steps)))
    moves = np.stack([np.cos(angles), np.sin(angles)], axis=1) * np.array(steps)[:, None]
    return np.vstack([[0.0, 0.0], np.cumsum(moves, axis=0)])


@settings(max_examples=150, deadline=None)
@given(polylines, st.integers(2, 40))
def test_resample_is_uniform_keeps_ends_and_stays_on_the_line(points, n):
    out = resample_polyline(points, n)
    assert out.shape == (n, 2)
    np.testing.assert_allclose(out[0], points[0], atol=1e-9)
    np.testing.assert_allclose(out[-1], points[-1], atol=1e-9)
    line = LineString(points)
    assert max(line.distance(Point(p)) for p in out) < 1e-6


@settings(max_examples=150, deadline=None)
@given(monotone_polylines(), st.integers(2, 40))
def test_resample_spacing_is_equal_along_the_line(points, n):
    out = resample_polyline(points, n)
    line = LineString(points)
    s = np.array([line.project(Point(p)) for p in out])
    np.testing.assert_allclose(np.diff(s), line.length / (n - 1), atol=1e-6 * max(1.0, line.length))


@st.composite
def lane_like_controls(draw):
    """Degree-5 control polygons that advance steadily (like a lane): every leg goes forward by
    5-60 px and sideways by at most as much (headings within 45 degrees of straight ahead)."""
    dy = np.array(draw(st.lists(st.floats(5.0, 60.0), min_size=6, max_size=6)))
    slope = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)))
    return np.stack([128.0 + np.cumsum(slope * dy), 255.0 - np.cumsum(dy)], axis=1)


@settings(max_examples=100, deadline=None)
@given(lane_like_controls(), st.integers(30, 80))
def test_bezier_fit_recovers_a_sampled_bezier_curve(control, m):
    curve = evaluate_bezier(control, m)
    refit = fit_bezier(curve, degree=5)
    # chord-length parameters differ from the true ones, so compare the curves, not the controls
    dense = evaluate_bezier(refit, 200)
    line = LineString(curve)
    assert max(line.distance(Point(p)) for p in dense) < 0.02 * line.length + 0.5


@settings(max_examples=100, deadline=None)
@given(polylines, st.integers(1, 12))
def test_bezier_fit_keeps_endpoints_and_is_finite(points, degree):
    control = fit_bezier(points, degree)
    assert control.shape == (degree + 1, 2)
    assert np.all(np.isfinite(control))
    np.testing.assert_allclose(control[0], points[0])
    np.testing.assert_allclose(control[-1], points[-1])
    curve = evaluate_bezier(control, 7)
    np.testing.assert_allclose(curve[0], points[0], atol=1e-9)
    np.testing.assert_allclose(curve[-1], points[-1], atol=1e-9)


def test_straight_line_is_exact_in_both_representations():
    points = np.stack([np.full(15, 128.0), np.linspace(255, 0, 15)], axis=1)
    for rep in ("polyline", "bezier"):
        decoded = decode_path(encode_path(points, rep), rep, 20)
        assert np.abs(decoded[:, 0] - 128.0).max() < 1e-9
        np.testing.assert_allclose(decoded[:, 1], np.linspace(255, 0, 20), atol=1e-6)


def test_degenerate_paths():
    single = np.array([[10.0, 20.0]])
    assert np.all(resample_polyline(single, 5) == [10.0, 20.0])
    assert np.all(fit_bezier(single, 3) == [10.0, 20.0])
    with pytest.raises(ValueError):
        resample_polyline(np.zeros((0, 2)), 5)
    with pytest.raises(ValueError, match="unknown representation"):
        encode_path(single, "spline")


def test_batched_bezier_evaluation_and_counts():
    control = np.random.default_rng(0).uniform(0, 256, size=(4, 3, 11, 2))
    assert evaluate_bezier(control, 20).shape == (4, 3, 20, 2)
    assert num_control_points("polyline", 20) == 20
    assert num_control_points("bezier", 10) == 11


@given(arrays(np.float64, (5, 2), elements=coords))
def test_normalisation_round_trip(points):
    norm = to_normalised(points)
    assert np.all((norm >= 0) & (norm <= 1))
    np.testing.assert_allclose(to_pixels(norm), points, rtol=1e-12, atol=1e-12)
