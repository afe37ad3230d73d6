"""``algt predict --images DIR|GLOB``: plain images of any size, no GT, a pose per image (default
or a CSV); one JSON per image with every path's score and the coordinate frame; nothing written
next to the inputs."""

import json

import cv2
import numpy as np
import pytest
import torch

from algt.checkpoint import save_checkpoint
from algt.cli import main
from algt.config import load_config
from helpers_engine import TINY_MODEL
from helpers_predict import known_prediction_checkpoint

YS = np.arange(250.0, 39.0, -30.0)
A = np.stack([np.full(8, 128.0), YS], axis=1)  # straight ahead of the ego, score 0.9
SIZES = {"a.png": (300, 200), "b.jpg": (512, 512), "c.png": (640, 480)}  # width, height


@pytest.fixture(scope="module")
def random_checkpoint(tmp_path_factory):
    from algt import models

    torch.manual_seed(0)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint-last.pt"
    save_checkpoint(path, model=models.build_model(dict(cfg["model"])), optimizer=None, scheduler=None, step=0,
                    config=cfg)
    return path


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "photos"
    d.mkdir()
    rng = np.random.default_rng(0)
    for name, (w, h) in SIZES.items():
        cv2.imwrite(str(d / name), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    (d / "notes.txt").write_text("not an image")
    return d


def test_a_folder_of_plain_images_gives_a_json_per_image(random_checkpoint, folder, tmp_path, capsys):
    out, viz = tmp_path / "out", tmp_path / "viz"
    before = sorted(p.name for p in folder.iterdir())
    assert main(["predict", str(random_checkpoint), "--images", str(folder), "--out", str(out),
                 "--viz", str(viz), "--batch-size", "2"]) == 0
    assert "3 prediction(s)" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written next to the inputs
    for name, (w, h) in SIZES.items():
        stem = name.split(".")[0]
        record = json.loads((out / f"{stem}.json").read_text())
        assert record["image"] == name and record["image_size_px"] == [w, h]
        assert record["pose"] == {"x": w / 2, "y": h / 2 + 127, "heading_deg": 0.0}  # the default pose
        assert record["coordinate_frame"]["kind"] == "image_pixels" and record["coordinate_frame"].get("crs") is None
        scores = [p["score"] for p in record["paths"]]
        assert len(scores) == 4 and scores == sorted(scores, reverse=True) and all(0 < s < 1 for s in scores)
        assert all(len(p["points"]) == 8 for p in record["paths"])
        assert record["nodes"] and len(record["node_scores"]) == len(record["nodes"])
        lanes = record["lanes"]
        assert {i for lane in lanes for i in lane["nodes"]} == set(range(len(record["nodes"])))
        assert cv2.imread(str(viz / f"{stem}-pred.png")) is not None


def test_default_output_is_under_runs_predict_not_the_input_folder(random_checkpoint, folder, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["predict", str(random_checkpoint), "--images", str(folder / "*.png"), "--no-progress"]) == 0
    assert sorted(p.name for p in (work / "runs" / "predict").iterdir()) == ["a.json", "c.json"]  # the glob's
    assert main(["predict", str(random_checkpoint), "--image", str(folder / "b.jpg")]) == 0
    assert (work / "runs" / "predict" / "b.json").is_file()
    assert not any(p.suffix == ".json" for p in folder.iterdir())


def test_poses_csv_places_each_prediction(folder, tmp_path, capsys):
    """The known checkpoint predicts path A (straight ahead) from every pose: from (x0, y0) facing
    east (90 degrees) its points lie (255 - v) px to the east."""
    ckpt = known_prediction_checkpoint(tmp_path / "known.pt", [A, A + [60.0, 0.0]], [0.9, 0.1])
    poses = tmp_path / "poses.csv"
    poses.write_text("image,x,y,heading\na.png,100,150,90\nb.jpg,256,383,0\nc.png,320,240,180\n")
    out = tmp_path / "out"
    assert main(["predict", str(ckpt), "--images", str(folder), "--poses", str(poses), "--out", str(out)]) == 0
    east = json.loads((out / "a.json").read_text())
    assert east["pose"] == {"x": 100.0, "y": 150.0, "heading_deg": 90.0}
    best = east["paths"][0]
    assert best["score"] == pytest.approx(0.9, abs=1e-4)
    np.testing.assert_allclose(best["points"], np.column_stack([100 + 255 - A[:, 1], 150 + A[:, 0] - 128]), atol=1e-2)
    south = json.loads((out / "c.json").read_text())["paths"][0]["points"]  # facing down: y grows ahead
    np.testing.assert_allclose(south, np.column_stack([320 - (A[:, 0] - 128), 240 + 255 - A[:, 1]]), atol=1e-2)

    poses.write_text("image,x,y,heading\na.png,100,150,90\n")
    assert main(["predict", str(ckpt), "--images", str(folder), "--poses", str(poses), "--out", str(out)]) == 2
    assert "no pose for b.jpg" in capsys.readouterr().err
    poses.write_text("image,x,y,heading\na.png,100,north,90\n")
    assert main(["predict", str(ckpt), "--images", str(folder), "--poses", str(poses), "--out", str(out)]) == 2
    assert "poses.csv line 2: x, y and heading must be numbers" in capsys.readouterr().err
    assert main(["predict", str(ckpt), "--images", str(tmp_path / "none-*.png"), "--out", str(out)]) == 2
    assert "no image files" in capsys.readouterr().err
