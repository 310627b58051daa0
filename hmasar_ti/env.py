"""SearchEnv: E batched HMA-SAR episodes whose state lives in torch tensors stepped by Taichi kernels.

Data flows one way: the map set becomes device tensors once; every step hands the same
tensors zero-copy to the kernels of `kernels/` in the order of docs/rules.md §World (agents move,
targets move, views refresh the known map, targets are found or spawn), then the
reward, the auto-reset of finished environments and the observation. Nothing is
copied between host and device per step and no Python loop runs over environments,
agents, targets or cells.

A step is one launch of `kernels/step.step_envs`, compiled once per configuration (sizes as
compile-time constants), its tensor arguments bound once, and the auto-reset masked on the device:
no value is read back to the host to decide it. Every user of the simulator (training, evaluation,
rendering, the PettingZoo and TorchRL adapters) runs this one step; the separate kernels of each
rule, composed one launch per rule, are the reference it is tested against bit for bit
(tests/reference_step.py). `hold_finished` leaves a finished episode as it ended instead of
starting the next one (a replay, or an API with one episode per reset).

The tensors that `reset` and `step` return are the environment's own buffers,
overwritten by the next step: copy what must outlive it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .kernels import episode as episode_kernels
from .kernels import observation, timestamps, visibility
from .kernels import step as step_kernels

from .config import Config
from .runtime import BoundLaunch, init_taichi, running_arch

INDEX_LIMIT = 2 ** 31   # flat cell indices over (E, N, H, W) are int32 in the kernels
MOVES = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=torch.int32)  # action -> (d_row, d_col)

# tensors fixed by the map set and config: not part of the state
CONSTANT_TENSORS = frozenset({"maps", "map_start", "free_count", "radius_choices", "all_envs"})
# scratch the next step overwrites before it reads it (the BFS work arrays; final_obs is read only where an
# episode ended in that step) and the observation, a function of the rest that `rebuild_observation` rebuilds;
# the packs whose rows are state under their own names (_flags holds done, _ep_stats the _ep_* rows) and the
# fused step's scratch as well. What is left is the state a resume saves and `copy_rows` copies.
SCRATCH_TENSORS = frozenset({"bfs_dist", "bfs_queue", "final_obs", "obs", "_flags", "_success", "_truncated",
                             "_ep_stats", "_repeat_dist", "_value_table", "_actions"})
# state tensors without a row per environment
UNBATCHED_STATE = frozenset({"disc", "next_episode"})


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


def observation_argument(obs: torch.Tensor, width: int, cell_threads: bool) -> torch.Tensor:
    """The observation tensor (E, N, H, W) float32 as the observation kernels take it: flat, and
    viewed as int64 where they store float pairs (kernels/observation.packs)."""
    flat = obs.view(-1)
    return flat.view(torch.int64) if observation.packs(width, cell_threads) else flat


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
    """Batched search-and-rescue world of docs/rules.md §World-3 behind the interface of docs/rules.md §Interfaces.

    hold_finished: a finished environment keeps its episode as it ended (its state, its episode
    index; `obs` is that episode's last observation) instead of starting the next episode, for a
    replay or an API with one episode per reset, which stop stepping it. Settable between steps."""

    def __init__(self, cfg: Config, maps, num_envs: int, seed: int | None = None, device: str | None = None,
                 keep_final_obs: bool = True, history_len: int | None = None, hold_finished: bool = False):
        self.cfg = cfg
        self.hold_finished = bool(hold_finished)
        env = cfg.env
        if not isinstance(num_envs, int) or num_envs < 1:
            raise EnvError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.device = init_taichi(cfg.device if device is None else device, fast_math=cfg.fast_math)
        self.taichi_arch = running_arch()   # cpu, cuda, vulkan or metal: vulkan and metal keep tensors on the CPU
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
        # done, success and truncated of the last step as rows of one tensor: the step returns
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
        self._bind_step()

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
        self._launch_step(actions)
        done, success, truncated = self._flags.bool()   # new tensors: callers may keep them (TorchRL does)
        info = StepInfo(self._ep_steps, self._ep_found, success, truncated, self.collided.bool(), self.final_obs,
                        self._ep_index)
        return self.obs, self.reward, done, info

    def privileged_state(self, out: torch.Tensor | None = None) -> torch.Tensor:
        """Training-time state no actor sees, for a centralised critic (algo.critic_privileged):
        (E, 2, S, S) uint8, plane 0 the number of active targets in each cell, plane 1 the episode's map
        (1 = wall). Written into `out` where given; torch ops on the state tensors, no host copy."""
        E, S = self.num_envs, self.map_size
        if out is None:
            out = torch.empty((E, 2, S, S), dtype=torch.uint8, device=self.device)
        pos = self.target_pos.long()                                          # (E, K, 2), -1 = inactive
        active = (pos[..., 0] >= 0).to(torch.uint8)                           # (E, K)
        cell = pos[..., 0].clamp(min=0) * S + pos[..., 1].clamp(min=0)        # (E, K) an inactive one adds 0 at 0
        targets = torch.zeros((E, S * S), dtype=torch.uint8, device=self.device)
        targets.scatter_add_(1, cell, active)
        out[:, 0].copy_(targets.view(E, S, S))
        out[:, 1].copy_(self.maps[(self.episode % self.num_maps).long()])     # the map episode e runs on
        return out

    def snapshot(self) -> dict:
        """The state as numpy arrays (docs/rules.md §Interfaces); for tests and tools, not for the inner loop."""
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

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The env's own state tensors by name (not copies): everything a step reads that is not fixed by
        the map set and config, nor scratch the step overwrites first."""
        return {k: v for k, v in vars(self).items()
                if isinstance(v, torch.Tensor) and k not in CONSTANT_TENSORS | SCRATCH_TENSORS}

    def copy_rows(self, src: "SearchEnv", rows: torch.Tensor) -> torch.Tensor:
        """Environment e of this env takes the state of environment rows[e] of `src` (same config and map
        set), then its observation is rebuilt: branches of one state that step on from there. The targets'
        walks and every other draw are functions of (seed, episode, step, entity), so branches with equal
        seeds meet the same draws and differ only by what their agents do. rows: (E,) integers."""
        rows = torch.as_tensor(rows, device=self.device).long()
        if rows.shape != (self.num_envs,):
            raise EnvError(f"copy_rows: rows has shape {tuple(rows.shape)}; expected ({self.num_envs},), "
                           "one source row per environment")
        if len(rows) and (int(rows.min()) < 0 or int(rows.max()) >= src.num_envs):
            raise EnvError(f"copy_rows: rows must lie in 0..{src.num_envs - 1}, the source's environments")
        if (src.cfg.env != self.cfg.env or src.seed != self.seed or src.num_maps != self.num_maps
                or not torch.equal(src.maps, self.maps)):
            raise EnvError("copy_rows: the source env has another env config, seed or map set")
        mine = self.state_tensors()
        for k, v in src.state_tensors().items():
            mine[k].copy_(v if k in UNBATCHED_STATE else v[rows])
        self.set_step_limits(src.limit_lo, src.limit_hi)
        self._started = src._started
        self._build_obs()
        return self.obs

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
                                       self.known_free, self.agent_pos, self.history, self.target_pos,
                                       self.bfs_queue, mask, self.seed, float(cfg.start_radius),
                                       cfg.target_exclusion_radius, bool(self.alpha), self.limit_lo, self.limit_hi)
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

    def place_agents(self, cells, step: int) -> torch.Tensor:
        """An episode driven from outside (robots that report their own poses): the agents stand on
        `cells` (E, N, 2) at step `step`, which enters their position history; their views refresh the
        known map and the observation is rebuilt. No target moves, none is found or spawns."""
        self.agent_pos.copy_(torch.as_tensor(cells, dtype=torch.int32).view_as(self.agent_pos))
        self.step_count.fill_(int(step))
        self.history[:, :, int(step) % self.history.shape[2]].copy_(self.agent_pos)
        self._view(self.all_envs)
        self._build_obs()
        return self.obs

    def _bind_step(self, gpu_layout: bool | None = None) -> None:
        """The tensor arguments of the step, bound once: they are the env's own buffers, updated in
        place (load_env_state copies into them too), so only the actions change between calls.
        gpu_layout (default: wherever Taichi runs on another arch than the CPU: cuda, vulkan, metal)
        picks the kernels' GPU loop structure; tests run it on the CPU too.

        Each storage is passed once, never as two views (kernels/observation.py says why)."""
        E, N, S = self.num_envs, self.num_agents, self.map_size
        gpu = self.taichi_arch != "cpu" if gpu_layout is None else bool(gpu_layout)
        obs = observation_argument(self.obs, S, gpu)
        # not touched without keep_final_obs; a buffer of its own, not a view of obs
        final = (self.final_obs.view(-1) if self.final_obs is not None
                 else torch.zeros(1, dtype=torch.float32, device=self.device))
        # the repeat term's search rows, all -1 between steps (each search resets the cells it touched)
        self._repeat_dist = torch.full((E, N, S * S), -1, dtype=torch.int32, device=self.device)
        stale = self.cfg.env.stale_steps
        self._value_table = torch.zeros(stale + 4, dtype=torch.float32, device=self.device)
        observation.value_table(self._value_table, stale)
        # the CPU structure's observation reads the team map through flat views of it (constant strides);
        # elsewhere a view is a copy of its own (Vulkan, Metal), so one-element stand-ins go unread
        flat_maps = self.taichi_arch == "cpu" and not gpu
        if flat_maps:
            map_views = obs_maps = (self.known.view(-1), self.last_seen.view(-1))
        else:
            map_views = (torch.zeros(1, dtype=torch.int8, device=self.device),
                         torch.zeros(1, dtype=torch.int32, device=self.device))
            obs_maps = (self.known, self.last_seen)
        self._step_before = (self.maps, self.map_start, self.free_count, self.radius_choices, self.disc, self.known,
                              self.last_seen, *map_views, self.episode, self.step_count, self.found, self.spawned,
                              self.step_limit, self.known_free, self.agent_pos, self.history, self.target_pos)
        self._step_after = (self.view_r, self.sight, self.collided, self.repeating, self.new_cells, self.freshness,
                             self.found_by, self.repeat_term, self.reward, self._repeat_dist, self.bfs_queue,
                             self._flags, self._ep_stats, self.next_episode, obs, final, self._value_table)
        # compile-time sizes and switches: one compiled step per configuration
        self._step_static = (N, self.num_targets, S, S, self.history.shape[2], len(self.disc), self.alpha,
                              self.collision_reset, self.final_obs is not None, flat_maps, not gpu, gpu)
        self._obs_args = (*obs_maps, self._value_table, self.step_count, self.agent_pos, self.history,
                          obs)
        self._obs_static = (N, S, S, self.history.shape[2], gpu)
        self._actions = torch.zeros((E, N), dtype=torch.int32, device=self.device)
        self._launch = None   # BoundLaunch of the step, made at the first step (False: the plain call)

    # Taichi types of step_envs' scalar arguments, in the order of _step_scalars
    _STEP_SCALAR_TYPES = ("uint", "int", "int", "int", "int", "float", "int", "float", "int", "int", "int",
                          "float", "float", "float", "float", "float", "float", "float", "int")

    def _step_scalars(self) -> tuple:
        cfg, rcfg = self.cfg.env, self.cfg.reward
        return (self.seed, cfg.stale_steps, rcfg.repeat_count, rcfg.repeat_window, int(rcfg.repeat_sign == "toward"),
                float(cfg.beta_spawn), cfg.beta_min_explored, float(cfg.start_radius), cfg.target_exclusion_radius,
                self.limit_lo, self.limit_hi, rcfg.explore_scale, rcfg.explore_weight, rcfg.collision_weight,
                rcfg.repeat_weight, rcfg.find_reward, rcfg.view_weight, rcfg.view_offset, int(not self.hold_finished))

    def _launch_step(self, actions: torch.Tensor) -> None:
        scalars = self._step_scalars()
        if self._launch is None and self.taichi_arch == "cpu":
            # the step's tensors bound once (the actions through a buffer of their own); where Taichi's
            # internals differ from 1.7.4's, the plain call below
            try:
                self._launch = BoundLaunch(step_kernels.step_envs,
                                           (*self._step_before, self._actions, *self._step_after), scalars,
                                           self._step_static, self._STEP_SCALAR_TYPES)
            except (AttributeError, TypeError, ValueError):
                self._launch = False
        if self._launch:
            self._actions.copy_(actions)
            self._launch(scalars)
            return
        step_kernels.step_envs(*self._step_before, actions, *self._step_after, *scalars, *self._step_static)

    def _build_obs(self) -> None:
        observation.build_observation_static(*self._obs_args, self.cfg.env.stale_steps, *self._obs_static)
