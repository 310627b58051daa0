"""Mixed precision for the networks (`train.precision: auto|bf16|fp32`) and the host allocator.

bf16 autocast runs the convolutions and linear layers in bfloat16 while the master weights, the
optimiser state, log-softmax / log-probabilities, values, the losses and every reduction stay fp32
(the networks cast their logits and values back to fp32; see network.py). `auto` picks bf16 where the
back end runs it fast: a CPU with AMX-BF16 or AVX512-BF16 (oneDNN's bf16 kernels), or a CUDA GPU that
supports bf16 (compute capability 8.0 and up); fp32 elsewhere.
"""
from __future__ import annotations

import contextlib
import ctypes
import platform
import sys
from functools import lru_cache

import torch

PRECISIONS = ("auto", "bf16", "fp32")


@lru_cache(maxsize=None)
def _cpuinfo(field: str) -> str | None:
    """The value of the first `field : value` line of /proc/cpuinfo; None where there is none."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(field):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_bf16_flags() -> tuple[str, ...]:
    """The CPU's bf16 feature flags (amx_bf16, avx512_bf16) from /proc/cpuinfo; () where unknown."""
    flags = set((_cpuinfo("flags") or "").split())
    return tuple(sorted(flags & {"amx_bf16", "avx512_bf16"}))


def device_name(device: torch.device) -> str:
    """What runs the networks: the GPU's name, or the CPU's model name from /proc/cpuinfo (platform's guess
    elsewhere), for the record of each launch a checkpoint keeps."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return _cpuinfo("model name") or platform.processor() or platform.machine() or "unknown CPU"


def resolve_precision(name: str, device: torch.device) -> str:
    """`auto|bf16|fp32` -> "bf16" or "fp32" for this device. Explicit bf16 on a GPU without it is an error;
    on a CPU without the bf16 instructions it runs (emulated, correct but slow: describe_precision says so)."""
    if name not in PRECISIONS:
        raise ValueError(f"train.precision must be one of {', '.join(PRECISIONS)}, got {name!r}")
    if device.type == "cuda":
        fast = torch.cuda.is_bf16_supported()
        where = f"CUDA device {torch.cuda.get_device_name(device)}"
    else:
        fast = bool(cpu_bf16_flags()) and torch.backends.mkldnn.is_available()
    if name == "bf16" and not fast and device.type == "cuda":
        raise ValueError(f"train.precision=bf16 was asked for, but {where} does not support bf16")
    if name == "auto":
        return "bf16" if fast else "fp32"
    return name


def describe_precision(precision: str, device: torch.device) -> str:
    if precision == "fp32":
        return f"precision fp32 on {device}"
    if device.type == "cpu":
        hw = ", ".join(cpu_bf16_flags()) or "emulated: this CPU has no amx_bf16 / avx512_bf16, so it is slow"
    else:
        hw = torch.cuda.get_device_name(device)
    return f"precision bf16 autocast on {device} ({hw}); fp32 master weights, optimiser, log-probs and losses"


def autocast(device: torch.device, precision: str):
    """The autocast context for the forward passes (a no-op context for fp32)."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


_ALLOCATOR = {"tuned": False}


def tune_host_allocator() -> bool:
    """Keep freed activation memory in glibc's heap instead of returning it to the OS.

    A minibatch's full-resolution activations (B x 8 x 60 x 60) are allocated and freed several times
    per gradient step; above glibc's mmap threshold each allocation is a fresh mmap whose first touch
    page-faults, which measured as most of the ReLU time. Raising the mmap
    threshold to its maximum (32 MiB) and the trim threshold out of reach makes them reuse the heap.
    Process-wide; a no-op (False) off glibc."""
    if _ALLOCATOR["tuned"]:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
        ok = (libc.mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024) == 1
              and libc.mallopt(M_TRIM_THRESHOLD, 2 ** 31 - 1) == 1
              and libc.mallopt(M_TOP_PAD, 64 * 1024 * 1024) == 1)
    except (OSError, AttributeError):
        return False
    _ALLOCATOR["tuned"] = ok
    return ok
