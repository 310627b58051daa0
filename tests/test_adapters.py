"""The MARL-ecosystem adapters over SearchEnv: PettingZoo's ParallelEnv, TorchRL's EnvBase, and
TensorBoard logging of the trainer."""
from __future__ import annotations

import csv
import warnings

import numpy as np
import pytest
import torch

from conftest import make_cfg
from hmasar_ti.env import SearchEnv
from test_trainer import room_maps, small_cfg

pytest.importorskip("pettingzoo")
pytest.importorskip("torchrl")

from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from hmasar_ti.adapters.pettingzoo import parallel_env  # noqa: E402
from hmasar_ti.adapters.torchrl import SearchTorchRLEnv  # noqa: E402

torch.set_num_threads(1)
SMALL = ["device=cpu", "env.map_size=20", "env.num_targets=1", "env.max_steps=40"]
MAPS = room_maps(8, 0)


def pz(*extra, seed=3, render_mode=None):
    return parallel_env(overrides=[*SMALL, *extra], maps=MAPS, seed=seed, render_mode=render_mode)


# ---------------------------------------------------------------------------------------------- PettingZoo
def test_pettingzoo_api_and_seed_tests():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(pz(), num_cycles=100)
        parallel_seed_test(lambda: pz(), num_cycles=100)
    assert not [str(w.message) for w in caught if "pettingzoo" in str(w.filename)]


def test_pettingzoo_spaces_and_agents():
    env = pz("env.num_agents=3")
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    space = env.observation_space("agent_1")
    assert space.shape == (20, 20) and space.dtype == np.float32
    assert (float(space.low.min()), float(space.high.max())) == (-6.5, 5.5)
    assert env.action_space("agent_2").n == 4
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.agents) == set(env.possible_agents)
    for a, o in obs.items():
        assert space.contains(o), a
        assert (o == -4.5).sum() == 1 and (o == 5.5).sum() == 2     # its own mark, two teammates (docs/rules.md §Observation)
    assert np.array_equal(env.state(), np.max(np.stack(list(obs.values())), 0))
    assert infos["agent_0"] == {"episode": 0, "step": 0, "found": 0, "collided": False}
    with pytest.raises(KeyError, match="agent_9"):
        env.action_space("agent_9")


def test_pettingzoo_episode_is_the_batched_envs_episode():
    """The same seed, episode index and actions give the SearchEnv episode, step for step, and the
    episode ends with SearchEnv's last observation."""
    cfg = make_cfg(*SMALL)
    env = pz(seed=11)
    obs, _ = env.reset(seed=5, options={"episode": 3})
    ref = SearchEnv(cfg, MAPS, 1, seed=5, device="cpu")
    ref_obs = ref.reset(first_episode=3)
    assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), ref_obs[0].numpy())
    rng = np.random.default_rng(0)
    for t in range(cfg.env.max_steps):
        act = rng.integers(0, 4, 2)
        obs, rew, term, trunc, infos = env.step({f"agent_{i}": int(act[i]) for i in range(2)})
        ref_obs, ref_rew, done, info = ref.step(torch.from_numpy(act[None]).int())
        want = info.final_obs[0] if bool(done[0]) else ref_obs[0]
        assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), want.numpy())
        assert [rew[f"agent_{i}"] for i in range(2)] == pytest.approx(ref_rew[0].tolist(), abs=0)
        assert term["agent_0"] == bool(info.episode_success[0] & done[0])
        assert trunc["agent_0"] == bool(info.truncated[0])
        if bool(done[0]):
            assert infos["agent_0"]["found"] == int(info.episode_found[0])
            assert infos["agent_0"]["step"] == int(info.episode_steps[0])
            break
    assert env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})
    # reset() without a seed goes on with the next episode index; reset(seed) starts again at 0
    assert env.reset()[1]["agent_0"]["episode"] == 4
    assert env.reset(seed=5)[1]["agent_0"]["episode"] == 0


def test_pettingzoo_terminations_and_truncations():
    env = pz()
    seen = {"terminated": 0, "truncated": 0}
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(12):
        while env.agents:
            _, _, term, trunc, infos = env.step({a: int(rng.integers(0, 4)) for a in env.agents})
        info = infos["agent_0"]
        assert term["agent_0"] == (info["found"] == 1) and trunc["agent_0"] == (info["found"] == 0)
        assert trunc["agent_0"] == (info["step"] == 40) or term["agent_0"]
        seen["terminated"] += term["agent_0"]
        seen["truncated"] += trunc["agent_0"]
        env.reset()
    assert seen["terminated"] and seen["truncated"]
    # env.collision: reset: a collision terminates the episode
    env = pz("env.collision=reset")
    env.reset(seed=0)
    for _ in range(40):
        _, _, term, trunc, infos = env.step({"agent_0": 0, "agent_1": 0})   # both walk up, into the wall
        if not env.agents:
            break
    assert term["agent_0"] and not trunc["agent_0"] and any(infos[a]["collided"] for a in infos)


def test_pettingzoo_errors_name_the_bad_value():
    env = pz()
    env.reset(seed=0)
    with pytest.raises(KeyError, match="agent_1"):
        env.step({"agent_0": 1})
    with pytest.raises(ValueError, match="agent_1 .* got 7"):
        env.step({"agent_0": 1, "agent_1": 7})
    with pytest.raises(KeyError, match="robot"):
        env.step({"agent_0": 1, "agent_1": 1, "robot": 0})
    with pytest.raises(ValueError, match="'human'"):
        pz(render_mode="human")
    with pytest.raises(ValueError, match="-1"):
        env.reset(options={"episode": -1})


def test_pettingzoo_render_rgb_array():
    env = pz(render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(5):
        if env.agents:
            env.step({"agent_0": 3, "agent_1": 1})
    later = env.render()
    assert later.shape == first.shape and not np.array_equal(later, first)
    with pytest.warns(UserWarning, match="render_mode"):
        assert pz().render() is None


# ---------------------------------------------------------------------------------------------- TorchRL
def trl(num_envs=4, **kw):
    cfg = make_cfg(*SMALL[:-1], "env.max_steps=6")
    return SearchTorchRLEnv(cfg, MAPS, num_envs, seed=0, **kw)


@pytest.mark.parametrize("categorical", [True, False])
def test_torchrl_check_env_specs(categorical):
    env = trl(categorical_actions=categorical)
    check_env_specs(env, break_when_any_done="both")
    spec = env.full_action_spec["agents", "action"]
    assert spec.shape == ((4, 2) if categorical else (4, 2, 4))
    assert env.full_observation_spec["agents", "observation"].shape == (4, 2, 20, 20)
    assert env.full_done_spec["agents", "done"].shape == (4, 2, 1)
    for key in (("agents", "observation"), ("agents", "reward"), "done"):
        spec = (env.full_observation_spec if key[-1] == "observation" else
                env.full_reward_spec if key[-1] == "reward" else env.full_done_spec)[key]
        assert spec.device == env.device


def test_torchrl_rollout_is_the_batched_env_with_torchrl_auto_reset():
    """A TorchRL rollout over 14 steps of 6-step episodes against a bare SearchEnv stepped with the same
    actions: "next" holds the finished episode's last observation, the root of the following step the
    next episode's first one (already begun by SearchEnv), rewards and flags match."""
    env = trl()
    data = env.rollout(14, break_when_any_done=False)
    ref = SearchEnv(env.cfg, MAPS, 4, seed=0, device="cpu")
    obs = ref.reset().clone()
    dones = 0
    for t in range(14):
        assert torch.equal(data["agents", "observation"][:, t], obs)
        obs, rew, done, info = ref.step(data["agents", "action"][:, t])
        want = torch.where(done[:, None, None, None], info.final_obs, obs)
        assert torch.equal(data["next", "agents", "observation"][:, t], want)
        assert torch.equal(data["next", "agents", "reward"][:, t, :, 0], rew)
        assert torch.equal(data["next", "done"][:, t, 0], done)
        assert torch.equal(data["next", "truncated"][:, t, 0], info.truncated)
        assert torch.equal(data["next", "agents", "done"][:, t, :, 0], done[:, None].expand(4, 2))
        dones += int(done.sum())
        obs = obs.clone()
    assert dones >= 8          # two episode ends per environment: the auto-reset was exercised
    assert torch.equal(env.env.episode, ref.episode)


def test_torchrl_partial_reset_of_a_running_env_starts_a_new_episode():
    env = trl()
    td = env.rand_step(env.reset())
    nxt = td["next"].clone()
    running = (~nxt["done"][:, 0]).nonzero()[:, 0].tolist()
    assert running
    i = running[0]
    before_ep, before_steps = env.env.episode.clone(), env.env.step_count.clone()
    mask = torch.zeros((4, 1), dtype=torch.bool)
    mask[i] = True
    out = env.reset(nxt.set("_reset", mask))
    want_ep, want_steps = before_ep.clone(), before_steps.clone()
    want_ep[i], want_steps[i] = int(before_ep.max()) + 1, 0           # the next unused episode index
    assert torch.equal(env.env.episode, want_ep) and torch.equal(env.env.step_count, want_steps)
    assert torch.equal(out["agents", "observation"][i], env.env.obs[i])
    j = (i + 1) % 4
    assert torch.equal(out["agents", "observation"][j], td["next", "agents", "observation"][j])
    # a partial reset hands out SearchEnv's own buffer (TorchRL merges it into the caller's tensordict)
    assert env._reset(nxt.set("_reset", mask))["agents", "observation"].data_ptr() == env.env.obs.data_ptr()


def test_torchrl_collector_with_a_small_policy():
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.modules import ProbabilisticActor

    env = trl(num_envs=4)
    net = nn.Sequential(nn.Flatten(-2, -1), nn.Linear(400, 4))
    module = TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "logits")])
    policy = ProbabilisticActor(module, in_keys={"logits": ("agents", "logits")}, out_keys=[("agents", "action")],
                                distribution_class=torch.distributions.Categorical, return_log_prob=True,
                                log_prob_key=("agents", "log_prob"), spec=env.full_action_spec)
    collector = Collector(env, policy, frames_per_batch=4 * 8, total_frames=4 * 8 * 3)
    batches = 0
    for batch in collector:
        batches += 1
        assert batch.batch_size == (4, 8)
        assert batch["agents", "log_prob"].shape == (4, 8, 2)
        assert batch["next", "done"].any()                  # 6-step episodes end in every batch
        o = batch["next", "agents", "observation"]
        assert float(o.min()) >= -6.5 and float(o.max()) <= 5.5
    collector.shutdown()
    assert batches == 3


# ---------------------------------------------------------------------------------------------- TensorBoard
def test_tensorboard_writes_every_metrics_row(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from hmasar_ti.trainer import Trainer
    cfg = small_cfg("hct", "train.num_envs=4", "algo.rollout_steps=8", "algo.ppo.epochs=1",
                    "train.total_steps=64", "train.tensorboard=true")
    Trainer(cfg, tmp_path, maps=MAPS).run()
    with open(tmp_path / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    events = acc.Scalars("train/mean_reward")
    assert [e.step for e in events] == [int(r["env_steps"]) for r in rows] == [32, 64]
    assert [e.value for e in events] == pytest.approx([float(r["mean_reward"]) for r in rows], nan_ok=True)
    assert {"train/success_rate", "train/policy_loss", "train/E", "train/steps_per_s"} <= set(acc.Tags()["scalars"])
