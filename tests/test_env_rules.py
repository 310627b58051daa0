"""Each rule of docs/rules.md §World-3 on small hand-made maps, with hand-worked numbers."""
import numpy as np
import pytest
import torch
from conftest import grid, make_cfg, mapset, place_agents

from hmasar_ti.env import SearchEnv

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3

CORRIDOR = grid("""
###########
#.........#
###########
""")


def open_map(size=20):
    w = np.zeros((size, size), np.uint8)
    w[0, :] = w[-1, :] = w[:, 0] = w[:, -1] = 1
    return w


def env_at(walls, start, *overrides, num_envs=1, seed=0):
    """An env whose agents start on `start` (start_radius 0 puts agent 0 there)."""
    cfg = make_cfg(f"env.map_size={max(walls.shape)}", "env.start_radius=0", *overrides)
    maps = mapset(walls, start=np.array([start], dtype=np.int16))
    env = SearchEnv(cfg, maps, num_envs, seed=seed)
    env.reset()
    return env


def act(env, *actions):
    return env.step(torch.tensor([list(actions)] * env.num_envs, dtype=torch.int64))


# ---------------------------------------------------------------- visibility
@pytest.mark.parametrize("radius,cells", [(4, 49), (5, 81)])
def test_view_disc_holds_the_lattice_points_within_the_radius(radius, cells):
    env = env_at(open_map(20), (10, 10), "env.num_agents=1", "env.num_targets=1", f"env.view_radius={radius}")
    known = env.snapshot()["known"][0]
    assert (known != -1).sum() == cells
    assert known[10, 10 + radius] == 0 and known[10 + radius, 10] == 0
    assert known[10 + radius, 11] == -1  # 25 + 1 > r^2 for r = 5; 16 + 1 > 16 for r = 4


def test_view_radius_is_drawn_from_both_values():
    env = env_at(open_map(20), (10, 10), "env.num_agents=1", "env.num_targets=1", num_envs=200)
    radii = env.view_r[:, 0].tolist()
    assert set(radii) == {4, 5}
    assert 60 < radii.count(4) < 140


def test_a_pillar_hides_the_cells_behind_it_and_rounding_goes_away_from_zero():
    walls = open_map(20)
    walls[10, 12] = 1
    env = env_at(walls, (10, 10), "env.num_agents=1", "env.num_targets=1", "env.view_radius=5")
    known = env.snapshot()["known"][0]
    assert known[10, 11] == 0
    assert known[10, 12] == 1          # walls are visible
    assert known[10, 13] == -1 and known[10, 14] == -1 and known[10, 15] == -1
    # (9, 14): the half-way cell k=2 is (10 + round(-0.5), 12) = (9, 12), free: visible.
    # Rounding half to even would give (10, 12), the pillar.
    assert known[9, 14] == 0 and known[11, 14] == 0


def test_a_diagonal_between_two_walls_touching_at_a_corner_is_not_blocked():
    walls = open_map(20)
    walls[10, 11] = 1
    walls[9, 12] = 1
    env = env_at(walls, (10, 10), "env.num_agents=1", "env.num_targets=1", "env.view_radius=5")
    known = env.snapshot()["known"][0]
    assert known[9, 11] == 0 and known[8, 12] == 0 and known[7, 13] == 0   # along the diagonal
    assert known[10, 12] == -1                                          # straight behind the wall


# ---------------------------------------------------------------- movement
def corridor_env(cells, *overrides):
    env = env_at(CORRIDOR, cells[0], f"env.num_agents={len(cells)}", "env.num_targets=1", "env.view_radius=1",
                 *overrides)
    place_agents(env, 0, cells)
    return env


def test_agents_move_in_index_order():
    env = corridor_env([(1, 1), (1, 2)])
    _, _, _, info = act(env, RIGHT, RIGHT)   # agent 0 hits agent 1, which has not moved yet
    assert env.agent_pos[0].tolist() == [[1, 1], [1, 3]]
    assert info.collided[0].tolist() == [True, False]
    env = corridor_env([(1, 2), (1, 1)])
    _, _, _, info = act(env, RIGHT, RIGHT)   # agent 0 moves first and frees the cell for agent 1
    assert env.agent_pos[0].tolist() == [[1, 3], [1, 2]]
    assert info.collided[0].tolist() == [False, False]


def test_swapping_agents_block_each_other_and_walls_block():
    env = corridor_env([(1, 2), (1, 3)])
    _, _, _, info = act(env, RIGHT, LEFT)
    assert env.agent_pos[0].tolist() == [[1, 2], [1, 3]]
    assert info.collided[0].tolist() == [True, True]
    _, _, done, info = act(env, UP, DOWN)
    assert info.collided[0].tolist() == [True, True] and not done[0]   # forbid: the episode goes on


def test_collision_reset_mode_ends_the_episode_with_the_penalty():
    env = corridor_env([(1, 4)], "env.collision=reset")
    _, reward, done, info = act(env, UP)
    assert bool(done[0]) and not bool(info.episode_success[0]) and int(info.episode_steps[0]) == 1
    # i_c = 1: r_e = 0.1 * (-30) = -3; r_s: 3 visible free cells seen at step 0, tau 0: 0.03 * 3 - 1
    assert reward[0, 0].item() == pytest.approx(-3 + 0.09 - 1)
    assert int(env.episode[0]) == 1 and int(env.step_count[0]) == 0


# ---------------------------------------------------------------- targets
def chi_square(counts):
    counts = np.asarray(counts, float)
    expected = counts.sum() / len(counts)
    return ((counts - expected) ** 2 / expected).sum()


def test_target_walk_is_uniform_over_stay_and_free_neighbours():
    walls = open_map(12)
    env = env_at(walls, (1, 1), "env.num_agents=1", "env.num_targets=2", "env.view_radius=1", num_envs=3000)
    env.target_pos[:, 0] = torch.tensor([6, 6], dtype=torch.int32)     # 4 free neighbours
    env.target_pos[:, 1] = torch.tensor([10, 10], dtype=torch.int32)   # a corner: 2 free neighbours
    act(env, UP)
    moved = env.target_pos.numpy()
    centre = [(6, 6), (5, 6), (7, 6), (6, 5), (6, 7)]
    corner = [(10, 10), (9, 10), (10, 9)]
    counts0 = [int(((moved[:, 0] == c).all(1)).sum()) for c in centre]
    counts1 = [int(((moved[:, 1] == c).all(1)).sum()) for c in corner]
    assert sum(counts0) == 3000 and sum(counts1) == 3000      # never into a wall
    assert chi_square(counts0) < 18.47                           # chi2(df=4) at p = 0.001
    assert chi_square(counts1) < 13.82                           # chi2(df=2) at p = 0.001


def test_alpha_targets_start_out_of_sight_of_every_start_cell():
    env = env_at(open_map(30), (5, 5), "env.num_agents=2", "env.num_targets=6", num_envs=64)
    s = env.snapshot()
    assert s["target_active"].all()
    for e in range(64):
        for t in s["target_pos"][e]:
            for a in s["agent_pos"][e]:
                assert ((t - a) ** 2).sum() > 25   # open map: out of sight = farther than radius 5


def test_beta_targets_spawn_once_half_the_map_is_known():
    walls = open_map(16)
    walls[8, 1:12] = 1
    env = env_at(walls, (2, 2), "env.scenario=beta", "env.num_targets=6", "env.max_steps=250", num_envs=32, seed=4)
    free = int((walls == 0).sum())
    spawned_at = np.full(32, -1)
    rng = np.random.default_rng(0)
    ended = np.zeros(32, bool)
    for t in range(1, 120):
        before = env.snapshot()
        _, _, done, _ = env.step(torch.as_tensor(rng.integers(0, 4, (32, 2))))
        s = env.snapshot()
        for e in np.flatnonzero((spawned_at < 0) & ~ended):
            known_free = int((s["known"][e] == 0).sum())
            if s["target_active"][e].any():
                spawned_at[e] = t
                assert known_free >= 0.5 * free
                assert int((before["known"][e] == 0).sum()) < 0.5 * free
                cells = s["target_pos"][e]
                assert s["target_active"][e].all() and s["found"][e] == 0   # not found in the spawn step
                assert all(s["last_seen"][e][r, c] != t for r, c in cells)  # none visible now
                assert sum(s["known"][e][r, c] == 0 for r, c in cells) >= 2
            else:
                assert s["found"][e] == 0 and known_free < 0.5 * free
        ended |= done.numpy()   # a success may follow the spawn; that env's next episode is not tracked
    assert (spawned_at > 0).sum() >= 16


# ---------------------------------------------------------------- observation
def test_observation_values_and_mark_overlaps():
    walls = open_map(8)
    env = env_at(walls, (4, 4), "env.num_agents=2", "env.num_targets=1", "env.stale_steps=20")
    env.known.fill_(-1)
    env.last_seen.fill_(-1)
    env.step_count.fill_(10)
    env.known[0, 2, 2] = 1
    for cell, seen in (((3, 3), 5), ((3, 4), 10), ((3, 5), 0)):
        env.known[0, cell[0], cell[1]] = 0
        env.last_seen[0, cell[0], cell[1]] = seen
    ring = env.history.shape[2]
    for t, cell in ((10, (4, 4)), (9, (4, 5)), (8, (4, 4))):
        env.history[0, 0, t % ring] = torch.tensor(cell, dtype=torch.int32)
    env.agent_pos[0, 0] = torch.tensor([4, 4], dtype=torch.int32)
    for t in (8, 9, 10):
        env.history[0, 1, t % ring] = torch.tensor([5, 5], dtype=torch.int32)
    env.agent_pos[0, 1] = torch.tensor([5, 5], dtype=torch.int32)
    env._build_obs()
    obs = env.obs[0].numpy()
    for a in (0, 1):
        assert obs[a, 0, 0] == 0.5                       # unknown
        assert obs[a, 2, 2] == 1.0                       # wall
        assert obs[a, 3, 3] == pytest.approx(0.075)      # 0.3 * 5 / 20
        assert obs[a, 3, 4] == 0.0                       # seen now
        assert obs[a, 3, 5] == pytest.approx(0.15)       # 0.3 * 10 / 20
    assert obs[0, 4, 4] == -4.5          # now and 2 steps ago overlap: the highest wins
    assert obs[0, 4, 5] == -5.5
    assert obs[0, 5, 5] == 5.5 and obs[1, 4, 4] == 5.5
    assert obs[1, 5, 5] == -4.5
    assert obs[1, 4, 5] == 0.5            # the other agent's trail is not shown


def test_observation_staleness_saturates_and_trail_starts_at_the_start_cell():
    env = env_at(CORRIDOR, (1, 1), "env.num_agents=1", "env.num_targets=1", "env.view_radius=1",
                 "env.stale_steps=4")
    env.target_pos.fill_(-1)   # no target to end the episode
    obs = env.obs[0, 0].numpy()
    assert obs[1, 1] == -4.5 and obs[1, 2] == 0.0 and obs[1, 3] == 0.5
    act(env, RIGHT)
    obs = env.obs[0, 0].numpy()
    assert obs[1, 2] == -4.5 and obs[1, 1] == -5.5   # 1 and 2 steps ago are both the start cell
    act(env, RIGHT)
    act(env, RIGHT)
    act(env, RIGHT)
    obs = env.obs[0, 0].numpy()
    # now 4: (1,2) last seen at step 2 (from (1,3)): 0.3 * 2/4; (1,1) at step 1: 0.3 * 3/4
    assert obs[1, 5] == -4.5 and obs[1, 4] == -5.5 and obs[1, 3] == -6.5
    assert obs[1, 2] == pytest.approx(0.15) and obs[1, 1] == pytest.approx(0.225)
    for _ in range(3):
        act(env, RIGHT)
    assert env.obs[0, 0, 1, 1].item() == pytest.approx(0.3)   # saturated at stale_steps


# ---------------------------------------------------------------- reward
def test_reward_m_ex_and_r_s_hand_worked():
    env = env_at(CORRIDOR, (1, 1), "env.num_agents=1", "env.num_targets=1", "env.view_radius=2")
    _, reward, _, _ = act(env, RIGHT)
    # at (1,2): (1,4) is new (m_ex = 1, tau 0.3 counts 0); (1,1..3) seen at step 0, tau 0: sum 3
    assert env.new_cells[0, 0] == 1
    assert reward[0, 0].item() == pytest.approx(0.1 * 4 * 1 + 0.03 * 3 - 1)
    _, reward, _, info = act(env, UP)
    # blocked: i_c = 1, nothing new, (1,1..4) all seen at step 1: tau 0, sum 4
    assert info.collided[0, 0]
    assert reward[0, 0].item() == pytest.approx(0.1 * (-30) + 0.03 * 4 - 1)


def test_reward_staleness_term_uses_tau_before_the_refresh():
    env = env_at(CORRIDOR, (1, 1), "env.num_agents=1", "env.num_targets=1", "env.view_radius=1",
                 "env.stale_steps=4")
    env.step_count.fill_(6)
    env.history[0, 0, 6 % env.history.shape[2]] = torch.tensor([1, 1], dtype=torch.int32)
    env.known[0, 1, 1:4] = 0
    env.last_seen[0, 1, 1] = 5   # shown at step 6 with tau = 0.3 * 1/4
    env.last_seen[0, 1, 2] = 3   # tau = 0.3 * 3/4
    env.last_seen[0, 1, 3] = 0   # tau = 0.3 (saturated)
    _, reward, _, _ = act(env, RIGHT)   # at (1,2) sees (1,1), (1,2), (1,3)
    assert env.new_cells[0, 0] == 0
    assert reward[0, 0].item() == pytest.approx(0.03 * ((1 - 0.25) + (1 - 0.75) + 0) - 1)


@pytest.mark.parametrize("sign,move,expected", [("toward", RIGHT, 1), ("toward", LEFT, -1),
                                                 ("literal", RIGHT, -1), ("literal", LEFT, 1)])
def test_repeat_term_both_signs(sign, move, expected):
    env = env_at(CORRIDOR, (1, 5), "env.num_agents=1", "env.num_targets=1", "env.view_radius=1",
                 f"reward.repeat_sign={sign}")
    env.target_pos.fill_(-1)
    env.step_count.fill_(20)
    ring = env.history.shape[2]
    for t, cell in zip(range(20, 10, -1), [(1, 5), (1, 4), (1, 5), (1, 6), (1, 5)] + [(1, 4)] * 5):
        env.history[0, 0, t % ring] = torch.tensor(cell, dtype=torch.int32)
    env.known[0, 1, 1:10] = 0
    env.last_seen[0, 1, 1:10] = 19
    env.last_seen[0, 1, 9] = 0       # the stalest cell g = (1, 9)
    _, reward, _, _ = act(env, move)
    # p_t = 4 from (1,5); p_t+1 = 3 after RIGHT, 5 after LEFT
    assert env.repeat_term[0, 0].item() == expected
    # r_s: the 3 visible free cells were all seen at step 19, shown at 20 with tau 0.3 * 1/100
    fresh = 3 * (1 - 0.01)
    assert reward[0, 0].item() == pytest.approx(0.1 * expected + 0.03 * fresh - 1, abs=1e-5)


def test_no_repeat_term_below_three_occurrences():
    env = env_at(CORRIDOR, (1, 5), "env.num_agents=1", "env.num_targets=1", "env.view_radius=1")
    for move in (RIGHT, LEFT, RIGHT):
        act(env, move)
        assert env.repeat_term[0, 0].item() == 0
    act(env, LEFT)   # before this move (1,6) occurs twice: p1, p3
    assert env.repeat_term[0, 0].item() == 0
    act(env, RIGHT)  # before this move (1,5) occurs three times: p0, p2, p4
    assert env.repeat_term[0, 0].item() != 0


def test_finding_a_target_pays_the_find_reward_instead_of_r_s():
    env = env_at(CORRIDOR, (1, 1), "env.num_agents=1", "env.num_targets=2", "env.view_radius=2")
    env.target_pos[0, 0] = torch.tensor([1, 3], dtype=torch.int32)
    env.target_pos[0, 1] = torch.tensor([-1, -1], dtype=torch.int32)
    env.found.fill_(0)
    _, reward, done, _ = act(env, RIGHT)
    # the target walks to (1,2), (1,3) or (1,4): all within radius 2 of (1,2)
    assert int(env.found[0]) == 1 and not done[0]
    assert reward[0, 0].item() == pytest.approx(0.1 * 4 * 1 + 0.1)


# ---------------------------------------------------------------- episodes
def test_auto_reset_takes_the_next_episode_on_the_next_map():
    maps = [open_map(12) for _ in range(3)]
    for i, m in enumerate(maps):
        m[3, 1:1 + 3 * (i + 1)] = 1
    cfg = make_cfg("env.map_size=12", "env.max_steps=5", "env.num_targets=1", "env.view_radius=1")
    env = SearchEnv(cfg, mapset(*maps), 2, seed=0)
    env.reset()
    for t in range(1, 11):
        _, _, done, info = env.step(torch.zeros((2, 2), dtype=torch.int64))
        if t % 5 == 0:
            assert done.all()
            assert info.episode_steps.tolist() == [5, 5]
            assert info.episode_index.tolist() == [t // 5 * 2 - 2, t // 5 * 2 - 1]
            assert env.episode.tolist() == [t // 5 * 2, t // 5 * 2 + 1]
            assert env.step_count.tolist() == [0, 0]
            s = env.snapshot()
            for e in range(2):
                np.testing.assert_array_equal(s["walls"][e], maps[s["episode"][e] % 3])
        else:
            assert not done.any()


def test_episode_alone_equals_episode_in_a_batch():
    maps = mapset(*[open_map(16) for _ in range(4)])
    for i in range(4):
        maps.walls[i, 5 + i, 2:12] = 1
    cfg = make_cfg("env.map_size=16", "env.max_steps=40", "env.num_agents=2")
    plan = np.random.default_rng(1).integers(0, 4, size=(40, 41, 2))   # plan[episode, step]

    def trajectory(num_envs, first, env_index):
        env = SearchEnv(cfg, maps, num_envs, seed=9)
        env.reset(first_episode=first)
        out = []
        for t in range(39):
            eps = env.episode.numpy()
            steps = env.step_count.numpy()
            actions = torch.as_tensor(plan[eps, steps])
            _, reward, _, _ = env.step(actions)
            out.append((env.agent_pos[env_index].tolist(), env.target_pos[env_index].tolist(),
                        reward[env_index].tolist(), env.known[env_index].sum().item()))
        return out

    k = 7
    alone = trajectory(1, k, 0)
    assert alone == trajectory(16, 0, k)
    assert alone == trajectory(5, k - 2, 2)


def test_a_collision_on_the_last_step_is_a_termination_not_a_truncation():
    env = corridor_env([(1, 4)], "env.collision=reset", "env.max_steps=1")
    _, _, done, info = act(env, UP)
    assert bool(done[0]) and not bool(info.truncated[0])
    env = corridor_env([(1, 4)], "env.collision=forbid", "env.max_steps=1")
    _, _, done, info = act(env, UP)
    assert bool(done[0]) and bool(info.truncated[0]) and int(info.episode_steps[0]) == 1
