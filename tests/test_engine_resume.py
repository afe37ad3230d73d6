"""Resuming a run: stale temporaries removed, the same run or an explicit change, no duplicate logs."""

import json
import shutil

import pytest
import torch
import yaml

from algt.checkpoint import load_checkpoint
from algt.cli import main
from algt.config import load_config
from algt.training import fit
from helpers_engine import TINY_MODEL, sample_dir_fixture, write_samples


sample_dir = sample_dir_fixture(2)


def tiny_cfg(sample_dir, *extra):
    torch.set_num_threads(1)
    return load_config(None, TINY_MODEL + [
        f"data.train_dir={sample_dir}", "data.batch_size=2", "data.augment.enabled=false",
        "train.warmup_steps=1", "train.log_every=1", "train.val_every=0",
        "train.ckpt_every=2", "train.threads=1", "stages=[{name: paths, steps: 4}]", *extra])


@pytest.fixture(scope="module")
def killed_run(sample_dir, tmp_path_factory):
    """A run killed after step 3 (rows for step 3 logged), its last checkpoint at step 2."""
    run = tmp_path_factory.mktemp("killed") / "run"
    fit(tiny_cfg(sample_dir), run, stop_after=3, progress=False)
    assert load_checkpoint(run / "checkpoint-last.pt")["step"] == 2
    return run


@pytest.fixture
def run(killed_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(killed_run, copy)
    return copy


def _steps(run):
    return [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_resume_removes_the_temporary_of_a_killed_checkpoint_write(sample_dir, run):
    stale = run / ".checkpoint-last.pt.0badf00d.tmp"  # what a kill inside the write leaves
    stale.write_bytes(b"half a checkpoint")
    fit(tiny_cfg(sample_dir), run, resume=run / "checkpoint-last.pt", progress=False)
    assert not stale.exists()
    assert load_checkpoint(run / "checkpoint-last.pt")["step"] == 4


def test_resumed_log_has_each_step_once(sample_dir, run):
    assert _steps(run) == [1, 2, 3]  # step 3 was logged after the last checkpoint
    with open(run / "metrics.jsonl", "a") as fh:
        fh.write('{"kind": "train", "st')  # a line cut by the kill
    fit(tiny_cfg(sample_dir), run, resume=run / "checkpoint-last.pt", progress=False)
    assert _steps(run) == [1, 2, 3, 4]


@pytest.mark.parametrize("override, key", [("train.lr=0.01", "train.lr"), ("seed=5", "seed"),
                                           ("data.augment.enabled=true", "data.augment.enabled")])
def test_a_changed_config_is_refused_and_nothing_is_touched(sample_dir, run, override, key):
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    with pytest.raises(ValueError, match=rf"checkpoint-last\.pt: resuming would change {key}: .*--allow-config-change"):
        fit(tiny_cfg(sample_dir, override), run, resume=run / "checkpoint-last.pt", progress=False)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def test_a_changed_train_dir_is_refused(tmp_path, sample_dir, run):
    other = tmp_path / "other"
    write_samples(other, 2)
    with pytest.raises(ValueError, match=r"resuming would change data\.train_dir"):
        fit(tiny_cfg(other), run, resume=run / "checkpoint-last.pt", progress=False)


def test_model_changes_are_refused_even_with_the_flag(sample_dir, run):
    with pytest.raises(ValueError, match=r"another model or stages than this config \(model\.hidden_dim\)"):
        fit(tiny_cfg(sample_dir, "model.hidden_dim=16"), run, resume=run / "checkpoint-last.pt",
            progress=False, allow_config_change=True)


def test_an_explicit_change_keeps_the_original_config(sample_dir, run):
    original = (run / "config.yaml").read_text()
    cfg = tiny_cfg(sample_dir, "train.lr=0.01")
    fit(cfg, run, resume=run / "checkpoint-last.pt", progress=False, allow_config_change=True)
    assert (run / "config.before-step2.yaml").read_text() == original
    assert yaml.safe_load((run / "config.yaml").read_text())["train"]["lr"] == 0.01
    assert load_checkpoint(run / "checkpoint-last.pt")["config"]["train"]["lr"] == 0.01


def test_free_keys_resume_without_the_flag(sample_dir, run):
    fit(tiny_cfg(sample_dir, "train.log_every=2", "data.num_workers=0"), run,
        resume=run / "checkpoint-last.pt", progress=False)
    assert _steps(run) == [1, 2, 4]
    assert yaml.safe_load((run / "config.before-step2.yaml").read_text())["train"]["log_every"] == 1


def test_cli_refusal_is_one_line(sample_dir, run, capsys):
    argv = ["train", "--out", str(run), "--resume", str(run / "checkpoint-last.pt"), "--config",
            str(run / "config.yaml"), "train.lr=0.5", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "resuming would change train.lr: 0.0001 -> 0.5" in err
    assert main(["train", "--out", str(run), "--allow-config-change"]) == 2
    assert "--allow-config-change only applies with --resume" in capsys.readouterr().err
