"""What the reward pays per agent-step along an episode, and what an early success forgoes.

One wave of E episodes (every environment starts at step 0; only the first episode of each counts) is
played by a policy on the validation maps. For every step t it records the mean reward per agent-step
of the episodes still running, and prints, in bins of --bin steps: that mean, the share of episodes
still running, and the return that an episode finishing at the bin's start forgoes against one that
runs on to env.max_steps, sum over s >= t of the mean (undiscounted, and discounted with algo.gamma
from t). The finished episodes' exploration terms are what `algo.finish_bonus` stands in for (README,
"The finish bonus").

run: python benchmarks/reward_per_step.py [--policy coordinated] [--checkpoint models/imitate_alpha/model.pt]
         [--scenario alpha] [--envs 128] [--bin 25]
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
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import resolve_eval_maps  # noqa: E402
from hmasar_ti.policies import make_policy  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="coordinated", help="a planner, or a learned name with --checkpoint")
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--scenario", default="alpha", choices=("alpha", "beta"))
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--bin", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    cfg = load_config(None, ["device=cpu", "env.collision=forbid", f"env.scenario={args.scenario}",
                             "env.max_steps=250"])
    maps = resolve_eval_maps(cfg)  # eval.maps, the validation maps (their fallback, with a notice, without ../shared)
    source = maps.source
    E, T = args.envs, int(cfg.env.max_steps)
    env = SearchEnv(cfg, maps, E, seed=args.seed, keep_final_obs=False, history_len=int(cfg.hybrid.window))
    env.reset()
    policy = make_policy(args.policy, cfg, checkpoint=args.checkpoint, hybrid=False)
    policy.reset(env)
    running = torch.ones(E, dtype=torch.bool)                   # (E,) the first episode goes on
    reward_sum = torch.zeros(T, dtype=torch.float64)            # (T,) sum over running episodes of mean_i r_i
    alive = torch.zeros(T, dtype=torch.float64)                 # (T,) running episodes at step t
    success = torch.zeros(E, dtype=torch.bool)
    length = torch.full((E,), T, dtype=torch.int64)
    for t in range(T):
        _, reward, done, info = env.step(policy.act(env))
        reward_sum[t] = (reward.mean(1).double() * running).sum()
        alive[t] = running.sum()
        ended = running & done
        success |= ended & info.episode_success
        length[ended] = t + 1
        running &= ~done
    mean = reward_sum / alive.clamp(min=1)                       # (T,) per agent-step, among running episodes
    gamma = float(cfg.algo.gamma)
    print(f"# reward_per_step: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, policy "
          f"{args.policy}{' ' + args.checkpoint if args.checkpoint else ''}, scenario {args.scenario}, "
          f"{E} episodes on {Path(source.split(':')[0]).name}, seed {args.seed}")
    print(f"# success {100 * success.float().mean():.1f} %, mean length {length.float().mean():.1f}, "
          f"mean reward per agent-step {float(reward_sum.sum() / alive.sum()):.3f}")
    print("| steps | running episodes | mean reward per agent-step | forgone by a finish at the bin's start: sum / discounted |")
    print("|---|---|---|---|")
    for lo in range(0, T, args.bin):
        hi = min(lo + args.bin, T)
        live = alive[lo:hi]
        r = float(reward_sum[lo:hi].sum() / live.sum()) if live.sum() > 0 else float("nan")
        rest = mean[lo:]
        disc = float((rest * gamma ** torch.arange(rest.numel(), dtype=torch.float64)).sum())
        print(f"| {lo}-{hi - 1} | {100 * float(live[0]) / E:.0f} % | {r:.3f} | {float(rest.sum()):.1f} / {disc:.1f} |")


if __name__ == "__main__":
    main()
