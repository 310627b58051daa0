"""SearchEnv.step (kernels/step.py: one launch, compile-time sizes, reset masked on the device) against
the separate kernels of each rule (reference_step.py), bit for bit, holding finished episodes included,
and the compile-time-size observation against the generic one."""
import numpy as np
import pytest
import torch
from conftest import make_cfg, random_maps
from reference_step import reference_step

from hmasar_ti.env import SearchEnv, observation_argument
from hmasar_ti.kernels import observation
from hmasar_ti.runtime import BoundLaunch

# every state tensor a step writes, compared exactly after each step
STATE = ("known", "last_seen", "episode", "step_count", "found", "spawned", "step_limit", "known_free", "agent_pos",
         "history", "target_pos", "view_r", "sight", "collided", "repeating", "new_cells", "freshness", "found_by",
         "repeat_term", "reward", "obs", "done", "next_episode")

CASES = {
    # name: (config overrides, map size, num_envs, keep_final_obs, history_len)
    "alpha": (("env.scenario=alpha", "env.collision=forbid"), 14, 6, True, None),
    "beta": (("env.scenario=beta", "env.collision=forbid"), 14, 6, True, None),
    "reset-mode, no final obs": (("env.scenario=alpha", "env.collision=reset"), 14, 6, False, None),
    "odd size, one agent, long ring": (("env.scenario=beta", "env.num_agents=1"), 15, 5, True, 12),
    "20x20, 2 agents": (("env.scenario=alpha", "env.num_agents=2", "env.view_radius=[4, 5]"), 20, 8, True, None),
}
BASE = ("env.num_agents=3", "env.num_targets=3", "env.max_steps=25", "env.view_radius=[2, 3, 4]", "env.stale_steps=7",
        "env.target_exclusion_radius=3")


def make_env(name, gpu_layout=None, hold=False):
    overrides, size, num_envs, keep_final, history_len = CASES[name]
    cfg = make_cfg(*BASE, f"env.map_size={size}", *overrides)
    env = SearchEnv(cfg, random_maps(5, size, seed=3), num_envs, seed=11, keep_final_obs=keep_final,
                    history_len=history_len, hold_finished=hold)
    if gpu_layout is not None:
        env._bind_step(gpu_layout=gpu_layout)
    env.set_step_limits(8, 25)   # short episodes: many resets
    return env


def assert_same_step(a, b, out_a, out_b, where):
    for key in STATE:
        assert torch.equal(getattr(a, key), getattr(b, key)), f"{where}: {key}"
    (_, reward_a, done_a, info_a), (_, reward_b, done_b, info_b) = out_a, out_b
    assert torch.equal(reward_a, reward_b) and torch.equal(done_a, done_b), where
    for key in ("episode_success", "truncated", "collided"):
        assert torch.equal(getattr(info_a, key), getattr(info_b, key)), f"{where}: {key}"
    # documented as valid where done
    for key in ("episode_steps", "episode_found", "episode_index"):
        assert torch.equal(getattr(info_a, key)[done_a], getattr(info_b, key)[done_b]), f"{where}: {key}"
    if info_a.final_obs is not None:
        assert torch.equal(info_a.final_obs[done_a], info_b.final_obs[done_b]), f"{where}: final_obs"


def run_pair(name, steps=70, gpu_layout=None, hold=False):
    fused, plain = make_env(name, gpu_layout, hold), make_env(name, hold=hold)
    assert torch.equal(fused.reset(), plain.reset())
    rng = np.random.default_rng(5)
    seen = dict(done=0, repeat=0, found=0, collided=0)
    for t in range(steps):
        actions = torch.as_tensor(rng.integers(0, 4, size=(fused.num_envs, fused.num_agents)))
        out_f, out_p = fused.step(actions), reference_step(plain, actions)
        assert_same_step(fused, plain, out_f, out_p, f"{name}, step {t}")
        seen["done"] += int(out_f[2].sum())
        seen["repeat"] += int((fused.repeat_term != 0).sum())
        seen["found"] += int((fused.found_by > 0).sum())
        seen["collided"] += int(out_f[3].collided.sum())
    return fused, seen


@pytest.mark.parametrize("name", list(CASES))
def test_step_equals_the_separate_kernels(name):
    fused, seen = run_pair(name)
    # the comparison only means something where every path ran, resets many times
    assert seen["done"] >= 2 * fused.num_envs and seen["repeat"] > 0 and seen["collided"] > 0, seen
    if fused.alpha:
        assert seen["found"] > 0, seen
    # the repeat term's search rows are left all -1 for the next step
    assert bool((fused._repeat_dist == -1).all())
    # the CPU structure's observation read the team map through flat views of it (flat_maps); on a
    # backend that copies its arguments a view would be a copy of its own, so there it reads (E, H, W)
    assert fused._step_static[-3] == (fused.taichi_arch == "cpu")


def test_bound_launch_follows_seed_and_step_limit_changes():
    """The step's arguments are bound once (BoundLaunch), its scalars set at every launch: a new seed
    (as the adapters' set_seed assigns) and new step limits take effect as in the separate kernels."""
    fused, plain = make_env("beta"), make_env("beta")
    fused.reset(), plain.reset()
    rng = np.random.default_rng(2)
    for t in range(50):
        if t == 12:
            for env in (fused, plain):
                env.seed = 12345
                env.set_step_limits(3, 6)
        if t == 40:
            assert int(fused.step_limit.max()) <= 6   # the new limits were used
            for env in (fused, plain):
                env.hold_finished = True
        actions = torch.as_tensor(rng.integers(0, 4, size=(fused.num_envs, fused.num_agents)))
        assert_same_step(fused, plain, fused.step(actions), reference_step(plain, actions), f"step {t}")
    if fused.taichi_arch == "cpu":                   # (other backends take the plain call by design)
        assert isinstance(fused._launch, BoundLaunch)   # the bound path ran, not the plain call
    assert bool(fused.done.all())                    # held from step 40 on: every episode over, none restarted


@pytest.mark.parametrize("name", ["alpha", "reset-mode, no final obs"])
def test_held_episodes_stay_as_they_ended(name):
    """hold_finished: a finished environment keeps its episode index and its state (its step count
    goes on from where it ended, where a restart would set it to 0); the others run on unchanged."""
    held, seen = run_pair(name, steps=40, hold=True)
    assert seen["done"] > 0, seen
    free = make_env(name)
    free.reset(), held.reset()
    rng = np.random.default_rng(5)
    ended = torch.zeros(held.num_envs, dtype=torch.bool)
    for _ in range(40):
        actions = torch.as_tensor(rng.integers(0, 4, size=(held.num_envs, held.num_agents)))
        before, steps_before = held.episode.clone(), held.step_count.clone()
        _, _, done_h, _ = held.step(actions)
        _, _, done_f, _ = free.step(actions)
        assert torch.equal(held.episode, before)                 # no episode ever restarts
        assert torch.equal(held.step_count, steps_before + 1)
        live = ~ended
        assert torch.equal(done_h[live], done_f[live])           # until it ends, the same world as the free env
        ended |= done_h
    assert bool(ended.any()) and int(held.next_episode) == held.num_envs


@pytest.mark.parametrize("name", ["beta", "odd size, one agent, long ring"])
def test_gpu_loop_structure_equals_the_separate_kernels_on_the_cpu(name):
    fused, seen = run_pair(name, steps=40, gpu_layout=True)
    assert not fused._step_static[-2] and fused._step_static[-1]   # per-rule loops, one thread per obs element
    assert not fused._step_static[-3]                               # the (E, H, W) team map, no flat views
    assert seen["done"] > 0 and seen["repeat"] > 0, seen


def test_step_reads_nothing_back_to_the_host(monkeypatch):
    """No `done.any()` decides the reset: the step never turns a tensor into a Python value (the
    CPU-only action range check aside, which is bypassed here), the separate kernels do."""
    envs = {f: make_env("alpha") for f in (True, False)}
    for env in envs.values():
        env.reset()
    actions = torch.zeros((6, 3), dtype=torch.int32)

    def refuse(*_):
        raise AssertionError("host read")

    monkeypatch.setattr(SearchEnv, "_check_actions", lambda self, a: a)
    monkeypatch.setattr(torch.Tensor, "__bool__", refuse)
    monkeypatch.setattr(torch.Tensor, "item", refuse)
    ends = 0
    for _ in range(30):
        ends += int(envs[True].step(actions)[2].to(torch.int32).sum().numpy())
    assert ends > 0   # resets happened inside those steps
    with pytest.raises(AssertionError, match="host read"):
        reference_step(envs[False], actions)


@pytest.mark.parametrize("size,agents,ring", [(14, 3, 3), (15, 2, 5), (20, 1, 10), (60, 2, 10)])
@pytest.mark.parametrize("cell_threads", [False, True])
def test_compile_time_observation_equals_the_generic_one(size, agents, ring, cell_threads):
    """Random states (any known/last_seen, agents and trails anywhere, overlapping marks included)."""
    rng = np.random.default_rng(size * 10 + agents)
    E, S, stale = 7, size, 9
    known = torch.as_tensor(rng.integers(-1, 2, size=(E, S, S)), dtype=torch.int8)
    step = torch.as_tensor(rng.integers(0, 40, size=E), dtype=torch.int32)
    last_seen = torch.as_tensor(rng.integers(-1, 40, size=(E, S, S)), dtype=torch.int32)
    last_seen = torch.minimum(last_seen, step[:, None, None])
    cells = torch.as_tensor(rng.integers(0, S, size=(E, agents, ring + 1, 2)), dtype=torch.int32)
    agent_pos, history = cells[:, :, 0].contiguous(), cells[:, :, 1:].contiguous()
    history[0, :, :, :] = agent_pos[0, :, None, :]   # env 0: trail marks under the agent's own mark
    generic = torch.full((E, agents, S, S), 7.0)
    observation.build_observation(known.view(-1), last_seen.view(-1), step, agent_pos, history, generic.view(-1),
                                  torch.ones(E, dtype=torch.uint8), stale, S, S, True)
    table = torch.zeros(stale + 4)
    observation.value_table(table, stale)
    fixed = torch.full((E, agents, S, S), -7.0)
    observation.build_observation_static(known, last_seen, table, step, agent_pos, history,
                                         observation_argument(fixed, S, cell_threads), stale, agents, S, S, ring,
                                         cell_threads)
    assert torch.equal(fixed, generic)
    assert bool((generic == 0.5).any() and (generic == 1.0).any() and (generic == observation.TAU_MAX).any())
