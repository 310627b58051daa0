"""The goal-level policy hct_goal (hmasar_ti/policies/goal.py, kernels/goal_candidates.py, network.GoalActor):
untrained it is the belief planner, its candidates and features agree with a plain-Python BFS, its rounds
commit only candidates the mask allows, and bad settings and checkpoints are clear errors."""
from __future__ import annotations

import pytest
import torch

from conftest import make_cfg
from reference import py_bfs, py_is_frontier
from hmasar_ti import load_maps
from hmasar_ti.checkpoint import CheckpointError, export_model, load_checkpoint
from hmasar_ti.config import ConfigError
from hmasar_ti.env import SearchEnv
from hmasar_ti.kernels import coordination, goal_candidates as gc
from hmasar_ti.network import GoalActor
from hmasar_ti.policies import BeliefPolicy, PolicyError, load_learned, make_policy
from hmasar_ti.policies.goal import GoalPolicy, GoalRounds


def untrained_actors(cfg, n):
    torch.manual_seed(0)
    return [GoalActor.from_config(cfg).eval() for _ in range(n)]


def rollout_actions(cfg, policy, steps=80, envs=4, maps="generated:6:0"):
    env = SearchEnv(cfg, load_maps(maps), envs, seed=3)
    env.reset()
    policy.reset(env)
    out = []
    for _ in range(steps):
        a = policy.act(env).clone()
        out.append(a)
        env.step(a.long())
    return torch.stack(out)


@pytest.mark.parametrize("scenario,agents", [("alpha", 2), ("beta", 2), ("beta", 3), ("alpha", 5)])
def test_the_untrained_policy_is_the_belief_planner(scenario, agents):
    """With the correction at zero (a fresh GoalActor: the head starts at zero, the rest is random) the
    arg-max of every round is slot 0, the planner's goal, so every action equals `belief`'s."""
    cfg = make_cfg(f"env.scenario={scenario}", f"env.num_agents={agents}")
    belief = rollout_actions(cfg, BeliefPolicy(cfg))
    goal = rollout_actions(cfg, GoalPolicy(cfg, untrained_actors(cfg, agents), agents))
    assert torch.equal(belief, goal)
    # the comparison can fail: a policy that takes the second candidate where there is one plays otherwise
    actors = untrained_actors(cfg, agents)
    for actor in actors:
        torch.nn.init.constant_(actor.head.bias, 0.0)
        actor.prior_logits = False
        torch.nn.init.normal_(actor.head.weight, std=1.0)
    other = rollout_actions(cfg, GoalPolicy(cfg, actors, agents))
    assert not torch.equal(belief, other)


def record_rounds(cfg, steps, envs=3, seed=0):
    """A rollout whose rounds choose uniformly among the valid candidates; yields, per step, the env's
    known map, positions and every round's (agent, candidates, features, choice, goal committed)."""
    env = SearchEnv(cfg, load_maps("generated:3:1"), envs, seed=4)
    env.reset()
    rounds = GoalRounds(env, cfg)
    gen = torch.Generator().manual_seed(seed)
    active = torch.ones(envs, dtype=torch.uint8)
    for _ in range(steps):
        known, pos = env.known.numpy().copy(), env.agent_pos.numpy().copy()
        last_seen, now = env.last_seen.numpy().copy(), env.step_count.numpy().copy()
        log = []

        def choose(r, agent, cand, feats):
            valid = (cand >= 0).float()
            valid[:, 0] = torch.where(valid.sum(1) > 0, valid[:, 0], torch.ones_like(valid[:, 0]))
            choice = torch.multinomial(valid, 1, generator=gen).squeeze(1)
            log.append((agent.clone(), cand.clone(), feats.clone(), choice.clone(), rounds.goal.clone()))
            return choice

        actions = rounds.decide(env, active, choose)
        yield known, pos, last_seen, now, log, rounds.goal.clone()
        env.step(actions.long())


def test_candidates_and_features_agree_with_a_plain_python_bfs():
    cfg = make_cfg("env.scenario=beta", "env.num_agents=3", "goal.candidates=6", "goal.separation=3")
    S, N, sep = cfg.env.map_size, 3, 3
    checked = 0
    for known, pos, last_seen, now, log, final_goal in record_rounds(cfg, steps=12):
        for e in range(known.shape[0]):
            cells = [tuple(p) for p in pos[e]]
            team = [py_bfs(known[e], cells[b], [c for i, c in enumerate(cells) if i != b]) for b in range(N)]
            chosen = {}
            for r, (agent, cand, feats, choice, _) in enumerate(log):
                a = int(agent[e])
                assert 0 <= a < N and a not in chosen   # every agent decides once per step
                slots = cand[e].tolist()
                valid = [c for c in slots if c >= 0]
                assert slots[:len(valid)] == valid      # the valid candidates come first
                dist_a = team[a]
                if valid and dist_a[valid[0] // S, valid[0] % S] < 0:
                    dist_a = py_bfs(known[e], cells[a])  # boxed in by teammates: it plans through them
                for s, cell in enumerate(valid):
                    y, x = divmod(cell, S)
                    f = feats[e, s]
                    assert dist_a[y, x] > 0
                    assert f[gc.F_DIST] == pytest.approx(dist_a[y, x] / S)
                    others = [team[b][y, x] for b in range(N) if b != a and team[b][y, x] >= 0]
                    assert f[gc.F_TEAM_DIST] == pytest.approx(min(others) / S if others else 2.0)
                    assert f[gc.F_FRONTIER] == float(py_is_frontier(known[e], (y, x)))
                    assert f[gc.F_PRIOR] <= 0.0 and (s > 0 or f[gc.F_PRIOR] == 0.0)
                    assert f[gc.F_ROUND] == pytest.approx(r / N)
                    assert f[gc.F_TIME] == pytest.approx(now[e] / cfg.env.max_steps)
                    age = min(now[e] - last_seen[e, y, x], cfg.env.stale_steps) if last_seen[e, y, x] >= 0 \
                        else cfg.env.stale_steps
                    assert f[gc.F_AGE] == pytest.approx(age / cfg.env.stale_steps)
                    gaps = [max(abs(y - g // S), abs(x - g % S)) for g in chosen.values() if g >= 0]
                    assert f[gc.F_GOAL_GAP] == pytest.approx(min(min(gaps) / S, 1.0) if gaps else 1.0)
                    for t in range(s):                 # distinct places
                        assert max(abs(y - valid[t] // S), abs(x - valid[t] % S)) > sep
                    checked += 1
                k = int(choice[e])
                chosen[a] = slots[k] if valid else -1
            assert sorted(chosen) == list(range(N))
            # the committed goals are the chosen candidates, nothing the mask forbids
            assert [chosen[a] for a in range(N)] == final_goal[e].tolist()
    assert checked > 100


def test_the_candidates_are_the_greedy_picks_of_the_planners_utility():
    """Slot 0 is the reached cell of largest utility, each later slot the one of next largest utility more
    than goal.separation cells from every earlier slot (ties to the earlier cell in BFS order), in plain
    Python over the utilities the round computed (util_num / util_den, the round agent's BFS order)."""
    cfg = make_cfg("env.scenario=beta", "env.num_agents=3", "goal.candidates=8", "goal.separation=2")
    S, sep = cfg.env.map_size, 2
    env = SearchEnv(cfg, load_maps("generated:3:2"), 3, seed=5)
    env.reset()
    rounds = GoalRounds(env, cfg)
    gen = torch.Generator().manual_seed(2)
    active = torch.ones(3, dtype=torch.uint8)
    checked = 0

    def choose(r, agent, cand, feats):
        nonlocal checked
        for e in range(3):
            a = int(agent[e])
            if a < 0 or cand[e, 0] < 0:
                continue
            reached = int(rounds.state[e, a, coordination.REACHED])
            queue = env.bfs_queue[e, a].tolist()
            utils = [(int(rounds.util_num[e, i]), int(rounds.util_den[e, i]), queue[i]) for i in range(1, reached)]
            picks = []
            for _ in range(cand.shape[1]):
                best = None
                for num, den, cell in utils:
                    apart = all(max(abs(cell // S - p // S), abs(cell % S - p % S)) > sep for p in picks)
                    if num > 0 and apart and (best is None or num * best[1] > best[0] * den):
                        best = (num, den, cell)
                if best is None:
                    break
                picks.append(best[2])
            assert cand[e, :len(picks)].tolist() == picks and bool((cand[e, len(picks):] < 0).all())
            checked += len(picks)
        valid = (cand >= 0).float()
        valid[:, 0] = 1.0
        return torch.multinomial(valid, 1, generator=gen).squeeze(1)

    for _ in range(25):
        env.step(rounds.decide(env, active, choose).long())
    assert checked > 200


def test_rounds_commit_only_valid_candidates():
    cfg = make_cfg("env.scenario=alpha", "env.num_agents=4", "goal.candidates=4")
    for _, _, _, _, log, goal in record_rounds(cfg, steps=20, envs=4, seed=1):
        picked = torch.stack([agent for agent, *_ in log], 1)                         # (E, N)
        assert torch.equal(picked.sort(1).values, torch.arange(4).expand(4, 4).to(picked.dtype))
        for agent, cand, _, choice, _ in log:
            slot = cand.gather(1, choice.unsqueeze(1)).squeeze(1)                      # (E,)
            assert torch.equal(goal.gather(1, agent.long().unsqueeze(1)).squeeze(1), slot)
            none_valid = (cand < 0).all(1)
            assert bool((slot >= 0)[~none_valid].all())


def test_bad_candidate_counts_and_temperatures_are_clear_errors():
    with pytest.raises(ConfigError, match="goal.candidates"):
        make_cfg("goal.candidates=0")
    with pytest.raises(ConfigError, match="goal.candidates"):
        make_cfg("goal.candidates=17")
    with pytest.raises(ConfigError, match="goal.temperature"):
        make_cfg("goal.temperature=0")
    cfg = make_cfg()
    cfg.goal["candidates"] = 40   # past the validation, as a hand-built config could be
    env = SearchEnv(cfg, load_maps("generated:1:0"), 1, seed=0)
    with pytest.raises(PolicyError, match="goal.candidates = 40"):
        GoalRounds(env, cfg)


def test_a_checkpoint_for_another_team_or_algorithm_is_refused(tmp_path):
    from hmasar_ti.trainer import Trainer
    cfg = make_cfg("algo.name=hct_goal", "env.num_agents=2", "train.num_envs=2", "algo.rollout_steps=4",
                   "train.total_steps=8", "train.progress=false", "curriculum.enabled=false",
                   "maps.source=generated:2:0", "env.max_steps=20")
    trainer = Trainer(cfg, tmp_path / "run")
    trainer.run()
    export_model(load_checkpoint(tmp_path / "run" / "last.pt"), tmp_path / "model.pt")
    policy = make_policy("hct_goal", cfg, tmp_path / "model.pt")
    assert policy.name == "hct_goal+hybrid" and isinstance(policy.base, GoalPolicy)
    with pytest.raises(CheckpointError, match="agent count"):
        load_learned("hct_goal", tmp_path / "model.pt", make_cfg("env.num_agents=3"))
    with pytest.raises(CheckpointError, match="trained with algo 'hct_goal'"):
        load_learned("hct", tmp_path / "model.pt", cfg)


def test_the_network_without_the_prior_learns_to_imitate_the_planner(tmp_path):
    """The ablation's warm start (goal.prior_logits false, algo.goal.imitation_iterations): DAgger on slot 0,
    belief's goal, takes the arg-max agreement from where a random network starts to nearly all."""
    from hmasar_ti.trainer import Trainer
    cfg = make_cfg("algo.name=hct_goal", "goal.prior_logits=false", "algo.goal.imitation_iterations=8",
                   "train.num_envs=8", "algo.rollout_steps=16", "algo.minibatch_size=32", "train.total_steps=1024",
                   "train.progress=false", "curriculum.enabled=false", "maps.source=generated:8:0",
                   "env.max_steps=60", "algo.lr=0.001")
    rows = Trainer(cfg, tmp_path / "run").run()
    accuracy = [r["imitation_accuracy"] for r in rows]
    assert len(accuracy) == 8 and accuracy[-1] > accuracy[0] and accuracy[-1] >= 0.95, accuracy
