"""``algt export``: the ONNX file run with onnxruntime predicts the same paths and scores (to 1e-4)
and the same graphs as the torch model; the TorchScript file gives the same outputs."""

import json

import numpy as np
import pytest
import torch

from algt.checkpoint import save_checkpoint
from algt.cli import main
from algt.config import load_config
from helpers_engine import TINY_MODEL

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A fixed small checkpoint (the ImageNet backbone of its PyPI wheel, seeded random weights
    elsewhere; every path kept) and its ONNX export. A random backbone would make the outputs all
    but independent of the image (and a preprocessing difference invisible)."""
    from algt import models

    d = tmp_path_factory.mktemp("export")
    torch.manual_seed(0)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0", "model.pretrained=true"])
    save_checkpoint(d / "ckpt.pt", model=models.build_model(dict(cfg["model"])), optimizer=None, scheduler=None,
                    step=0, config=cfg)
    assert main(["export", str(d / "ckpt.pt"), "--format", "onnx", "--out", str(d / "model.onnx")]) == 0
    return d


def _images():
    rng = np.random.default_rng(1)
    return [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for h, w in ((512, 512), (300, 700), (512, 512))]


def test_onnxruntime_predicts_the_same_paths_scores_and_graphs(exported):
    import algt

    torch_pred = algt.Predictor.from_checkpoint(exported / "ckpt.pt", device="cpu")
    onnx_pred = algt.Predictor.from_checkpoint(exported / "model.onnx")
    assert type(onnx_pred.model).__name__ == "OnnxModel"
    images, poses = _images(), [None, (350.0, 200.0, 135.0), (100.0, 400.0, -30.0)]
    a = torch_pred.predict_many(images, poses, batch_size=3)  # a batch of 3: the batch axis is dynamic
    b = onnx_pred.predict_many(images, poses, batch_size=2)
    assert np.abs(a[0].scores - a[2].scores).max() > 1e-2  # the outputs depend on the image
    for p, q in zip(a, b):
        np.testing.assert_allclose(q.scores, p.scores, rtol=0, atol=1e-4)
        np.testing.assert_allclose(np.stack(q.paths), np.stack(p.paths), rtol=0, atol=1e-4 * 256)  # 1e-4 of the ROI
        assert sorted(q.graph.edges) == sorted(p.graph.edges)
        np.testing.assert_allclose([q.graph.nodes[n]["pos"] for n in sorted(q.graph)],
                                   [p.graph.nodes[n]["pos"] for n in sorted(p.graph)], rtol=0, atol=1e-2)
    raw_t = torch_pred.model(torch.rand(2, 3, 512, 512, generator=torch.Generator().manual_seed(2)))
    raw_o = onnx_pred.model(torch.rand(2, 3, 512, 512, generator=torch.Generator().manual_seed(2)))
    for name in ("pred_logits", "pred_points"):
        np.testing.assert_allclose(raw_o[name].numpy(), raw_t[name].detach().numpy(), rtol=0, atol=1e-4)


def test_predict_command_runs_the_onnx_file(exported, tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "crop.png"), _images()[0])
    for model in ("ckpt.pt", "model.onnx"):
        out = tmp_path / f"{model}.json"
        assert main(["predict", str(exported / model), "--image", str(tmp_path / "crop.png"), "--out", str(out)]) == 0
    t, o = (json.loads((tmp_path / f"{m}.json").read_text()) for m in ("ckpt.pt", "model.onnx"))
    np.testing.assert_allclose([p["score"] for p in o["paths"]], [p["score"] for p in t["paths"]], atol=1e-4)


def test_torchscript_export_gives_the_same_outputs(exported, tmp_path):
    from algt.inference import load_predictor

    assert main(["export", str(exported / "ckpt.pt"), "--format", "torchscript", "--out", str(tmp_path / "m.ts")]) == 0
    files = {"algt.json": ""}
    scripted = torch.jit.load(str(tmp_path / "m.ts"), _extra_files=files)
    assert json.loads(files["algt.json"])["outputs"] == ["pred_logits", "pred_points"]
    model, _, _ = load_predictor(str(exported / "ckpt.pt"), torch.device("cpu"))
    x = torch.rand(3, 3, 512, 512, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        logits, points = scripted(x)
        ref = model(x)
    torch.testing.assert_close(logits, ref["pred_logits"], rtol=0, atol=1e-5)
    torch.testing.assert_close(points, ref["pred_points"], rtol=0, atol=1e-5)


def test_an_onnx_file_not_from_algt_export_is_a_clear_error(tmp_path, capsys):
    import onnx
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["images"], ["y"])], "g",
                              [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    onnx.save(helper.make_model(graph, ir_version=10, opset_imports=[helper.make_opsetid("", 17)]),
              str(tmp_path / "other.onnx"))
    image = tmp_path / "x.png"
    import cv2

    cv2.imwrite(str(image), np.zeros((64, 64, 3), np.uint8))
    out = tmp_path / "o.json"
    assert main(["predict", str(tmp_path / "other.onnx"), "--image", str(image), "--out", str(out)]) == 2
    assert "other.onnx: an ONNX model without algt metadata" in capsys.readouterr().err
