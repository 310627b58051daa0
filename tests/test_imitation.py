"""The DAgger warm start (algo.name: imitate), its labels, and algo.warm_start.init_from into the on-policy algorithms."""
from __future__ import annotations

import csv
from collections import deque

import numpy as np
import pytest
import torch

from conftest import make_cfg, random_maps
from hmasar_ti.checkpoint import CheckpointError
from hmasar_ti.env import SearchEnv
from hmasar_ti.trainer import Trainer
from hmasar_ti.kernels import paths
from test_trainer import room_maps, small_cfg

torch.set_num_threads(1)


def _python_moves(known: np.ndarray, pos, others, goal: int, taken: int, avoid: bool) -> set[int]:
    """The moves of `shortest_moves` by hand: BFS from the goal over known free cells."""
    h, w = known.shape
    src = pos[0] * w + pos[1]
    if goal < 0 or goal == src:
        return {taken}

    def bfs(blocked):
        dist = {goal: 0}
        q = deque([goal])
        while q:
            cur = q.popleft()
            r, c = divmod(cur, w)
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                nr, nc = r + dr, c + dc
                n = nr * w + nc
                if 0 <= nr < h and 0 <= nc < w and known[nr, nc] == 0 and n not in dist and n not in blocked:
                    dist[n] = dist[cur] + 1
                    q.append(n)
        return dist

    dist = bfs({o[0] * w + o[1] for o in others} - {goal} if avoid else set())
    if avoid and src not in dist:
        dist = bfs(set())
    out = {taken}
    if src in dist and dist[src] > 0:
        for k, (dr, dc) in enumerate(((-1, 0), (1, 0), (0, -1), (0, 1))):
            nr, nc = pos[0] + dr, pos[1] + dc
            if 0 <= nr < h and 0 <= nc < w and dist.get(nr * w + nc, -9) == dist[src] - 1:
                out.add(k)
    return out


@pytest.mark.parametrize("avoid", [0, 1])
def test_shortest_moves_equal_a_python_bfs(avoid):
    cfg = make_cfg("env.map_size=12", "env.num_agents=3")
    env = SearchEnv(cfg, random_maps(6, 12, seed=4), 6, seed=2, device="cpu")
    env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(12):
        env.step(torch.randint(0, 4, (6, 3), generator=gen))
    E, N, S = 6, 3, 12
    known = env.known.numpy()
    free = [np.flatnonzero(known[e].reshape(-1) == 0) for e in range(E)]
    goal = torch.tensor([[int(free[e][(7 * e + 5 * a) % len(free[e])]) for a in range(N)] for e in range(E)],
                        dtype=torch.int32)
    goal[0, 0] = -1                                                    # no goal
    goal[1, 1] = int(env.agent_pos[1, 1, 0] * S + env.agent_pos[1, 1, 1])  # the agent's own cell
    taken = torch.randint(0, 4, (E, N), generator=gen, dtype=torch.int32)
    moves = torch.zeros((E, N, 4), dtype=torch.uint8)
    dist = torch.zeros((E, N, S * S), dtype=torch.int32)
    queue = torch.zeros_like(dist)
    paths.shortest_moves(env.known, env.agent_pos, goal, taken, dist, queue, avoid, moves)
    pos = env.agent_pos.numpy()
    for e in range(E):
        for a in range(N):
            others = [pos[e, b] for b in range(N) if b != a]
            want = _python_moves(known[e], pos[e, a], others, int(goal[e, a]), int(taken[e, a]), bool(avoid))
            assert set(np.flatnonzero(moves[e, a].numpy())) == want, (e, a)


def _imitate_cfg(*extra: str):
    return small_cfg("imitate", "env.num_targets=2", "train.num_envs=16", "algo.imitation.probe_envs=4", "algo.imitation.teacher_decay=8",
                     "algo.rollout_steps=16", "algo.minibatch_size=256", "train.precision=fp32", *extra)


def _rows(path):
    with open(path / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_imitation_accuracy_rises_well_above_chance(tmp_path):
    # 20x20 rooms, 2 agents, the coordinated teacher acting throughout (the learner's own states come
    # later in DAgger and are harder); 40 iterations of 16 envs x 16 steps, a 2048-step buffer (~30 s)
    cfg = _imitate_cfg("train.total_steps=10240", "algo.imitation.teacher_decay=1000000", "algo.imitation.epochs=8",
                       "algo.minibatch_size=128", "algo.imitation.buffer=2048")
    trainer = Trainer(cfg, tmp_path, maps=room_maps(64, 0))
    trainer.run()
    rows = _rows(tmp_path)
    first = float(rows[0]["set_accuracy"])
    last = np.mean([float(r["set_accuracy"]) for r in rows[-5:]])
    probe = np.mean([float(r["probe_set_accuracy"]) for r in rows[-5:]])
    # chance: the near-uniform initial policy's argmax lands in the target set ~ |set| / 4 of the time
    # (mean set size ~1.4 here); measured: 0.53 at the start, 0.62-0.70 over the last iterations
    assert first < 0.56, first
    assert last > 0.6 and last > first + 0.08, (first, last, probe)
    assert float(rows[0]["beta"]) == 1.0
    assert np.mean([float(r["explained_variance"]) for r in rows[-5:]]) > 0.2   # the critic learned the returns


def test_init_from_starts_each_on_policy_algorithm(tmp_path):
    maps = room_maps(8, 2)
    src = Trainer(_imitate_cfg("train.total_steps=512", "algo.critic_input=team"), tmp_path / "im", maps=maps)
    src.run()
    actor = src.algo.actors[0].state_dict()
    for algo in ("hct", "happo", "happo_nc", "mappo"):
        cfg = small_cfg(algo, "algo.critic_input=team", f"algo.warm_start.init_from={tmp_path / 'im' / 'last.pt'}",
                        "train.total_steps=512")
        t = Trainer(cfg, tmp_path / algo, maps=maps)
        for a in t.algo.actors:                       # one imitation actor initialises every actor
            for k, v in a.state_dict().items():
                assert torch.equal(v, actor[k]), (algo, k)
        for k, v in t.algo.critic.state_dict().items():
            assert torch.equal(v, src.algo.critic.state_dict()[k]), (algo, k)
        # fresh optimisers: no state yet
        assert all(not opt.state for opt in t.algo.actor_opts)


def test_init_from_refuses_a_mismatched_checkpoint(tmp_path):
    maps = room_maps(8, 2)
    Trainer(_imitate_cfg("train.total_steps=256"), tmp_path / "im", maps=maps).run()
    ckpt = tmp_path / "im" / "last.pt"
    with pytest.raises(CheckpointError, match="env.num_agents: checkpoint 2, this run 3"):
        Trainer(small_cfg("hct", "env.num_agents=3", f"algo.warm_start.init_from={ckpt}"), tmp_path / "a", maps=maps)
    with pytest.raises(CheckpointError, match="env.map_size"):
        Trainer(small_cfg("hct", "env.map_size=30", f"algo.warm_start.init_from={ckpt}"), tmp_path / "b",
                maps=room_maps(8, 2, size=30))
    with pytest.raises(ValueError, match="critic_input must match"):
        Trainer(small_cfg("hct", "algo.critic_input=agent", f"algo.warm_start.init_from={ckpt}"), tmp_path / "c", maps=maps)
    with pytest.raises(CheckpointError, match="does not exist"):
        Trainer(small_cfg("hct", f"algo.warm_start.init_from={tmp_path / 'nope.pt'}"), tmp_path / "d", maps=maps)


def test_masac_warm_start_fits_its_critics_before_the_first_actor_step(tmp_path):
    maps = room_maps(8, 2)
    src = Trainer(_imitate_cfg("train.total_steps=256"), tmp_path / "im", maps=maps)
    src.run()
    actor = src.algo.actors[0].state_dict()
    # 2 iterations of 32 envs x 16 steps, 16 gradient steps each: 32 steps in all
    common = ("algo.sac.learning_starts=0", "algo.sac.buffer_size=2048", "train.total_steps=1024",
              f"algo.warm_start.init_from={tmp_path / 'im' / 'last.pt'}")
    moved = {}
    for warmup in (32, 16):
        t = Trainer(small_cfg("masac", f"algo.sac.critic_warmup_steps={warmup}", *common), tmp_path / f"m{warmup}",
                    maps=maps)
        for a in t.algo.actors:                       # the imitation actor starts every MASAC actor
            for k, v in a.state_dict().items():
                assert torch.equal(v, actor[k]), k
        q_before = [p.detach().clone() for p in t.algo.q1.parameters()]
        t.run()
        assert t.algo.critic_steps == 32
        assert any(not torch.equal(p, q) for p, q in zip(t.algo.q1.parameters(), q_before))   # critics fitted
        moved[warmup] = any(not torch.equal(v, actor[k]) for a in t.algo.actors for k, v in a.state_dict().items())
    assert moved == {32: False, 16: True}, moved     # actors wait for exactly the warm-up steps


def test_warm_start_team_size_any_starts_another_team_size_from_a_shared_actor(tmp_path):
    maps = room_maps(8, 2)
    src = Trainer(_imitate_cfg("train.total_steps=256", "algo.critic_input=team"), tmp_path / "im", maps=maps)
    src.run()
    ckpt = tmp_path / "im" / "last.pt"
    actor, critic = src.algo.actors[0].state_dict(), src.algo.critic.state_dict()
    for algo, n in (("imitate", 3), ("hct", 4)):
        extra = ("algo.critic_input=team",) if algo == "hct" else ()
        make = _imitate_cfg if algo == "imitate" else (lambda *a: small_cfg("hct", *a))
        t = Trainer(make(f"env.num_agents={n}", "algo.warm_start.team_size=any", f"algo.warm_start.init_from={ckpt}",
                         "train.total_steps=256", *extra), tmp_path / f"{algo}{n}", maps=maps)
        assert len(t.algo.actors) == (1 if algo == "imitate" else n)
        for a in t.algo.actors:
            for k, v in a.state_dict().items():
                assert torch.equal(v, actor[k]), (algo, k)
        for k, v in t.algo.critic.state_dict().items():
            assert torch.equal(v, critic[k]), (algo, k)
        t.run()                                      # and it trains at the new team size
    # a checkpoint with one actor per agent cannot say which of them the extra agents should get
    Trainer(small_cfg("hct", "train.total_steps=256"), tmp_path / "hct2", maps=maps).run()
    with pytest.raises(CheckpointError, match="from one shared actor, and this checkpoint holds 2"):
        Trainer(small_cfg("hct", "env.num_agents=3", "algo.warm_start.team_size=any",
                          f"algo.warm_start.init_from={tmp_path / 'hct2' / 'last.pt'}"), tmp_path / "x", maps=maps)
    # the default still refuses, and says how to ask for the transfer
    with pytest.raises(CheckpointError, match="algo.warm_start.team_size=any"):
        Trainer(small_cfg("hct", "env.num_agents=3", "algo.critic_input=team", f"algo.warm_start.init_from={ckpt}"),
                tmp_path / "y", maps=maps)


def test_imitate_refuses_a_learned_teacher_and_too_many_probes(tmp_path):
    with pytest.raises(ValueError, match="algo.imitation.teacher='hct'"):
        Trainer(_imitate_cfg("algo.imitation.teacher=hct"), tmp_path / "a", maps=room_maps(4, 0))
    with pytest.raises(ValueError, match="probe_envs=16"):
        Trainer(_imitate_cfg("algo.imitation.probe_envs=16"), tmp_path / "b", maps=room_maps(4, 0))


def _target_nll(actor, obs: torch.Tensor, targets: torch.Tensor) -> float:
    """-log pi(target moves | o), the mean over samples: obs (b, S, S), targets (b, 4) bool."""
    from hmasar_ti.algorithms.teacher import target_log_prob
    with torch.no_grad():
        return float(-target_log_prob(torch.log_softmax(actor(obs).float(), -1), targets).mean())


def test_a_teacher_that_is_not_a_planner_is_refused(tmp_path):
    with pytest.raises(ValueError, match="algo.imitation.teacher='hct'"):
        Trainer(_imitate_cfg("algo.imitation.teacher=hct"), tmp_path / "h", maps=room_maps(8, 2))


def test_dihedral_augment_maps_states_and_shortest_moves_together():
    # a labelled state and its 8 images: each image's moves must be the shortest moves (a python BFS)
    # toward the image of the goal on the image of the known map, for every agent
    from hmasar_ti.algorithms.imitate import DihedralAugment
    cfg = make_cfg("env.map_size=12", "env.num_agents=2")
    E, N, S = 4, 2, 12
    env = SearchEnv(cfg, random_maps(E, S, seed=5), E, seed=3, device="cpu")
    env.reset()
    gen = torch.Generator().manual_seed(1)
    for _ in range(15):
        env.step(torch.randint(0, 4, (E, N), generator=gen))
    known = env.known.numpy()
    free = [np.flatnonzero(known[e].reshape(-1) == 0) for e in range(E)]
    goal = torch.tensor([[int(free[e][(11 * e + 3 * a + 2) % len(free[e])]) for a in range(N)] for e in range(E)],
                        dtype=torch.int32)
    taken = torch.randint(0, 4, (E, N), generator=gen, dtype=torch.int32)
    moves = torch.zeros((E, N, 4), dtype=torch.uint8)
    dist = torch.zeros((E, N, S * S), dtype=torch.int32)
    paths.shortest_moves(env.known, env.agent_pos, goal, taken, dist, torch.zeros_like(dist), 0, moves)
    aug = DihedralAugment("cpu")
    cells = torch.arange(S * S).reshape(S, S)
    images = set()
    for g in range(DihedralAugment.COUNT):
        where = DihedralAugment.transform(cells, g).reshape(-1).argsort()     # old cell -> its new flat index
        images.add(tuple(DihedralAugment.transform(cells, g).reshape(-1).tolist()))
        known_g = DihedralAugment.transform(env.known, g).numpy()
        moves_g = aug.moves(moves.bool(), g)
        for e in range(E):
            for a in range(N):
                pos = env.agent_pos[e, a]
                new_pos = divmod(int(where[int(pos[0]) * S + int(pos[1])]), S)
                new_goal = int(where[int(goal[e, a])])
                new_taken = int(np.flatnonzero(aug.moves(torch.nn.functional.one_hot(
                    taken[e, a].long(), 4).bool(), g).numpy())[0])
                want = _python_moves(known_g[e], new_pos, [], new_goal, new_taken, False)
                assert set(np.flatnonzero(moves_g[e, a].numpy())) == want, (g, e, a)
    assert len(images) == 8                                   # eight distinct symmetries, the identity among them
    assert torch.equal(aug.inverse[0], torch.arange(4))
    # the batched call: each sample (both agents' views of it) is one image of its state, with that image's moves
    obs = torch.randn(64, N, S, S)
    tgt = torch.rand(64, N, 4) > 0.5
    out_obs, out_tgt = aug(obs, tgt, torch.Generator().manual_seed(2))
    drawn = set()
    for i in range(64):
        g = next(g for g in range(8) if torch.equal(DihedralAugment.transform(obs[i], g), out_obs[i]))
        assert torch.equal(out_tgt[i], aug.moves(tgt[i], g)), i
        drawn.add(g)
    assert len(drawn) >= 6, drawn                             # drawn per sample, not one for the batch


def test_imitation_augment_runs_and_a_bad_value_is_refused(tmp_path):
    cfg = _imitate_cfg("train.total_steps=512", "algo.imitation.buffer=256", "algo.imitation.augment=d4")
    trainer = Trainer(cfg, tmp_path / "d4", maps=room_maps(8, 1))
    trainer.run()
    assert trainer.algo.augment is not None and len(_rows(tmp_path / "d4")) == 2
    with pytest.raises(ValueError, match="algo.imitation.augment"):
        small_cfg("imitate", "algo.imitation.augment=rot")
