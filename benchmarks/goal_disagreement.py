"""How often does a trained goal-level policy choose another goal than the `belief` planner would?

In every round of `hct_goal`'s arg-max (docs/goal-policy.md) slot 0 is `belief`'s goal, so the share of rounds
in which the arg-max picks another slot is how far training has moved the policy off the planner, and the
prior feature of the goals it picks instead (ln(utility / utility of slot 0)) says how far down the planner's
ranking it reaches. Counted over the rounds in which the round agent has at least two candidates, split by
whether the targets exist yet (beta's spawn; alpha's targets exist from the start), beside the mean episode
length of the policy and of `belief` on the same episodes. The episodes are played by the policy itself
on maps of the training file (5100-5199 by default, where the planner's parameters were chosen; the goal
runs train on maps 0-5412, these among them, with other draws), never on the validation maps.

run: python benchmarks/goal_disagreement.py runs/<run>/last.pt [more checkpoints ...] --scenario beta --seeds 4 \\
         --out benchmarks/results/goal_disagreement_beta.json
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_maps import load_episode_maps  # noqa: E402
from hmasar_ti.atomic import atomic_write_text  # noqa: E402
from hmasar_ti.config import CONFIG_DIR, load_config  # noqa: E402
from hmasar_ti.evaluation import merge_seeds, run_config, run_episodes  # noqa: E402
from hmasar_ti.intervals import paired_difference  # noqa: E402
from hmasar_ti.kernels.goal_candidates import F_PRIOR  # noqa: E402
from hmasar_ti.policies import PolicyError, make_policy  # noqa: E402
from hmasar_ti.policies.goal import GoalPolicy  # noqa: E402

PHASES = ("before the targets exist", "with targets")


class Tally:
    """Per phase: rounds with a choice, rounds whose arg-max is not slot 0, and the sum of those goals' prior
    feature; kept on the device and read once at the end."""

    def __init__(self, active):
        self.active = active                                                       # the policy's (E,) uint8 rows in play
        self.rounds = self.changed = self.prior = None

    def __call__(self, env, r, round_agent, cand, feats, choice):
        if self.rounds is None:
            self.rounds, self.changed, self.prior = (torch.zeros(2, dtype=torch.float64, device=cand.device)
                                                     for _ in range(3))
        live = (self.active(env) > 0) & (cand[:, 1] >= 0)                          # (E,) two candidates or more
        phase = (env.spawned > 0).long()                                           # (E,)
        off = live & (choice != 0)
        chosen_prior = feats[:, :, F_PRIOR].gather(1, choice.view(-1, 1)).squeeze(1).double()
        self.rounds.index_add_(0, phase, live.double())
        self.changed.index_add_(0, phase, off.double())
        self.prior.index_add_(0, phase, torch.where(off, chosen_prior, torch.zeros_like(chosen_prior)))

    def read(self) -> list[dict]:
        rows = []
        for k, name in enumerate(PHASES):
            n, c = float(self.rounds[k]), float(self.changed[k])
            rows.append({"phase": name, "rounds": int(n), "changed": int(c),
                         "changed_share": c / n if n else None,
                         "mean_prior_when_changed": float(self.prior[k]) / c if c else None})
        return rows


def play(cfg, maps, policy, name: str, seeds: int):
    """Every episode once per seed (eval.seed, eval.seed + 1, ...): one RunResult over them, seed after seed."""
    runs = []
    for k in range(seeds):
        run = copy.deepcopy(cfg)
        run.eval["seed"] = int(cfg.eval.seed) + k
        runs.append(run_episodes(run, maps, policy, name))
    return merge_seeds(runs[0], runs[1:])


def measure(cfg, maps, checkpoint: str, seeds: int) -> dict:
    policy = make_policy("hct_goal", cfg, checkpoint, hybrid=False)
    if not isinstance(policy, GoalPolicy):
        raise SystemExit(f"{checkpoint}: not a goal-level checkpoint (expected one trained by hct_goal)")
    tally = Tally(policy.active)
    policy.observe = tally
    t0 = time.perf_counter()
    res = play(cfg, maps, policy, "hct_goal", seeds)
    return {"checkpoint": checkpoint, "iteration": (policy.meta or {}).get("iteration"),
            "episodes": res.episodes, "mean_steps": float(res.steps.mean()),
            "success_rate": float(res.success.mean()), "phases": tally.read(),
            "episode_steps": res.steps.tolist(), "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+", help="hct_goal checkpoints (train or model files)")
    ap.add_argument("--scenario", default="beta", choices=["alpha", "beta"])
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--maps", default="../shared/maps/dungeon_train.npz:5100:5200",
                    help="map source (default: maps 5100-5199 of the training file)")
    ap.add_argument("--episodes", type=int, default=100, help="maps played, episode i on map i")
    ap.add_argument("--seeds", type=int, default=1, help="play every map this many times (eval.seed 0, 1, ...)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    cfg = load_config(CONFIG_DIR / "eval.yaml", [f"eval.episodes={args.episodes}", "eval.seed=0"])
    cfg = run_config(cfg, args.scenario, args.agents)
    maps = load_episode_maps(args.maps, cfg.env.map_size, args.episodes)
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: expected 1 or more")
    planner = play(cfg, maps, make_policy("belief", cfg, None, hybrid=False), "belief", args.seeds)
    belief_steps = planner.steps.tolist()
    reference = {"policy": "belief", "episodes": planner.episodes, "mean_steps": float(planner.steps.mean()),
                 "success_rate": float(planner.success.mean()), "episode_steps": belief_steps}
    print(f"belief: {reference['episodes']} episodes, mean steps {reference['mean_steps']:.2f}")
    rows = []
    for ck in args.checkpoints:
        try:
            rows.append(measure(cfg, maps, ck, args.seeds))
        except PolicyError as exc:
            raise SystemExit(str(exc))
        r = rows[-1]
        # the same episodes pair up (docs/rules.md §World); the maps are the clusters of the interval
        d, lo, hi = paired_difference(r["episode_steps"], belief_steps, planner.map_of_episode())
        r["steps_minus_belief"] = {"mean": d, "lo": lo, "hi": hi}
        print(f"{ck} (iteration {r['iteration']}): {r['episodes']} episodes, mean steps {r['mean_steps']:.2f}, "
              f"minus belief's {d:+.2f} [{lo:+.2f}, {hi:+.2f}]")
        for p in r["phases"]:
            share = "-" if p["changed_share"] is None else f"{100 * p['changed_share']:.2f} %"
            print(f"  {p['phase']}: {p['rounds']} rounds, another goal than belief's in {share}")
    atomic_write_text(args.out, json.dumps({"argv": sys.argv[1:] if argv is None else list(argv),
                                            "scenario": args.scenario, "agents": args.agents, "maps": args.maps,
                                            "seeds": args.seeds,
                                            "belief": reference, "results": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
