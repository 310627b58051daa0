"""torchrun: 2 ranks x 1 thread on the CPU (gloo) train HCT with identical networks, one run folder, and resume."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys

import pytest
import torch

from conftest import ROOT
from hmasar_ti.maps import MapSet, save_maps
from test_trainer import room_maps

TORCHRUN = shutil.which("torchrun") or os.path.join(os.path.dirname(sys.executable), "torchrun")
E, T = 4, 8
ARGS = ["device=cpu", "env.map_size=20", "env.num_targets=1", "env.max_steps=12", f"train.num_envs={E}",
        f"algo.rollout_steps={T}", "algo.ppo.epochs=2", "algo.minibatch_size=16", "train.progress=false",
        "train.torch_threads=1", "train.checkpoint_every=1", "train.plot_every=1000", "curriculum.e_min=4",
        "curriculum.e_max=12", "curriculum.patience=1", "curriculum.window=0"]


def torchrun(out, *args):
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    cmd = [TORCHRUN, "--standalone", "--nproc_per_node", "2", str(ROOT / "tests" / "dist_worker.py"), str(out), *args]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return [torch.load(out / f"rank{r}.pt") for r in range(2)]


def metrics(run):
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.skipif(not os.path.exists(TORCHRUN), reason="torchrun is not installed")
def test_two_ranks_identical_networks_one_run_folder_and_resume(tmp_path):
    maps = tmp_path / "rooms.npz"
    rooms = room_maps(16, 0)
    save_maps(maps, MapSet(rooms.walls, None, [f"room{i}" for i in range(16)], "rooms"))
    run = tmp_path / "run"
    args = ["--config", str(ROOT / "configs" / "hct.yaml"), "--run-dir", str(run), *ARGS,
            f"maps.source={maps}", f"train.total_steps={2 * 2 * E * T}"]
    ranks = torchrun(tmp_path / "first", *args)
    # after every iteration the actors' and the critic's parameters are the same on both ranks ...
    assert [r[0] for r in ranks[0]] == [r[0] for r in ranks[1]] == [1, 2]
    for (_, p0, _), (_, p1, _) in zip(*ranks):
        assert torch.equal(p0, p1)
    assert not torch.equal(ranks[0][0][1], ranks[0][1][1])       # ... and they did train
    # ... on disjoint episodes
    half = (2**31 - 1) // 2
    for it in range(2):
        assert int(ranks[0][it][2].max()) < half <= int(ranks[1][it][2].min())
    rows = metrics(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2]           # written once, by rank 0
    assert [int(r["env_steps"]) for r in rows] == [2 * E * T, 4 * E * T]   # every rank's steps
    assert all(int(r["world_size"]) == 2 for r in rows)
    assert sorted(p.name for p in run.iterdir() if p.suffix == ".pt") == ["best.pt", "last.pt"]
    ckpt = torch.load(run / "last.pt", weights_only=False)
    assert ckpt["trainer"]["world_size"] == 2 and len(ckpt["trainer"]["ranks"]) == 2

    # resume continues on both ranks: iterations 3 and 4, identical networks, metrics rows 1..4 once
    resumed = torchrun(tmp_path / "second", "--resume", str(run), f"train.total_steps={4 * 2 * E * T}")
    assert [r[0] for r in resumed[0]] == [r[0] for r in resumed[1]] == [3, 4]
    for (_, p0, _), (_, p1, _) in zip(*resumed):
        assert torch.equal(p0, p1)
    assert not torch.equal(resumed[0][0][1], ranks[0][-1][1])
    for it in range(2):   # each rank went on with its own environments
        assert int(resumed[0][it][2].max()) < half <= int(resumed[1][it][2].min())
        assert int(resumed[1][it][2].min()) >= int(ranks[1][-1][2].min())
    rows = metrics(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert int(rows[-1]["env_steps"]) == 8 * E * T


def test_each_rank_sees_only_its_own_gpu(monkeypatch):
    # Taichi's CUDA back end runs on the first visible GPU: rank k must see only the k-th
    import os

    from hmasar_ti.distributed import _pin_visible_gpu
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    assert _pin_visible_gpu(1) == "1" and os.environ["CUDA_VISIBLE_DEVICES"] == "1"
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2, 5")
    assert _pin_visible_gpu(1) == "5"
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,5")
    assert _pin_visible_gpu(2) == "-1"          # more ranks than GPUs: none, and from_torchrun says so
