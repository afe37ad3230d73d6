"""A killed DistributedDataParallel run resumed from checkpoint-last.pt is the same run: every rank
continues its own RNG stream (dropout masks differ per rank), so the weights end identical."""

import os
import socket
from pathlib import Path

import pytest
import torch

from algt.checkpoint import content_digest, load_checkpoint
from algt.config import load_config
from algt.training import fit
from helpers_engine import TINY_MODEL, write_samples


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, cfg: dict, out: str) -> None:
    """One gloo rank: an uninterrupted run, a run killed after step 3 (last checkpoint at 2), its resumption."""
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from algt import distributed

    out = Path(out)
    full = fit(cfg, out / "full", progress=False)
    torch.save(full.state_dict(), out / f"full-rank{rank}.pt")
    fit(cfg, out / "killed", stop_after=3, progress=False)
    resumed = fit(cfg, out / "killed", resume=out / "killed" / "checkpoint-last.pt", progress=False)
    torch.save(resumed.state_dict(), out / f"resumed-rank{rank}.pt")
    distributed.cleanup()


def test_ddp_resume_restores_every_ranks_rng_and_ends_with_the_same_weights(tmp_path):
    import torch.multiprocessing as mp

    write_samples(tmp_path / "samples", 4)
    torch.set_num_threads(1)
    cfg = load_config(None, TINY_MODEL + [
        f"data.train_dir={tmp_path / 'samples'}", "data.batch_size=2", "data.augment.enabled=false",
        "model.dropout=0.5", "model.input_size=32", "train.warmup_steps=1", "train.val_every=0",
        "train.ckpt_every=2", "train.lr=1e-2", "train.backbone_lr=1e-2", "stages=[{name: paths, steps: 4}]"])
    mp.start_processes(_worker, args=(2, _free_port(), cfg, str(tmp_path)), nprocs=2, start_method="spawn")
    ckpt = load_checkpoint(tmp_path / "killed" / "checkpoint-last.pt")
    assert ckpt["step"] == 4 and len(ckpt["rng_ranks"]) == 2
    assert not torch.equal(ckpt["rng_ranks"][0]["torch"], ckpt["rng_ranks"][1]["torch"])
    full, resumed = (torch.load(tmp_path / f"{kind}-rank0.pt", weights_only=True) for kind in ("full", "resumed"))
    for name, value in full.items():
        assert torch.equal(value, resumed[name]), name


def test_resuming_with_another_number_of_processes_is_refused(tmp_path):
    write_samples(tmp_path / "samples", 2)
    cfg = load_config(None, TINY_MODEL + [f"data.train_dir={tmp_path / 'samples'}", "data.batch_size=2",
                                          "model.input_size=32", "train.val_every=0", "train.ckpt_every=1",
                                          "stages=[{name: paths, steps: 1}]"])
    fit(cfg, tmp_path / "run", progress=False)
    path = tmp_path / "run" / "checkpoint-last.pt"
    ckpt = torch.load(path, weights_only=True)
    assert len(ckpt["rng_ranks"]) == 1
    ckpt["rng_ranks"] = ckpt["rng_ranks"] * 2  # as written by a 2-process run
    ckpt["checkpoint_sha256"] = content_digest(ckpt)
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match=r"run of 2 process\(es\); resume it with 2 \(this run has 1\)"):
        fit(cfg, tmp_path / "run", resume=path, progress=False)
