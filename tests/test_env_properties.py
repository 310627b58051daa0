"""Invariants of the world over random rollouts (hypothesis)."""
import numpy as np
import torch
from conftest import make_cfg, random_maps
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hmasar_ti.env import UNBATCHED_STATE, SearchEnv


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_seed=st.integers(0, 10_000), action_seed=st.integers(0, 10_000), env_seed=st.integers(0, 2**32 - 1),
       agents=st.integers(1, 5), scenario=st.sampled_from(["alpha", "beta"]),
       wall_share=st.floats(0.0, 0.35))
def test_invariants_hold_over_random_rollouts(map_seed, action_seed, env_seed, agents, scenario, wall_share):
    cfg = make_cfg("env.map_size=12", f"env.num_agents={agents}", "env.num_targets=4", "env.max_steps=20",
                   f"env.scenario={scenario}")
    maps = random_maps(3, 12, seed=map_seed, wall_share=wall_share)
    env = SearchEnv(cfg, maps, 4, seed=env_seed)
    env.reset()
    rng = np.random.default_rng(action_seed)
    for _ in range(30):
        s = env.snapshot()
        walls = s["walls"]
        for e in range(4):
            cells = [tuple(p) for p in s["agent_pos"][e]]
            assert len(set(cells)) == agents                       # never two agents on one cell
            assert all(walls[e][c] == 0 for c in cells)           # agents only on free cells
            known = s["known"][e]
            assert np.array_equal(known[known != -1], walls[e][known != -1])  # known never contradicts
            assert ((known == -1) == (s["last_seen"][e] == -1)).all()
            active = s["target_active"][e]
            if scenario == "alpha" or active.any() or s["found"][e]:
                assert s["found"][e] + active.sum() == 4           # found + active = K
            for t in s["target_pos"][e][active]:
                assert walls[e][tuple(t)] == 0                     # targets on free cells
            assert (s["target_pos"][e][~active] == -1).all()
            assert s["obs"][e].shape == (agents, 12, 12)
        env.step(torch.as_tensor(rng.integers(0, 4, (4, agents))))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_seed=st.integers(0, 10_000), action_seed=st.integers(0, 10_000), env_seed=st.integers(0, 2**32 - 1),
       scenario=st.sampled_from(["alpha", "beta"]), warmup=st.integers(0, 12))
def test_copied_rows_step_on_as_their_sources(map_seed, action_seed, env_seed, scenario, warmup):
    """An env whose rows are copies of another's (SearchEnv.copy_rows) steps on exactly as the rows it copied,
    to the end of their episodes: the state is all in the tensors it copies. (After an end each env numbers its
    next episodes from its own counter, so the resets differ.)"""
    cfg = make_cfg("env.map_size=12", "env.num_agents=2", "env.num_targets=4", "env.max_steps=30",
                   f"env.scenario={scenario}")
    maps = random_maps(3, 12, seed=map_seed, wall_share=0.2)
    src = SearchEnv(cfg, maps, 3, seed=env_seed)
    src.reset()
    rng = np.random.default_rng(action_seed)
    for _ in range(warmup):
        src.step(torch.as_tensor(rng.integers(0, 4, (3, 2))))
    rows = torch.tensor([2, 0, 1, 2, 0])
    branch = SearchEnv(cfg, maps, 5, seed=env_seed)
    obs = branch.copy_rows(src, rows)
    assert torch.equal(obs, src.obs[rows])
    for _ in range(30):
        actions = torch.as_tensor(rng.integers(0, 4, (3, 2)))
        s_obs, s_rew, s_done, s_info = src.step(actions)
        b_obs, b_rew, b_done, b_info = branch.step(actions[rows])
        assert torch.equal(b_rew, s_rew[rows]) and torch.equal(b_done, s_done[rows])
        assert torch.equal(b_info.episode_steps, s_info.episode_steps[rows])
        if bool(s_done.any()):                              # the next episodes start: the copies' end here
            break
        assert torch.equal(b_obs, s_obs[rows])
        mine = branch.state_tensors()
        for k, v in src.state_tensors().items():
            if k not in UNBATCHED_STATE:
                assert torch.equal(mine[k], v[rows]), k
