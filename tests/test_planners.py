"""Planning kernels and policies: BFS against plain Python, the frontier walk, the rescue re-planning
rule, the hybrid switch, coordination, and counter-based sampling."""

import numpy as np
import pytest
import torch
import taichi as ti
from conftest import grid, make_cfg, mapset, place_agents, random_maps
from reference import py_bfs, py_is_frontier

from hmasar_ti.env import SearchEnv
from hmasar_ti.policies import (POLICIES, FrontierPolicy, Hybrid, Policy, PolicyError, RescuePolicy, make_policy)
from hmasar_ti.kernels import assignment, belief_search, coordination, paths, rescue, sampling
from hmasar_ti.kernels.common import F32_3, I32_2, I32_3, I8_3, U8_1

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


# ---------------------------------------------------------------- plain-Python references
def random_known(rng, E, S, N):
    known = rng.choice(np.array([-1, 0, 1], np.int8), size=(E, S, S), p=[0.3, 0.5, 0.2])
    pos = np.zeros((E, N, 2), np.int32)
    for e in range(E):
        free = np.argwhere(known[e] == 0)
        pick = rng.choice(len(free), N, replace=False)
        pos[e] = free[pick]
    last_seen = rng.integers(-1, 60, size=(E, S, S)).astype(np.int32)
    return known, pos, last_seen


def run_plan(known, pos, last_seen, now, fallback, full):
    E, S, _ = known.shape
    N = pos.shape[1]
    t = lambda x: torch.from_numpy(np.ascontiguousarray(x))  # noqa: E731
    out = dict(frontier=torch.zeros((E, N), dtype=torch.int32), stalest=torch.zeros((E, N), dtype=torch.int32),
               actions=torch.zeros((E, N), dtype=torch.int32),
               dist=torch.zeros((E, N, S * S), dtype=torch.int32), queue=torch.zeros((E, N, S * S), dtype=torch.int32))
    paths.plan_paths(t(known), t(last_seen), torch.full((E,), now, dtype=torch.int32),
                     torch.arange(E, dtype=torch.int32), t(pos), torch.ones(E, dtype=torch.uint8), out["dist"],
                     out["queue"], out["frontier"], out["stalest"], out["actions"], 7, 100, fallback, full)
    return {k: v.numpy() for k, v in out.items()}


@pytest.fixture(scope="module")
def cpu():
    from hmasar_ti.runtime import init_taichi
    init_taichi("cpu")


def test_bfs_kernel_matches_python_on_random_maps(cpu):
    rng = np.random.default_rng(3)
    E, S, N, now = 12, 14, 3, 80
    known, pos, last_seen = random_known(rng, E, S, N)
    got = run_plan(known, pos, last_seen, now, paths.FALLBACK_STALEST, 1)
    checked_frontier = checked_stale = 0
    for e in range(E):
        for a in range(N):
            src = tuple(pos[e, a])
            ref = py_bfs(known[e], src)
            assert (got["dist"][e, a].reshape(S, S) == ref).all()
            # nearest frontier other than the agent's own cell
            fr = [(ref[c], c) for c in map(tuple, np.argwhere(ref >= 0)) if c != src and py_is_frontier(known[e], c)]
            f = got["frontier"][e, a]
            if not fr:
                assert f == -1
            else:
                cell = divmod(int(f), S)
                assert py_is_frontier(known[e], cell) and ref[cell] == min(fr)[0]
                checked_frontier += 1
            # nearest reached cell of largest tau (age capped at stale_steps)
            reached = np.argwhere(ref >= 0)
            age = np.minimum(now - last_seen[e][ref >= 0], 100)
            s = divmod(int(got["stalest"][e, a]), S)
            assert min(now - last_seen[e][s], 100) == age.max()
            assert ref[s] == min(ref[tuple(c)] for c, g in zip(reached, age) if g == age.max())
            checked_stale += 1
            # the action is the first step of a shortest path to the goal
            goal = cell if fr else s
            if goal != src:
                to_goal = py_bfs(known[e], goal)
                dr, dc = MOVES[got["actions"][e, a]]
                nxt = (src[0] + dr, src[1] + dc)
                assert known[e][nxt] == 0 and to_goal[nxt] == to_goal[src] - 1
    assert checked_frontier > 10 and checked_stale == E * N


def test_bfs_without_full_stops_at_the_frontier_and_falls_back_to_random(cpu):
    rng = np.random.default_rng(5)
    known, pos, last_seen = random_known(rng, 8, 12, 2)
    full = run_plan(known, pos, last_seen, 50, paths.FALLBACK_RANDOM, 1)
    part = run_plan(known, pos, last_seen, 50, paths.FALLBACK_RANDOM, 0)
    assert (full["frontier"] == part["frontier"]).all()
    has = full["frontier"] >= 0
    assert (full["actions"][has] == part["actions"][has]).all()
    # a fully known map has no frontier: the actions are the counter-based random ones
    known[:] = np.where(known < 0, 1, known)
    res = run_plan(known, pos, last_seen, 50, paths.FALLBACK_RANDOM, 0)
    assert (res["frontier"] == -1).all()
    again = run_plan(known, pos, last_seen, 50, paths.FALLBACK_RANDOM, 0)
    assert (res["actions"] == again["actions"]).all()
    assert len(np.unique(res["actions"])) > 1


# ---------------------------------------------------------------- policies on hand-made maps
L_CORRIDOR = grid("""
#########
#.......#
#######.#
#######.#
#########
""")


def env_on(walls, start, *overrides, num_envs=1, agents=1):
    cfg = make_cfg(f"env.map_size={max(walls.shape)}", "env.start_radius=0", f"env.num_agents={agents}",
                   "env.num_targets=1", *overrides)
    env = SearchEnv(cfg, mapset(walls, start=np.array([start], dtype=np.int16)), num_envs, seed=0)
    env.reset()
    return env


def test_frontier_policy_walks_the_corridor_to_its_end():
    env = env_on(L_CORRIDOR, (1, 1), "env.view_radius=1", "env.scenario=beta", "env.beta_spawn=1.0",
                 "env.max_steps=50")
    policy = make_policy("frontier", env.cfg)
    policy.reset(env)
    walked = []
    for _ in range(8):
        env.step(policy.act(env))
        walked.append(tuple(env.agent_pos[0, 0].tolist()))
    assert walked == [(1, 2), (1, 3), (1, 4), (1, 5), (1, 6), (1, 7), (2, 7), (3, 7)]
    # now everything is known: no frontier, random moves (from the counter-based stream)
    policy.act(env)
    assert int(policy.frontier[0, 0]) == -1


OPEN = np.pad(np.zeros((7, 14), np.uint8), 1, constant_values=1)   # 9 x 16, free interior


def rescue_setup(*overrides):
    env = env_on(OPEN, (4, 1), "env.view_radius=2", "env.scenario=beta", "env.beta_spawn=1.0", *overrides,
                 agents=2)
    place_agents(env, 0, [(4, 1), (7, 14)])   # agent 1 far away in the corner
    policy = RescuePolicy(env.cfg)
    policy.reset(env)
    actions = policy.act(env).clone()
    goal = int(policy.goal[0, 0])
    assert int(policy.kind[0, 0]) == rescue.KIND_FRONTIER
    return env, policy, actions, divmod(goal, OPEN.shape[1])


def unknown_neighbour(env, cell):
    known = env.known[0].numpy()
    for dr, dc in MOVES:
        n = (cell[0] + dr, cell[1] + dc)
        if known[n] == -1:
            return n, (-dr, -dc)
    raise AssertionError("goal is not a frontier")


def test_rescue_replans_when_another_agent_reveals_the_goal():
    env, policy, _, goal = rescue_setup()
    u, back = unknown_neighbour(env, goal)
    place_agents(env, 0, [(4, 1), u])   # agent 1 stands on the goal's unknown side and steps onto the goal
    env.step(torch.tensor([[LEFT, MOVES.index(back)]]))   # agent 0 bumps into the wall: it stays
    assert tuple(env.agent_pos[0, 1].tolist()) == goal and tuple(env.agent_pos[0, 0].tolist()) == (4, 1)
    policy.act(env)
    assert divmod(int(policy.goal[0, 0]), OPEN.shape[1]) != goal


def test_rescue_keeps_its_goal_when_nothing_changes_or_its_own_view_reveals_it():
    env, policy, actions, goal = rescue_setup()
    env.step(torch.tensor([[LEFT, DOWN]]))   # both bump into walls
    policy.act(env)
    assert divmod(int(policy.goal[0, 0]), OPEN.shape[1]) == goal
    assert int(policy.kind[0, 0]) == rescue.KIND_FRONTIER
    # its own step towards the goal reveals it: under the rule of docs/rules.md §Planners it walks on to it
    env.step(torch.tensor([[int(policy.act(env)[0, 0]), DOWN]]))
    assert not paths_is_frontier(env, goal) and tuple(env.agent_pos[0, 0].tolist()) != goal
    policy.act(env)
    assert divmod(int(policy.goal[0, 0]), OPEN.shape[1]) == goal
    assert int(policy.kind[0, 0]) == rescue.KIND_WALK


def paths_is_frontier(env, cell):
    return py_is_frontier(env.known[0].numpy(), cell)


def test_rescue_replan_any_lets_its_own_view_trigger():
    env, policy, _, goal = rescue_setup("planner.rescue_replan=any")
    for _ in range(3):
        env.step(torch.tensor([[int(policy.actions[0, 0]), DOWN]]))
        if not paths_is_frontier(env, goal) and tuple(env.agent_pos[0, 0].tolist()) != goal:
            policy.act(env)
            assert divmod(int(policy.goal[0, 0]), OPEN.shape[1]) != goal
            return
        policy.act(env)
    pytest.fail("the agent's own view never revealed its goal before it arrived")


class Alternate(Policy):
    """Right on even steps, left on odd ones: a policy stuck between two cells."""

    def act(self, env):
        self.actions.copy_(torch.where(env.step_count[:, None] % 2 == 0, RIGHT, LEFT).expand_as(self.actions))
        return self.actions


def test_hybrid_switches_on_the_third_repeat_and_hands_back_on_arrival():
    env = env_on(OPEN, (4, 7), "env.view_radius=2", "env.scenario=beta", "env.beta_spawn=1.0")
    hybrid = Hybrid(Alternate(env.cfg), env.cfg)
    hybrid.reset(env)
    modes = []
    for t in range(4):   # positions (4,7), (4,8), (4,7), (4,8): no cell three times yet
        a = hybrid.act(env)
        modes.append(int(hybrid.mode[0, 0]))
        assert int(a[0, 0]) == (RIGHT if t % 2 == 0 else LEFT)
        env.step(a)
    assert modes == [0, 0, 0, 0]
    a = hybrid.act(env)          # t = 4: (4,7) for the third time in the last 10 positions
    assert int(hybrid.mode[0, 0]) == 1
    goal = int(hybrid.goal[0, 0])
    for _ in range(40):
        env.step(a)
        here = int(env.agent_pos[0, 0, 0]) * OPEN.shape[1] + int(env.agent_pos[0, 0, 1])
        a = hybrid.act(env)
        if here == goal:
            assert int(hybrid.mode[0, 0]) == 0
            base = RIGHT if int(env.step_count[0]) % 2 == 0 else LEFT
            assert int(a[0, 0]) == base
            return
        assert int(hybrid.mode[0, 0]) == 1
        goal = int(hybrid.goal[0, 0])   # re-planned goals count too
    pytest.fail("the rescue goal was never reached")


T_JUNCTION = grid("""
###############
#.............#
#######.#######
#######.#######
#######.#######
#######.#######
###############
""")


def test_coordinated_agents_split_at_a_junction():
    env = env_on(T_JUNCTION, (5, 7), "env.view_radius=2", "env.scenario=beta", "env.beta_spawn=1.0",
                 "env.max_steps=100", agents=2)
    place_agents(env, 0, [(4, 7), (5, 7)])   # one behind the other in the stem
    policy = make_policy("coordinated", env.cfg)
    policy.reset(env)
    for _ in range(9):
        env.step(policy.act(env))
    cols = env.agent_pos[0, :, 1].tolist()
    assert (cols[0] - 7) * (cols[1] - 7) < 0, cols   # one went left, the other right


@pytest.mark.parametrize("name", ["coordinated", "frontier"])
def test_side_by_side_agents_get_distinct_goals_only_when_coordinated(name):
    env = env_on(OPEN, (4, 7), "env.view_radius=2", "env.scenario=beta", "env.beta_spawn=1.0", agents=2)
    place_agents(env, 0, [(4, 7), (4, 8)])
    env.step(torch.tensor([[UP, UP]]))
    env.step(torch.tensor([[DOWN, DOWN]]))   # back where they were, the rows above seen
    policy = make_policy(name, env.cfg)
    policy.reset(env)
    policy.act(env)
    goals = (policy.goal if name == "coordinated" else policy.frontier)[0].tolist()
    (r0, c0), (r1, c1) = (divmod(g, OPEN.shape[1]) for g in goals)
    apart = max(abs(r0 - r1), abs(c0 - c1))
    if name == "coordinated":
        assert apart >= 3     # the second goal avoids the first goal's window
    else:
        assert apart <= 1     # both head for the same frontier


def test_make_policy_names_and_errors(tmp_path):
    cfg = make_cfg()
    assert {"random", "frontier", "rescue", "coordinated"} <= set(POLICIES)
    assert isinstance(make_policy("frontier", cfg), FrontierPolicy)
    assert isinstance(make_policy("frontier", cfg, hybrid=True), Hybrid)
    with pytest.raises(PolicyError, match="unknown policy 'nope'.*coordinated"):
        make_policy("nope", cfg)
    with pytest.raises(PolicyError, match="does not exist"):
        make_policy("hct", cfg, checkpoint=tmp_path / "missing.pt")
    with pytest.raises(PolicyError, match="takes no checkpoint"):
        make_policy("rescue", cfg, checkpoint=tmp_path)


def test_hybrid_needs_a_long_enough_history():
    env = env_on(OPEN, (4, 7), "env.view_radius=2", "hybrid.window=20")
    with pytest.raises(PolicyError, match="history_len >= 20"):
        Hybrid(Alternate(env.cfg), env.cfg).reset(env)


# ---------------------------------------------------------------- the assignment's rounds as launches
@ti.kernel
def per_environment_rounds(known: I8_3, dist: I32_3, queue: I32_3, integral: I32_2, agent_pos: I32_3,
                           state: I32_3, active: U8_1, params: assignment.PARAMS, avoid_agents: ti.i32,
                           choice_map: F32_3, choice_params: assignment.CHOICE_PARAMS, goal_of: ti.template(),
                           choose: ti.template()):
    """The reference: every environment's N rounds in one thread (coordination.assign_rounds; the search
    start has left every agent unassigned)."""
    for e in range(state.shape[0]):
        if active[e]:
            coordination.assign_rounds(known, dist, queue, integral, agent_pos, state, e, avoid_agents, params,
                                       goal_of, choose, (choice_map, choice_params))


def start_search(name, policy, env, state, active):
    if name == "coordinated":
        coordination.coordinated_search_start(env.known, env.last_seen, env.step_count, env.episode, env.agent_pos,
                                              active, env.bfs_dist, env.bfs_queue, policy.integral, state,
                                              *policy._start)
    else:
        belief_search.belief_search_start(env.known, policy.belief, env.episode, env.agent_pos, active, env.bfs_dist,
                                          env.bfs_queue, policy.integral, state, *policy._start)


@pytest.mark.parametrize("name,agents", [("coordinated", 2), ("coordinated", 5), ("belief", 3), ("belief", 5),
                                         ("belief_lookahead", 3)])
def test_the_rounds_as_launches_equal_one_thread_per_environment(cpu, name, agents):
    """kernels/assignment.py's launches (one thread per agent) choose the goals and moves that
    coordination.assign_rounds' serial rounds choose, searches through teammates included, in
    cramped maps where agents box each other in. belief's rank cost is on, so that a search through
    teammates changes the later agents' scores (their rank terms read its distances); the lookahead
    re-scores its top 4 goals by an 8-step rollout."""
    cfg = make_cfg("env.map_size=16", f"env.num_agents={agents}", "env.scenario=beta", "env.beta_spawn=0.2",
                   "env.max_steps=40", "env.view_radius=2", "planner.stale_weight=0.5", "planner.belief_rank_cost=0.5",
                   "planner.lookahead_k=4", "planner.lookahead_steps=8")
    env = SearchEnv(cfg, random_maps(16, 16, seed=agents, wall_share=0.4), 64, seed=3)
    env.reset()
    policy = make_policy(name, cfg)
    policy.reset(env)
    active = torch.ones(env.num_envs, dtype=torch.uint8)
    through = 0
    for t in range(60):
        before = policy.state.clone()
        actions = policy.act(env).clone()
        through += int((policy.state[..., coordination.THROUGH] == 1).sum())
        ref = before.clone()
        start_search(name, policy, env, ref, active)
        choice_map = policy.rounds.no_map if name == "coordinated" else policy.belief
        per_environment_rounds(env.known, env.bfs_dist, env.bfs_queue, policy.integral, env.agent_pos, ref, active,
                               policy.rounds.params, int(cfg.planner.avoid_agents), choice_map,
                               policy.rounds.choice_params, policy.rounds.goal_of, policy.rounds.choose)
        ref_actions = torch.zeros_like(actions)
        coordination.goal_steps(env.known, env.step_count, env.episode, env.agent_pos, active, env.bfs_dist, ref,
                                ref_actions, env.seed)
        assert torch.equal(ref[..., coordination.GOAL], policy.state[..., coordination.GOAL]), t
        assert torch.equal(ref_actions, actions), t
        env.step(actions)
    assert through > 0   # the searches through teammates happened


# ---------------------------------------------------------------- sampling
def test_categorical_sampling_follows_the_probabilities_and_ignores_the_batch(cpu):
    E, N = 4000, 2
    probs = torch.tensor([0.1, 0.0, 0.6, 0.3]).expand(E, N, 4).contiguous()
    episode = torch.arange(E, dtype=torch.int32)
    step = torch.full((E,), 3, dtype=torch.int32)
    out = torch.zeros((E, N), dtype=torch.int32)
    sampling.sample_categorical(probs, episode, step, torch.ones(E, dtype=torch.uint8), out, 11)
    counts = np.bincount(out.flatten().numpy(), minlength=4) / (E * N)
    assert counts[1] == 0
    assert np.abs(counts - [0.1, 0.0, 0.6, 0.3]).max() < 0.02
    # the same (seed, episode, step, agent) draws the same action in a smaller batch
    part = torch.zeros((7, N), dtype=torch.int32)
    sampling.sample_categorical(probs[100:107].contiguous(), episode[100:107].contiguous(), step[:7].contiguous(),
                                torch.ones(7, dtype=torch.uint8), part, 11)
    assert (part == out[100:107]).all()
    rand = torch.zeros((E, N), dtype=torch.int32)
    sampling.random_actions(episode, step, torch.ones(E, dtype=torch.uint8), rand, 11)
    freq = np.bincount(rand.flatten().numpy(), minlength=4) / (E * N)
    assert np.abs(freq - 0.25).max() < 0.02
