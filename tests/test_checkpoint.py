"""Checkpoints: the weights hash catches damaged bytes; weights that do not fit their own config,
or a config without a section, are clear errors naming the file (issue 13, items 2 and 6)."""

import io

import pytest
import torch

from algt import models
from algt.checkpoint import content_digest, load_checkpoint, save_checkpoint, weights_digest
from algt.cli import main
from algt.config import load_config
from helpers_engine import TINY_MODEL, make_sample, write_samples


@pytest.fixture(scope="module")
def cfg():
    torch.set_num_threads(1)
    return load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])


@pytest.fixture(scope="module")
def checkpoint(cfg, tmp_path_factory):
    torch.manual_seed(0)
    model = models.build_model(dict(cfg["model"]))
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint-last.pt"
    save_checkpoint(path, model=model, optimizer=None, scheduler=None, step=0, config=cfg)
    return path


@pytest.fixture(scope="module")
def crop(tmp_path_factory):
    import cv2

    path = tmp_path_factory.mktemp("img") / "crop.png"
    cv2.imwrite(str(path), cv2.cvtColor(make_sample("x_0", 1).rgb_context, cv2.COLOR_RGB2BGR))
    return path


def _flip_inside_largest_tensor(src, dst, n=256):
    """Copy ``src`` to ``dst`` with ``n`` bytes inverted in the middle of the largest weight."""
    state = torch.load(src, weights_only=True)["model"]
    name = max(state, key=lambda k: state[k].numel() * state[k].element_size())
    raw = state[name].contiguous().reshape(-1).view(torch.uint8).numpy().tobytes()
    data = bytearray(src.read_bytes())
    at = data.find(raw[:4096])
    assert at >= 0, "tensor bytes are stored uncompressed in the zip"
    start = at + len(raw) // 2
    data[start:start + n] = bytes(b ^ 0xFF for b in data[start:start + n])
    dst.write_bytes(bytes(data))
    return name


def test_digest_covers_names_dtypes_and_bytes():
    a = {"w": torch.zeros(3), "b": torch.ones(2)}
    assert weights_digest(a) == weights_digest({"b": torch.ones(2), "w": torch.zeros(3)})
    assert weights_digest(a) != weights_digest({"w": torch.zeros(3), "c": torch.ones(2)})
    assert weights_digest(a) != weights_digest({"w": torch.zeros(3, dtype=torch.float64), "b": torch.ones(2)})
    b = {"w": torch.zeros(3), "b": torch.tensor([1.0, 1.0 + 2 ** -20])}
    assert weights_digest(a) != weights_digest(b)
    assert weights_digest({"s": torch.tensor(1.5, dtype=torch.bfloat16)})  # 0-d, 2-byte dtype


def test_damaged_weights_are_refused_naming_the_file(checkpoint, tmp_path, crop, capsys):
    damaged = tmp_path / "damaged.pt"
    name = _flip_inside_largest_tensor(checkpoint, damaged)
    # the damage is real: torch reads the file without complaint, with different weights
    raw = torch.load(damaged, weights_only=True)["model"]
    assert not torch.equal(raw[name], torch.load(checkpoint, weights_only=True)["model"][name])
    with pytest.raises(ValueError, match=r"damaged\.pt: damaged checkpoint: the model weights do not match"):
        load_checkpoint(damaged)
    assert main(["predict", str(damaged), "--image", str(crop), "--out", str(tmp_path / "g.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "damaged.pt: damaged checkpoint" in err
    assert not (tmp_path / "g.json").exists()


def test_intact_checkpoint_loads_and_an_old_one_without_hash_warns(checkpoint, tmp_path):
    ckpt = load_checkpoint(checkpoint)
    assert ckpt["weights_sha256"] == weights_digest(ckpt["model"])
    del ckpt["weights_sha256"]
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    (tmp_path / "old.pt").write_bytes(buf.getvalue())
    with pytest.warns(UserWarning, match="old.pt: checkpoint has no weights hash"):
        load_checkpoint(tmp_path / "old.pt")


def _rewritten(checkpoint, path, edit):
    ckpt = torch.load(checkpoint, weights_only=True)
    edit(ckpt)
    ckpt.pop("weights_sha256", None)
    ckpt["weights_sha256"] = weights_digest(ckpt["model"])  # an intact file, only inconsistent
    ckpt["checkpoint_sha256"] = content_digest(ckpt)
    torch.save(ckpt, path)
    return path


def test_weights_that_disagree_with_their_config(checkpoint, tmp_path, crop, capsys):
    bad = _rewritten(checkpoint, tmp_path / "mismatch.pt",
                     lambda c: c["config"]["model"].update(hidden_dim=48))
    assert main(["predict", str(bad), "--image", str(crop), "--out", str(tmp_path / "g.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "mismatch.pt: the weights do not fit the model of the checkpoint's own config" in err
    assert "shape (stored vs model)" in err and "Traceback" not in err
    assert not (tmp_path / "g.json").exists()


def test_weights_with_missing_tensors(checkpoint, tmp_path, crop, capsys):
    def drop(c):
        c["model"] = {k: v for i, (k, v) in enumerate(c["model"].items()) if i % 2}

    bad = _rewritten(checkpoint, tmp_path / "partial.pt", drop)
    assert main(["predict", str(bad), "--image", str(crop)]) == 2
    err = capsys.readouterr().err
    assert "partial.pt: the weights do not fit" in err and " missing: " in err


@pytest.mark.parametrize("section", ["postprocess", "model"])
def test_config_without_a_section(checkpoint, tmp_path, crop, capsys, section):
    bad = _rewritten(checkpoint, tmp_path / "nosection.pt", lambda c: c["config"].pop(section))
    assert main(["predict", str(bad), "--image", str(crop)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"algt predict: error: {bad}: checkpoint config has no {section!r} section (not written by "
                   "'algt train', or by an incompatible version)")


def test_resume_from_a_damaged_checkpoint_is_refused(checkpoint, tmp_path, capsys):
    damaged = tmp_path / "damaged.pt"
    _flip_inside_largest_tensor(checkpoint, damaged)
    write_samples(tmp_path / "samples", 2)
    assert main(["train", "--out", str(tmp_path / "run"), "--resume", str(damaged),
                 f"data.train_dir={tmp_path / 'samples'}"] + TINY_MODEL) == 2
    assert "damaged.pt: damaged checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
