"""One Taichi runtime per process, on the device asked for.

`cpu` and `cuda` run Taichi on the arch of the torch device; `vulkan` (and `metal` on macOS) run
Taichi on that GPU API with the torch tensors on the CPU: torch has no device of that name, so
Taichi copies every tensor argument to the device and back at each launch. Asking for a device
that is not there is an error, never a silent fall-back to the CPU, and asking later for another
arch than the one running is an error too: Taichi runs on one arch per process.
"""
from __future__ import annotations

import os
import sys

import torch

from .config import REPO_ROOT

_STATE: dict = {"arch": None, "fast_math": True}

# Taichi archs reached through a graphics API: the torch tensors stay on the CPU
GRAPHICS_ARCHS = ("vulkan", "metal")


class DeviceError(RuntimeError):
    """The requested device is not available or conflicts with the running one."""


def taichi_arch_name(device: str | torch.device) -> str:
    """The Taichi arch that `device` runs on: cpu, cuda, vulkan or metal (`auto` is cuda or cpu)."""
    name = str(device)
    if name in GRAPHICS_ARCHS:
        return name
    return "cuda" if resolve_device(name).type == "cuda" else "cpu"


def resolve_device(device: str | torch.device) -> torch.device:
    """Map `auto|cpu|cuda|vulkan|metal` (or a torch device) to the torch device its tensors live on,
    checking that it exists; vulkan and metal keep them on the CPU, and `auto` never picks them."""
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
    if name == "metal" and sys.platform != "darwin":
        raise DeviceError(f"device 'metal' exists on macOS only, this is {sys.platform}; use device=vulkan or cpu")
    if name in ("cpu", *GRAPHICS_ARCHS):
        return torch.device("cpu")
    raise DeviceError(f"device {name!r} is not one of auto, cpu, cuda, vulkan" + (", metal" if sys.platform == "darwin" else ""))


def running_arch() -> str | None:
    """The Taichi arch this process runs (cpu, cuda, vulkan, metal), None before init_taichi."""
    return _STATE["arch"]


def init_taichi(device: str | torch.device = "auto", kernel_profiler: bool = False,
                fast_math: bool = True) -> torch.device:
    """Initialise Taichi for `device` (once) and return the torch device to put tensors on.
    `kernel_profiler` (benchmarks) records the time of every offloaded task; it counts only at the first call.
    `fast_math` (config key `fast_math`) lets the compiler reorder float arithmetic: on the CPU it
    reassociates the view reward's sums, whose last bit then differs from a GPU backend's; without
    it every backend gives the same floats. A process keeps the setting it started with."""
    import taichi as ti

    tdev = resolve_device(device)
    arch_name = taichi_arch_name(device)
    if _STATE["arch"] is not None:
        if _STATE["arch"] != arch_name:
            raise DeviceError(f"Taichi already runs on {_STATE['arch']} in this process; "
                              f"cannot switch to {arch_name} (device {device!r})")
        if _STATE["fast_math"] != bool(fast_math):
            raise DeviceError(f"Taichi already runs with fast_math={_STATE['fast_math']} in this process; "
                              f"cannot switch to fast_math={bool(fast_math)}")
        return tdev
    cache = os.environ.get("TI_OFFLINE_CACHE_FILE_PATH", str(REPO_ROOT / ".ti_cache"))
    arch = getattr(ti, arch_name)
    ti.init(arch=arch, offline_cache=True, offline_cache_file_path=cache,
            default_ip=ti.i32, default_fp=ti.f32, log_level=ti.WARN, kernel_profiler=kernel_profiler,
            fast_math=bool(fast_math))
    got = ti.lang.impl.current_cfg().arch
    if got != arch:
        raise DeviceError(f"Taichi was asked for {arch_name} but started on {got} (no usable {arch_name} device?); "
                          "refusing to fall back silently")
    _STATE["arch"] = arch_name
    _STATE["fast_math"] = bool(fast_math)
    if arch_name in GRAPHICS_ARCHS:
        print(f"hmasar_ti: Taichi kernels run on {arch_name}; torch tensors stay on the CPU and are copied to the "
              "device and back at every kernel launch", file=sys.stderr)
    return tdev


class BoundLaunch:
    """A Taichi kernel launched again and again with the same tensors: their arguments are set once.

    Taichi 1.7 checks and converts every argument in Python at every call (about 13 us per torch
    tensor on the development box, 0.5 ms for the fused step's 37); the step's tensors are the
    env's own buffers, updated in place, so this sets them once on a launch context and then sets
    only the scalars (which may change between calls: SearchEnv.seed, the step limits) before each
    launch. It uses Taichi's launch internals (1.7.4: Kernel.ensure_compiled, make_launch_context,
    Program.compile_kernel / launch_kernel): `SearchEnv` uses it on the CPU only and falls back to
    the plain call where those are missing. `kernel(*tensors, *scalars, *templates)` is the call it
    stands for; scalar_types gives each scalar's Taichi type (int, unsigned or float)."""

    def __init__(self, kernel, tensors: tuple, scalars: tuple, templates: tuple, scalar_types: tuple):
        from taichi.lang import impl

        primal = kernel._primal
        args = (*tensors, *scalars, *templates)
        key = primal.ensure_compiled(*args)
        self._t_kernel = primal.compiled_kernels[key]
        self._prog = impl.get_runtime().prog
        self._compiled = self._prog.compile_kernel(self._prog.config(), self._prog.get_device_caps(), self._t_kernel)
        self._ctx = self._t_kernel.make_launch_context()
        self._tensors = tensors   # keeps them alive while their pointers are bound
        for i, t in enumerate(tensors):
            if not t.is_contiguous() or t.device.type != "cpu":
                raise ValueError("BoundLaunch binds contiguous CPU tensors only")
            self._ctx.set_arg_external_array_with_shape((i,), int(t.data_ptr()), t.element_size() * t.nelement(),
                                                        list(t.shape), 0)
        setters = {"int": self._ctx.set_arg_int, "uint": self._ctx.set_arg_uint, "float": self._ctx.set_arg_float}
        first = len(tensors)
        self._setters = [(setters[kind], (first + j,), float if kind == "float" else int)
                         for j, kind in enumerate(scalar_types)]

    def __call__(self, scalars: tuple) -> None:
        for (setter, index, cast), value in zip(self._setters, scalars):
            setter(index, cast(value))
        self._prog.launch_kernel(self._compiled, self._ctx)
