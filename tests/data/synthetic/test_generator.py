"""Rendered samples: files, geometry against the image, determinism, the stream."""

from __future__ import annotations

import numpy as np
import pytest

from algt.cli import main
from algt.data.sample import FILE_KINDS, list_samples, read_sample
from algt.graph import ROI_OFFSET
from algt.data.synthetic import STYLES, generate_samples, write_split
from algt.graph.io import load_benchmark_pickle, load_graph_pickle

SEED, COUNT = 5, 3


@pytest.fixture(scope="module")
def eval_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth-a")
    assert main(["synth", str(out), "--samples", str(COUNT), "--seed", str(SEED), "--split", "eval",
                 "--preview"]) == 0
    return out


@pytest.fixture(scope="module")
def samples(eval_dir):
    return [read_sample(eval_dir, i) for i in list_samples(eval_dir)]


def test_file_set_and_dtypes(eval_dir, samples):
    ids = list_samples(eval_dir)
    assert len(ids) == COUNT
    names = {p.name for p in eval_dir.iterdir()}
    assert names == {f"{i}-{f}" for i in ids for f in FILE_KINDS.values()} | {"annotations.pickle", "preview.png", "synth.json"}
    for s in samples:
        assert s.rgb_context.shape == (512, 512, 3) and s.rgb_context.dtype == np.uint8
        assert s.rgb.shape == (256, 256, 3)
        for a in (s.sdf_context, s.sdf_ego_context, s.drivable):
            assert a.shape == (512, 512) and a.dtype == np.uint8
        assert set(np.unique(s.drivable)) <= {0, 128, 255}
        assert list(s.graph.nodes) == list(range(s.graph.number_of_nodes()))
        assert all(p.dtype == np.float64 and p.shape == (2,) for _, p in s.graph.nodes(data="pos"))


def test_annotations_are_benchmark_format(eval_dir):
    ann = load_benchmark_pickle(eval_dir / "annotations.pickle")
    assert set(ann) <= set(STYLES)
    graphs = {sid: g for city in ann.values() for sid, g in city["eval"].items()}
    assert set(graphs) == set(list_samples(eval_dir))
    for sid, g in graphs.items():
        assert sid.startswith(next(c for c in ann if sid in ann[c]["eval"]))
        on_disk = load_graph_pickle(eval_dir / f"{sid}-graph.gpickle")
        assert list(g.edges) == list(on_disk.edges)


def test_ego_near_roi_bottom_centre_and_nodes_inside_roi(samples):
    for s in samples:
        g = s.graph
        assert g.number_of_nodes() >= 10
        ego = g.nodes[0]["pos"]
        assert np.linalg.norm(ego - [128, 255]) < 30  # pose noise sigma 5 px
        xy = np.array([p for _, p in g.nodes(data="pos")])
        assert (xy >= 0).all() and (xy < 256).all()
        assert max(d for _, d in g.in_degree()) <= 1  # a tree, like the real annotations


def test_graph_lies_on_rendered_lanes(samples):
    for s in samples:
        g = s.graph
        mids = np.array([(g.nodes[u]["pos"] + g.nodes[v]["pos"]) / 2 for u, v in g.edges]) + ROI_OFFSET
        cols, rows = np.round(mids).astype(int).T
        assert (s.sdf_ego_context[rows, cols] >= 200).all()
        assert (s.sdf_context[rows, cols] >= 200).all()
        # the painted road surface is under the lanes (the image agrees with the graph)
        assert np.mean(s.drivable[rows, cols] == 128) >= 0.98
        # and lane pixels look like road: asphalt is greyer than the image average off-road
        road = s.rgb_context[s.drivable == 128].astype(float)
        assert road.std(axis=1).mean() < 25


def test_same_seed_byte_identical_files(eval_dir, tmp_path):
    again = write_split(tmp_path, COUNT, SEED, split="eval", progress=False)
    for p in eval_dir.iterdir():
        if p.name != "preview.png":
            assert (again / p.name).read_bytes() == p.read_bytes(), p.name


def test_synth_levers_with_a_share_render_every_other_sample(eval_dir, tmp_path):
    assert main(["synth", str(tmp_path), "--samples", "2", "--seed", str(SEED), "--split", "eval",
                 "--levers", "canopy,camera", "--lever-share", "0.5"]) == 0
    first, second = list_samples(tmp_path)
    for name in (f"{first}-rgb-context.png", f"{first}-graph.gpickle", f"{second}-graph.gpickle",
                 f"{second}-drivable.png"):
        assert (tmp_path / name).read_bytes() == (eval_dir / name).read_bytes(), name
    assert (tmp_path / f"{second}-rgb-context.png").read_bytes() != (eval_dir / f"{second}-rgb-context.png").read_bytes()


def test_samples_rendered_otherwise_are_not_mixed_in(eval_dir, tmp_path):
    before = {p.name: p.read_bytes() for p in eval_dir.iterdir()}
    with pytest.raises(ValueError, match="synth-a.*holds samples rendered with .*'seed': 5.* write these to another"):
        write_split(eval_dir, COUNT, SEED, split="eval", progress=False, levers=("camera",))
    with pytest.raises(ValueError, match="holds samples rendered with"):
        write_split(eval_dir, COUNT, SEED + 1, split="eval", progress=False)
    assert {p.name: p.read_bytes() for p in eval_dir.iterdir()} == before  # nothing written
    write_split(eval_dir, COUNT, SEED, split="eval", progress=False, lever_share=0.5)  # no levers: the same images
    legacy = tmp_path / "legacy"  # written before synth.json: plain samples
    write_split(legacy, 1, SEED, split="eval", progress=False)
    (legacy / "synth.json").unlink()
    with pytest.raises(ValueError, match="'levers': \\[\\]"):
        write_split(legacy, 1, SEED, split="eval", progress=False, levers=("canopy",))


def test_negative_share_adds_samples_off_every_lane_and_keeps_the_others():
    from algt.data.extract import EGO_CONTEXT_XY

    plain = [s for _, s in generate_samples(12, SEED)]
    mixed = [s for _, s in generate_samples(16, SEED, negative_share=0.3)]
    negatives = [s for s in mixed if s.graph.number_of_nodes() == 0]
    assert 2 <= len(negatives) <= 10
    x, y = (int(v) for v in EGO_CONTEXT_XY)
    for s in negatives:
        assert s.sdf_context[y, x] == 0  # the ego 20 px or more from every lane (the SDF's clip)
        assert s.sdf_context.max() > 0 or s.drivable.max() == 0  # the lane raster is still drawn
        assert not s.sdf_ego_context.any()  # no ego lane to regress
    positives = [s for s in mixed if s.graph.number_of_nodes() > 0]
    for a, b in zip(positives, plain):  # the same poses, graphs and images as without negatives
        assert np.array_equal(a.rgb_context, b.rgb_context) and sorted(a.graph.edges) == sorted(b.graph.edges)
    assert [s.sample_id for s in mixed] == [f"{mixed[0].sample_id[:-3]}{k:03d}" for k in range(16)]  # ids in order
    with pytest.raises(ValueError, match="for the train split, not 'eval'"):
        next(generate_samples(1, SEED, "eval", negative_share=0.3))


def test_a_split_with_negatives_records_them_and_refuses_another_share(tmp_path):
    import json

    write_split(tmp_path, 2, SEED, progress=False, negative_share=0.5)
    assert json.loads((tmp_path / "synth.json").read_text())["negative_share"] == 0.5
    with pytest.raises(ValueError, match="'negative_share': 0.5"):
        write_split(tmp_path, 2, SEED, progress=False)
    write_split(tmp_path, 2, SEED, progress=False, negative_share=0.5)  # the same share: resumed, fine
    legacy = tmp_path / "legacy"  # written before synth.json had the key: no negatives
    write_split(legacy, 1, SEED, progress=False)
    (legacy / "synth.json").write_text(json.dumps({"seed": SEED, "split": "train", "levers": [], "lever_share": 1.0}))
    with pytest.raises(ValueError, match="'negative_share': 0.0"):
        write_split(legacy, 1, SEED, progress=False, negative_share=0.2)


def test_different_seed_differs(samples):
    (_, other), = list(generate_samples(1, SEED + 1, "eval"))
    assert not np.array_equal(other.rgb_context, samples[0].rgb_context)
    assert other.sample_id != samples[0].sample_id


def test_skips_complete_samples(eval_dir):
    before = {p.name: p.stat().st_mtime_ns for p in eval_dir.iterdir()}
    write_split(eval_dir, COUNT, SEED, split="eval", progress=False)
    after = {p.name: p.stat().st_mtime_ns for p in eval_dir.iterdir()}
    assert all(after[n] == t for n, t in before.items() if n.endswith(".png") and n != "preview.png")


def test_bad_split_is_a_clear_error():
    with pytest.raises(ValueError, match="split"):
        next(generate_samples(1, 0, "validation"))
