"""The target belief (kernels/belief.py) against Fig. 1 and a plain-Python model, its priors, its
soundness in the simulator, and the `belief` planner (kernels/belief_search.py)."""
import numpy as np
import pytest
import torch
from conftest import grid, make_cfg, mapset, place_agents

from hmasar_ti import load_maps
from hmasar_ti.config import ConfigError
from hmasar_ti.env import SearchEnv
from hmasar_ti.evaluation import evaluate
from hmasar_ti.policies import BeliefPolicy, TargetBelief, make_policy
from hmasar_ti.kernels import belief as kb

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))
WALL, FREE, UNKNOWN = 1, 0, -1


@pytest.fixture(scope="module")
def cpu():
    from hmasar_ti.runtime import init_taichi
    init_taichi("cpu")


# ---------------------------------------------------------------- plain-Python model of docs/rules.md §Belief
def py_open(known, r, c):
    h, w = known.shape
    return 0 <= r < h and 0 <= c < w and known[r, c] != WALL


def py_step(known, last_seen, now, p, missing):
    """Diffuse (unknown = free, known walls drop their mass), zero the cells seen now, renormalise."""
    h, w = known.shape
    n = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            n[r, c] = sum(py_open(known, r + dr, c + dc) for dr, dc in MOVES)
    q = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if not py_open(known, r, c) or last_seen[r, c] == now:
                continue
            v = p[r, c] / (n[r, c] + 1)
            for dr, dc in MOVES:
                if py_open(known, r + dr, c + dc):
                    v += p[r + dr, c + dc] / (n[r + dr, c + dc] + 1)
            q[r, c] = v
    if q.sum() <= 0 and missing > 0:
        q = ((known != WALL) & (last_seen != now)).astype(float)
    return q * (missing / q.sum()) if q.sum() > 0 and missing > 0 else np.zeros_like(q), q.sum()


def py_beta_prior(known, last_seen, now, K, spawn, min_explored):
    hidden = (known == FREE) & (last_seen != now)
    kf, hk, u = int((known == FREE).sum()), int(hidden.sum()), int((known == UNKNOWN).sum())
    q = min(1.0, kf * (1 - spawn) / spawn / u) if u else 0.0
    on_known = min(min_explored, K) if hk else 0
    pool = hk + q * u
    out = np.zeros(known.shape)
    out[hidden] = (on_known / hk if hk else 0) + (K - on_known) / pool
    out[known == UNKNOWN] = (K - on_known) * q / pool
    return out


def py_seen_from(known, a, cell, radius):
    dr, dc = cell[0] - a[0], cell[1] - a[1]
    if dr * dr + dc * dc > radius * radius:
        return False
    span = max(abs(dr), abs(dc))
    rnd = lambda x: int(np.sign(x)) * ((2 * abs(x) + span) // (2 * span))  # noqa: E731
    return all(known[a[0] + rnd(k * dr), a[1] + rnd(k * dc)] == FREE for k in range(1, span))


class Batch:
    """Tensors for update_belief, built from numpy."""

    def __init__(self, known, last_seen, now, agents, found, belief=None, track=True, spawned=1):
        E, H, W = known.shape
        t = lambda x, dt: torch.tensor(np.ascontiguousarray(x), dtype=dt)  # noqa: E731
        self.known = t(known, torch.int8)
        self.last_seen = t(last_seen, torch.int32)
        self.step = torch.full((E,), now, dtype=torch.int32)
        self.episode = torch.arange(E, dtype=torch.int32)
        self.agents = t(agents, torch.int32)
        self.spawned = torch.full((E,), spawned, dtype=torch.int32)
        self.found = t(found, torch.int32)
        self.active = torch.ones(E, dtype=torch.uint8)
        self.belief = t(np.zeros((E, H, W)) if belief is None else belief, torch.float32)
        self.scratch = torch.zeros((E, H, W), dtype=torch.float32)
        self.scale = torch.zeros(E, dtype=torch.float32)
        self.state = torch.zeros((E, kb.STATE_COLUMNS), dtype=torch.int32)
        self.state[:, kb.OWNER] = self.episode
        self.state[:, kb.PHASE] = kb.PHASE_TRACK if track else kb.PHASE_WAIT

    def update(self, K, alpha=1, spawn=0.5, min_explored=2, exclusion=5):
        kb.update_belief(self.known, self.last_seen, self.step, self.episode, self.agents, self.spawned, self.found,
                         self.active, self.belief, self.scratch, self.state, self.scale, K, alpha, spawn,
                         min_explored, exclusion)
        return self.belief.numpy().copy()


def fig1():
    known = np.full((1, 3, 3), WALL, np.int8)
    for cell in ((0, 0), (1, 0), (1, 1)):   # blue above green, red right of green: an L
        known[(0,) + cell] = FREE
    p = np.zeros((1, 3, 3))
    p[0][known[0] == FREE] = 1 / 3
    return known, p


def test_fig1_one_step_and_fixed_point(cpu):
    known, p = fig1()
    b = Batch(known, np.full(known.shape, -1), 5, np.array([[[2, 2]]]), [0], belief=p)
    one = b.update(1)
    assert one[0, 0, 0] == pytest.approx(5 / 18, abs=1e-6)     # blue
    assert one[0, 1, 0] == pytest.approx(8 / 18, abs=1e-6)     # green
    assert one[0, 1, 1] == pytest.approx(5 / 18, abs=1e-6)     # red
    assert b.scale[0].item() == pytest.approx(1.0, abs=1e-6)   # nothing seen: the walk alone conserves mass
    for _ in range(200):
        out = b.update(1)
    assert out[0, 0, 0] == pytest.approx(2 / 7, abs=1e-5)
    assert out[0, 1, 0] == pytest.approx(3 / 7, abs=1e-5)
    assert out[0, 1, 1] == pytest.approx(2 / 7, abs=1e-5)
    assert out[0][known[0] == WALL].sum() == 0


def random_state(rng, E, S, K):
    known = rng.choice(np.array([UNKNOWN, FREE, WALL], np.int8), size=(E, S, S), p=[0.35, 0.45, 0.2])
    now = 30
    last_seen = np.where(known != UNKNOWN, rng.integers(0, now, size=(E, S, S)), -1)
    last_seen[(known != UNKNOWN) & (rng.random((E, S, S)) < 0.15)] = now
    p = rng.random((E, S, S)) * (known != WALL)
    found = rng.integers(0, K, size=E)
    p *= ((K - found) / p.reshape(E, -1).sum(1))[:, None, None]
    return known, last_seen, now, p, found


def test_update_matches_python_on_random_maps_for_several_steps(cpu):
    rng = np.random.default_rng(11)
    E, S, K = 6, 9, 6
    known, last_seen, now, p, found = random_state(rng, E, S, K)
    b = Batch(known, last_seen, now, np.zeros((E, 1, 2)), found, belief=p)
    ref = p.copy()
    for t in range(4):
        got = b.update(K)
        for e in range(E):
            ref[e], total = py_step(known[e], last_seen[e], now, ref[e], K - found[e])
            np.testing.assert_allclose(got[e], ref[e], rtol=2e-5, atol=1e-6)
            # the diffused total is the previous mass less what the step's observations removed
            assert (K - found[e]) / b.scale[e].item() == pytest.approx(total, rel=1e-5)
            assert got[e].sum() == pytest.approx(K - found[e], rel=1e-5)
            assert (got[e][(known[e] == WALL) | (last_seen[e] == now)] == 0).all()
        # the team sees more: a few unknown cells turn out free or wall, some cells are seen now
        now += 1
        reveal = (known == UNKNOWN) & (rng.random(known.shape) < 0.2)
        known[reveal] = rng.choice(np.array([FREE, WALL], np.int8), size=int(reveal.sum()))
        last_seen[reveal] = now
        b.known.copy_(torch.from_numpy(known))
        b.last_seen.copy_(torch.from_numpy(last_seen.astype(np.int32)))
        b.step.fill_(now)


def test_diffusion_conserves_mass_without_observations(cpu):
    rng = np.random.default_rng(2)
    known, last_seen, now, p, found = random_state(rng, 4, 10, 6)
    last_seen[last_seen == now] = now - 1
    b = Batch(known, last_seen, now, np.zeros((4, 1, 2)), found, belief=p)
    b.update(6)
    np.testing.assert_allclose(b.scale.numpy(), 1.0, atol=2e-6)


def test_all_mass_seen_restarts_uniform_and_nothing_missing_is_zero(cpu):
    known, p = fig1()
    known[0, 2, 2] = UNKNOWN            # an unknown cell the belief gave no mass
    last_seen = np.full(known.shape, -1)
    last_seen[0, 0, 0] = last_seen[0, 1, 0] = last_seen[0, 1, 1] = 3
    b = Batch(np.concatenate([known, known]), np.concatenate([last_seen, last_seen]), 3, np.zeros((2, 1, 2)),
              [0, 2], belief=np.concatenate([p, p]))
    out = b.update(2)
    # env 0: every cell with mass was seen empty and 2 targets are missing: they can only be on the
    # one open cell not seen, so the belief restarts there instead of dividing by zero
    assert out[0, 2, 2] == pytest.approx(2.0) and out[0].sum() == pytest.approx(2.0)
    assert np.isfinite(out).all() and out[1].sum() == 0   # env 1: all found


def test_beta_prior_in_the_spawn_step(cpu):
    rng = np.random.default_rng(4)
    E, S, K = 5, 10, 6
    known, last_seen, now, _, _ = random_state(rng, E, S, K)
    b = Batch(known, last_seen, now, np.zeros((E, 2, 2)), np.zeros(E), track=False, spawned=0)
    assert (b.update(K, alpha=0) == 0).all()              # nothing exists before the spawn
    b.spawned.fill_(1)
    got = b.update(K, alpha=0, spawn=0.5, min_explored=2)
    for e in range(E):
        ref = py_beta_prior(known[e], last_seen[e], now, K, 0.5, 2)
        np.testing.assert_allclose(got[e], ref * (K / ref.sum()), rtol=2e-5, atol=1e-7)
        hidden = (known[e] == FREE) & (last_seen[e] != now)
        # min_explored targets are on the known cells on top of their share of the rest
        assert got[e][hidden].sum() > 2.0
    assert (b.state[:, kb.PHASE] == kb.PHASE_TRACK).all()


def test_alpha_prior_excludes_what_the_start_view_could_see(cpu):
    rng = np.random.default_rng(8)
    E, S = 4, 14
    known = rng.choice(np.array([UNKNOWN, FREE, WALL], np.int8), size=(E, S, S), p=[0.3, 0.6, 0.1])
    agents = np.zeros((E, 2, 2), np.int32)
    for e in range(E):
        free = np.argwhere(known[e] == FREE)
        agents[e] = free[rng.choice(len(free), 2, replace=False)]
    last_seen = np.where(known != UNKNOWN, 0, -1)
    last_seen[(known != UNKNOWN) & (rng.random(known.shape) < 0.5)] = -1   # part of the known map is old
    b = Batch(known, last_seen, 0, agents, np.zeros(E), track=False)
    got = b.update(6, alpha=1, exclusion=5)
    for e in range(E):
        elig = np.zeros((S, S), bool)
        for r in range(S):
            for c in range(S):
                elig[r, c] = (known[e, r, c] != WALL and last_seen[e, r, c] != 0
                              and not any(py_seen_from(known[e], a, (r, c), 5) for a in agents[e]))
        assert elig.sum() > 5
        np.testing.assert_allclose(got[e], elig * (6 / elig.sum()), rtol=2e-5, atol=1e-7)


@pytest.mark.parametrize("scenario", ["alpha", "beta"])
def test_the_belief_never_rules_out_a_true_target(cpu, scenario):
    cfg = make_cfg(f"env.scenario={scenario}", "env.max_steps=120")
    maps = load_maps("generated:6:3")
    env = SearchEnv(cfg, maps, 6, seed=5)
    env.reset()
    pol = make_policy("belief", cfg)
    pol.reset(env)
    checked = 0
    for _ in range(120):
        actions = pol.act(env).clone()
        bel = pol.belief
        missing = env.num_targets - env.found
        spawned = env.spawned.bool()
        np.testing.assert_allclose(bel.sum((1, 2))[spawned].numpy(), missing[spawned].numpy(), rtol=1e-4)
        assert (bel[~spawned] == 0).all()
        assert (bel[env.known == WALL] == 0).all()
        seen = env.last_seen == env.step_count[:, None, None]
        assert (bel[seen] == 0).all()
        pos = env.target_pos
        e_idx, k_idx = torch.nonzero(pos[..., 0] >= 0, as_tuple=True)
        cells = bel[e_idx, pos[e_idx, k_idx, 0], pos[e_idx, k_idx, 1]]
        assert (cells > 0).all(), "a target stands where the belief says none can be"
        checked += len(cells)
        env.step(actions)
    assert checked > 100


# ---------------------------------------------------------------- the planner
ROOM = grid("""
###############
#.............#
#.............#
#.............#
#.............#
#.............#
###############
""")


def plan(known, bel, agents, cfg_over=()):
    cfg = make_cfg("env.map_size=15", f"env.num_agents={len(agents)}", *cfg_over)
    env = SearchEnv(cfg, mapset(ROOM), 1, seed=0)
    env.reset()
    place_agents(env, 0, agents)
    pad = lambda x, v: np.pad(x, ((0, 15 - x.shape[0]), (0, 0)), constant_values=v)  # noqa: E731
    env.known[0] = torch.from_numpy(pad(known, WALL))
    bel = pad(bel, 0.0)
    pol = BeliefPolicy(cfg)
    pol.reset(env)
    pol.assign(env, torch.from_numpy(bel[None].astype(np.float32)), torch.ones(1, dtype=torch.uint8))
    return pol.actions[0].tolist(), pol.goal[0].tolist()


def test_two_agents_split_two_masses_instead_of_chasing_one(cpu):
    known = np.where(ROOM == 1, WALL, FREE).astype(np.int8)
    bel = np.zeros(ROOM.shape)
    bel[3, 1] = 1.0   # a mass at the west end, nearer to both agents
    bel[3, 13] = 0.6  # a smaller one at the east end
    actions, goals = plan(known, bel, [(3, 5), (3, 6)], ["planner.belief_radius=2"])
    cols = [g % ROOM.shape[1] for g in goals]
    # alone, each would go west (1 / 6 and 1 / 7 targets per step against 0.6 / 10 and 0.6 / 9); the
    # nearer agent takes the west mass and the other, finding it covered, goes east
    assert cols[0] <= 3 and cols[1] >= 11, goals
    assert actions == [2, 3]
    actions, goals = plan(known, bel, [(3, 6)], ["planner.belief_radius=2"])
    assert goals[0] % ROOM.shape[1] <= 3 and actions == [2]


def test_frontier_goals_count_the_unknown_mass_behind_them(cpu):
    known = np.where(ROOM == 1, WALL, FREE).astype(np.int8)
    known[1:6, 10:14] = UNKNOWN          # the east part is unexplored
    bel = np.zeros(ROOM.shape)
    bel[1:6, 10:14] = 0.05              # with mass in it
    bel[3, 1] = 0.3                     # and a smaller known mass west
    actions, goals = plan(known, bel, [(3, 6)], ["planner.belief_radius=2", "planner.belief_explore=0"])
    assert goals[0] % ROOM.shape[1] == 9 and actions == [3]
    actions, goals = plan(known, bel, [(3, 6)], ["planner.belief_radius=2", "planner.belief_explore=0",
                                                 "planner.belief_unknown_weight=0"])
    assert goals[0] % ROOM.shape[1] <= 3 and actions == [2]


def test_belief_results_do_not_depend_on_the_batch_size(cpu):
    maps = load_maps("generated:6:5")
    out = []
    for num_envs in (6, 4, 1):
        cfg = make_cfg("eval.maps=generated:6:5", "eval.episodes=6", "eval.max_steps=60", "eval.scenarios=[beta]",
                       "eval.agents=[3]", f"eval.num_envs={num_envs}")
        res = evaluate(cfg, ["belief"], progress=False, maps=maps)[0]
        out.append((res.steps.tolist(), res.found.tolist()))
    assert out[0] == out[1] == out[2]


def test_belief_keys_are_range_checked():
    with pytest.raises(ConfigError, match="planner.belief_offset.*0"):
        make_cfg("planner.belief_offset=0")
    with pytest.raises(ConfigError, match="planner.belief_explore"):
        make_cfg("planner.belief_explore=0.5")


def test_target_belief_tracks_any_policy(cpu):
    """The belief needs no planner: the renderer runs it beside any policy."""
    cfg = make_cfg("env.scenario=alpha")
    env = SearchEnv(cfg, load_maps("generated:2:1"), 2, seed=3)
    env.reset()
    tracker = TargetBelief(env)
    act = torch.zeros((2, cfg.env.num_agents), dtype=torch.int32)
    for _ in range(5):
        tracker.update(env, env.all_envs)
        assert torch.allclose(tracker.belief.sum((1, 2)), (env.num_targets - env.found).float(), rtol=1e-4)
        env.step(act)


def test_render_belief_draws_the_heat_map_layer(tmp_path, capsys):
    import evaluate as evaluate_script
    from PIL import Image
    args = ["--policy", "belief", "--render", "1", "--no-progress", "eval.maps=generated:2:5", "eval.episodes=2",
            "eval.max_steps=30", "eval.scenarios=[alpha]", "eval.agents=[2]", "device=cpu"]
    assert evaluate_script.main([*args, "--render-dir", str(tmp_path / "plain")]) == 0
    assert evaluate_script.main([*args, "--render-dir", str(tmp_path / "heat"), "--render-belief"]) == 0
    capsys.readouterr()
    name = "belief_alpha_2a_ep0000.png"
    plain = np.asarray(Image.open(tmp_path / "plain" / name).convert("RGB")).astype(int)
    heat = np.asarray(Image.open(tmp_path / "heat" / name).convert("RGB")).astype(int)
    violet = lambda img: ((img[..., 2] - img[..., 1] > 60) & (img[..., 0] - img[..., 1] > 30)).sum()  # noqa: E731
    assert violet(heat) > 200 + violet(plain), "the heat map layer is missing"


def test_render_belief_needs_render(capsys):
    import evaluate as evaluate_script
    with pytest.raises(SystemExit):
        evaluate_script.main(["--policy", "belief", "--render-belief", "--no-progress", "eval.maps=generated:2:5"])
    assert "--render-belief needs --render K" in capsys.readouterr().err


def test_explicit_missing_maps_is_an_error_naming_the_path(tmp_path, capsys):
    import evaluate as evaluate_script
    missing = tmp_path / "nope.npz"
    assert evaluate_script.main(["--policy", "belief", "--no-progress", f"eval.maps={missing}"]) == 2
    err = capsys.readouterr().err
    assert f"error: eval.maps = '{missing}': map file {missing} does not exist" in err
    assert "evaluating on eval.fallback_maps" not in err   # no silent switch to generated maps
