"""Hostile input to the whole-area commands (map, evaluate --task full|planning, synth --task full,
paper-tables, and predict/oracle where they share the defect): one line, exit 2, nothing written
over an input, nothing silently wrong (issue 29; the limits: docs/reliability.md).

Each row of ``CASES`` is ``(argv, expected exit code, text stderr must contain, outputs that must
not exist, setup)``. ``{t}`` is the test's directory, ``{name}`` a file of the ``inputs`` fixture.
``setup(t, inputs)`` prepares what the row needs (a first run to resume, a lock held, ...) and
may return a check ``check(t, out, err)`` run after the command. Rows with exit code 0 are input
that must be accepted and scored right (with a warning where it says so). ``MEMORY_CASES`` run
the command in a child process under an address-space cap (``RLIMIT_AS``, as ``prlimit --as``):
a request for gigabytes must be refused before it is made.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import pickle
import resource
import shlex
import shutil
import stat
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
import pytest
import torch

from algt import models
from algt.checkpoint import save_checkpoint
from algt.config import load_config
from algt.data.synthetic.full import ANNOTATIONS_FILE, read_manifest, write_full_tiles
from algt.fileio import directory_lock
from algt.graph.io import load_benchmark_pickle
from algt.mapping import MapConfig
from algt.mapping.drive import MapRun
from helpers_engine import TINY_MODEL, write_samples
from helpers_faults import run_cli

TILE = "austin_0_39178_3232"  # tile 0 of seed 0 (write_full_tiles)
MAP = "map {t}/img.png --oracle --gt {gt.pickle} --tile-id " + TILE + " --seeding grid --max-poses 1 --no-progress"
MAP_MODEL = "map {t}/img.png --checkpoint {t}/ckpt.pt --tile-id " + TILE + " --seeding grid --max-poses 1 --no-progress"


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header declares ``width x height`` RGB pixels, with almost no data."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    torch.manual_seed(0)
    # a checkpoint with Adam state (exp_avg_sq filled by one step)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])
    model = models.build_model(dict(cfg["model"]))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    sum(p.float().pow(2).sum() for p in model.parameters()).backward()
    optimizer.step()
    save_checkpoint(d / "ckpt.pt", model=model, optimizer=optimizer, scheduler=None, step=1, config=cfg)
    ckpt = torch.load(d / "ckpt.pt", weights_only=True)
    moments = next(s["exp_avg_sq"] for s in ckpt["optimizer"]["state"].values() if s["exp_avg_sq"].numel() > 8)
    moments.view(-1)[3] += 1.0  # a flipped byte in the optimizer state; the stored digests are kept
    torch.save(ckpt, d / "optimizer-damaged.pt")
    bad = dict(cfg, postprocess={**cfg["postprocess"], "p_min": "high"})  # written so by hand, intact
    save_checkpoint(d / "pmin-string.pt", model=model, optimizer=None, scheduler=None, step=1, config=bad)
    write_samples(d / "samples", 2)
    # a 512 px Full-LGP tile, its GT in every broken form
    full = write_full_tiles(d / "full", tiles=1, seed=0, size=512, progress=False)
    entry = read_manifest(full)[0]
    assert entry["tile_id"] == TILE
    shutil.copy(full / entry["image"], d / "tile.png")
    shutil.copy(full / f"{TILE}-graph.gpickle", d / "tile.gpickle")
    shutil.copy(full / ANNOTATIONS_FILE, d / "gt.pickle")
    gt = load_benchmark_pickle(full / ANNOTATIONS_FILE)["austin"]["eval"][TILE]

    def dump(name, graph):
        (d / name).write_bytes(pickle.dumps({"austin": {"eval": {TILE: graph}}}))

    dump("gt-multi.pickle", nx.MultiDiGraph(gt))
    dump("pred-undirected.pickle", gt.to_undirected())
    no_pos, nan_pos = gt.copy(), gt.copy()
    del no_pos.nodes[next(iter(no_pos))]["pos"]
    nan_pos.nodes[next(iter(nan_pos))]["pos"] = np.array([np.nan, 1.0])
    dump("gt-nopos.pickle", no_pos)
    far = gt.copy()
    far.nodes[next(iter(far))]["pos"] = far.nodes[next(iter(far))]["pos"] + 1e12  # one node shifted by 1e12
    dump("gt-far.pickle", far)
    dump("gt-nan.pickle", nan_pos)
    big = nx.DiGraph()
    big.add_nodes_from((i, {"pos": np.array([float(i % 500), float(i // 500)])}) for i in range(60001))  # off the tile
    dump("pred-huge.pickle", big)
    # images
    (d / "huge-header.png").write_bytes(_png_header(100000, 100000))
    rgb = cv2.imread(str(d / "tile.png"))
    cv2.imwrite(str(d / "photo.jpg"), rgb)
    raw = (d / "photo.jpg").read_bytes()
    (d / "truncated.jpg").write_bytes(raw[:len(raw) // 2])
    raw = bytearray((d / "tile.png").read_bytes())
    raw[len(raw) // 2:len(raw) // 2 + 64] = bytes(64)
    (d / "corrupt.png").write_bytes(bytes(raw))
    cv2.imwrite(str(d / "one-px.png"), np.zeros((1, 1, 3), np.uint8))
    cv2.imwrite(str(d / "100px.png"), np.zeros((100, 100, 3), np.uint8))
    cv2.imwrite(str(d / "600px.png"), np.zeros((600, 600, 3), np.uint8))
    (d / "paper-data").mkdir()
    return d


def _image(t, inputs):
    """The tile's image as {t}/img.png (a row may replace it)."""
    shutil.copy(inputs / "tile.png", t / "img.png")


def _with_ckpt(t, inputs):
    _image(t, inputs)
    shutil.copy(inputs / "ckpt.pt", t / "ckpt.pt")


_PATCHES: list = []  # what a row's setup patched, undone after the row


@pytest.fixture(autouse=True)
def _undo_patches():
    yield
    while _PATCHES:
        _PATCHES.pop().undo()


def _first_run(argv_template, then):
    """Run the map once (a state to resume), then ``then(t, inputs)`` changes something."""
    def setup(t, inputs):
        _with_ckpt(t, inputs)
        assert run_cli(_fill(argv_template, t, inputs)) == 0
        assert (t / "m" / "map-state.pkl").is_file() or (t / "m" / "tiles" / "plan.json").is_file()
        return then(t, inputs)
    return setup


def _replace_image(t, inputs):
    rgb = cv2.imread(str(t / "img.png"))
    cv2.imwrite(str(t / "img.png"), np.ascontiguousarray(rgb[::-1]))  # same path, same size, other pixels


def _replace_checkpoint(t, inputs):
    torch.manual_seed(1)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])
    save_checkpoint(t / "ckpt.pt", model=models.build_model(dict(cfg["model"])), optimizer=None, scheduler=None,
                    step=0, config=cfg)


def _edit_state(edit):
    def then(t, inputs):
        path = t / "m" / "map-state.pkl"
        state = pickle.loads(path.read_bytes())
        edit(state)
        path.write_bytes(pickle.dumps(state))
    return then


def _state_dir(t, inputs):
    """map-state.pkl is a directory: refused before the driving starts (driving here is an error)."""
    _image(t, inputs)
    (t / "m" / "map-state.pkl").mkdir(parents=True)
    patch = pytest.MonkeyPatch()
    _PATCHES.append(patch)

    def drive(self, *args, **kwargs):
        raise RuntimeError("the work started before the outputs were checked")

    patch.setattr(MapRun, "run", drive)


def _input_inside_out(name, source):
    def setup(t, inputs):
        _image(t, inputs)
        (t / "m").mkdir()
        shutil.copy(inputs / source, t / "m" / name)
        before = (t / "m" / name).read_bytes()

        def check(t, out, err):
            assert (t / "m" / name).read_bytes() == before, f"{name} was overwritten"
        return check
    return setup


def _copy(name, to):
    def setup(t, inputs):
        _image(t, inputs)
        shutil.copy(inputs / name, t / to)
        before = (t / to).read_bytes()

        def check(t, out, err):
            assert (t / to).read_bytes() == before, f"{to} was overwritten"
        return check
    return setup


def _fifo(t, inputs):
    """A special file as --json (a FIFO here: the same check refuses /dev/full, which a broken
    check would replace by a regular file when the suite runs as root)."""
    os.mkfifo(t / "fifo")

    def check(t, out, err):
        assert stat.S_ISFIFO(os.stat(t / "fifo").st_mode), "the FIFO was replaced by a file"
    return check


def _symlinked_json(t, inputs):
    (t / "real").mkdir()
    (t / "link.json").symlink_to(t / "real" / "scores.json")

    def check(t, out, err):
        assert (t / "link.json").is_symlink(), "the link was replaced by a file"
        assert "overall" in json.loads((t / "real" / "scores.json").read_text())
    return check


def _locked(t, inputs):
    _image(t, inputs)
    lock = directory_lock(t / "m")
    lock.__enter__()  # held by this test (another fd: flock refuses the command's own open)

    def check(t, out, err):
        lock.__exit__(None, None, None)
        assert not (t / "m" / "full_lgp.pickle").exists()
    return check


def _planning_warns_and_routes_both_ways(t, inputs):
    def check(t, out, err):
        assert "are undirected graphs" in err and "both ways" in err
        overall = json.loads((t / "s.json").read_text())["overall"]
        assert overall["sr"] == 1.0 and overall["mmd"] < 1.0  # the GT's own routes, as the reference finds
    return check


def _full_warns(t, inputs):
    def check(t, out, err):
        assert "are undirected graphs" in err
    return check


def _multi_gt(t, inputs):
    _image(t, inputs)

    def check(t, out, err):
        assert (t / "m" / "full_lgp.pickle").is_file()
    return check


def _damaged_synth_tile(t, inputs):
    shutil.copytree(inputs / "full", t / "f")
    image = t / "f" / f"{TILE}-rgb.png"
    whole = image.read_bytes()
    image.write_bytes(whole[:len(whole) // 3])  # truncated after the run

    def check(t, out, err):
        assert image.read_bytes() == whole, "the truncated tile was kept"
    return check


# id: (argv, exit code, stderr fragment, outputs that must not exist, setup)
CASES = {
    # 1. tracebacks (the resampled-size cap: MEMORY_CASES, where a broken cap cannot take the suite's memory)
    "map-png-header-100000px": ("map {huge-header.png} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m", 2,
                                "huge-header.png: the image is 100000x100000 px", ["m"], None),
    "predict-png-header-100000px": ("predict {ckpt.pt} --image {huge-header.png} --out {t}/g.json", 2,
                                    "huge-header.png: the image is 100000x100000 px", ["g.json"], None),
    "map-multidigraph-gt": (MAP.replace("{gt.pickle}", "{gt-multi.pickle}") + " --out {t}/m", 0, "", [], _multi_gt),
    "map-state-without-graph": (MAP + " --out {t}/m", 2, "map-state.pkl: a damaged map state (KeyError", [],
                                _first_run(MAP + " --out {t}/m", _edit_state(lambda s: s.pop("graph")))),
    "map-state-without-queue": (MAP + " --out {t}/m", 2, "map-state.pkl: a damaged map state", [],
                                _first_run(MAP + " --out {t}/m", _edit_state(lambda s: s.pop("queue")))),
    "map-state-driven-none": (MAP + " --out {t}/m", 2, "map-state.pkl: a damaged map state (TypeError", [],
                              _first_run(MAP + " --out {t}/m", _edit_state(lambda s: s.update(driven=None)))),
    "paper-steps-scale-inf": ("paper-tables --data {paper-data} --out {t}/p --dry-run --steps-scale inf", 2,
                              "--steps-scale must be in (0, 100], got inf", ["p"], None),
    "predict-ckpt-p-min-string": ("predict {pmin-string.pt} --image {t}/img.png --out {t}/g.json", 2,
                                  "pmin-string.pt (its config): postprocess.p_min must be a number, got 'high'",
                                  ["g.json"], _image),
    "map-ckpt-p-min-string": ("map {t}/img.png --checkpoint {pmin-string.pt} --out {t}/m", 2,
                              "postprocess.p_min must be a number", ["m"], _image),
    "map-amp-fp16-on-cpu": ("map {t}/img.png --checkpoint {ckpt.pt} --device cpu --amp fp16 --out {t}/m", 2,
                            "amp 'fp16' is not available on cpu: choose none or bf16", ["m"], _image),
    # 2. resume checks the content, not the path
    "map-resume-image-replaced": (MAP + " --out {t}/m", 2, "map-state.pkl: a run with other inputs", [],
                                  _first_run(MAP + " --out {t}/m", _replace_image)),
    "map-tiled-resume-image-replaced": (MAP + " --tile-size 256 --out {t}/m", 2, "plan.json: a run with other inputs",
                                        [], _first_run(MAP + " --tile-size 256 --out {t}/m", _replace_image)),
    "map-resume-checkpoint-replaced": (MAP_MODEL + " --out {t}/m", 2, "map-state.pkl: a run with other inputs",
                                       [], _first_run(MAP_MODEL + " --out {t}/m", _replace_checkpoint)),
    # 3. every tensor of a checkpoint is checked
    "predict-optimizer-damaged": ("predict {optimizer-damaged.pt} --image {t}/img.png --out {t}/g.json", 2,
                                  "optimizer-damaged.pt: damaged checkpoint: its optimizer", ["g.json"], _image),
    "map-optimizer-damaged": ("map {t}/img.png --checkpoint {optimizer-damaged.pt} --out {t}/m", 2,
                              "optimizer-damaged.pt: damaged checkpoint", ["m"], _image),
    "train-resume-optimizer-damaged": ("train --out {t}/run --resume {optimizer-damaged.pt} data.train_dir={samples} "
                                       + " ".join(TINY_MODEL), 2, "optimizer-damaged.pt: damaged checkpoint",
                                       ["run"], None),
    # 4. outputs never over inputs or special files
    "evaluate-json-is-the-prediction": ("evaluate {t}/p.pickle {gt.pickle} --task full --json {t}/p.pickle", 2,
                                        "p.pickle: is also an input", [], _copy("gt.pickle", "p.pickle")),
    "oracle-out-is-the-gt": ("oracle {t}/a.pickle --out {t}/a.pickle", 2, "a.pickle: is also an input", [],
                             _copy("gt.pickle", "a.pickle")),
    "map-image-named-overlay-in-out": ("map {t}/m/overlay.png --oracle --gt {gt.pickle} --tile-id " + TILE
                                       + " --out {t}/m", 2, "overlay.png: is also an input", ["m/full_lgp.pickle"],
                                       _input_inside_out("overlay.png", "tile.png")),
    "map-gt-named-full-lgp-in-out": ("map {t}/img.png --oracle --gt {t}/m/full_lgp.pickle --tile-id " + TILE
                                     + " --out {t}/m", 2,
                                     "full_lgp.pickle: is also an input", ["m/overlay.png"],
                                     _input_inside_out("full_lgp.pickle", "gt.pickle")),
    "map-model-gt-named-full-lgp-in-out": ("map {t}/img.png --checkpoint {ckpt.pt} --gt {t}/m/full_lgp.pickle "
                                           "--tile-id " + TILE + " --out {t}/m", 2,
                                           "full_lgp.pickle: is also an input", ["m/overlay.png"],
                                           _input_inside_out("full_lgp.pickle", "gt.pickle")),
    "evaluate-json-is-a-fifo": ("evaluate {gt.pickle} {gt.pickle} --task full --json {t}/fifo", 2,
                                "fifo: is a device, FIFO or socket", [], _fifo),
    "evaluate-json-through-symlink": ("evaluate {gt.pickle} {gt.pickle} --task full --json {t}/link.json --no-progress",
                                      0, "", [], _symlinked_json),
    # 5. bad input that was accepted silently
    "map-truncated-jpeg": ("map {truncated.jpg} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m", 2,
                           "truncated.jpg: damaged image (image file is truncated", ["m"], None),
    "map-lane-min-prob-7": (MAP + " --out {t}/m --lane-min-prob 7", 2, "lane_min_prob must be in [0, 1]", ["m"],
                            _image),
    "map-seed-min-support-inf": (MAP + " --out {t}/m --seed-min-support inf", 2,
                                 "seed_min_support must be in [0, 1] (a fraction), got inf", ["m"], _image),
    "map-merge-radius-inf": (MAP + " --out {t}/m --merge-radius inf", 2,
                             "merge_radius must be > 0 px and finite, got inf", ["m"], _image),
    "map-lateral-offset-negative": (MAP + " --out {t}/m --lateral-offset -22", 2,
                                    "lateral_offset must be >= 0 px and finite, got -22.0", ["m"], _image),
    "map-lateral-passes-negative": (MAP + " --out {t}/m --lateral-passes -1", 2,
                                    "lateral_passes must be an integer >= 0, got -1", ["m"], _image),
    "map-gpickle-gt-wrong-tile": ("map {t}/img.png --oracle --gt {tile.gpickle} --tile-id austin_0_0_0 --out {t}/m", 2,
                                  "tile.gpickle: none of its", ["m"], _image),
    "map-1px-image": ("map {one-px.png} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m", 2,
                      "one-px.png: 1x1 px at 0.15 m/px is too small to map", ["m"], None),
    "map-100px-image": ("map {100px.png} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m", 2,
                        "100px.png: 100x100 px at 0.15 m/px is too small to map", ["m"], None),
    "oracle-points-0": ("oracle {gt.pickle} --points 0 --out {t}/o.pickle", 2, "--points must be >= 2, got 0",
                        ["o.pickle"], None),
    "oracle-d-max-nan": ("oracle {gt.pickle} --d-max nan --out {t}/o.pickle", 2,
                         "--d-max must be > 0 px and finite, got nan", ["o.pickle"], None),
    "paper-step-rate-nan": ("paper-tables --data {paper-data} --out {t}/p --dry-run --step-rate nan", 2,
                            "--step-rate must be a positive finite number of steps/s, got nan", ["p"], None),
    # 6. an undirected prediction: scored as the official evaluator does, with a warning
    "evaluate-planning-undirected": ("evaluate {pred-undirected.pickle} {gt.pickle} --task planning --no-progress "
                                     "--json {t}/s.json", 0,
                                     "", [], _planning_warns_and_routes_both_ways),
    "evaluate-full-undirected": ("evaluate {pred-undirected.pickle} {gt.pickle} --task full --no-progress", 0, "",
                                 [], _full_warns),
    # 7. invalid GT is an error
    "evaluate-full-gt-without-pos": ("evaluate {gt.pickle} {gt-nopos.pickle} --task full --json {t}/s.json", 2,
                                     f"annotation austin/eval/{TILE}: node", ["s.json"], None),
    "evaluate-full-gt-nan-pos": ("evaluate {gt.pickle} {gt-nan.pickle} --task full --json {t}/s.json", 2,
                                 "has non-finite pos", ["s.json"], None),
    "evaluate-planning-gt-without-pos": ("evaluate {gt.pickle} {gt-nopos.pickle} --task planning", 2,
                                         "has no 'pos' attribute", [], None),
    "evaluate-full-gt-undirected": ("evaluate {gt.pickle} {pred-undirected.pickle} --task full", 2,
                                    "undirected graph: lane graph annotations are directed", [], None),
    # 8. unbounded work (synth --size: MEMORY_CASES)
    "evaluate-full-60001-nodes": ("evaluate {pred-huge.pickle} {gt.pickle} --task full --json {t}/s.json", 2,
                                  "60001 nodes, more than algt scores on one tile (50000", ["s.json"], None),
    # 9. messages
    "evaluate-seed-negative": ("evaluate {gt.pickle} {gt.pickle} --task planning --seed -1", 2,
                               "--seed must be >= 0, got -1", [], None),
    "synth-seed-negative": ("synth --task full {t}/f --tiles 1 --size 512 --seed -1", 2,
                            "--seed must be >= 0, got -1", ["f"], None),
    "paper-steps-scale-nan": ("paper-tables --data {paper-data} --out {t}/p --dry-run --steps-scale nan", 2,
                              "--steps-scale must be in (0, 100], got nan", ["p"], None),
    "map-corrupt-png-one-line": ("map {corrupt.png} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m", 2,
                                 "corrupt.png: damaged image", ["m"], None),
    "map-state-is-a-directory": (MAP + " --out {t}/m", 2, "map-state.pkl: is a directory",
                                 ["m/full_lgp.pickle", "m/overlay.png", "m/summary.json"], _state_dir),
    # 10. synth resume rewrites a damaged tile
    "synth-resume-truncated-tile": ("synth --task full {t}/f --tiles 1 --size 512", 0, "", [], _damaged_synth_tile),
    # 11. one run per output directory
    "map-out-locked": (MAP + " --out {t}/m", 2, "m: is in use by another algt run", [], _locked),
    "map-tiled-out-locked": (MAP + " --tile-size 256 --out {t}/m", 2, "m: is in use by another algt run", [], _locked),
    # 1. (the overlay's geometry, found before the work): a GT node shifted by 1e12, a huge tile offset
    "map-gt-node-shifted-1e12": (MAP.replace("{gt.pickle}", "{gt-far.pickle}") + " --out {t}/m", 2,
                                 "beyond +-2^31 px", ["m"], _image),
    "map-huge-tile-offset": ("map {t}/img.png --checkpoint {ckpt.pt} --tile-id austin_0_1000000000000_0 --out {t}/m",
                             2, "tile id austin_0_1000000000000_0: its offset", ["m"], _image),
}


def _fill(template, t, inputs):
    text = template.replace("{t}", str(t))
    for name in sorted(os.listdir(inputs), key=len, reverse=True):
        text = text.replace("{" + name + "}", str(inputs / name))
    return shlex.split(text)


@pytest.mark.parametrize("case", sorted(CASES))
def test_whole_area_bad_input(case, inputs, tmp_path, capfd):
    template, code, fragment, absent, setup = CASES[case]
    check = setup(tmp_path, inputs) if setup else None
    capfd.readouterr()
    rc = run_cli(_fill(template, tmp_path, inputs))
    out, err = capfd.readouterr()  # the file descriptors: a C library's line would show here too
    assert rc == code, f"{case}: exit code {rc}, stderr: {err}"
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, f"{case}: not one line:\n{err}"
        assert lines[0].startswith("algt ") and ": error: " in lines[0], lines[0]
        assert fragment.replace("{t}", str(tmp_path)) in lines[0], f"{case}: {fragment!r} not in {lines[0]!r}"
    for pattern in absent:
        assert not list(tmp_path.glob(pattern)), f"{case}: {pattern} was written"
    assert not list(tmp_path.rglob(".*.tmp")), f"{case}: a temporary file was left behind"
    if check:
        check(tmp_path, out, err)


# id: (argv, stderr fragment); run as `python -m algt ...` under an address-space cap
MEMORY_CASES = {
    "map-gsd-20-asks-19-gb": ("map {600px.png} --oracle --gt {gt.pickle} --tile-id " + TILE
                              + " --gsd 20 --out {t}/m --no-progress",
                              "600px.png: at 0.15 m/px (from 20 m/px) the image is 80000x80000 px"),
    "map-png-header-30-gb": ("map {huge-header.png} --oracle --gt {gt.pickle} --tile-id " + TILE + " --out {t}/m --no-progress",
                             "the image is 100000x100000 px"),
    "synth-full-size-60000": ("synth --task full {t}/f --tiles 1 --size 60000", "--size must be in [512, 10000] px"),
}
ADDRESS_SPACE = 6 * 2 ** 30  # bytes: the interpreter with torch takes about 3.5 GB of address space


@pytest.mark.parametrize("field, value", [("lane_min_prob", 7.0), ("seed_min_support", math.inf),
                                          ("keep_min_support", math.nan), ("leaf_min_support", -0.1),
                                          ("merge_radius", math.inf), ("seed_nms_radius", math.nan),
                                          ("upstream_step", -1.0), ("upstream_step", math.inf),
                                          ("lateral_offset", math.nan), ("lateral_spacing", 0.0),
                                          ("lateral_min_prob", 1.5), ("lateral_passes", 1.5)])
def test_map_config_refuses_out_of_range_values(field, value):
    """The library's own check, for callers of map_image/map_array that bypass the command line."""
    with pytest.raises(ValueError, match=f"{field} must be"):
        MapConfig(**{field: value})


@pytest.mark.parametrize("case", sorted(MEMORY_CASES))
def test_memory_bounds_under_an_address_space_cap(case, inputs, tmp_path):
    template, fragment = MEMORY_CASES[case]

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "algt", *_fill(template, tmp_path, inputs)], capture_output=True,
                          text=True, preexec_fn=cap, env=env, timeout=300)
    assert proc.returncode == 2, f"{case}: exit code {proc.returncode}:\n{proc.stderr[-2000:]}"
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr


def test_overlay_of_a_20000_px_image_under_an_address_space_cap(tmp_path):
    """The overlay downscales the uint8 image first: a 20000 px image (1.2 GB) needs no float copy
    (4.8 GB), so it is drawn under a cap the float copy would exceed."""
    code = ("import networkx as nx, numpy as np; from algt.mapping.io import write_overlay; "
            f"write_overlay({str(tmp_path / 'overlay.png')!r}, np.full((20000, 20000, 3), 90, np.uint8), nx.DiGraph())")

    def cap():
        limit = ADDRESS_SPACE + 2 ** 30  # the interpreter, the image and a 2400 px canvas; not a float copy
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, preexec_fn=cap,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert cv2.imread(str(tmp_path / "overlay.png")).shape[:2] == (2400, 2400)


def test_lock_is_released_when_the_holder_ends(tmp_path):
    """The lock is the kernel's: a finished holder (however it ended) leaves the directory free."""
    with directory_lock(tmp_path / "m"):
        fd = os.open(tmp_path / "m" / ".algt.lock", os.O_RDWR)
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.close(fd)
    with directory_lock(tmp_path / "m"):  # free again
        pass
