"""Training throughput: environment steps/s of the whole HCT loop with plain fp32 settings and with
the shipped defaults, in one run, and the actor's forward + backward time per sample in each precision.

    python benchmarks/train_throughput.py [--iterations 3] [--repeats 3] [--threads 1]
        [--maps ../shared/maps/dungeon_train.npz:0:5413] [--out FILE.json] [--quick]

Each setting runs in its own process (the host allocator's tuning is process-wide), on configs/hct.yaml
(64 environments x 32 steps, 2 agents, 60x60) with one warm-up iteration that is not counted:

    fp32-plain    the loop without its speed-ups: fp32, the whole rollout as one
                  minibatch, a critic pass per agent, no allocator tuning, N actor calls when acting
    bf16-only     the same with bf16 autocast and the allocator tuned
    defaults      configs/hct.yaml as shipped (bf16 where fast, 512-sample minibatches, the team critic)
    defaults-agent   the defaults with the per-agent critic

Reported per setting: loop steps/s (median over --repeats measurements of --iterations iterations),
the update's and the simulator's share of the loop, and the networks' share (everything but the
simulator and the host-side bookkeeping: acting, the update). The micro benchmark times one actor's
forward + backward + Adam step per sample at several minibatch sizes in fp32 and bf16.
Per step the loop moves nothing between host and device (one read per iteration, the metrics row).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_maps import training_maps  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

PLAIN = ["train.precision=fp32", "algo.minibatch_size=0", "algo.micro_batch=0", "algo.critic_input=agent",
          "train.tune_allocator=false", "algo.batched_act=loop"]
SETTINGS = {
    "fp32-plain": PLAIN,
    "bf16-only": ["train.precision=bf16", "algo.minibatch_size=0", "algo.micro_batch=0",
                  "algo.critic_input=agent", "train.tune_allocator=true", "algo.batched_act=loop"],
    "defaults": [],
    "defaults-agent": ["algo.critic_input=agent"],
}


def measure_loop(setting: str, args) -> dict:
    import torch

    from hmasar_ti import load_config
    from hmasar_ti.config import CONFIG_DIR
    from hmasar_ti.trainer import Trainer

    maps = args.maps or training_maps(":0:5413", fallback="generated:256:0")
    cfg = load_config(CONFIG_DIR / "hct.yaml",
                      [f"device={args.device}", f"maps.source={maps}", "train.progress=false",
                       f"train.torch_threads={args.threads}", "train.checkpoint_every=1000000",
                       "train.plot_every=1000000", "train.name=bench", *SETTINGS[setting]])
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, tmp)
        env = trainer.env
        cuda = env.device.type == "cuda"
        sim = [0.0]
        step = env.step

        def timed_step(actions):
            if cuda:
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            out = step(actions)
            if cuda:
                torch.cuda.synchronize()
            sim[0] += time.perf_counter() - t0
            return out

        env.step = timed_step
        trainer.iterate()  # warm-up: Taichi compilation, allocator
        runs = []
        for _ in range(args.repeats):
            sim[0] = 0.0
            rollout = update = total = 0.0
            for _ in range(args.iterations):
                t0 = time.perf_counter()
                row = trainer.iterate()
                total += time.perf_counter() - t0
                rollout += row["rollout_s"]
                update += row["update_s"]
            steps = args.iterations * cfg.train.num_envs * cfg.algo.rollout_steps
            runs.append({"loop_steps_per_s": steps / total, "update_share": update / total,
                         "simulator_share": sim[0] / total, "network_share": (total - sim[0]) / total,
                         "acting_share": (rollout - sim[0]) / total})
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        return {"setting": setting, "overrides": SETTINGS[setting], "device": str(env.device),
                "threads": torch.get_num_threads(), "precision": trainer.algo.precision,
                "num_envs": cfg.train.num_envs, "rollout_steps": cfg.algo.rollout_steps,
                "agents": cfg.env.num_agents, "map_size": cfg.env.map_size, "runs": runs, **med}


def measure_actor(tuned: bool, args) -> list[dict]:
    import torch

    from hmasar_ti.network import Actor
    from hmasar_ti.precision import autocast, tune_host_allocator

    torch.set_num_threads(args.threads)
    if tuned:
        tune_host_allocator()
    dev = torch.device("cpu")
    torch.manual_seed(0)
    actor = Actor(map_size=60)
    opt = torch.optim.Adam(actor.parameters(), lr=1e-4)
    out = []
    for precision in ("fp32", "bf16"):
        for batch in (256, 512, 1024, 2048):
            x = torch.rand(batch, 60, 60)
            actions = torch.randint(0, 4, (batch,))
            times = []
            for rep in range(2 + args.repeats * 2):
                t0 = time.perf_counter()
                with autocast(dev, precision):
                    logp, entropy = actor.evaluate_actions(x, actions)
                loss = -logp.mean() - 0.01 * entropy.mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if rep >= 2:
                    times.append(time.perf_counter() - t0)
            out.append({"precision": precision, "batch": batch, "allocator_tuned": tuned,
                        "us_per_sample": 1e6 * statistics.median(times) / batch})
    return out


def _worker(kind: str, args) -> None:
    if kind.startswith("actor:"):
        print(json.dumps(measure_actor(kind == "actor:tuned", args)))
    else:
        print(json.dumps(measure_loop(kind, args)))


def _spawn(kind: str, args) -> dict | list:
    cmd = [sys.executable, __file__, "--worker", kind, "--iterations", str(args.iterations), "--repeats",
           str(args.repeats), "--threads", str(args.threads), "--device", args.device]
    if args.maps:
        cmd += ["--maps", args.maps]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode:
        raise RuntimeError(f"benchmark worker {kind} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=3, help="iterations per measurement")
    p.add_argument("--repeats", type=int, default=3, help="measurements per setting (the median is reported)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--maps", default=None)
    p.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    p.add_argument("--out", default=None, help="write the results as JSON (atomically)")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        _worker(args.worker, args)
        return 0
    loops = [_spawn(s, args) for s in args.settings]
    actor = _spawn("actor:plain", args) + _spawn("actor:tuned", args)
    base = next((r for r in loops if r["setting"] == "fp32-plain"), loops[0])
    print(f"HCT loop, configs/hct.yaml ({base['num_envs']} envs x {base['rollout_steps']} steps, {base['agents']} agents, "
          f"{base['map_size']}x{base['map_size']}), {base['device']}, {base['threads']} thread(s); median of "
          f"{args.repeats} x {args.iterations} iterations")
    print(f"{'setting':<15} {'prec':<5} {'steps/s':>8} {'x before':>8} {'update':>7} {'network':>8} {'simulator':>9}")
    for r in loops:
        print(f"{r['setting']:<15} {r['precision']:<5} {r['loop_steps_per_s']:8.1f} "
              f"{r['loop_steps_per_s'] / base['loop_steps_per_s']:8.2f} {100 * r['update_share']:6.1f}% "
              f"{100 * r['network_share']:7.1f}% {100 * r['simulator_share']:8.1f}%")
    print("\nactor forward + backward + Adam step, us per sample (median)")
    print(f"{'allocator':<10} {'prec':<5} " + " ".join(f"{b:>6}" for b in (256, 512, 1024, 2048)))
    for tuned in (False, True):
        for prec in ("fp32", "bf16"):
            row = {r["batch"]: r["us_per_sample"] for r in actor if r["allocator_tuned"] == tuned and r["precision"] == prec}
            print(f"{'tuned' if tuned else 'default':<10} {prec:<5} " + " ".join(f"{row[b]:6.0f}" for b in (256, 512, 1024, 2048)))
    if args.out:
        out = Path(args.out)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"loop": loops, "actor": actor}, indent=1))
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
