"""One Taichi runtime per process, on the same device as torch.

Taichi is initialised once with the arch that matches the torch device; asking
for CUDA without a GPU is an error, never a silent fall-back to the CPU, and
asking later for another arch than the one running is an error too.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

_STATE: dict = {"arch": None}

REPO_ROOT = Path(__file__).resolve().parent.parent


class DeviceError(RuntimeError):
    """The requested device is not available or conflicts with the running one."""


def resolve_device(device: str | torch.device) -> torch.device:
    """Map `auto|cpu|cuda` (or a torch device) to a torch device, checking that it exists."""
    name = str(device)
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise DeviceError(f"device {name!r} was asked for but torch sees no CUDA GPU on this machine; "
                              "use device=cpu or device=auto")
        dev = torch.device(name)
        # tensors report cuda:0, and torch.device("cuda") != torch.device("cuda:0"): pin the index
        return dev if dev.index is not None else torch.device("cuda", torch.cuda.current_device())
    if name == "cpu":
        return torch.device("cpu")
    raise DeviceError(f"device {name!r} is not one of auto, cpu, cuda")


def init_taichi(device: str | torch.device = "auto", kernel_profiler: bool = False) -> torch.device:
    """Initialise Taichi for `device` (once) and return the torch device to put tensors on.
    `kernel_profiler` (benchmarks) records the time of every offloaded task; it counts only at the first call."""
    import taichi as ti

    tdev = resolve_device(device)
    arch_name = "cuda" if tdev.type == "cuda" else "cpu"
    if _STATE["arch"] is not None:
        if _STATE["arch"] != arch_name:
            raise DeviceError(f"Taichi already runs on {_STATE['arch']} in this process; "
                              f"cannot switch to {arch_name} (device {device!r})")
        return tdev
    cache = os.environ.get("TI_OFFLINE_CACHE_FILE_PATH", str(REPO_ROOT / ".ti_cache"))
    arch = ti.cuda if arch_name == "cuda" else ti.cpu
    ti.init(arch=arch, offline_cache=True, offline_cache_file_path=cache,
            default_ip=ti.i32, default_fp=ti.f32, log_level=ti.WARN, kernel_profiler=kernel_profiler)
    got = ti.lang.impl.current_cfg().arch
    if got != arch:
        raise DeviceError(f"Taichi was asked for {arch_name} but started on {got}; refusing to fall back silently")
    _STATE["arch"] = arch_name
    return tdev
