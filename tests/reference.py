"""A plain-Python reference of the HMA-SAR world (docs/rules.md §World-3), written from the spec for the tests.

It runs one episode at a time with Python loops and shares only the random draws
(the counter hash, re-implemented here) with the kernels, so that whole
trajectories can be compared cell by cell.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

M32 = 0xFFFFFFFF
STREAMS = dict(start_centre=1, agent_place=2, target_place=3, target_walk=4, view_radius=5, beta_spawn=6,
               step_limit=7)
MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1)]


def mix32(h: int) -> int:
    h &= M32
    h ^= h >> 16
    h = (h * 0x7FEB352D) & M32
    h ^= h >> 15
    h = (h * 0x846CA68B) & M32
    h ^= h >> 16
    return h


def draw(seed, episode, step, stream, entity, k=0) -> int:
    h = mix32(seed ^ 0x9E3779B9)
    for part in (episode, step, (STREAMS[stream] * 0x85EBCA6B) & M32, entity, k):
        h = mix32(h ^ (part & M32))
    return h


def below(h: int, n: int) -> int:
    return (h * n) >> 32


def round_half_away(x: float) -> int:
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def wall(walls, r, c) -> bool:
    h, w = walls.shape
    return not (0 <= r < h and 0 <= c < w) or bool(walls[r, c])


def line_of_sight(walls, a, c) -> bool:
    dr, dc = c[0] - a[0], c[1] - a[1]
    n = max(abs(dr), abs(dc))
    for k in range(1, n):
        # exact rational rounding: k*dr/n with halves away from zero
        cell = (a[0] + round_half_away(k * dr / n), a[1] + round_half_away(k * dc / n))
        if wall(walls, *cell):
            return False
    return True


def visible_cells(walls, a, radius):
    h, w = walls.shape
    out = []
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            c = (a[0] + dr, a[1] + dc)
            if 0 <= c[0] < h and 0 <= c[1] < w and dr * dr + dc * dc <= radius * radius and line_of_sight(walls, a, c):
                out.append(c)
    return out


def bfs(known, src):
    h, w = known.shape
    dist = {src: 0}
    order = [src]
    q = deque([src])
    while q:
        cur = q.popleft()
        for dr, dc in MOVES:
            n = (cur[0] + dr, cur[1] + dc)
            if 0 <= n[0] < h and 0 <= n[1] < w and known[n] == 0 and n not in dist:
                dist[n] = dist[cur] + 1
                order.append(n)
                q.append(n)
    return dist, order


class ReferenceEpisode:
    def __init__(self, cfg, walls, start, seed, episode, limit=None):
        self.cfg = cfg
        self.walls = walls.astype(np.uint8)
        self.seed, self.ep = seed & M32, episode
        e = cfg.env
        self.N, self.K = e.num_agents, e.num_targets
        self.radii = e.view_radius if isinstance(e.view_radius, list) else [e.view_radius]
        h, w = walls.shape
        self.known = np.full((h, w), -1, np.int8)
        self.last_seen = np.full((h, w), -1, np.int32)
        self.t = 0
        self.found = 0
        free = [(r, c) for r in range(h) for c in range(w) if not walls[r, c]]
        self.free = free
        lo, hi = (e.max_steps, e.max_steps) if limit is None else limit
        self.limit = lo + below(draw(seed, episode, 0, "step_limit", 0), hi - lo + 1)
        # start centre and agents
        if start is not None and start[0] >= 0:
            centre = tuple(int(x) for x in start)
        else:
            centre = free[below(draw(seed, episode, 0, "start_centre", 0), len(free))]
        radius = e.start_radius
        while True:
            reach = int(math.floor(radius))
            disc = [(centre[0] + dr, centre[1] + dc) for dr in range(-reach, reach + 1) for dc in range(-reach, reach + 1)
                    if dr * dr + dc * dc <= radius * radius and not wall(walls, centre[0] + dr, centre[1] + dc)]
            if len(disc) >= self.N:
                break
            radius += 1.0
        self.pos = []
        for a in range(self.N):
            options = [c for c in disc if c not in self.pos]
            self.pos.append(options[below(draw(seed, episode, 0, "agent_place", a), len(options))])
        self.history = [list(self.pos)]  # history[t][a]
        # targets
        self.targets = [None] * self.K
        self.spawned = e.scenario == "alpha"
        if self.spawned:
            seen = set()
            for p in self.pos:
                seen.update(visible_cells(walls, p, e.target_exclusion_radius))
            eligible = [c for c in free if c not in seen] or free
            for k in range(self.K):
                self.targets[k] = eligible[below(draw(seed, episode, 0, "target_place", k), len(eligible))]
        self.view_r = [0] * self.N
        self._view()

    def _view(self):
        """Draw radii, compute the view terms against the old map, then refresh."""
        now = self.t
        self.view_r = [self.radii[below(draw(self.seed, self.ep, now, "view_radius", a), len(self.radii))]
                       for a in range(self.N)]
        self.views = [visible_cells(self.walls, self.pos[a], self.view_r[a]) for a in range(self.N)]
        stale = self.cfg.env.stale_steps
        self.m_ex, self.fresh = [], []
        for a in range(self.N):
            new = 0
            fresh = 0.0
            for c in self.views[a]:
                if self.walls[c]:
                    continue
                if self.known[c] == -1:
                    new += 1
                else:
                    tau = 0.3 * min(1.0, (now - 1 - self.last_seen[c]) / stale)
                    fresh += 1 - tau / 0.3
            self.m_ex.append(new)
            self.fresh.append(fresh)
        for a in range(self.N):
            for c in self.views[a]:
                self.known[c] = self.walls[c]
                self.last_seen[c] = now

    def repeating(self, a):
        w = self.cfg.reward.repeat_window
        recent = [h[a] for h in self.history[-w:]]
        return recent.count(self.pos[a]) >= self.cfg.reward.repeat_count

    def step(self, actions):
        e, rc = self.cfg.env, self.cfg.reward
        repeat = [self.repeating(a) for a in range(self.N)]
        before = list(self.pos)
        collided = []
        for a in range(self.N):
            dr, dc = MOVES[int(actions[a])]
            n = (self.pos[a][0] + dr, self.pos[a][1] + dc)
            blocked = wall(self.walls, *n) or any(self.pos[b] == n for b in range(self.N) if b != a)
            collided.append(blocked)
            if not blocked:
                self.pos[a] = n
        self.t += 1
        self.history.append(list(self.pos))
        for k, p in enumerate(self.targets):
            if p is None:
                continue
            options = [p] + [(p[0] + dr, p[1] + dc) for dr, dc in MOVES if not wall(self.walls, p[0] + dr, p[1] + dc)]
            self.targets[k] = options[below(draw(self.seed, self.ep, self.t, "target_walk", k), len(options))]
        self._view()
        found_by = [0] * self.N
        for k, p in enumerate(self.targets):
            if p is None:
                continue
            seers = [a for a in range(self.N) if p in self.views[a]]
            for a in seers:
                found_by[a] += 1
            if seers:
                self.targets[k] = None
                self.found += 1
        known_free = int(((self.known == 0)).sum())
        if not self.spawned and known_free >= e.beta_spawn * len(self.free):
            hidden = [c for c in self.free if self.last_seen[c] != self.t]
            hidden_known = [c for c in hidden if self.known[c] == 0]
            for k in range(self.K):
                pool = hidden_known if (k < e.beta_min_explored and hidden_known) else hidden
                self.targets[k] = pool[below(draw(self.seed, self.ep, self.t, "beta_spawn", k), len(pool))]
            self.spawned = True
        rep = [0] * self.N
        for a in range(self.N):
            if repeat[a]:
                dist, order = bfs(self.known, before[a])
                age = lambda c: min(self.t - self.last_seen[c], e.stale_steps)  # noqa: E731
                best = max(age(c) for c in order)
                goal = next(c for c in order if age(c) == best)
                p_t = dist[goal]
                p_t1 = bfs(self.known, self.pos[a])[0][goal]
                closer = p_t1 < p_t if rc.repeat_sign == "toward" else p_t < p_t1
                rep[a] = 1 if closer else -1
        rewards = []
        for a in range(self.N):
            r_e = rc.explore_scale * (rc.explore_weight * self.m_ex[a] - rc.collision_weight * collided[a]
                                      + rc.repeat_weight * rep[a])
            r_s = rc.find_reward * found_by[a] if found_by[a] else rc.view_weight * self.fresh[a] - rc.view_offset
            rewards.append(r_e + r_s)
        success = self.found >= self.K
        done = success or self.t >= self.limit or (e.collision == "reset" and any(collided))
        return dict(reward=rewards, collided=collided, repeat=rep, found_by=found_by, done=done, success=success)

    def observation(self):
        stale = self.cfg.env.stale_steps
        base = np.where(self.known == -1, 0.5, np.where(self.known == 1, 1.0, 0.0)).astype(np.float32)
        free = self.known == 0
        base[free] = (0.3 * np.minimum(1.0, (self.t - self.last_seen[free]) / stale)).astype(np.float32)
        out = []
        for a in range(self.N):
            o = base.copy()
            marks = {}
            for back, value in ((2, -6.5), (1, -5.5), (0, -4.5)):
                cell = self.history[max(len(self.history) - 1 - back, 0)][a]
                marks[cell] = max(marks.get(cell, -99), value)
            for b in range(self.N):
                if b != a:
                    marks[self.pos[b]] = max(marks.get(self.pos[b], -99), 5.5)
            for cell, value in marks.items():
                o[cell] = value
            out.append(o)
        return np.stack(out)


# ---------------------------------------------------------------- the known map's BFS and frontier (planners)
def py_bfs(known, src, blocked=()):
    h, w = known.shape
    dist = np.full((h, w), -1, int)
    dist[src] = 0
    q = deque([src])
    while q:
        r, c = q.popleft()
        for dr, dc in MOVES:
            n = (r + dr, c + dc)
            if 0 <= n[0] < h and 0 <= n[1] < w and known[n] == 0 and dist[n] < 0 and n not in blocked:
                dist[n] = dist[r, c] + 1
                q.append(n)
    return dist


def py_is_frontier(known, cell):
    r, c = cell
    h, w = known.shape
    return known[cell] == 0 and any(0 <= r + dr < h and 0 <= c + dc < w and known[r + dr, c + dc] == -1
                                    for dr, dc in MOVES)
