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


def test_lever_share_mixes_both_renderings_of_one_world():
    """At a share of 0.5 every odd sample of a world is cut from its lever rendering, every even
    one from its plain rendering, at the same poses and with the same graphs."""
    import itertools

    from algt.data.synthetic.generator import uses_levers, world_samples

    def first(levers, share, n=4):
        return [s for _, s in itertools.islice(world_samples(5, "eval", 0, levers, share), n)]

    mixed, plain, levered = first(LEVERS, 0.5), first((), None), first(LEVERS, 1.0)
    assert [uses_levers(k, 0.5) for k in range(4)] == [False, True, False, True]
    for k, (m, p, v) in enumerate(zip(mixed, plain, levered)):
        assert m.sample_id == p.sample_id == v.sample_id
        assert np.array_equal(m.rgb_context, (v if k % 2 else p).rgb_context)
        assert not np.array_equal(m.rgb_context, (p if k % 2 else v).rgb_context)
        assert np.array_equal(m.sdf_ego_context, p.sdf_ego_context)
        assert list(m.graph.edges) == list(p.graph.edges)
        assert all(np.array_equal(m.graph.nodes[n]["pos"], p.graph.nodes[n]["pos"]) for n in p.graph)
    assert sum(uses_levers(k, 0.25) for k in range(256)) == 64
    with pytest.raises(ValueError, match="lever share"):
        first(LEVERS, 1.5)
