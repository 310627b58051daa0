"""One step path: every user of the simulator (the PettingZoo and TorchRL adapters, the renderer,
evaluation) steps through SearchEnv.step's one launch of kernels/step.step_envs. The separate
per-rule kernels, which only the tests' reference composes, are made to fail here, and the launches
of the step are counted."""
from __future__ import annotations

import pytest

from hmasar_ti.env import SearchEnv
from hmasar_ti.kernels import movement, observation, paths, reward, targets
from test_trainer import room_maps

pytest.importorskip("pettingzoo")
pytest.importorskip("torchrl")

from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from hmasar_ti.adapters.pettingzoo import parallel_env  # noqa: E402
from hmasar_ti.adapters.torchrl import SearchTorchRLEnv  # noqa: E402

SMALL = ["device=cpu", "env.map_size=20", "env.num_targets=1", "env.max_steps=40"]
MAPS = room_maps(8, 0)


@pytest.fixture
def step_launches(monkeypatch):
    """The number of SearchEnv step launches so far; any per-rule step kernel raises."""
    for module, name in ((movement, "move_agents"), (targets, "walk_targets"), (targets, "detect_and_spawn"),
                         (paths, "repeat_terms"), (reward, "combine_reward"), (observation, "build_observation")):
        def refuse(*_, _name=name):
            raise AssertionError(f"the per-rule kernel {_name} ran")
        monkeypatch.setattr(module, name, refuse)
    count = [0]
    launch = SearchEnv._launch_step

    def counted(self, actions):
        count[0] += 1
        return launch(self, actions)
    monkeypatch.setattr(SearchEnv, "_launch_step", counted)
    return count


def test_pettingzoo_api_and_seed_tests_run_the_one_step(step_launches):
    parallel_api_test(parallel_env(overrides=SMALL, maps=MAPS, seed=3), num_cycles=60)
    parallel_seed_test(lambda: parallel_env(overrides=SMALL, maps=MAPS, seed=3))
    assert step_launches[0] > 60


def test_torchrl_adapter_runs_the_one_step(step_launches):
    from conftest import make_cfg
    env = SearchTorchRLEnv(make_cfg(*SMALL), MAPS, 4, seed=0)
    env.rollout(30, break_when_any_done=False)
    assert step_launches[0] == 30


def test_evaluation_and_rendering_run_the_one_step(step_launches, tmp_path):
    from conftest import make_cfg
    from hmasar_ti.evaluation import run_config, run_episodes
    from hmasar_ti.policies import make_policy
    from hmasar_ti.rendering import render_episodes
    cfg = make_cfg(*SMALL, "eval.episodes=4", "eval.num_envs=4", "eval.max_steps=40")
    run_cfg = run_config(cfg, "alpha", 2)
    result = run_episodes(run_cfg, MAPS, make_policy("coordinated", run_cfg), "coordinated", record=2)
    evaluated = step_launches[0]
    assert evaluated > 0
    written = render_episodes(run_cfg, MAPS, result, 2, tmp_path)
    assert len(written) == 4 and step_launches[0] > evaluated
    assert all(p.stat().st_size > 0 for p in written)
