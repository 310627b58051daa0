"""How much of a hybrid run the rescue algorithm plays: the hybrid mechanism's handover, measured.

The hybrid (docs/rules.md §Planners) hands an agent to the rescue algorithm when its cell occurs hybrid.repeat_count times in
its last hybrid.window positions, and back when it reaches the rescue goal. For each policy, one wave of E
episodes (every environment starts at step 0; only the first episode of each counts) is played with the
hybrid on the validation maps, and this prints the wave's success rate and mean length, the share of the
running agent-steps that the rescue algorithm chose, the share of agents that ever handed over, and the
median step of an agent's first handover (among those that did).

run: python benchmarks/hybrid_share.py [--policy random,hct_scratch,mappo_scratch,hct] [--scenario alpha]
         [--envs 250]
A learned name takes its shipped model (models/<name>_<scenario>/model.pt); policies without one are skipped.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti import load_config  # noqa: E402
from hmasar_ti.checkpoint import default_model_path  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import resolve_eval_maps  # noqa: E402
from hmasar_ti.policies import POLICIES, make_policy  # noqa: E402


def one_wave(cfg, maps, name: str, E: int, seed: int) -> dict:
    T = int(cfg.env.max_steps)
    env = SearchEnv(cfg, maps, E, seed=seed, keep_final_obs=False, history_len=int(cfg.hybrid.window))
    env.reset()
    checkpoint = None if name in POLICIES else str(default_model_path(name, cfg))
    policy = make_policy(name, cfg, checkpoint=checkpoint, hybrid=True)
    policy.episode_limit = E                                    # every env's first episode is planned
    policy.reset(env)
    N = env.num_agents
    running = torch.ones(E, dtype=torch.bool)                   # (E,) the first episode goes on
    rescue_steps = torch.zeros((), dtype=torch.float64)         # agent-steps the rescue algorithm chose
    agent_steps = torch.zeros((), dtype=torch.float64)          # running agent-steps
    first = torch.full((E, N), -1, dtype=torch.int64)           # (E, N) step of the first handover
    success = torch.zeros(E, dtype=torch.bool)
    length = torch.full((E,), T, dtype=torch.int64)
    for t in range(T):
        actions = policy.act(env)
        rescued = (policy.mode == 1) & running[:, None]        # (E, N)
        rescue_steps += rescued.sum()
        agent_steps += running.sum() * N
        first[rescued & (first < 0)] = t
        _, _, done, info = env.step(actions)
        ended = running & done
        success |= ended & info.episode_success
        length[ended] = t + 1
        running &= ~done
    handed = first >= 0
    return {"SR": 100 * float(success.float().mean()), "length": float(length.float().mean()),
            "rescue_share": 100 * float(rescue_steps / agent_steps), "handed": 100 * float(handed.float().mean()),
            "first_median": float(first[handed].float().median()) if handed.any() else float("nan")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="random,hct_scratch,mappo_scratch,hct,imitate")
    parser.add_argument("--scenario", default="alpha", choices=("alpha", "beta"))
    parser.add_argument("--envs", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_config(None, ["device=cpu", "env.collision=forbid", f"env.scenario={args.scenario}",
                             "env.max_steps=250"])
    maps = resolve_eval_maps(cfg)  # eval.maps, the validation maps (their fallback, with a notice, without ../shared)
    print(f"# hybrid_share: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, scenario "
          f"{args.scenario}, {args.envs} episodes on {Path(maps.source.split(':')[0]).name}, seed {args.seed}")
    print("| policy + hybrid | SR (%) | mean length | agent-steps chosen by rescue | agents that handed over | "
          "median first handover step |")
    print("|---|---|---|---|---|---|")
    for name in [p.strip() for p in args.policy.split(",") if p.strip()]:
        if name not in POLICIES and not default_model_path(name, cfg).is_file():
            print(f"| {name} | (no shipped model for {args.scenario}) | | | | |")
            continue
        r = one_wave(cfg, maps, name, args.envs, args.seed)
        print(f"| {name} | {r['SR']:.1f} | {r['length']:.1f} | {r['rescue_share']:.1f} % | {r['handed']:.1f} % | "
              f"{r['first_median']:.0f} |")


if __name__ == "__main__":
    main()
