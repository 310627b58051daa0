"""kernels/paths.py: the single-BFS repeat term against the plain-Python two-BFS computation of docs/rules.md §Reward."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hmasar_ti.runtime import init_taichi
from reference import bfs

init_taichi("cpu")
from hmasar_ti.kernels import paths  # noqa: E402


def two_bfs_term(known, last_seen, now, stale, before, after, toward):
    dist, order = bfs(known, before)
    age = lambda c: min(now - last_seen[c], stale)  # noqa: E731
    best = max(age(c) for c in order)
    goal = next(c for c in order if age(c) == best)
    p_t = dist[goal]
    p_t1 = bfs(known, after)[0][goal]
    closer = p_t1 < p_t if toward else p_t < p_t1
    return 1 if closer else -1


@pytest.mark.parametrize("toward", [1, 0])
def test_single_bfs_repeat_term_equals_two_bfs(toward):
    rng = np.random.default_rng(7 + toward)
    E, N, S, stale = 48, 3, 14, 20
    known = np.where(rng.random((E, S, S)) < 0.22, 1, 0).astype(np.int8)      # walls, free
    known[rng.random((E, S, S)) < 0.15] = -1                                    # unknown
    now = rng.integers(5, 60, E).astype(np.int32)
    # last seen anywhere in [now - 40, now]: many cells at the capped age `stale`, some ties
    last_seen = (now[:, None, None] - rng.integers(0, 41, (E, S, S))).astype(np.int32)
    pos = np.zeros((E, N, 2), np.int32)
    hist = np.zeros((E, N, 4, 2), np.int32)
    for e in range(E):
        free = np.argwhere(known[e] == 0)
        for a in range(N):
            while True:
                before = free[rng.integers(len(free))]
                moves = [before + d for d in ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))]
                moves = [m for m in moves if 0 <= m[0] < S and 0 <= m[1] < S and known[e, m[0], m[1]] == 0]
                if moves:
                    break
            after = moves[rng.integers(len(moves))]                              # a neighbour or the same cell
            pos[e, a] = after
            hist[e, a, (now[e] - 1) % 4] = before
    repeating = np.ones((E, N), np.uint8)
    term = torch.zeros((E, N), dtype=torch.int32)
    dist = torch.zeros((E, N, S * S), dtype=torch.int32)
    queue = torch.zeros_like(dist)
    paths.repeat_terms(torch.from_numpy(known), torch.from_numpy(last_seen), torch.from_numpy(now),
                       torch.from_numpy(pos), torch.from_numpy(hist), torch.from_numpy(repeating), term, dist, queue,
                       stale, toward)
    moved = 0
    for e in range(E):
        for a in range(N):
            before = tuple(int(x) for x in hist[e, a, (now[e] - 1) % 4])
            after = tuple(int(x) for x in pos[e, a])
            want = two_bfs_term(known[e], last_seen[e], int(now[e]), stale, before, after, bool(toward))
            assert int(term[e, a]) == want, (e, a, before, after)
            moved += before != after
    assert 0 < moved < E * N                    # both cases were exercised
    assert set(term.flatten().tolist()) == {-1, 1}
