"""Would a coded observation built by torch pay? The fused step against the torch operations that route needs.

    python benchmarks/obs_expand_cost.py [--envs 1024] [--agents 2] [--repeats 9] [--torch-threads 1]

The idea: the step kernel writes one byte per cell of the team map (unknown, wall, or a free cell's
staleness level), torch expands the codes into the floats through a value table and copies the team map
to every agent, and a small launch writes the agent marks. This measures, in one process with the timed
repeats interleaved, the fused step as it is (`SearchEnv`, random actions) beside the torch operations of that
route at the same sizes: the uint8 -> int64 conversion of the codes (index_select wants int64), the table
lookup, and the copy of the team map to each agent's observation; and `fill_` of the whole observation (the
write bound of benchmarks/sim_throughput.py). The route pays only if its torch operations cost well under the
observation task of today's step (about half of it).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402
from hmasar_ti.runtime import init_taichi  # noqa: E402
from bench_maps import training_maps  # noqa: E402
from sim_throughput import interleaved_medians, random_pool, stepper  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--steps", type=int, default=20, help="calls per timed repeat")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads (1: on a box whose cores other jobs keep busy, more threads are slower)")
    args = parser.parse_args()
    torch.set_num_threads(args.torch_threads)

    init_taichi("cpu")
    source = training_maps()
    cfg = load_config(None, ["device=cpu", f"env.num_agents={args.agents}"])
    env = SearchEnv(cfg, load_maps(source), args.envs, seed=0)
    env.reset()
    step = stepper(env, random_pool(env, args.agents))
    for _ in range(10):
        step()

    obs = env.obs  # (E, N, H, W) float32, the values
    num_envs, num_agents = obs.shape[0], obs.shape[1]
    cells = obs[0, 0].numel()
    levels = cfg["env"]["stale_steps"] + 4  # unknown, wall, the free cells' staleness levels, spare
    codes = torch.randint(0, levels, (num_envs, cells), dtype=torch.uint8)  # (E, H*W)
    table = torch.rand(levels)  # (levels,)
    index = torch.empty(num_envs * cells, dtype=torch.int64)  # (E*H*W,)
    team = torch.empty(num_envs, cells)  # (E, H*W)
    target = torch.empty_like(obs).view(num_envs, num_agents, cells)  # (E, N, H*W)

    route = {  # random codes: the cost of these operations does not depend on the values
        "codes uint8 -> int64": lambda: index.copy_(codes.view(-1)),
        "table lookup (index_select)": lambda: torch.index_select(table, 0, index, out=team.view(-1)),
        "team map -> every agent (expand copy)": lambda: target.copy_(team.unsqueeze(1).expand_as(target)),
    }
    ops = {"fused step (whole)": step, **route, "fill_ of the observation (write bound)": lambda: target.fill_(0.5)}
    for fn in ops.values():
        fn()
    medians = interleaved_medians(ops, args.repeats, args.steps, lambda: None)
    print(f"# obs_expand_cost: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}, torch threads "
          f"{torch.get_num_threads()}, E = {num_envs}, {num_agents} agents, {cells} cells, maps {Path(source).name}, "
          f"median of {args.repeats} interleaved repeats of {args.steps} calls")
    print("| operation | ms |")
    print("|---|---|")
    for name, seconds in medians.items():
        print(f"| {name} | {seconds * 1e3:.2f} |")
    print(f"| the route's torch operations together | {sum(medians[k] for k in route) * 1e3:.2f} |")


if __name__ == "__main__":
    main()
