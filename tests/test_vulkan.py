"""The simulator on Taichi's Vulkan backend equals the CPU backend bit for bit.

Taichi runs one arch per process, so both rollouts run as scripts (tests/backend_rollout.py), each
in a subprocess of its own, every case in one process per backend, both with `fast_math: false`
(with fast math the CPU backend reassociates float sums and the view reward's last bit moves).
Vulkan copies the CPU tensors to the device and back at every launch and runs the GPU loop
structure (one thread per rule and agent, the observation one thread per element), so these tests
see what no CPU run shows: arguments that alias one storage, arrays a kernel writes without
reading, constructs a GPU compiler treats differently, order dependences and races. Where no
Vulkan device exists (Debian's `mesa-vulkan-drivers` brings a software one) they are skipped."""
import subprocess
import sys

import numpy as np
import pytest
from backend_rollout import ROOT

STEPS = 30
# (scenario, agents, layout): the GPU loop structure (Vulkan's default) for both scenarios and 2-5
# agents, and the CPU loop structure on Vulkan, so that no construct hides behind the default
CASES = [("alpha", 2, "default"), ("beta", 2, "default"), ("alpha", 3, "default"), ("beta", 3, "default"),
         ("alpha", 4, "default"), ("beta", 4, "default"), ("alpha", 5, "default"), ("beta", 5, "default"),
         ("beta", 3, "off")]


def run_rollouts(device: str, path) -> dict:
    args = [sys.executable, str(ROOT / "tests" / "backend_rollout.py"), "--device", device, "--out", str(path),
            "--steps", str(STEPS), "--fast-math", "off"]
    for scenario, agents, layout in CASES:
        args += ["--case", f"{scenario}:{agents}:{layout}"]
    run = subprocess.run(args, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    if device == "vulkan":
        assert "Taichi kernels run on vulkan" in run.stderr   # the start-up line
    return dict(np.load(path))


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    folder = tmp_path_factory.mktemp("backends")
    return run_rollouts("cpu", folder / "cpu.npz"), run_rollouts("vulkan", folder / "vulkan.npz")


def case_arrays(arrays: dict, index: int) -> dict:
    prefix = f"{index}__"
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


@pytest.mark.parametrize("index", range(len(CASES)), ids=[f"{s}-{a}-{lay}" for s, a, lay in CASES])
def test_vulkan_rollout_equals_the_cpu_backend(rollouts, index):
    """Observations, rewards, episode ends, final observations and the state, every step."""
    cpu, gpu = (case_arrays(r, index) for r in rollouts)
    assert str(cpu["taichi_arch"]) == "cpu" and str(gpu["taichi_arch"]) == "vulkan"
    assert bool(gpu["gpu_layout"]) == (CASES[index][2] == "default") and not bool(cpu["gpu_layout"])
    assert cpu["done"].sum() > 0 and cpu["repeating"].sum() > 0   # restarts and repeat terms happened
    for key, value in cpu.items():
        if key in ("taichi_arch", "gpu_layout"):
            continue
        other = gpu[key]
        assert value.shape == other.shape, key
        same = (np.array_equal(value.view(np.uint32), other.view(np.uint32)) if value.dtype == np.float32
                else np.array_equal(value, other))
        if not same:
            where = np.argwhere(value != other)
            pytest.fail(f"{key} differs first at (step, env, ...) {where[0].tolist() if len(where) else '?'}; "
                        f"{len(where)} elements")


def test_unknown_device_is_refused_by_name():
    from hmasar_ti.config import ConfigError, load_config
    with pytest.raises(ConfigError, match="'device'.*opengl.*one of auto, cpu, cuda, vulkan"):
        load_config(None, ["device=opengl"])
    if sys.platform != "darwin":
        with pytest.raises(ConfigError, match="metal exists on macOS only"):
            load_config(None, ["device=metal"])


def test_vulkan_keeps_tensors_on_the_cpu_and_auto_never_picks_it():
    from hmasar_ti.runtime import resolve_device, taichi_arch_name
    assert resolve_device("vulkan").type == "cpu" and taichi_arch_name("vulkan") == "vulkan"
    assert taichi_arch_name("auto") in ("cpu", "cuda")


def test_fast_math_cannot_change_in_a_running_process():
    from hmasar_ti.runtime import DeviceError, init_taichi
    init_taichi("cpu")
    with pytest.raises(DeviceError, match="fast_math=True in this process; cannot switch to fast_math=False"):
        init_taichi("cpu", fast_math=False)
