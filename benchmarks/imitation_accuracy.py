"""How well a warm-start actor agrees with its teacher on maps it never trained on.

    python benchmarks/imitation_accuracy.py --checkpoint runs/imitate_alpha/last.pt
        [--maps ../shared/maps/dungeon_train.npz:5413:5513] [--scenario alpha] [--steps 250] [--out FILE.json]

On every map one episode runs twice: once with the teacher acting (the teacher's own states) and once
with the learner acting alone (sampled, its own states, as DAgger's probes). At every state of every
agent the teacher labels the moves that start a shortest path to its goal (kernels/paths.shortest_moves);
reported: the share of states where the learner's argmax is in that set (`set_accuracy`), equals the
teacher's action (`accuracy`), and the learner-alone episodes' success rate and targets found.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from hmasar_ti.checkpoint import actors_from_checkpoint, load_checkpoint  # noqa: E402
from hmasar_ti.config import Config, as_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.maps import load_maps  # noqa: E402
from hmasar_ti.policies import logits_function, make_policy  # noqa: E402
from hmasar_ti.precision import autocast, resolve_precision  # noqa: E402
from hmasar_ti.kernels import paths  # noqa: E402
from hmasar_ti.kernels.sampling import sample_categorical  # noqa: E402
from bench_maps import SHARED_TRAIN  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def run(cfg: Config, maps, logits_fn, learner_acts: bool, steps: int, seed: int) -> dict:
    E = len(maps.walls)
    env = SearchEnv(cfg, maps, E, seed=seed, device="cpu")
    env.reset()
    env.set_step_limits(steps, steps)
    teacher = make_policy(cfg.algo.imitation.teacher, cfg, hybrid=False)
    teacher.reset(env)
    N, S = env.num_agents, env.map_size
    moves = torch.zeros((E, N, 4), dtype=torch.uint8)
    dist = torch.zeros((E, N, S * S), dtype=torch.int32)
    queue = torch.zeros_like(dist)
    actions = torch.zeros((E, N), dtype=torch.int32)
    hits = in_set = count = 0
    success = torch.zeros(E, dtype=torch.bool)
    found = torch.zeros(E, dtype=torch.int32)
    finished = torch.zeros(E, dtype=torch.bool)
    all_envs = torch.ones(E, dtype=torch.uint8)
    for _ in range(steps):
        live = ~finished
        teacher_actions = teacher.act(env).clone()
        paths.shortest_moves(env.known, env.agent_pos, teacher.goal.contiguous(), teacher.actions, dist, queue,
                             int(cfg.planner.avoid_agents), moves)
        logits = logits_fn(env.obs)                                                   # (E, N, 4)
        greedy = logits.argmax(-1)
        hits += int(((greedy == teacher_actions) & live[:, None]).sum())
        in_set += int((moves.gather(-1, greedy.unsqueeze(-1)).squeeze(-1).bool() & live[:, None]).sum())
        count += int(live.sum()) * N
        if learner_acts:
            sample_categorical(torch.softmax(logits.float(), -1).contiguous(), env.episode, env.step_count, all_envs,
                               actions, env.seed)
        else:
            actions.copy_(teacher_actions)
        _, _, done, info = env.step(actions)
        new = done & ~finished
        success |= new & info.episode_success
        found = torch.where(new, info.episode_found, found)
        finished |= done
    return {"states": count, "accuracy": hits / count, "set_accuracy": in_set / count,
            "success_rate": float(success.float().mean()), "mean_found": float(found.float().mean())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--maps", default=f"{SHARED_TRAIN}:5413:5513")
    p.add_argument("--scenario", default=None, help="default: the checkpoint's")
    p.add_argument("--steps", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint)
    cfg = as_config({**ckpt["config"], "device": "cpu"})
    if args.scenario:
        cfg.env["scenario"] = args.scenario
    maps = load_maps(args.maps, cfg.env.map_size, cfg.maps.largest_region)
    actors, shared = actors_from_checkpoint(ckpt)
    raw = logits_function(actors, shared)
    precision = resolve_precision(cfg.train.precision, torch.device("cpu"))

    def logits_fn(obs):
        with autocast(torch.device("cpu"), precision):
            return raw(obs).float()

    out = {"checkpoint": ckpt["path"], "maps": args.maps, "scenario": cfg.env.scenario,
           "env_steps": ckpt.get("meta", {}).get("env_steps"), "teacher": cfg.algo.imitation.teacher}
    for who in ("teacher", "learner"):
        out[f"{who}_acts"] = run(cfg, maps, logits_fn, who == "learner", args.steps, args.seed)
        r = out[f"{who}_acts"]
        print(f"{who} acting: set accuracy {r['set_accuracy']:.3f}, action accuracy {r['accuracy']:.3f} over "
              f"{r['states']} agent-states; success {r['success_rate']:.3f}, found {r['mean_found']:.2f}", flush=True)
    if args.out:
        path = Path(args.out)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        os.replace(tmp, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
