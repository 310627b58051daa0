"""The privileged `oracle_bound` planner (kernels/oracle.py) and `belief_lookahead` (kernels/lookahead.py):
the oracle walks shortest true paths to the targets it is paired with and never to an inactive one,
is `belief` where no target exists, and neither depends on the batch size; the lookahead's degenerate
settings are `belief` exactly, and bad parameters are clear errors."""
from collections import deque

import numpy as np
import pytest
import torch
from conftest import grid, make_cfg, mapset, place_agents

from hmasar_ti import load_maps
from hmasar_ti.config import ConfigError
from hmasar_ti.env import SearchEnv
from hmasar_ti.evaluation import evaluate
from hmasar_ti.policies import POLICIES, BeliefLookaheadPolicy, OraclePolicy, PolicyError, make_policy

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


@pytest.fixture(scope="module")
def cpu():
    from hmasar_ti.runtime import init_taichi
    init_taichi("cpu")


def py_dist(walls, src):
    """Plain-Python BFS over the free cells of `walls` from `src`: {cell: distance}."""
    h, w = walls.shape
    dist = {tuple(src): 0}
    todo = deque([tuple(src)])
    while todo:
        r, c = todo.popleft()
        for dr, dc in MOVES:
            n = (r + dr, c + dc)
            if 0 <= n[0] < h and 0 <= n[1] < w and not walls[n] and n not in dist:
                dist[n] = dist[(r, c)] + 1
                todo.append(n)
    return dist


# a maze of corridors: the oracle's true-map paths differ from straight lines
MAZE = grid("""
###############
#.....#.......#
#.###.#.#####.#
#.#...#.....#.#
#.#.#######.#.#
#.#.........#.#
#.###########.#
#.............#
###############
""")


def lone_target_env(start, target, *overrides):
    cfg = make_cfg("env.map_size=15", "env.start_radius=0", "env.num_agents=1", "env.num_targets=1",
                   "env.view_radius=1", "env.max_steps=200", *overrides)
    env = SearchEnv(cfg, mapset(MAZE, start=np.array([start], dtype=np.int16)), 1, seed=3, hold_finished=True)
    env.reset()
    env.target_pos[0, 0] = torch.tensor(target, dtype=torch.int32)
    return env


def test_a_target_held_still_is_reached_in_its_true_path_length(cpu):
    """The planner alone: the target held on its cell, the agent moved by the oracle's actions (no env
    step, so nothing is found on the way): it arrives after exactly the true BFS distance, through the
    maze's corridors, not along the straight line."""
    env = lone_target_env((1, 1), (5, 11))
    policy = make_policy("oracle_bound", env.cfg)
    policy.reset(env)
    dist = py_dist(MAZE, (5, 11))
    pos = (1, 1)
    assert dist[pos] == 18
    steps = 0
    while pos != (5, 11):
        action = int(policy.act(env)[0, 0])
        assert int(policy.chase[0, 0]) == 0
        nxt = (pos[0] + MOVES[action][0], pos[1] + MOVES[action][1])
        assert dist[nxt] == dist[pos] - 1, (pos, nxt)
        pos = nxt
        place_agents(env, 0, [pos])
        steps += 1
    assert steps == 18


def test_the_oracle_closes_on_a_moving_target_every_step(cpu):
    env = lone_target_env((1, 1), (3, 5))
    policy = make_policy("oracle_bound", env.cfg)
    policy.reset(env)
    walked = 0
    while int(env.found[0]) == 0:
        pos = tuple(env.agent_pos[0, 0].tolist())
        d = py_dist(MAZE, tuple(env.target_pos[0, 0].tolist()))
        env.step(policy.act(env).clone())
        walked += 1
        # one step nearer to where the target stood when the oracle planned
        assert d[tuple(env.agent_pos[0, 0].tolist())] == d[pos] - 1
        assert walked < 60
    assert int(env.found[0]) == 1


def test_the_oracle_never_heads_for_an_inactive_target(cpu):
    env = lone_target_env((7, 13), (7, 1), "env.num_targets=2")
    env.target_pos[0, 1] = torch.tensor([-1, -1], dtype=torch.int32)   # inactive (found, or not spawned)
    policy = make_policy("oracle_bound", env.cfg)
    policy.reset(env)
    for _ in range(5):
        d = py_dist(MAZE, tuple(env.target_pos[0, 0].tolist()))
        pos = tuple(env.agent_pos[0, 0].tolist())
        env.step(policy.act(env))
        assert int(policy.chase[0, 0]) == 0
        assert d[tuple(env.agent_pos[0, 0].tolist())] == d[pos] - 1
    # with every target inactive the agent is paired with none
    env.target_pos[0, :] = -1
    policy.act(env)
    assert int(policy.chase[0, 0]) == -1


def test_two_agents_are_paired_with_two_targets_by_true_path_length(cpu):
    cfg = make_cfg("env.map_size=15", "env.start_radius=0", "env.num_agents=2", "env.num_targets=3",
                   "env.view_radius=1", "env.max_steps=200")
    env = SearchEnv(cfg, mapset(MAZE, start=np.array([(7, 7)], dtype=np.int16)), 1, seed=3)
    env.reset()
    place_agents(env, 0, [(7, 5), (7, 9)])
    env.target_pos[0] = torch.tensor([[7, 1], [1, 13], [-1, -1]], dtype=torch.int32)
    policy = make_policy("oracle_bound", cfg)
    policy.reset(env)
    actions = policy.act(env).tolist()[0]
    assert policy.chase[0].tolist() == [0, 1]
    assert actions == [2, 3]   # west to the west target, east to the one up the east corridor


def lockstep(env, a, b, steps, compare=lambda env: torch.ones(env.num_envs, dtype=torch.bool)):
    """Step env with policy a's actions; every step where `compare` holds, b's actions must equal a's.
    Returns how many (environment, step) pairs were compared."""
    a.reset(env)
    b.reset(env)
    compared = 0
    for _ in range(steps):
        mask = compare(env)
        xa = a.act(env).clone()
        xb = b.act(env).clone()
        assert torch.equal(xa[mask], xb[mask]), (int(env.step_count[0]), xa[mask].tolist(), xb[mask].tolist())
        compared += int(mask.sum())
        env.step(xa)
    return compared


def test_the_oracle_is_belief_before_the_beta_spawn(cpu):
    cfg = make_cfg("env.scenario=beta", "env.num_agents=3", "env.max_steps=150")
    env = SearchEnv(cfg, load_maps("generated:6:3"), 6, seed=2)
    env.reset()
    compared = lockstep(env, make_policy("belief", cfg), make_policy("oracle_bound", cfg), 80,
                        lambda env: env.spawned == 0)
    assert compared > 100


@pytest.mark.parametrize("setting", [("planner.lookahead_k=1",), ("planner.lookahead_steps=0",)])
@pytest.mark.parametrize("scenario", ["alpha", "beta"])
def test_degenerate_lookahead_is_belief_exactly(cpu, setting, scenario):
    cfg = make_cfg(f"env.scenario={scenario}", "env.num_agents=3", "env.max_steps=100", *setting)
    env = SearchEnv(cfg, load_maps("generated:4:7"), 4, seed=1)
    env.reset()
    lookahead = make_policy("belief_lookahead", cfg)
    assert isinstance(lookahead, BeliefLookaheadPolicy)
    assert lockstep(env, make_policy("belief", cfg), lookahead, 100) == 400


def test_the_lookahead_changes_choices_once_it_rolls_out(cpu):
    """Not vacuous: with k > 1 and steps > 0 the lookahead makes other choices than belief."""
    cfg = make_cfg("env.scenario=alpha", "env.num_agents=2", "env.max_steps=100", "planner.lookahead_k=4",
                   "planner.lookahead_steps=8")
    env = SearchEnv(cfg, load_maps("generated:4:7"), 4, seed=1)
    env.reset()
    a, b = make_policy("belief", cfg), make_policy("belief_lookahead", cfg)
    a.reset(env)
    b.reset(env)
    differ = 0
    for _ in range(60):
        xa, xb = a.act(env).clone(), b.act(env).clone()
        differ += int((xa != xb).sum())
        env.step(xb)
    assert differ > 0


ROOM = grid("""
###############
#.............#
#.............#
#.............#
#.............#
#.............#
###############
""")


def goals_in_room(name, bel, agent, *overrides):
    """(action, goal) of one agent in the fully known ROOM under belief `bel` (7 x 15), for `name`."""
    cfg = make_cfg("env.map_size=15", "env.num_agents=1", "planner.belief_radius=2", "planner.belief_explore=0",
                   *overrides)
    env = SearchEnv(cfg, mapset(ROOM), 1, seed=0)
    env.reset()
    place_agents(env, 0, [agent])
    env.known[0] = torch.from_numpy(np.pad(ROOM, ((0, 8), (0, 0)), constant_values=1).astype(np.int8))
    policy = make_policy(name, cfg)
    policy.reset(env)
    belief = torch.from_numpy(np.pad(bel, ((0, 8), (0, 0))).astype(np.float32))[None]
    policy.tracker.belief.copy_(belief)
    policy.tracker.update = lambda env, active: policy.tracker.belief   # the belief as given, not updated
    action = int(policy.act(env)[0, 0])
    return action, divmod(int(policy.goal[0, 0]), 15)


def test_the_lookahead_takes_the_goal_whose_path_passes_more_mass(cpu):
    bel = np.zeros(ROOM.shape)
    bel[3, 1] = 1.05    # west: a little more mass at the goal
    bel[3, 13] = 1.0    # east: a little less ...
    bel[1, 8] = 0.5     # ... but this on the way there, seen from (3, 8), outside the east goal's window
    action, goal = goals_in_room("belief", bel, (3, 7))
    assert action == 2 and goal[1] <= 3, goal            # belief: the larger mass, west
    action, goal = goals_in_room("belief_lookahead", bel, (3, 7))
    assert action == 3 and goal == (3, 11), goal         # the lookahead: east, past the mass on the way
    action, goal = goals_in_room("belief_lookahead", bel, (3, 7), "planner.lookahead_steps=0")
    assert action == 2 and goal[1] <= 3, goal            # no rollout: belief's choice
    bel[1, 8] = 0.0
    action, goal = goals_in_room("belief_lookahead", bel, (3, 7))
    assert action == 2 and goal[1] <= 3, goal            # nothing on the way: belief's choice


@pytest.mark.parametrize("scenario", ["alpha", "beta"])
@pytest.mark.parametrize("name", ["oracle_bound", "belief_lookahead"])
def test_results_do_not_depend_on_the_batch_size(cpu, name, scenario):
    maps = load_maps("generated:5:5")
    out = []
    for num_envs in (5, 3, 1):
        cfg = make_cfg("eval.maps=generated:5:5", "eval.episodes=5", "eval.max_steps=80",
                       f"eval.scenarios=[{scenario}]", "eval.agents=[3]", f"eval.num_envs={num_envs}")
        res = evaluate(cfg, [name], progress=False, maps=maps)[0]
        out.append((res.steps.tolist(), res.found.tolist()))
    assert out[0] == out[1] == out[2]


def test_the_oracle_is_marked_privileged_and_named_a_bound():
    assert POLICIES["oracle_bound"] is OraclePolicy and OraclePolicy.privileged
    assert not any(getattr(cls, "privileged", False) for name, cls in POLICIES.items() if name != "oracle_bound")


def test_bad_lookahead_parameters_are_clear_errors():
    with pytest.raises(ConfigError, match="planner.lookahead_k"):
        make_cfg("planner.lookahead_k=0")
    with pytest.raises(ConfigError, match="planner.lookahead_k"):
        make_cfg("planner.lookahead_k=9")
    with pytest.raises(ConfigError, match="planner.lookahead_steps"):
        make_cfg("planner.lookahead_steps=-1")
    cfg = make_cfg("env.map_size=15", "env.start_radius=0", "env.num_agents=1")
    env = SearchEnv(cfg, mapset(MAZE, start=np.array([(1, 1)], dtype=np.int16)), 1, seed=0)
    env.reset()
    cfg.planner.lookahead_k = 2.5   # set past the config's checks
    with pytest.raises(PolicyError, match=r"planner.lookahead_k = 2.5; expected an integer in 1..8"):
        make_policy("belief_lookahead", cfg).reset(env)
