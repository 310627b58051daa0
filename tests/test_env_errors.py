"""SearchEnv rejects bad input with a clear message."""
import numpy as np
import pytest
import torch
from conftest import make_cfg, mapset, random_maps

from hmasar_ti.env import EnvError, SearchEnv
from hmasar_ti.runtime import DeviceError, resolve_device


def small_env(**kw):
    cfg = make_cfg("env.map_size=12")
    return SearchEnv(cfg, random_maps(2, 12, seed=0), 3, **kw)


def test_actions_are_checked():
    env = small_env()
    with pytest.raises(EnvError, match="call reset"):
        env.step(torch.zeros((3, 2), dtype=torch.int64))
    env.reset()
    with pytest.raises(EnvError, match=r"shape \(num_envs, num_agents\) = \(3, 2\), got \(3,\)"):
        env.step(torch.zeros(3, dtype=torch.int64))
    with pytest.raises(EnvError, match="integer tensor, got dtype torch.float32"):
        env.step(torch.zeros((3, 2)))
    with pytest.raises(EnvError, match=r"in 0..3 .*got 4"):
        env.step(torch.full((3, 2), 4))
    with pytest.raises(EnvError, match=r"got -1"):
        env.step(torch.full((3, 2), -1))


def test_map_sets_are_checked():
    cfg = make_cfg("env.map_size=12")
    with pytest.raises(EnvError, match="larger than env.map_size = 12"):
        SearchEnv(cfg, random_maps(1, 14, seed=0), 2)
    walls = np.ones((12, 12), np.uint8)
    walls[5, 5] = 0
    with pytest.raises(EnvError, match="map 0 has 1 free cells, fewer than the 2 agents"):
        SearchEnv(cfg, mapset(walls), 2)
    ok = random_maps(1, 12, seed=0).walls[0]
    with pytest.raises(EnvError, match=r"start cell \(0, 0\) of map 0 is not a free cell"):
        SearchEnv(cfg, mapset(ok, start=np.array([[0, 0]])), 2)
    with pytest.raises(EnvError, match="num_envs must be a positive integer"):
        SearchEnv(cfg, mapset(ok), 0)
    with pytest.raises(EnvError, match="set_step_limits|lo <= hi"):
        SearchEnv(cfg, mapset(ok), 1).set_step_limits(5, 3)


def test_cuda_without_a_gpu_is_an_error():
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(DeviceError, match="no CUDA GPU"):
        resolve_device("cuda")
    with pytest.raises(DeviceError, match="no CUDA GPU"):
        small_env(device="cuda")
    assert resolve_device("auto").type == "cpu"


def test_int32_index_limit_is_refused_with_the_largest_that_fits():
    from hmasar_ti.env import EnvError, SearchEnv
    cfg = make_cfg("env.map_size=60", "env.num_agents=2")
    maps = random_maps(1, 60, seed=0)
    # 2 agents x 3600 cells: 2^31 / 7200 = 298,261.3 -> 298,261 environments fit, 298,262 do not
    with pytest.raises(EnvError, match=r"int32 index limit of 2\^31 = 2,147,483,648; .* at most 298,261 environments"):
        SearchEnv(cfg, maps, 298_262, device="cpu")


def test_copied_rows_are_checked():
    cfg = make_cfg("env.map_size=12", "env.num_agents=2")
    maps = random_maps(2, 12, seed=0)
    src = SearchEnv(cfg, maps, 3, seed=1)
    src.reset()
    dst = SearchEnv(cfg, maps, 2, seed=1)
    with pytest.raises(EnvError, match=r"rows has shape \(3,\); expected \(2,\)"):
        dst.copy_rows(src, torch.tensor([0, 1, 2]))
    with pytest.raises(EnvError, match=r"rows must lie in 0\.\.2"):
        dst.copy_rows(src, torch.tensor([0, 3]))
    with pytest.raises(EnvError, match="another env config, seed or map set"):
        SearchEnv(cfg, maps, 2, seed=2).copy_rows(src, torch.tensor([0, 1]))
    with pytest.raises(EnvError, match="another env config, seed or map set"):
        SearchEnv(cfg, random_maps(2, 12, seed=5), 2, seed=1).copy_rows(src, torch.tensor([0, 1]))
