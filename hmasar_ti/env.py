"""SearchEnv: E batched HMA-SAR episodes whose state lives in torch tensors stepped by Taichi kernels.

Data flows one way: the map set becomes device tensors once; every step hands the same
tensors zero-copy to the kernels of `kernels/` in the order of SPEC 1 (agents move,
targets move, views refresh the known map, targets are found or spawn), then the
reward, the auto-reset of finished environments and the observation. Nothing is
copied between host and device per step and no Python loop runs over environments,
agents, targets or cells.

By default (`fused`) a step is one launch of `kernels/step.step_envs`, compiled once per
configuration (sizes as compile-time constants), its tensor arguments bound once, and the
auto-reset masked on the device: no value is read back to the host to decide it. `fused=False`
runs the separate kernels of each rule with a `done.any()` read per step, as before: the
reference the fused step is tested against, bit for bit.

The tensors that `reset` and `step` return are the environment's own buffers,
overwritten by the next step: copy what must outlive it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .kernels import episode as episode_kernels
from .kernels import movement, observation, paths, reward, targets, timestamps, visibility
from .kernels import step as step_kernels

from .config import Config
from .runtime import BoundLaunch, init_taichi

INDEX_LIMIT = 2 ** 31   # flat cell indices over (E, N, H, W) are int32 in the kernels
MOVES = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=torch.int32)  # action -> (d_row, d_col)


class EnvError(ValueError):
    """The map set, actions or arguments given to SearchEnv are not usable."""


@dataclass
class StepInfo:
    """What `step` reports besides obs, reward and done. All tensors (E,) unless noted, on the env device."""
    episode_steps: torch.Tensor    # int32: steps of the episode that finished in this step (valid where done)
    episode_found: torch.Tensor    # int32: targets it found
    episode_success: torch.Tensor  # bool: it found all K
    truncated: torch.Tensor        # bool: it ended at its step limit without success
    collided: torch.Tensor         # (E, N) bool: i_c of this step
    final_obs: torch.Tensor | None  # (E, N, H, W) float32: last observation of the finished episode (where done)
    episode_index: torch.Tensor    # int32: the episode index that finished (valid where done)


def _pad_maps(walls: np.ndarray, size: int, source: str) -> np.ndarray:
    walls = np.asarray(walls)
    if walls.ndim != 3:
        raise EnvError(f"map set {source!r}: walls must be (M, H, W), got shape {walls.shape}")
    m, h, w = walls.shape
    if m == 0:
        raise EnvError(f"map set {source!r} holds no map")
    if h > size or w > size:
        raise EnvError(f"map set {source!r}: maps are {h}x{w}, larger than env.map_size = {size}")
    out = np.ones((m, size, size), dtype=np.uint8)
    out[:, :h, :w] = walls != 0
    return out


class SearchEnv:
    """Batched search-and-rescue world of SPEC 1-3 behind the interface of SPEC 8."""

    # step with kernels.step.step_envs (one launch, compile-time sizes, reset masked on the device);
    # False runs the separate kernels of each rule, as before (the reference for tests and benchmarks).
    # A subclass that overrides _start (to hold finished episodes, e.g. rendering's and PettingZoo's)
    # gets the separate kernels: the fused step restarts episodes without calling _start.
    fused = True

    def __init__(self, cfg: Config, maps, num_envs: int, seed: int | None = None, device: str | None = None,
                 keep_final_obs: bool = True, history_len: int | None = None, fused: bool | None = None):
        self.cfg = cfg
        if fused is not None:
            self.fused = bool(fused)
        if type(self)._start is not SearchEnv._start:
            self.fused = False
        env = cfg.env
        if not isinstance(num_envs, int) or num_envs < 1:
            raise EnvError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.device = init_taichi(cfg.device if device is None else device)
        self.seed = int(cfg.seed if seed is None else seed) & 0xFFFFFFFF
        self.num_envs = E = num_envs
        self.num_agents = N = env.num_agents
        self.num_targets = K = env.num_targets
        self.map_size = S = env.map_size
        self.collision_reset = env.collision == "reset"
        self.alpha = env.scenario == "alpha"
        radii = env.view_radius if isinstance(env.view_radius, list) else [env.view_radius]
        self.max_radius = max(radii)
        # the kernels index the (E, N, H*W) scratch and observation rows with int32 flat indices
        if E * N * S * S >= INDEX_LIMIT:
            raise EnvError(f"num_envs={E} x env.num_agents={N} x env.map_size^2={S * S} = {E * N * S * S:,} cells "
                           f"reaches the kernels' int32 index limit of 2^31 = {INDEX_LIMIT:,}; at this agent count "
                           f"and map size at most {(INDEX_LIMIT - 1) // (N * S * S):,} environments fit")

        source = getattr(maps, "source", "maps")
        walls = _pad_maps(maps.walls, S, source)
        free = (walls == 0).reshape(len(walls), -1).sum(1).astype(np.int32)
        too_small = np.flatnonzero(free < N)
        if len(too_small):
            raise EnvError(f"map set {source!r}: map {too_small[0]} has {free[too_small[0]]} free cells, "
                           f"fewer than the {N} agents")
        start = np.full((len(walls), 2), -1, dtype=np.int32)
        if getattr(maps, "start", None) is not None:
            start[:] = np.asarray(maps.start, dtype=np.int32)
            bad = np.flatnonzero(walls[np.arange(len(walls)), start[:, 0].clip(0, S - 1), start[:, 1].clip(0, S - 1)]
                                 | (start[:, 0] < 0) | (start[:, 0] >= S) | (start[:, 1] < 0) | (start[:, 1] >= S))
            if len(bad):
                raise EnvError(f"map set {source!r}: start cell {tuple(int(x) for x in start[bad[0]])} of map {bad[0]} is not a free cell")
        self.num_maps = len(walls)

        dev = self.device
        i32 = dict(dtype=torch.int32, device=dev)
        self.maps = torch.from_numpy(walls).to(dev)                      # (M, H, W) uint8, 1 = wall
        self.map_start = torch.from_numpy(start).to(dev)                 # (M, 2) int32, -1 = none
        self.free_count = torch.from_numpy(free).to(dev)                 # (M,) int32
        self.radius_choices = torch.tensor(radii, **i32)                 # (C,) int32
        self.disc = torch.from_numpy(visibility.disc_table(self.max_radius)).to(dev)  # (P, 4 + 2R) int32

        ring = max(3, cfg.reward.repeat_window, history_len or 0)
        self.known = torch.full((E, S, S), -1, dtype=torch.int8, device=dev)   # -1 unknown, 0 free, 1 wall
        self.last_seen = torch.full((E, S, S), -1, **i32)               # step last visible, -1 never
        self.episode = torch.zeros(E, **i32)                            # episode index run by each env
        self.step_count = torch.zeros(E, **i32)                         # steps taken in the episode
        self.found = torch.zeros(E, **i32)
        self.spawned = torch.zeros(E, **i32)                            # beta: targets exist
        self.step_limit = torch.zeros(E, **i32)                         # this episode's truncation step
        self.known_free = torch.zeros(E, **i32)
        self.agent_pos = torch.zeros((E, N, 2), **i32)                  # (row, col)
        self.history = torch.zeros((E, N, ring, 2), **i32)              # position at step t in slot t % ring
        self.target_pos = torch.full((E, K, 2), -1, **i32)              # (-1, -1) = inactive
        self.view_r = torch.zeros((E, N), **i32)
        self.sight = torch.zeros((E, N, len(self.disc)), dtype=torch.uint8, device=dev)  # disc offsets seen
        # per-step terms
        self.collided = torch.zeros((E, N), dtype=torch.uint8, device=dev)
        self.repeating = torch.zeros((E, N), dtype=torch.uint8, device=dev)
        self.new_cells = torch.zeros((E, N), **i32)
        self.freshness = torch.zeros((E, N), dtype=torch.float32, device=dev)
        self.found_by = torch.zeros((E, N), **i32)
        self.repeat_term = torch.zeros((E, N), **i32)
        self.reward = torch.zeros((E, N), dtype=torch.float32, device=dev)
        self.obs = torch.zeros((E, N, S, S), dtype=torch.float32, device=dev)
        self.final_obs = torch.zeros_like(self.obs) if keep_final_obs else None
        # done, success and truncated of the last step as rows of one tensor: the fused step returns
        # them as bools with one conversion
        self._flags = torch.zeros((3, E), dtype=torch.uint8, device=dev)
        self.done, self._success, self._truncated = self._flags
        self.all_envs = torch.ones(E, dtype=torch.uint8, device=dev)
        self.next_episode = torch.zeros(1, dtype=torch.int64, device=dev)
        # BFS scratch: one distance row and one queue row per (env, agent)
        self.bfs_dist = torch.zeros((E, N, S * S), **i32)
        self.bfs_queue = torch.zeros((E, N, S * S), **i32)
        # what a finished episode reports
        self._ep_stats = torch.zeros((3, E), **i32)
        self._ep_steps, self._ep_found, self._ep_index = self._ep_stats
        self.limit_lo = self.limit_hi = env.max_steps
        self._started = False
        if self.fused:
            self._bind_fused()

    # ------------------------------------------------------------------ public API
    def set_step_limits(self, lo: int, hi: int) -> None:
        """Episodes started from now on draw their step limit uniformly from the integers lo..hi."""
        lo, hi = int(lo), int(hi)
        if not 1 <= lo <= hi:
            raise EnvError(f"step limits must satisfy 1 <= lo <= hi, got lo={lo}, hi={hi}")
        self.limit_lo, self.limit_hi = lo, hi

    def reset(self, first_episode: int = 0) -> torch.Tensor:
        """Start episode first_episode + e in environment e; returns obs (E, N, H, W)."""
        self.episode.copy_(torch.arange(first_episode, first_episode + self.num_envs, dtype=torch.int32,
                                        device=self.device))
        self.next_episode.fill_(first_episode + self.num_envs)
        self._start(self.all_envs)
        self.done.zero_()
        self._build_obs()
        self._started = True
        return self.obs

    def step(self, actions: torch.Tensor):
        """Advance every environment one step. actions: (E, N) integers in 0..3.

        Returns (obs (E,N,H,W) f32, reward (E,N) f32, done (E,) bool, StepInfo). Finished
        environments are already reset: obs is the next episode's first observation."""
        if not self._started:
            raise EnvError("call reset() before step()")
        actions = self._check_actions(actions)
        if self.fused:
            self._step_fused(actions)
            done, success, truncated = self._flags.bool()   # new tensors: callers may keep them (TorchRL does)
            info = StepInfo(self._ep_steps, self._ep_found, success, truncated, self.collided.bool(), self.final_obs,
                            self._ep_index)
            return self.obs, self.reward, done, info
        cfg, rcfg = self.cfg.env, self.cfg.reward
        # (1) agents move in index order
        movement.move_agents(self.maps, self.episode, self.step_count, self.agent_pos, actions, self.history,
                             self.collided, self.repeating, rcfg.repeat_count, rcfg.repeat_window)
        # (2) targets random-walk
        targets.walk_targets(self.maps, self.episode, self.step_count, self.target_pos, self.seed)
        # (3) views: reward terms against the old map, then the refresh
        self._view(self.all_envs)
        # (4) detection, then the beta spawn
        targets.detect_and_spawn(self.maps, self.known, self.last_seen, self.episode, self.step_count,
                                 self.agent_pos, self.view_r, self.target_pos, self.found, self.found_by,
                                 self.spawned, self.known_free, self.free_count, self.seed,
                                 float(cfg.beta_spawn), cfg.beta_min_explored)
        paths.repeat_terms(self.known, self.last_seen, self.step_count, self.agent_pos, self.history,
                           self.repeating, self.repeat_term, self.bfs_dist, self.bfs_queue, cfg.stale_steps,
                           int(rcfg.repeat_sign == "toward"))
        reward.combine_reward(self.new_cells, self.collided, self.repeat_term, self.found_by, self.freshness,
                              self.reward, rcfg.explore_scale, rcfg.explore_weight, rcfg.collision_weight,
                              rcfg.repeat_weight, rcfg.find_reward, rcfg.view_weight, rcfg.view_offset)
        # episode ends
        success = self.found >= self.num_targets
        truncated = (self.step_count >= self.step_limit) & ~success
        done = success | truncated
        collided = self.collided.bool()
        if self.collision_reset:
            crashed = collided.any(1)
            done = done | crashed
            truncated = truncated & ~crashed   # a collision is a termination, even on the last step
        self.done.copy_(done)
        # one flag read (free on the CPU, one sync on CUDA) skips the reset launches in most steps
        if bool(self.done.any()):
            self._ep_steps.copy_(self.step_count)
            self._ep_found.copy_(self.found)
            self._ep_index.copy_(self.episode)
            if self.final_obs is not None:
                observation.build_observation(self.known.view(-1), self.last_seen.view(-1), self.step_count,
                                              self.agent_pos, self.history, self.final_obs.view(-1), self.done,
                                              cfg.stale_steps, self.map_size, self.map_size, False)
            # auto-reset: finished environments take the next unused episode indices, in index order
            rank = torch.cumsum(self.done, 0, dtype=torch.int64) - 1
            self.episode.copy_(torch.where(done, self.next_episode + rank, self.episode.to(torch.int64)))
            self.next_episode += rank[-1] + 1
            self._start(self.done)
        self._build_obs()
        info = StepInfo(self._ep_steps, self._ep_found, success, truncated, collided, self.final_obs, self._ep_index)
        return self.obs, self.reward, done, info

    def snapshot(self) -> dict:
        """The state as numpy arrays (SPEC 8); for tests and tools, not for the inner loop."""
        walls = self.maps[(self.episode % self.num_maps).long()]
        out = {
            "walls": walls,
            "known": self.known,
            "last_seen": self.last_seen,
            "agent_pos": self.agent_pos,
            "target_pos": self.target_pos,
            "target_active": self.target_pos[..., 0] >= 0,
            "found": self.found,
            "step": self.step_count,
            "done": self.done.bool(),
            "obs": self.obs,
            "episode": self.episode,
        }
        return {k: v.detach().cpu().numpy().copy() for k, v in out.items()}

    # ------------------------------------------------------------------ internals
    def _check_actions(self, actions) -> torch.Tensor:
        if not isinstance(actions, torch.Tensor):
            actions = torch.as_tensor(actions)
        if actions.shape != (self.num_envs, self.num_agents):
            raise EnvError(f"actions must have shape (num_envs, num_agents) = ({self.num_envs}, {self.num_agents}), "
                           f"got {tuple(actions.shape)}")
        if actions.dtype.is_floating_point or actions.dtype == torch.bool:
            raise EnvError(f"actions must be an integer tensor, got dtype {actions.dtype}")
        if actions.device != self.device:
            raise EnvError(f"actions are on {actions.device}, the environment on {self.device}")
        if actions.dtype != torch.int32:
            actions = actions.to(torch.int32)
        if self.device.type == "cpu" and not 0 <= int(actions.min()) <= int(actions.max()) <= 3:
            bad = actions[(actions < 0) | (actions > 3)][0].item()
            raise EnvError(f"actions must be in 0..3 (up, down, left, right), got {bad}")
        return actions.contiguous()

    def _start(self, mask: torch.Tensor) -> None:
        cfg = self.cfg.env
        episode_kernels.start_episodes(self.maps, self.map_start, self.free_count, self.known, self.last_seen,
                                       self.episode, self.step_count, self.found, self.spawned, self.step_limit,
                                       self.known_free, self.agent_pos, self.history, self.target_pos, mask,
                                       self.seed, float(cfg.start_radius), cfg.target_exclusion_radius,
                                       int(self.alpha), self.limit_lo, self.limit_hi)
        self._view(mask)

    def _view(self, mask: torch.Tensor) -> None:
        visibility.view_terms(self.maps, self.known, self.last_seen, self.episode, self.step_count, self.agent_pos,
                              self.radius_choices, self.disc, self.view_r, self.sight, self.new_cells,
                              self.freshness, mask, self.seed, self.cfg.env.stale_steps)
        timestamps.refresh_known(self.maps, self.known, self.last_seen, self.episode, self.step_count,
                                 self.agent_pos, self.disc, self.sight, self.known_free, mask)

    def rebuild_observation(self) -> torch.Tensor:
        """obs from the state tensors (after they were restored from a resume state)."""
        self._build_obs()
        return self.obs

    def _bind_fused(self, cuda_layout: bool | None = None) -> None:
        """The tensor arguments of the fused step, bound once: they are the env's own buffers, updated
        in place (load_env_state copies into them too), so only the actions change between calls.
        cuda_layout (default: on CUDA) picks the kernels' CUDA loop structure; tests run it on the CPU."""
        E, N, S = self.num_envs, self.num_agents, self.map_size
        # obs as int64 float pairs (kernels/observation.write_observation); unread for an odd H*W
        obs64 = (self.obs.view(-1).view(torch.int64) if S * S % 2 == 0
                 else torch.zeros(1, dtype=torch.int64, device=self.device))
        final = self.final_obs if self.final_obs is not None else self.obs
        # the repeat term's search rows, all -1 between steps (each search resets the cells it touched)
        self._repeat_dist = torch.full((E, N, S * S), -1, dtype=torch.int32, device=self.device)
        flat = (self.known.view(-1), self.last_seen.view(-1))
        stale = self.cfg.env.stale_steps
        self._value_table = torch.zeros(stale + 4, dtype=torch.float32, device=self.device)
        observation.value_table(self._value_table, stale)
        self._fused_before = (self.maps, self.map_start, self.free_count, self.radius_choices, self.disc, self.known,
                              self.last_seen, *flat, self.episode, self.step_count, self.found, self.spawned,
                              self.step_limit, self.known_free, self.agent_pos, self.history, self.target_pos)
        self._fused_after = (self.view_r, self.sight, self.collided, self.repeating, self.new_cells, self.freshness,
                             self.found_by, self.repeat_term, self.reward, self._repeat_dist, self.bfs_queue,
                             self._flags, self._ep_stats, self.next_episode, self.obs.view(-1), obs64, final.view(-1),
                             self._value_table)
        cuda = self.device.type == "cuda" if cuda_layout is None else bool(cuda_layout)
        # compile-time sizes and switches: one compiled step per configuration
        self._fused_static = (N, self.num_targets, S, S, self.history.shape[2], len(self.disc), self.alpha,
                              self.collision_reset, self.final_obs is not None, not cuda, cuda)
        self._obs_args = (*flat, self._value_table, self.step_count, self.agent_pos, self.history, self.obs.view(-1),
                          obs64)
        self._obs_static = (N, S, S, self.history.shape[2], cuda)
        self._actions = torch.zeros((E, N), dtype=torch.int32, device=self.device)
        self._launch = None   # BoundLaunch of the step, made at the first step (False: the plain call)

    # Taichi types of step_envs' scalar arguments, in the order of _fused_scalars
    _FUSED_SCALAR_TYPES = ("uint", "int", "int", "int", "int", "float", "int", "float", "int", "int", "int",
                           "float", "float", "float", "float", "float", "float", "float")

    def _fused_scalars(self) -> tuple:
        cfg, rcfg = self.cfg.env, self.cfg.reward
        return (self.seed, cfg.stale_steps, rcfg.repeat_count, rcfg.repeat_window, int(rcfg.repeat_sign == "toward"),
                float(cfg.beta_spawn), cfg.beta_min_explored, float(cfg.start_radius), cfg.target_exclusion_radius,
                self.limit_lo, self.limit_hi, rcfg.explore_scale, rcfg.explore_weight, rcfg.collision_weight,
                rcfg.repeat_weight, rcfg.find_reward, rcfg.view_weight, rcfg.view_offset)

    def _step_fused(self, actions: torch.Tensor) -> None:
        scalars = self._fused_scalars()
        if self._launch is None and self.device.type == "cpu":
            # the step's tensors bound once (the actions through a buffer of their own); where Taichi's
            # internals differ from 1.7.4's, the plain call below
            try:
                self._launch = BoundLaunch(step_kernels.step_envs,
                                           (*self._fused_before, self._actions, *self._fused_after), scalars,
                                           self._fused_static, self._FUSED_SCALAR_TYPES)
            except (AttributeError, TypeError, ValueError):
                self._launch = False
        if self._launch:
            self._actions.copy_(actions)
            self._launch(scalars)
            return
        step_kernels.step_envs(*self._fused_before, actions, *self._fused_after, *scalars, *self._fused_static)

    def _build_obs(self) -> None:
        if self.fused:
            observation.build_observation_static(*self._obs_args, self.cfg.env.stale_steps, *self._obs_static)
            return
        observation.build_observation(self.known.view(-1), self.last_seen.view(-1), self.step_count,
                                      self.agent_pos, self.history, self.obs.view(-1), self.all_envs,
                                      self.cfg.env.stale_steps, self.map_size, self.map_size, True)
