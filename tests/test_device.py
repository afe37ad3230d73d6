"""The device and precision rules of algt.device."""

import torch

from algt.device import native_bf16, resolve_amp


def test_native_bf16_reads_the_cpu_flags():
    cpu = torch.device("cpu")
    assert native_bf16(cpu, "fpu sse avx512f avx512_bf16 avx512vl")
    assert native_bf16(cpu, "fpu amx_tile amx_bf16")
    assert not native_bf16(cpu, "fpu sse avx2 avx512f avx512bw")  # AVX-512 alone emulates bf16
    assert not native_bf16(cpu, "")


def test_auto_is_bf16_only_where_it_runs_natively(monkeypatch):
    cpu = torch.device("cpu")
    monkeypatch.setattr("algt.device.native_bf16", lambda device, cpu_flags=None: True)
    assert resolve_amp("auto", cpu) == "bf16"
    monkeypatch.setattr("algt.device.native_bf16", lambda device, cpu_flags=None: False)
    assert resolve_amp("auto", cpu) == "none"
    for choice in ("none", "bf16", "fp16"):  # an explicit choice is kept (ModelDriver rejects fp16 on a CPU)
        assert resolve_amp(choice, cpu) == choice
