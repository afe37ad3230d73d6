"""Tiles spread over torchrun processes (gloo): two processes give the graph of one."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from algt.cli import main
from algt.graph.io import load_benchmark_pickle
from helpers_tiles import write_lanes_world

ARGS = ["--oracle", "--tile-size", "256", "--seed-headings", "4", "--no-progress"]


def _graph(out: Path):
    return load_benchmark_pickle(out / "full_lgp.pickle")["map"]["eval"]["map_0_0_0"]


def test_two_torchrun_processes_map_the_graph_of_one(tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists() and shutil.which("torchrun") is None:
        pytest.skip("torchrun is not installed")
    image, gt = write_lanes_world(tmp_path, 640, 384)  # 3 x 2 tiles: rank 0 maps 3, rank 1 maps 3
    assert main(["map", str(image), "--gt", str(gt), "--out", str(tmp_path / "one"), *ARGS]) == 0
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([str(torchrun if torchrun.exists() else "torchrun"), "--standalone", "--nproc_per_node", "2",
                           "-m", "algt", "map", str(image), "--gt", str(gt), "--out", str(tmp_path / "two"), *ARGS],
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    import json

    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    ranks = summary["tiling"]["per_rank"]
    assert summary["tiling"]["ranks"] == 2 and summary["tiling"]["tiles"] == 6
    assert [sorted(r["tiles"]) for r in ranks] == [[0, 2, 4], [1, 3, 5]]  # rank r maps tiles r::2
    one, two = _graph(tmp_path / "one"), _graph(tmp_path / "two")
    assert one.number_of_nodes() > 100
    assert list(one.nodes) == list(two.nodes) and sorted(one.edges) == sorted(two.edges)
    assert all(np.array_equal(one.nodes[n]["pos"], two.nodes[n]["pos"]) for n in one)
