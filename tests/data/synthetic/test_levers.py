"""The renderer's realism levers: deterministic, pixels only, present in the statistics."""

from __future__ import annotations

import numpy as np
import pytest

from algt.data.synthetic.render import LEVERS, render_world
from algt.data.synthetic.stats import element_statistics, format_elements
from algt.data.synthetic.styles import STYLE_PRESETS
from algt.data.synthetic.world import build_world

SIZE = 1200  # a small world: seconds, not tens of seconds


def _render(levers, record=None, seed=4):
    rng = np.random.default_rng(seed)
    world = build_world(rng, SIZE)
    return render_world(world, STYLE_PRESETS["austin"], rng, levers, np.random.default_rng(99), record)


@pytest.fixture(scope="module")
def plain():
    return _render(())


@pytest.fixture(scope="module")
def full():
    record: dict = {}
    rgb, drivable = _render(LEVERS, record)
    return rgb, drivable, record


def test_levers_off_is_the_plain_renderer(plain):
    rng = np.random.default_rng(4)
    rgb, drivable = render_world(build_world(rng, SIZE), STYLE_PRESETS["austin"], rng)
    assert np.array_equal(rgb, plain[0]) and np.array_equal(drivable, plain[1])


def test_levers_are_deterministic_and_change_pixels_only(plain, full):
    rgb, drivable, record = full
    again = _render(LEVERS)
    assert np.array_equal(rgb, again[0])
    assert np.array_equal(drivable, plain[1])  # the lanes (and so the graph) stay
    assert np.abs(rgb.astype(int) - plain[0].astype(int)).mean() > 5


def test_each_lever_is_in_the_statistics(full):
    _, _, record = full
    with_canopy = record["canopy_over_road"]
    plain_record: dict = {}
    _render((), plain_record)
    assert with_canopy > plain_record["canopy_over_road"] + 0.03  # crowns close over the lanes
    assert record["canopy_trees"] > 0 and 18 <= record["canopy_mean_radius_px"] <= 45
    assert 0.6 <= record["camera_blur_px"] <= 1.6 and 35 <= record["camera_jpeg_quality"] <= 85
    stats = element_statistics(seed=3, worlds=1, levers=LEVERS, size=SIZE)
    assert {"canopy_over_road", "canopy_trees", "camera_blur_px", "camera_jpeg_quality"} <= set(stats)
    text = format_elements(stats, LEVERS)
    assert "canopy_trees" in text and "camera_jpeg_quality" in text
    assert "canopy_trees" not in element_statistics(seed=3, worlds=1, levers=(), size=SIZE)


def test_unknown_lever_is_refused():
    with pytest.raises(ValueError, match="unknown realism lever"):
        _render(("fog",))
