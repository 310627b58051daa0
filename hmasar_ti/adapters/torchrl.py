"""TorchRL EnvBase over the batched SearchEnv: E environments, the agents in one "agents" group.

    from hmasar_ti import load_config
    from hmasar_ti.adapters.torchrl import SearchTorchRLEnv
    env = SearchTorchRLEnv(load_config(None, ["env.map_size=20"]), "generated:16:0", num_envs=64)
    data = env.rollout(100)            # random actions; (64, 100) TensorDict

Keys (batch_size [E]; the "agents" group has shape [E, N]):

    ("agents", "observation")   (E, N, H, W) float32   docs/rules.md §Observation, Bounded(-6.5, 5.5)
    ("agents", "action")        (E, N) int64 in 0..3, Categorical(4)   (categorical_actions=False: (E, N, 4) one-hot)
    ("agents", "reward")        (E, N, 1) float32      docs/rules.md §Reward, each agent's own
    ("agents", "done" | "terminated" | "truncated")   (E, N, 1) bool, the team's flag for every agent
    "done" | "terminated" | "truncated"               (E, 1) bool
terminated: success, or a collision with env.collision: reset; truncated: the episode's step limit.

Auto-reset, the TorchRL way: SearchEnv starts the next episode of a finished environment inside
`step` (docs/rules.md §World). The adapter's step returns the finished episode's last observation in "next" (SearchEnv's
final_obs) with done set, and remembers which environments have already begun their next episode; the
`reset` that TorchRL then issues with a "_reset" mask (rollout, collectors: `maybe_reset`) hands out
those new episodes' first observations without restarting anything. A "_reset" of an environment
that is not done restarts it with the next unused episode index; `reset()` without a mask restarts
them all (episodes 0..E-1 after `set_seed`, unused indices otherwise).

The tensors come from SearchEnv's own buffers on its device, with no host copy; because those buffers
are overwritten by the next step, each step's observation is one device-side copy (with the finished
environments' final_obs copied in), so rollouts that keep the tensordicts of several steps stay right.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from ..env import SearchEnv
from ..precision import tune_host_allocator
from ._common import OBS_HIGH, OBS_LOW, build_config, build_maps

NUM_ACTIONS = 4


class SearchTorchRLEnv(EnvBase):
    """Batched TorchRL env over SearchEnv(cfg, maps, num_envs, seed, device); see the module docstring.

    cfg: a Config or a config file; maps: a map set, a load_maps source string or None (cfg.maps.source)."""

    _has_dynamic_specs = False

    def __init__(self, cfg, maps, num_envs: int, seed: int | None = None, device=None,
                 categorical_actions: bool = True):
        cfg = build_config(cfg)
        env = SearchEnv(cfg, build_maps(cfg, maps), num_envs, seed=seed, device=device, keep_final_obs=True)
        super().__init__(device=env.device, batch_size=torch.Size([env.num_envs]))
        if env.device.type == "cpu" and cfg.train.tune_allocator:
            tune_host_allocator()   # each step's fresh observation reuses the heap instead of page-faulting a new mmap
        self.cfg, self.env = cfg, env
        self.categorical_actions = bool(categorical_actions)
        E, N, S, dev = env.num_envs, env.num_agents, env.map_size, env.device
        self.num_envs, self.num_agents = E, N
        self.group_map = {"agents": [f"agent_{i}" for i in range(N)]}

        def group(**specs):
            return Composite(agents=Composite(**specs, shape=(E, N), device=dev), shape=(E,), device=dev)

        flag = dict(n=2, dtype=torch.bool, device=dev)
        self.observation_spec = group(observation=Bounded(OBS_LOW, OBS_HIGH, (E, N, S, S), dtype=torch.float32,
                                                          device=dev))
        action = (Categorical(NUM_ACTIONS, (E, N), dtype=torch.int64, device=dev) if self.categorical_actions
                  else OneHot(NUM_ACTIONS, (E, N, NUM_ACTIONS), dtype=torch.int64, device=dev))
        self.action_spec = group(action=action)
        self.reward_spec = group(reward=Unbounded((E, N, 1), dtype=torch.float32, device=dev))
        self.done_spec = Composite(
            done=Categorical(shape=(E, 1), **flag), terminated=Categorical(shape=(E, 1), **flag),
            truncated=Categorical(shape=(E, 1), **flag),
            agents=Composite(done=Categorical(shape=(E, N, 1), **flag), terminated=Categorical(shape=(E, N, 1), **flag),
                             truncated=Categorical(shape=(E, N, 1), **flag), shape=(E, N), device=dev),
            shape=(E,), device=dev)
        self._pending = torch.zeros(E, dtype=torch.bool, device=dev)   # next episode already begun in env.step
        self._restart_at: int | None = 0                                # first episode of the next full reset

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            return
        self.env.seed = int(seed) & 0xFFFFFFFF     # SearchEnv's kernels read it at every call
        self._restart_at = 0

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        env = self.env
        mask = self._reset_mask(tensordict)
        if mask is None:
            first = self._restart_at if self._restart_at is not None else int(env.next_episode)
            env.reset(first_episode=first)
            self._restart_at = None
            self._pending.zero_()
            full = True
        else:
            restart = mask & ~self._pending
            if bool(restart.any()):
                self._restart(restart)
            self._pending &= ~mask
            full = bool(mask.all())
        # a full reset's tensordict is taken as it is (so it must own its observation); a partial one
        # is merged into the caller's tensordict (a copy) by TorchRL
        obs = env.obs.clone() if full else env.obs
        zeros = torch.zeros((self.num_envs, 1), dtype=torch.bool, device=self.device)
        return self._pack(obs, None, zeros, zeros, zeros)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action"))
        if not self.categorical_actions:
            action = action.argmax(-1)
        obs, reward, done, info = self.env.step(action)
        nxt = obs.clone()                                   # (E, N, S, S): the env's buffer is overwritten next step
        if bool(done.any()):                                # finished episodes: their own last observation
            idx = done.nonzero()[:, 0]
            nxt.index_copy_(0, idx, info.final_obs.index_select(0, idx))
        self._pending |= done
        truncated = info.truncated
        return self._pack(nxt, reward.unsqueeze(-1).clone(), done.unsqueeze(-1), (done & ~truncated).unsqueeze(-1),
                          truncated.unsqueeze(-1))

    # ------------------------------------------------------------------ helpers
    def _pack(self, obs, reward, done, terminated, truncated) -> TensorDict:
        E, N = self.num_envs, self.num_agents
        agents = {"observation": obs}
        if reward is not None:
            agents["reward"] = reward
        for k, v in (("done", done), ("terminated", terminated), ("truncated", truncated)):
            agents[k] = v.unsqueeze(1).expand(E, N, 1).clone()
        return TensorDict({"agents": TensorDict(agents, batch_size=(E, N), device=self.device),
                           "done": done, "terminated": terminated, "truncated": truncated},
                          batch_size=(E,), device=self.device)

    def _reset_mask(self, tensordict) -> torch.Tensor | None:
        """(E,) bool of the environments a partial reset names, or None for a full reset."""
        if tensordict is None:
            return None
        mask = tensordict.get("_reset", None)
        if mask is None:
            mask = tensordict.get(("agents", "_reset"), None)
            if mask is None:
                return None
            return mask.reshape(self.num_envs, -1).any(-1)
        return mask.reshape(self.num_envs)

    def _restart(self, mask: torch.Tensor) -> None:
        """Start the next unused episode index in the environments of `mask` (E,) bool, in index order,
        as SearchEnv's auto-reset does for finished ones."""
        env = self.env
        rank = torch.cumsum(mask, 0, dtype=torch.int64) - 1
        env.episode.copy_(torch.where(mask, env.next_episode + rank, env.episode.to(torch.int64)))
        env.next_episode += rank[-1] + 1
        env._start(mask.to(torch.uint8))
        env._build_obs()
