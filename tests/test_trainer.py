"""The trainer: short HCT and MAPPO runs must beat random play, a resumed run equals an
uninterrupted one, checkpoints are atomic and refuse configs they do not fit."""
from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from conftest import make_cfg, mapset
from hmasar_ti.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hmasar_ti.env import SearchEnv
from hmasar_ti.policies import LearnedPolicy, PolicyError, load_learned, make_policy
from hmasar_ti.trainer import Trainer

torch.set_num_threads(1)


def room_maps(count: int, seed: int, size: int = 20, inner: int = 16, segments: int = 6):
    """An inner x inner open room (walled, padded into size x size) with short wall segments.

    Segments are 3 cells long inside a room whose every row and column stays mostly open, so the
    free region stays connected."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        w = np.ones((size, size), np.uint8)
        w[1:inner + 1, 1:inner + 1] = 0
        for _ in range(segments):
            r, c = rng.integers(3, inner - 1, 2)
            if rng.random() < 0.5:
                w[r, c:c + 3] = 1
            else:
                w[r:r + 3, c] = 1
        out.append(w)
    return mapset(*out)


def success_rate(cfg, maps, policy, episodes: int = 128, seed: int = 999) -> float:
    """Share of the first `episodes` episodes (one per environment, env.max_steps steps) that find every target."""
    env = SearchEnv(cfg, maps, episodes, seed=seed, device="cpu")
    env.reset()
    policy.reset(env)
    finished = torch.zeros(episodes, dtype=torch.bool)
    success = torch.zeros(episodes, dtype=torch.bool)
    for _ in range(cfg.env.max_steps):
        _, _, done, info = env.step(policy.act(env))
        success |= done & ~finished & info.episode_success
        finished |= done
    assert bool(finished.all())
    return float(success.float().mean())


def small_cfg(algo: str, *extra: str):
    """20x20 maps, 2 agents, 1 target, 30-step episodes; the algorithm's own config file."""
    from hmasar_ti.config import CONFIG_DIR
    from hmasar_ti import load_config
    return load_config(CONFIG_DIR / f"{algo}.yaml",
                       ["device=cpu", "env.map_size=20", "env.num_targets=1", "env.max_steps=30",
                        "train.num_envs=32", "algo.rollout_steps=16", "train.progress=false",
                        "train.checkpoint_every=1000", "train.plot_every=1000",
                        "curriculum.e_min=10", "curriculum.e_max=30", "curriculum.patience=3", *extra])


@pytest.mark.parametrize("algo", ["hct", "mappo"])
def test_short_run_beats_random_play(algo, tmp_path):
    cfg = small_cfg(algo, "train.total_steps=20480", "curriculum.patience=6")  # 40 iterations of 32 x 16 steps
    trainer = Trainer(cfg, tmp_path, maps=room_maps(64, 0))
    trainer.run()
    if algo == "hct":
        assert trainer.curriculum.e > 10  # the curriculum moved
        assert trainer.iteration == 40 or trainer.curriculum.finished
    else:
        assert trainer.iteration == 40
    eval_maps = room_maps(64, 1)  # maps never trained on
    policy = load_learned(algo, tmp_path / "last.pt", cfg)
    learned = success_rate(cfg, eval_maps, policy)
    rand = success_rate(cfg, eval_maps, make_policy("random", cfg))
    print(f"{algo}: learned {learned:.3f} vs random {rand:.3f}")
    assert learned >= rand + 0.12, (learned, rand)


def tiny_cfg(algo: str, *extra: str):
    return small_cfg(algo, "train.num_envs=8", "algo.rollout_steps=8", "algo.minibatch_size=32",
                     "algo.ppo.epochs=2", "curriculum.patience=1", "algo.sac.learning_starts=32",
                     "algo.sac.batch_size=16", "algo.sac.updates_per_iteration=2", "algo.sac.buffer_size=200", *extra)


def _params(trainer) -> torch.Tensor:
    return trainer.algo.parameters_vector()


# imitate: its ring buffer is not checkpointed (see README), so the bit-identical resume holds without one
RESUME_EXTRA = {"imitate": ["algo.imitation.probe_envs=2", "algo.imitation.buffer=0", "algo.imitation.teacher_decay=4"],
                # the belief teacher's tracker is planner state a resume must restore
                "imitate+belief": ["algo.imitation.probe_envs=2", "algo.imitation.buffer=0", "algo.imitation.teacher_decay=4",
                                   "algo.imitation.teacher=belief"],
                # the goal-level policy's belief and goals are state a resume must restore; its actors move
                # from the second iteration on
                "hct_goal": ["algo.goal.critic_warmup_iterations=1"],
                # the privileged critic's planes come from the env's state, which a resume restores
                "hct_goal+privileged": ["algo.goal.critic_warmup_iterations=1", "algo.critic_privileged=true"]}


@pytest.mark.parametrize("algo", ["hct", "masac", "imitate", "imitate+belief", "hct_goal", "hct_goal+privileged"])
def test_resumed_run_equals_uninterrupted(algo, tmp_path):
    maps = room_maps(8, 2)
    k = 6
    extra = RESUME_EXTRA.get(algo, [])
    algo = algo.split("+")[0]
    straight = Trainer(tiny_cfg(algo, f"train.total_steps={k * 64}", *extra), tmp_path / "a", maps=maps)
    straight.run()
    half = Trainer(tiny_cfg(algo, f"train.total_steps={k // 2 * 64}", *extra), tmp_path / "b", maps=maps)
    half.run()
    assert half.iteration == k // 2
    resumed = Trainer(tiny_cfg(algo, f"train.total_steps={k * 64}", *extra), tmp_path / "b", maps=maps, resume=True)
    assert resumed.iteration == k // 2
    resumed.run()
    assert resumed.iteration == straight.iteration == k
    assert torch.equal(_params(straight), _params(resumed))
    # the checkpoint records each launch: where the run started and where it was resumed, with its precision
    launches = load_checkpoint(tmp_path / "b" / "last.pt")["meta"]["launches"]
    assert [x["from_iteration"] for x in launches] == [0, k // 2]
    assert all(x["precision"] == resumed.algo.precision and x["hardware"] and x["world_size"] == 1 for x in launches)
    assert straight.curriculum.state_dict() == resumed.curriculum.state_dict()
    assert torch.equal(straight.env.obs, resumed.env.obs)
    assert torch.equal(straight.env.episode, resumed.env.episode)
    # the metrics agree row by row on everything but timings
    def rows(path):
        with open(path / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if not k.endswith("_s") and k != "steps_per_s"}
                    for r in csv.DictReader(f)]
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    assert len(rows(tmp_path / "a")) == k
    # a different seed gives a different run (the comparison above can fail)
    other = Trainer(tiny_cfg(algo, f"train.total_steps={k // 2 * 64}", "train.seed=5", *extra), tmp_path / "c",
                    maps=maps)
    other.run()
    assert not torch.equal(_params(other), _params(half))


def test_resume_state_holds_no_scratch_and_is_small(tmp_path):
    # what the next step overwrites (BFS arrays, final_obs) or rebuilds (obs) stays out of last.pt: the env
    # part is then below one float32 observation per env, the size that makes a resume state committable
    trainer = Trainer(tiny_cfg("hct", "train.total_steps=64"), tmp_path, maps=room_maps(4, 3))
    trainer.run()
    saved = load_checkpoint(tmp_path / "last.pt")["trainer"]["env"]["tensors"]
    env_bytes = sum(v.numel() * v.element_size() for v in saved.values())
    assert env_bytes < trainer.env.obs.numel() * trainer.env.obs.element_size()
    assert {"known", "last_seen", "agent_pos", "target_pos"} <= set(saved)


def test_masac_resume_state_without_its_replay_refills_before_it_learns_again(tmp_path):
    # 8 envs x 8 steps = 64 transitions per iteration, 2 gradient steps per iteration from 128 on
    maps = room_maps(8, 2)
    common = ("algo.sac.learning_starts=128", "algo.sac.replay_in_checkpoint=false")
    first = Trainer(tiny_cfg("masac", "train.total_steps=192", *common), tmp_path / "r", maps=maps)
    first.run()
    assert first.algo.critic_steps == 4                                # iterations 2 and 3
    state = load_checkpoint(tmp_path / "r" / "last.pt")["algo_state"]
    assert state["replay"] is None and state["env_steps"] == 192
    resumed = Trainer(tiny_cfg("masac", "train.total_steps=384", *common), tmp_path / "r", maps=maps, resume=True)
    assert resumed.algo.replay.size == 0 and resumed.algo.critic_steps == 4
    params = resumed.algo.parameters_vector()
    resumed.run()
    # iteration 4 refills 64 < 128 transitions and waits; iterations 5 and 6 learn (2 steps each)
    assert resumed.algo.critic_steps == 8, resumed.algo.critic_steps
    assert resumed.algo.replay.size == 192
    assert not torch.equal(params, resumed.algo.parameters_vector())
    # with the default the replay is in the state, and the resumed run goes on learning at once
    kept = Trainer(tiny_cfg("masac", "train.total_steps=192", "algo.sac.learning_starts=128"), tmp_path / "k", maps=maps)
    kept.run()
    assert load_checkpoint(tmp_path / "k" / "last.pt")["algo_state"]["replay"]["size"] == 192


def test_finish_bonus_pays_the_remaining_steps_at_a_success_and_only_to_the_learning_signal(tmp_path):
    bonus = 0.5
    t = Trainer(small_cfg("mappo", f"algo.finish_bonus={bonus}"), tmp_path, maps=room_maps(8, 2))
    seen = []                                  # what the env returned at each step of the rollout
    step = t.env.step

    def recording_step(actions):
        out = step(actions)
        _, reward, done, info = out
        seen.append((reward.clone(), done.clone(), info.episode_success.clone(), info.episode_steps.clone()))
        return out

    t.env.step = recording_step
    t.collect()
    max_steps = t.cfg.env.max_steps
    wins = 0
    running = torch.zeros(t.cfg.train.num_envs)            # docs/rules.md §Reward returns of the running episodes (mean over agents)
    ended_returns = 0.0
    for i, (reward, done, success, steps) in enumerate(seen):
        won = success & done
        wins += int(won.sum())
        expected = reward + (bonus * (max_steps - steps) * won).unsqueeze(1)
        assert torch.equal(t.buf.rewards[i], expected), i
        running += reward.mean(1)
        ended_returns += float((running.double() * done.double()).sum())
        running.masked_fill_(done, 0.0)
    assert wins > 0                           # random play on these maps finds the one target within the rollout
    # the metrics (and the curriculum) keep the reward: the ended episodes' returns hold no bonus
    assert float(t.stats[1]) == pytest.approx(ended_returns, rel=1e-6)


def test_curriculum_window_takes_only_episodes_started_in_the_stage(tmp_path):
    # an episode running at a step-up keeps the old stage's step limit: its return is not the new stage's
    trainer = Trainer(tiny_cfg("hct", "train.total_steps=100000", "curriculum.patience=1", "curriculum.window=0"),
                      tmp_path, maps=room_maps(4, 3))
    excluded = steps_up = 0
    for _ in range(8):
        fresh = trainer.in_stage.clone()                          # (E,) at the start of the iteration
        e_before = trainer.curriculum.e
        trainer.iterate()
        dones = trainer.buf.dones                                 # (T, E)
        expect = torch.zeros_like(dones)
        for t in range(dones.shape[0]):
            expect[t] = dones[t] & fresh
            fresh |= dones[t]
        assert torch.equal(trainer.stage_ended, expect)
        excluded += int((dones & ~expect).sum())
        if trainer.curriculum.e != e_before:
            steps_up += 1
            assert not trainer.in_stage.any()
    assert steps_up >= 2 and excluded > 0


def test_best_checkpoint_waits_for_a_full_window(tmp_path):
    Trainer(tiny_cfg("hct", "train.total_steps=256", "curriculum.window=100000"), tmp_path / "a",
            maps=room_maps(4, 3)).run()
    assert not (tmp_path / "a" / "best.pt").exists()          # no R measured on a full window yet
    Trainer(tiny_cfg("hct", "train.total_steps=256", "curriculum.window=0"), tmp_path / "b",
            maps=room_maps(4, 3)).run()
    assert (tmp_path / "b" / "best.pt").is_file()


def test_checkpoint_records_config_and_rejects_mismatch(tmp_path):
    cfg = tiny_cfg("hct", "train.total_steps=64")
    trainer = Trainer(cfg, tmp_path, maps=room_maps(4, 3))
    trainer.run()
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["config"] == cfg.to_dict() and ckpt["algo"] == "hct" and ckpt["kind"] == "train"
    assert isinstance(load_learned("hct", tmp_path, cfg), LearnedPolicy)  # a run folder works too
    with pytest.raises(CheckpointError, match="agent count.*num_agents=2.*num_agents=3"):
        load_learned("hct", tmp_path / "last.pt", make_cfg("env.num_agents=3", "env.map_size=20"))
    with pytest.raises(CheckpointError, match=r"observation size.*map_size=20.*map_size=60"):
        load_learned("hct", tmp_path / "last.pt", make_cfg())
    with pytest.raises(CheckpointError, match="trained with algo 'hct'.*--policy hct"):
        load_learned("mappo", tmp_path / "last.pt", cfg)
    # the from-scratch regime's name reads the same algorithm's checkpoint, and only that one
    assert load_learned("hct_scratch", tmp_path / "last.pt", cfg).name == "hct_scratch"
    with pytest.raises(CheckpointError, match="trained with algo 'hct', not 'mappo'"):
        load_learned("mappo_scratch", tmp_path / "last.pt", cfg)
    # the policy refuses an env of another shape even when loaded for a matching config
    policy = load_learned("hct", tmp_path / "last.pt", cfg)
    env3 = SearchEnv(make_cfg("env.num_agents=3", "env.map_size=20", "env.num_targets=1"), room_maps(2, 4), 2)
    with pytest.raises(PolicyError, match="trained for 2 agents"):
        policy.reset(env3)
    # and evaluation's make_policy goes through load_learned
    assert make_policy("hct", cfg, tmp_path / "last.pt", hybrid=False).learned
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"kind": "model", "value": 1})

    def broken_save(obj, f, *a, **k):
        f.write(b"half a file")
        raise KeyboardInterrupt  # killed mid-write

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, {"kind": "model", "value": 2})
    monkeypatch.undo()
    assert load_checkpoint(path)["value"] == 1  # the old file is intact


def test_learned_policy_is_batch_size_independent(tmp_path):
    cfg = tiny_cfg("hct", "train.total_steps=64")
    Trainer(cfg, tmp_path, maps=room_maps(4, 3)).run()
    policy = load_learned("hct", tmp_path / "last.pt", cfg)
    maps = room_maps(6, 5)
    env_cfg = make_cfg("env.map_size=20", "env.num_targets=6")  # no episode ends within the 12 steps
    first = []
    for num_envs in (6, 2):
        env = SearchEnv(env_cfg, maps, num_envs, seed=3, device="cpu")
        env.reset()
        policy.reset(env)
        seq = []
        for _ in range(12):
            a = policy.act(env)
            seq.append(a[:2].clone())  # episodes 0 and 1 run in envs 0 and 1 either way
            env.step(a)
        first.append(torch.stack(seq))
    assert torch.equal(first[0], first[1])


def test_missing_map_file_falls_back_to_generated_maps(capsys):
    from hmasar_ti.maps import resolve_training_maps
    cfg = make_cfg("maps.source=../no/such/maps.npz:0:10", "train.fallback_maps=generated:3:0")
    maps = resolve_training_maps(cfg)
    assert len(maps) == 3 and "absent" in capsys.readouterr().err
    from hmasar_ti.maps import MapError
    with pytest.raises(MapError):
        resolve_training_maps(make_cfg("maps.source=../no/such/maps.npz", "train.fallback_maps="))


def test_metrics_carry_the_diagnostics_and_the_team_critic_is_one_value_per_env(tmp_path):
    cfg = tiny_cfg("hct", "train.total_steps=192", "algo.critic_input=team", "algo.minibatch_size=16")
    trainer = Trainer(cfg, tmp_path, maps=room_maps(8, 2))
    trainer.run()
    with open(tmp_path / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3
    for key in ("explained_variance", "grad_norm_critic", "grad_norm_actor_0", "grad_norm_actor_1", "entropy_agent_0",
                "entropy_agent_1", "factor_mean_pos_0", "factor_std_pos_0", "factor_mean_pos_1", "factor_std_pos_1",
                "approx_kl", "clip_fraction", "window_R", "counted"):
        assert rows[-1][key] not in ("", "nan"), key
    # the first agent in the order is weighted by the empty product: factor exactly 1
    assert float(rows[-1]["factor_mean_pos_0"]) == 1.0 and float(rows[-1]["factor_std_pos_0"]) == 0.0
    assert float(rows[-1]["grad_norm_actor_0"]) > 0
    buf = trainer.buf
    assert torch.equal(buf.values[..., 0], buf.values[..., 1])          # one V(s) per environment
    assert torch.all((buf.time_frac >= 0) & (buf.time_frac < 1))
    assert trainer.algo.critic.trunk.in_channels == 2


def test_the_privileged_critic_reads_the_targets_and_the_map_and_no_actor_does(tmp_path):
    cfg = tiny_cfg("hct", "train.total_steps=128", "algo.critic_input=team", "algo.critic_privileged=true")
    trainer = Trainer(cfg, tmp_path, maps=room_maps(8, 2))
    trainer.run()
    algo, env, buf = trainer.algo, trainer.env, trainer.buf
    assert algo.critic.trunk.in_channels == 4
    assert all(actor.trunk.in_channels == 1 for actor in algo.actors)
    # the rollout's last planes are the env's state at o_T: one mark per active target, the episode's walls
    planes = buf.next_privileged.long()                                        # (E, 2, S, S)
    snap = env.snapshot()
    for e in range(env.num_envs):
        expect = torch.zeros_like(planes[e, 0])
        for (r, c), on in zip(snap["target_pos"][e].tolist(), snap["target_active"][e].tolist()):
            if on:
                expect[r, c] += 1
        assert torch.equal(planes[e, 0], expect)
        assert torch.equal(planes[e, 1], torch.as_tensor(snap["walls"][e]).long())
    assert int(planes[:, 0].sum()) > 0
    # the value changes with the targets' planes alone (the critic does read them)
    obs, tf = buf.obs[0], buf.time_frac[0]
    moved = buf.privileged[0].clone()
    moved[:, 0] = moved[:, 0].roll(5, dims=-1)
    with torch.no_grad():
        assert not torch.equal(algo.values_of(obs, tf, buf.privileged[0]), algo.values_of(obs, tf, moved))
    with pytest.raises(ValueError, match="algo.critic_privileged"):
        algo.values_of(obs, tf)


def test_the_privileged_critic_needs_the_team_critic_and_a_ppo_algorithm(tmp_path):
    with pytest.raises(ValueError, match="algo.critic_input: team"):
        Trainer(tiny_cfg("hct", "algo.critic_input=agent", "algo.critic_privileged=true"), tmp_path / "a",
                maps=room_maps(8, 2))
    with pytest.raises(ValueError, match="masac"):
        Trainer(tiny_cfg("masac", "algo.critic_privileged=true"), tmp_path / "b", maps=room_maps(8, 2))


def test_resume_accepts_keys_added_since_with_their_defaults(tmp_path):
    from hmasar_ti.checkpoint import load_checkpoint, save_checkpoint
    maps = room_maps(8, 2)
    Trainer(tiny_cfg("hct", "train.total_steps=64"), tmp_path, maps=maps).run()
    ckpt = load_checkpoint(tmp_path / "last.pt")
    del ckpt["config"]["algo"]["micro_batch"]          # as if the run predated the key
    save_checkpoint(tmp_path / "last.pt", {k: v for k, v in ckpt.items() if k not in ("format", "version", "path")})
    resumed = Trainer(tiny_cfg("hct", "train.total_steps=128"), tmp_path, maps=maps, resume=True)
    assert resumed.iteration == 1
    with pytest.raises(ValueError, match=r"differs from this one in algo\.micro_batch"):
        Trainer(tiny_cfg("hct", "train.total_steps=128", "algo.micro_batch=7"), tmp_path, maps=maps, resume=True)
