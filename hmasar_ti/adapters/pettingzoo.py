"""PettingZoo ParallelEnv over one SearchEnv episode at a time.

    from hmasar_ti.adapters.pettingzoo import parallel_env
    env = parallel_env("configs/default.yaml", ["env.map_size=20"], maps="generated:16:0", seed=0)
    obs, infos = env.reset(seed=42)
    while env.agents:
        obs, rewards, terminations, truncations, infos = env.step(
            {a: env.action_space(a).sample() for a in env.agents})

- agents `agent_0 ... agent_{N-1}`; all of them finish together (the episode is the team's).
- observation: agent i's (H, W) float32 map of docs/rules.md §Observation, `Box(-6.5, 5.5)`; action `Discrete(4)` (up, down,
  left, right, docs/rules.md §World).
- `terminations` on success (every target found) or, with env.collision: reset, on a collision;
  `truncations` at the episode's step limit (env.max_steps). After either, `agents` is empty and
  the next `step` is an error until `reset`.
- `infos[agent]`: `episode` (its index), `step`, `found` (targets found so far), `collided` (this step).
- `reset(seed=s)` makes s the seed of the counter-based streams (docs/rules.md §World) and starts episode 0; a
  `reset()` without a seed starts the next episode index; `options={"episode": i}` starts episode i
  (other option keys are ignored). Episode i runs on map i mod M, so the same (seed, episode, actions)
  give the same episode as in the batched SearchEnv.
- `state()`: the team map, the elementwise max of the agents' maps (the shared known map with every
  agent's cell marked 5.5), as the team critic sees it (network.team_state, channel 0).
- `render_mode="rgb_array"`: `render()` returns the current frame (H', W', 3) uint8 from
  hmasar_ti.rendering.draw_frame (true map, known area, trails, targets).

It wraps a SearchEnv with one environment whose finished episode is held as it ended (no
auto-reset), so the last observation, the state and the last frame are the episode's own. Each step
copies the (N, H, W) observation to the host once: PettingZoo's dicts are numpy arrays.
"""
from __future__ import annotations

import functools

import numpy as np
import torch
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv

from ..env import SearchEnv
from ._common import OBS_HIGH, OBS_LOW, build_config, build_maps

NUM_ACTIONS = 4


class SearchParallelEnv(ParallelEnv):
    metadata = {"render_modes": ["rgb_array"], "name": "hmasar_search_v0", "is_parallelizable": True,
                "render_fps": 10}

    def __init__(self, cfg, maps, seed: int | None = None, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        # one episode per reset: a finished episode is held as it ended until the next reset
        self.env = SearchEnv(cfg, maps, 1, seed=seed, device=cfg.device, keep_final_obs=False, hold_finished=True)
        self.num_agents_ = N = self.env.num_agents
        S = self.env.map_size
        self.possible_agents = [f"agent_{i}" for i in range(N)]
        self.agents: list[str] = []
        self.observation_spaces = {a: spaces.Box(OBS_LOW, OBS_HIGH, (S, S), np.float32) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(NUM_ACTIONS) for a in self.possible_agents}
        self.state_space = spaces.Box(OBS_LOW, OBS_HIGH, (S, S), np.float32)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._next_episode = 0
        self.episode = -1
        self._obs = np.zeros((N, S, S), np.float32)
        self._actions = torch.zeros((1, N), dtype=torch.int32, device=self.env.device)

    # ------------------------------------------------------------------ spaces
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self.observation_spaces[self._check_agent(agent)]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent):
        if agent not in self._index:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")
        return agent

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | None = None, options: dict | None = None):
        env = self.env
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
                raise TypeError(f"seed must be an integer, got {seed!r}")
            env.seed = int(seed) & 0xFFFFFFFF       # the kernels read it at every call
            self._next_episode = 0
        episode = self._next_episode
        if options and "episode" in options:
            episode = options["episode"]
            if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or not 0 <= episode < 2**31 - 1:
                raise ValueError(f"options['episode'] must be an integer in [0, 2**31 - 1), got {episode!r}")
        self.episode = int(episode)
        self._next_episode = self.episode + 1
        env.reset(first_episode=self.episode)
        self.agents = self.possible_agents[:]
        self._read(collided=None)
        if self.render_mode is not None:
            self._trails = [[tuple(p)] for p in self._agent_pos]
            self._found_at: list = []
        return self._obs_dict(), self._info_dict()

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode is over (agents is empty); call reset() before step()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._index]
        if missing or unknown:
            raise KeyError(f"actions must name every live agent {self.agents}: "
                           f"missing {missing}, unknown {unknown}")
        row = []
        for agent in self.possible_agents:
            a = actions[agent]
            if isinstance(a, np.ndarray) and a.shape == ():
                a = a.item()
            if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < NUM_ACTIONS:
                raise ValueError(f"action of {agent} must be an integer in 0..3 (up, down, left, right), got {a!r}")
            row.append(int(a))
        self._actions.copy_(torch.tensor([row], dtype=torch.int32))
        prev_targets = self._target_pos if self.render_mode is not None else None
        _, reward, done, info = self.env.step(self._actions)
        success, truncated = info.episode_success[0], info.truncated[0]
        flags = self._read(collided=info.collided[0], extra=torch.stack([done[0], success, truncated]), reward=reward[0])
        done_, success_, truncated_ = flags
        terminated = done_ and not truncated_          # success, or a collision with env.collision: reset
        if self.render_mode is not None:
            for trail, p in zip(self._trails, self._agent_pos):
                trail.append(tuple(p))
            self._found_at += [tuple(o) for o, n in zip(prev_targets, self._target_pos) if o[0] >= 0 > n[0]]
        agents = self.agents
        obs, infos = self._obs_dict(), self._info_dict()
        rewards = {a: self._reward[self._index[a]] for a in agents}
        terminations = {a: terminated for a in agents}
        truncations = {a: truncated_ for a in agents}
        if done_:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _read(self, collided, extra=None, reward=None):
        """One host copy of what this step reports (obs, positions, counters, flags)."""
        env = self.env
        parts = [env.obs[0].reshape(-1), env.agent_pos[0].reshape(-1).float(), env.target_pos[0].reshape(-1).float(),
                 env.step_count[:1].float(), env.found[:1].float()]
        if collided is not None:
            parts += [collided.float(), extra.float(), reward]
        flat = torch.cat(parts).cpu().numpy()
        N, K = self.num_agents_, env.num_targets
        n = self._obs.size
        self._obs = flat[:n].reshape(self._obs.shape).copy()
        at = n
        self._agent_pos = flat[at:at + 2 * N].reshape(N, 2).astype(np.int64)
        at += 2 * N
        self._target_pos = flat[at:at + 2 * K].reshape(K, 2).astype(np.int64)
        at += 2 * K
        self._step, self._found = int(flat[at]), int(flat[at + 1])
        at += 2
        if collided is None:
            self._collided = [False] * N
            return None
        self._collided = [bool(x) for x in flat[at:at + N]]
        at += N
        flags = [bool(x) for x in flat[at:at + 3]]
        self._reward = [float(x) for x in flat[at + 3:at + 3 + N]]
        return flags

    def _obs_dict(self) -> dict:
        return {a: self._obs[self._index[a]] for a in self.agents}

    def _info_dict(self) -> dict:
        return {a: {"episode": self.episode, "step": self._step, "found": self._found,
                    "collided": self._collided[self._index[a]]} for a in self.agents}

    # ------------------------------------------------------------------ views
    def state(self) -> np.ndarray:
        """The team map (H, W) float32: the agents' maps' elementwise max (network.team_state channel 0)."""
        if self.episode < 0:
            raise RuntimeError("call reset() before state()")
        return self._obs.max(0)

    def render(self):
        if self.render_mode is None:
            logger.warn("render() was called without a render_mode; pass render_mode='rgb_array' to parallel_env")
            return None
        if self.episode < 0:
            raise RuntimeError("call reset() before render()")
        from ..rendering import crop_box, draw_frame
        env = self.env
        walls = env.maps[self.episode % env.num_maps].cpu().numpy()
        state = {"known": env.known[0].cpu().numpy(), "last_seen": env.last_seen[0].cpu().numpy(),
                 "agents": self._agent_pos, "targets": self._target_pos, "step": self._step, "found": self._found}
        box = crop_box(walls)
        cell = max(4, 420 // max(box[2] - box[0], box[3] - box[1]))
        frame = draw_frame(walls, state, self._trails, self._found_at, f"episode {self.episode}", cell,
                           int(self.cfg.env.stale_steps), env.num_targets, box)
        return np.asarray(frame)

    def close(self):
        self.agents = []


def parallel_env(config="configs/default.yaml", overrides=(), maps=None, seed: int | None = None,
                 render_mode: str | None = None) -> SearchParallelEnv:
    """A PettingZoo ParallelEnv: `config` a YAML file (relative paths also from the project root) or
    a Config, `overrides` dotted.key=value strings, `maps` a map set or a load_maps source (None:
    the config's maps.source), `seed` the counter-based streams' seed (None: the config's seed)."""
    cfg = build_config(config, overrides)
    return SearchParallelEnv(cfg, build_maps(cfg, maps), seed=seed, render_mode=render_mode)
