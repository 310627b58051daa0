"""The batched kernels against the plain-Python reference, trajectory by trajectory."""
import numpy as np
import pytest
import torch
from conftest import make_cfg, random_maps
from reference import ReferenceEpisode

from hmasar_ti.env import SearchEnv


def run_both(cfg, maps, num_envs, steps, seed, action_seed=0, limits=None, required=None):
    env = SearchEnv(cfg, maps, num_envs, seed=seed)
    if limits:
        env.set_step_limits(*limits)
    env.reset()
    next_ep = num_envs
    refs = [ReferenceEpisode(cfg, maps.walls[e % len(maps.walls)], None, seed, e, limit=None) for e in range(num_envs)]
    if limits:
        refs = [ReferenceEpisode(cfg, maps.walls[e % len(maps.walls)], None, seed, e, limit=limits)
                for e in range(num_envs)]

    def check(label):
        s = env.snapshot()
        for e, ref in enumerate(refs):
            where = f"{label}, env {e}, episode {ref.ep}, step {ref.t}"
            assert s["episode"][e] == ref.ep, where
            assert s["step"][e] == ref.t, where
            assert [tuple(p) for p in s["agent_pos"][e]] == ref.pos, where
            assert [tuple(p) if p[0] >= 0 else None for p in s["target_pos"][e]] == ref.targets, where
            np.testing.assert_array_equal(s["known"][e], ref.known, err_msg=where)
            np.testing.assert_array_equal(s["last_seen"][e], ref.last_seen, err_msg=where)
            np.testing.assert_allclose(s["obs"][e], ref.observation(), atol=1e-6, err_msg=where)
            assert s["found"][e] == ref.found, where

    check("reset")
    rng = np.random.default_rng(action_seed)
    finished = 0
    seen = dict(rep_plus=0, rep_minus=0, found=0, collided=0, spawned=0)
    for t in range(steps):
        actions = rng.integers(0, 4, size=(num_envs, cfg.env.num_agents))
        _, reward, done, info = env.step(torch.as_tensor(actions))
        for e in range(num_envs):
            out = refs[e].step(actions[e])
            where = f"step {t}, env {e}"
            np.testing.assert_allclose(reward[e].numpy(), out["reward"], rtol=1e-5, atol=1e-5, err_msg=where)
            assert bool(done[e]) == out["done"], where
            assert info.collided[e].tolist() == out["collided"], where
            seen["rep_plus"] += out["repeat"].count(1)
            seen["rep_minus"] += out["repeat"].count(-1)
            seen["found"] += sum(out["found_by"])
            seen["collided"] += sum(out["collided"])
            seen["spawned"] += refs[e].spawned
            if out["done"]:
                finished += 1
                assert int(info.episode_steps[e]) == refs[e].t
                assert int(info.episode_found[e]) == refs[e].found
                assert bool(info.episode_success[e]) == out["success"]
                assert int(info.episode_index[e]) == refs[e].ep
                np.testing.assert_allclose(info.final_obs[e].numpy(), refs[e].observation(), atol=1e-6)
        for e in range(num_envs):
            if bool(done[e]):
                refs[e] = ReferenceEpisode(cfg, maps.walls[next_ep % len(maps.walls)], None, seed, next_ep,
                                           limit=limits)
                next_ep += 1
        check(f"after step {t}")
    # the comparison only means something if every rule was exercised
    assert all(seen[k] > 0 for k in (required or seen)), seen
    return finished


@pytest.mark.parametrize("scenario,collision", [("alpha", "forbid"), ("beta", "forbid"), ("alpha", "reset")])
def test_trajectories_match_reference(scenario, collision):
    cfg = make_cfg("env.map_size=14", "env.num_agents=3", "env.num_targets=3", "env.max_steps=30",
                   f"env.scenario={scenario}", f"env.collision={collision}", "env.view_radius=[2, 3, 4]",
                   "env.stale_steps=7", "env.target_exclusion_radius=3")
    maps = random_maps(5, 14, seed=3)
    # collisions end reset-mode episodes within a few steps, too soon for repeats
    required = ("found", "collided") if collision == "reset" else None
    finished = run_both(cfg, maps, num_envs=4, steps=70, seed=11, required=required)
    assert finished >= 4  # resets happened and were checked


def test_repeat_sign_literal_and_step_limit_range_match_reference():
    cfg = make_cfg("env.map_size=12", "env.num_agents=2", "env.num_targets=2", "reward.repeat_sign=literal",
                   "env.scenario=beta", "env.beta_spawn=0.3")
    maps = random_maps(3, 12, seed=5, wall_share=0.15)
    finished = run_both(cfg, maps, num_envs=3, steps=60, seed=2, limits=(8, 14))
    assert finished >= 6
