"""The repeat term's cost (kernels/paths.repeat_terms, the i_rep) with one BFS per repeating agent
against the two BFS it took before, on the same states, in one run; the results must be equal.

    python benchmarks/repeat_term_cost.py [--envs 1024] [--repeats 7] [--maps ../shared/maps/dungeon_train.npz]

States: E environments stepped with random actions for 30 steps (random walks repeat their cells
often: the share of repeating agents is printed). The old kernel is kept here, as the reference the
new one is measured against; it is not used anywhere else.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import taichi as ti  # noqa: E402
import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402
from hmasar_ti.kernels import paths  # noqa: E402
from hmasar_ti.kernels.common import I8_3, I32_1, I32_2, I32_3, I32_4, U8_2  # noqa: E402
from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


@ti.kernel
def repeat_terms_two_bfs(known: I8_3, last_seen: I32_3, step: I32_1, agent_pos: I32_3, history: I32_4,
                         repeating: U8_2, repeat_term: I32_2, dist: I32_3, queue: I32_3, stale_steps: ti.i32,
                         toward: ti.i32):
    """The repeat term as it was computed before: a full BFS from the cell before the move (goal and
    p_t), then a second BFS from the cell after it to the goal (p_t+1)."""
    width = known.shape[2]
    for e, a in repeat_term:
        term = 0
        if repeating[e, a]:
            now = step[e]
            slot = (now - 1) % history.shape[2]
            before = history[e, a, slot, 0] * width + history[e, a, slot, 1]
            after = agent_pos[e, a, 0] * width + agent_pos[e, a, 1]
            reached = paths.bfs_search(known, e, dist, queue, e, a, before, -1, 0, agent_pos, 0)[0]
            goal = paths.stalest_reached(last_seen, queue, e, e, a, reached, now, stale_steps)
            p_before = dist[e, a, goal]
            paths.bfs_search(known, e, dist, queue, e, a, after, goal, 0, agent_pos, 0)
            p_after = dist[e, a, goal]
            closer = (0 <= p_after < p_before) if toward else (p_before < p_after)
            term = 1 if closer else -1
        repeat_term[e, a] = term


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--inner", type=int, default=5)
    p.add_argument("--maps", default=training_maps())
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(None, ["device=cpu"])
    env = SearchEnv(cfg, load_maps(args.maps, 60), args.envs, seed=0, device="cpu")
    env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        env.step(torch.randint(0, 4, (args.envs, 2), generator=gen, dtype=torch.int32))
    share = float(env.repeating.float().mean())
    args_common = (env.known, env.last_seen, env.step_count, env.agent_pos, env.history, env.repeating)
    out_old, out_new = torch.zeros_like(env.repeat_term), torch.zeros_like(env.repeat_term)
    dist, queue = torch.zeros_like(env.bfs_dist), torch.zeros_like(env.bfs_queue)
    stale = cfg.env.stale_steps

    def old():
        repeat_terms_two_bfs(*args_common, out_old, dist, queue, stale, 1)

    def new():
        paths.repeat_terms(*args_common, out_new, dist, queue, stale, 1)

    old(), new()
    assert torch.equal(out_old, out_new), "the single-BFS repeat term differs from the two-BFS one"
    times = {"two BFS (before)": [], "one BFS (now)": []}
    for _ in range(args.repeats):         # interleaved, so that load changes hit both alike
        for name, fn in (("two BFS (before)", old), ("one BFS (now)", new)):
            t0 = time.perf_counter()
            for _ in range(args.inner):
                fn()
            times[name].append((time.perf_counter() - t0) / args.inner * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"E = {args.envs}, 2 agents, {share:.1%} of the agents repeating (random walks, step 30); equal results: yes")
    for k, v in med.items():
        print(f"{k:<18} {v:8.2f} ms per call (median of {args.repeats})")
    print(f"ratio {med['two BFS (before)'] / med['one BFS (now)']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
