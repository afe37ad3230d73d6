import json

import cv2
import numpy as np
import pytest
import torch

from algt.checkpoint import save_checkpoint
from algt.cli import main
from algt.config import load_config
from algt.graph.io import load_benchmark_pickle
from helpers_engine import TINY_MODEL, make_sample, write_samples


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from algt import models

    torch.set_num_threads(1)
    cfg = load_config(None, TINY_MODEL + ["model.backbone=efficientnet_lite0", "postprocess.p_min=0.0"])
    model = models.build_model(dict(cfg["model"]))
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint-last.pt"
    save_checkpoint(path, model=model, optimizer=None, scheduler=None, step=0, config=cfg)
    return path


def test_predict_sample_dir_writes_submission_and_figures(checkpoint, tmp_path):
    ids = write_samples(tmp_path / "samples", 2, city="miami")
    out, viz = tmp_path / "sub.pickle", tmp_path / "viz"
    assert main(["predict", str(checkpoint), str(tmp_path / "samples"), "--out", str(out), "--viz", str(viz)]) == 0
    sub = load_benchmark_pickle(out)
    assert set(sub) == {"miami"} and sorted(sub["miami"]["eval"]) == ids
    g = sub["miami"]["eval"][ids[0]]
    assert g.number_of_nodes() > 0 and all(len(p) == 2 for _, p in g.nodes(data="pos"))
    for sid in ids:
        figure = cv2.imread(str(viz / f"{sid}-pred.png"))
        assert figure is not None and figure.shape[1] > figure.shape[0] * 2  # three panels side by side


def test_predict_single_image_and_bad_images(checkpoint, tmp_path, capsys):
    rgb = make_sample("x_0", 1).rgb_context
    crop = tmp_path / "crop.png"
    cv2.imwrite(str(crop), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    out = tmp_path / "graph.json"
    assert main(["predict", str(checkpoint), "--image", str(crop), "--out", str(out), "--viz", str(tmp_path / "v.png")]) == 0
    graph = json.loads(out.read_text())
    assert graph["nodes"] and (tmp_path / "v.png").is_file()

    roi = tmp_path / "roi.png"
    cv2.imwrite(str(roi), rgb[128:384, 128:384])
    assert main(["predict", str(checkpoint), "--image", str(roi), "--out", str(out)]) == 0
    assert "padded" in capsys.readouterr().err

    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    assert main(["predict", str(checkpoint), "--image", str(bad), "--out", str(out)]) == 2
    assert "bad.png: not a readable image" in capsys.readouterr().err
    cv2.imwrite(str(bad), np.zeros((512, 512), np.uint8))
    assert main(["predict", str(checkpoint), "--image", str(bad), "--out", str(out)]) == 2
    assert "3 channels, got 1" in capsys.readouterr().err


def test_incomplete_sample_is_a_warning_and_a_count(checkpoint, tmp_path, capsys):
    ids = write_samples(tmp_path / "samples", 3, city="miami")
    (tmp_path / "samples" / f"{ids[1]}-graph.gpickle").unlink()  # a copy cut short
    out = tmp_path / "sub.pickle"
    assert main(["predict", str(checkpoint), str(tmp_path / "samples"), "--out", str(out)]) == 0
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert f"warning: 1 incomplete sample(s) in {tmp_path / 'samples'} have no graph file" in err
    assert f"e.g. {ids[1]}" in err and "wrote 2 predictions" in err and "(1 incomplete sample(s) skipped)" in err
    assert sorted(load_benchmark_pickle(out)["miami"]["eval"]) == [ids[0], ids[2]]
