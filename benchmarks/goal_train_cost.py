"""Training cost of the goal-level loop (hct_goal) beside the low-level HCT loop, on the same machine in one run.

    python benchmarks/goal_train_cost.py [--iterations 3] [--repeats 3] [--threads 1] [--agents 2]
        [--maps ../shared/maps/dungeon_train.npz:0:5413] [--out FILE.json]

Each loop runs its shipped config (configs/hct.yaml, configs/hct_goal.yaml: 64 environments x 32 steps,
60x60, the curriculum off so both play 250-step episodes) for one warm-up iteration that is not counted,
then --repeats measurements of --iterations iterations. Reported per loop: environment steps/s (median)
and the share of the loop's time spent in

    simulator   env.step (movement, views, targets, reward, observation)
    features    hct_goal only: the target belief and the candidate kernels of every round
                (kernels/goal_candidates.py, TargetBelief.update)
    network     acting (the actors' forward passes, the critic's values) and the update
    other       what is left: the rollout buffer's copies, the episode statistics, the metrics row
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def timed(timers: dict, key: str, fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            timers[key] += time.perf_counter() - t0
    return wrapper


def measure(algo: str, args, maps: str) -> dict:
    import torch

    from hmasar_ti import load_config
    from hmasar_ti.config import CONFIG_DIR
    from hmasar_ti.kernels import assignment, belief_search, coordination, goal_candidates as gc
    from hmasar_ti.policies.planners import TargetBelief
    from hmasar_ti.precision import device_name
    from hmasar_ti.trainer import Trainer

    cfg = load_config(CONFIG_DIR / f"{algo}.yaml",
                      [f"maps.source={maps}", "train.progress=false", f"train.torch_threads={args.threads}",
                       f"env.num_agents={args.agents}", "curriculum.enabled=false",
                       "train.checkpoint_every=1000000", "train.plot_every=1000000",
                       "algo.goal.critic_warmup_iterations=0"])
    timers: dict = defaultdict(float)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, Path(tmp) / "run")
        env = trainer.env
        env.step = timed(timers, "simulator", env.step)
        act, update = trainer.algo.act, trainer.algo.update
        trainer.algo.act = timed(timers, "act", act)
        trainer.algo.update = timed(timers, "update", update)
        patched = {(module, name): getattr(module, name) for module, name in
                   ((belief_search, "belief_search_start"), (assignment, "round_scores"), (assignment, "round_through"),
                    (assignment, "round_select"), (gc, "round_candidates"), (gc, "round_slot"),
                    (gc, "round_features"), (gc, "goal_commit"), (coordination, "goal_steps"))}
        for (module, name), fn in patched.items():
            setattr(module, name, timed(timers, "features", fn))
        belief_update = TargetBelief.update
        TargetBelief.update = timed(timers, "features", belief_update)
        try:
            trainer.iterate()                                   # warm-up: kernels compile, buffers fill
            runs = []
            for _ in range(args.repeats):
                timers.clear()
                t0 = time.perf_counter()
                for _ in range(args.iterations):
                    trainer.iterate()
                wall = time.perf_counter() - t0
                steps = args.iterations * cfg.train.num_envs * cfg.algo.rollout_steps
                network = timers["act"] - timers["features"] + timers["update"]
                runs.append({"steps_per_s": steps / wall, "simulator": timers["simulator"] / wall,
                             "features": timers["features"] / wall, "network": network / wall,
                             "other": max(0.0, 1.0 - (timers["simulator"] + timers["act"] + timers["update"]) / wall)})
        finally:
            for (module, name), fn in patched.items():
                setattr(module, name, fn)
            TargetBelief.update = belief_update
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    return {"algo": algo, "agents": args.agents, "num_envs": cfg.train.num_envs,
            "rollout_steps": cfg.algo.rollout_steps, "precision": trainer.algo.precision,
            "hardware": device_name(trainer.device), "torch_threads": torch.get_num_threads(),
            "median": med, "runs": runs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--maps", default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    maps = args.maps or training_maps(":0:5413", fallback="generated:256:0")
    results = [measure(algo, args, maps) for algo in ("hct", "hct_goal")]
    for r in results:
        m = r["median"]
        print(f"{r['algo']:9s} {m['steps_per_s']:7.1f} steps/s   simulator {m['simulator']:.0%}  features "
              f"{m['features']:.0%}  network {m['network']:.0%}  other {m['other']:.0%}   ({r['hardware']}, "
              f"{r['precision']}, {r['torch_threads']} thread)")
    print(f"hct_goal / hct steps/s: {results[1]['median']['steps_per_s'] / results[0]['median']['steps_per_s']:.2f}")
    if args.out:
        from hmasar_ti.atomic import atomic_write_text
        shown = maps.replace(str(ROOT.parent), "..")   # the maps as the repository names them, not this machine's path
        atomic_write_text(args.out, json.dumps({"argv": sys.argv[1:], "maps": shown, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
