"""Shared helpers: small hand-made map sets and a config for them."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".ti_cache"))

SHARED_MAPS = ROOT.parent / "shared" / "maps" / "dungeon_train.npz"


def grid(text: str) -> np.ndarray:
    """A map from rows of '#' (wall) and '.' (free)."""
    rows = [r.strip() for r in text.strip().splitlines()]
    return np.array([[ch == "#" for ch in r] for r in rows], dtype=np.uint8)


def mapset(*walls: np.ndarray, start=None) -> SimpleNamespace:
    return SimpleNamespace(walls=np.stack(walls), start=start, source="test maps")


def random_maps(count: int, size: int, seed: int, wall_share: float = 0.25) -> SimpleNamespace:
    """Open rooms with random wall cells and a few walls segments, border walls."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        w = (rng.random((size, size)) < wall_share).astype(np.uint8)
        w[0, :] = w[-1, :] = w[:, 0] = w[:, -1] = 1
        out.append(w)
    return mapset(*out)


# the Taichi backend of the tests that build their config with make_cfg: cpu, or vulkan where
# tests/test_vulkan.py runs the rule tests again in a process of their own (one arch per process)
TEST_DEVICE = os.environ.get("HMASAR_TEST_DEVICE", "cpu")


def make_cfg(*overrides: str):
    from hmasar_ti import load_config
    return load_config(None, [f"device={TEST_DEVICE}", *overrides])


def place_agents(env, e: int, cells) -> None:
    """Put env e's agents on `cells` now, as if they had stood there since the last step."""
    import torch
    t = int(env.step_count[e])
    for a, (r, c) in enumerate(cells):
        env.agent_pos[e, a] = torch.tensor([r, c], dtype=torch.int32)
        for back in range(env.history.shape[2]):
            env.history[e, a, (t - back) % env.history.shape[2]] = torch.tensor([r, c], dtype=torch.int32)


@pytest.fixture
def shared_maps_path():
    if not SHARED_MAPS.is_file():
        pytest.skip(f"{SHARED_MAPS} is absent")
    return SHARED_MAPS


_PROBED: dict = {}


def taichi_backend(arch: str) -> str | None:
    """None where Taichi starts on `arch` in a fresh process, else why not (probed once per session):
    a process runs one Taichi arch, so the probe runs in a subprocess."""
    import subprocess
    if arch not in _PROBED:
        code = (f"import taichi as ti; ti.init(arch=ti.{arch}, log_level=ti.ERROR); "
                "print('ARCH', ti.lang.impl.current_cfg().arch.name)")
        try:
            run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
            got = [line.split()[1] for line in run.stdout.splitlines() if line.startswith("ARCH ")]
            _PROBED[arch] = (None if got == [arch] else
                             f"Taichi offers no {arch} device here (it started on {got[0] if got else 'nothing'}; "
                             f"for vulkan on Debian: apt-get install mesa-vulkan-drivers libvulkan1)")
        except subprocess.TimeoutExpired:
            _PROBED[arch] = f"starting Taichi on {arch} took over 120 s"
    return _PROBED[arch]


@pytest.fixture
def vulkan():
    """Skips the test where Taichi has no Vulkan device."""
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    return "vulkan"


def pytest_sessionfinish(session, exitstatus):
    """Where the rule tests run on another backend, say which arch Taichi ran on (tests/test_vulkan.py checks)."""
    if TEST_DEVICE != "cpu" and "taichi" in sys.modules:
        import taichi as ti
        print(f"\nHMASAR_TEST_ARCH {ti.lang.impl.current_cfg().arch.name}")
