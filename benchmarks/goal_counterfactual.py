"""What is one goal choice worth against `belief`'s, and can the goal features predict it?

`belief` plays each map of the training file (5100-5199 by default, where the planner's parameters were
chosen; never the validation maps) up to a branch step t. There the episode is copied into one branch per
candidate slot of round 0 (hmasar_ti/policies/goal.py: slot 0 is `belief`'s goal, slots 1..C-1 the reached
cells of next largest utility, docs/goal-policy.md); in branch c the round's agent takes slot c at step t,
and from then on every round takes slot 0, so each branch is `belief` after one changed decision. The
branches are copies of one state (SearchEnv.copy_rows) and the targets' walks are functions of (seed,
episode, step, target), so they meet the same target motion and differ only by that decision: the
difference of their episode lengths, d_c = L_c - L_0, is the decision's advantage under `belief` (in steps,
negative = faster), with no noise of another draw of the world.

Reported, over the decisions with two or more candidates, split by whether the targets exist yet:
- the mean d_c of the other slots, and the hindsight best: the share of decisions where some slot beats
  slot 0 and the mean of min(0, min_c d_c). The hindsight best knows the future, so it bounds what any
  choice at this one decision could gain; it is not a policy.
- what the features can predict: a ridge regression of d_c on the candidate's features (docs/goal-policy.md's
  table) and their difference to slot 0's, fitted on the maps of one half and applied to the other (two
  folds, split by map). Its policy takes the slot of least predicted d where that is below 0, else slot 0;
  the mean realised d of its choices per decision, with a 95 % interval clustered by map, is what a learned
  correction from these features could gain at one decision, at this sample size. Summed over the ~100
  decisions of an episode (the policy improvement theorem), a small gain per decision can be many steps.

run: python benchmarks/goal_counterfactual.py --scenario beta --branch-steps 5,20,35,50,65,80,95 \\
         --out benchmarks/results/goal_counterfactual_beta.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_maps import load_episode_maps  # noqa: E402
from hmasar_ti.atomic import atomic_write_text  # noqa: E402
from hmasar_ti.config import CONFIG_DIR, load_config  # noqa: E402
from hmasar_ti.env import SearchEnv  # noqa: E402
from hmasar_ti.evaluation import run_config  # noqa: E402
from hmasar_ti.intervals import paired_difference  # noqa: E402
from hmasar_ti.policies.goal import GoalRounds, candidate_count  # noqa: E402

PHASES = ("before the targets exist", "with targets")


def slot_zero(r, round_agent, cand, feats):
    return torch.zeros(cand.shape[0], dtype=torch.long, device=cand.device)


def branch(cfg, maps, src: SearchEnv, src_rounds: GoalRounds, rows: torch.Tensor, C: int):
    """Copies of src's environments `rows`, C per row (branch c of row k is environment k * C + c), played
    to the end of their episodes with round 0 of their first step taking slot c. Returns, per branch,
    the episode's length and success and the first step's round-0 candidates and features."""
    B = len(rows)
    env = SearchEnv(cfg, maps, B * C, seed=src.seed, device=cfg.device, keep_final_obs=False)
    source_row = rows.repeat_interleave(C)                                     # (B*C,)
    env.copy_rows(src, source_row)
    rounds = GoalRounds(env, cfg)
    rounds.copy_rows(src_rounds, source_row)
    dev = env.device
    slot = torch.arange(C, device=dev).repeat(B)                               # (B*C,) the branch's slot
    episode = env.episode.clone()
    length = torch.full((B * C,), -1, dtype=torch.int32, device=dev)
    success = torch.zeros(B * C, dtype=torch.bool, device=dev)
    active = torch.ones(B * C, dtype=torch.uint8, device=dev)
    seen = {}

    def deviate(r, round_agent, cand, feats):
        if r != 0:
            return slot_zero(r, round_agent, cand, feats)
        seen["cand"], seen["feats"] = cand.clone(), feats.clone()
        valid = cand.gather(1, slot.view(-1, 1)).squeeze(1) >= 0
        return torch.where(valid, slot, torch.zeros_like(slot))

    choose = deviate
    for _ in range(int(cfg.env.max_steps) + 1):
        if not bool(active.any()):
            break
        actions = rounds.decide(env, active, choose)
        choose = slot_zero
        _, _, done, info = env.step(actions)
        ended = done & (active > 0) & (info.episode_index == episode)
        length = torch.where(ended, info.episode_steps, length)
        success = success | (ended & info.episode_success)
        active = active & ~ended.to(torch.uint8)
    if bool((length < 0).any()):
        raise RuntimeError("a branch did not end within env.max_steps")
    return length.view(B, C), success.view(B, C), seen["cand"].view(B, C, C)[:, 0], seen["feats"].view(B, C, C, -1)[:, 0]


def collect(cfg, maps, episodes: int, branch_steps: list[int], seed: int):
    """Per branch step: the maps still running there and their branches (numpy arrays)."""
    C = candidate_count(cfg)
    rows_out = []
    for t in branch_steps:
        src = SearchEnv(cfg, maps, episodes, seed=seed, device=cfg.device, keep_final_obs=False)
        src.reset()
        rounds = GoalRounds(src, cfg)
        running = torch.ones(episodes, dtype=torch.uint8, device=src.device)
        for _ in range(t):
            actions = rounds.decide(src, running, slot_zero)
            _, _, done, _ = src.step(actions)
            running = running & ~done.to(torch.uint8)     # an episode over before t is not branched
        rows = running.nonzero().squeeze(1)
        if not len(rows):
            continue
        spawned = src.spawned[rows].cpu().numpy()
        length, success, cand, feats = branch(cfg, maps, src, rounds, rows, C)
        rows_out.append({"step": t, "map": rows.cpu().numpy(), "spawned": spawned, "length": length.cpu().numpy(),
                         "success": success.cpu().numpy(), "valid": (cand >= 0).cpu().numpy(),
                         "feats": feats.cpu().numpy()})
    return rows_out


def read_data(path: Path) -> list[dict]:
    """The list `collect` returned, from the npz that --data wrote."""
    try:
        z = np.load(path)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"--from-data {str(path)!r}: {exc}")
    fields = ("step", "map", "spawned", "length", "success", "valid", "feats")
    n = sum(1 for k in z.files if k.startswith("length_"))
    missing = [f"{k}_{i}" for i in range(n) for k in fields if f"{k}_{i}" not in z.files]
    if not n or missing:
        raise SystemExit(f"--from-data {str(path)!r}: not written by --data (missing {missing[:3] or 'length_0'})")
    return [{k: (int(z[f"{k}_{i}"]) if k == "step" else z[f"{k}_{i}"]) for k in fields} for i in range(n)]


def design(feats: np.ndarray) -> np.ndarray:
    """(..., C, F) -> (..., C, 2F + 1): each slot's features, their difference to slot 0's, and 1."""
    diff = feats - feats[..., :1, :]
    return np.concatenate([feats, diff, np.ones(feats.shape[:-1] + (1,))], -1)


def ridge(x: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
    return np.linalg.solve(x.T @ x + lam * np.eye(x.shape[1]), x.T @ y)


def analyse(data: list[dict], lam: float) -> dict:
    length = np.concatenate([d["length"] for d in data]).astype(np.float64)      # (D, C)
    valid = np.concatenate([d["valid"] for d in data])                            # (D, C)
    feats = np.concatenate([d["feats"] for d in data]).astype(np.float64)         # (D, C, F)
    maps = np.concatenate([d["map"] for d in data])
    phase = np.concatenate([d["spawned"] for d in data]) > 0
    step = np.concatenate([np.full(len(d["map"]), d["step"]) for d in data])
    choice = valid[:, 1]                                                          # two candidates or more
    adv = length - length[:, :1]                                                  # (D, C) d_c
    x = design(feats)
    predicted = np.zeros_like(adv)
    fold = maps % 2
    for k in (0, 1):
        fit = (fold != k) & choice
        rows = valid[fit].copy()
        rows[:, 0] = False                                                        # slot 0's d is 0 by definition
        w = ridge(x[fit][rows], adv[fit][rows], lam)
        predicted[fold == k] = x[fold == k] @ w
    predicted[:, 0] = 0.0
    predicted[~valid] = np.inf
    picked = predicted.argmin(1)                                                  # slot 0 unless some d < 0
    realised = adv[np.arange(len(adv)), picked]
    out = {"decisions": int(choice.sum()), "ridge_lambda": lam, "phases": []}
    for k, name in enumerate(PHASES):
        sel = choice & (phase == bool(k))
        if not sel.any():
            continue
        others = adv[sel][:, 1:][valid[sel][:, 1:]]
        best = np.where(valid[sel], adv[sel], np.inf).min(1)
        d, lo, hi = paired_difference(realised[sel].tolist(), [0.0] * int(sel.sum()), maps[sel].tolist())
        per_slot = []
        for c in range(1, adv.shape[1]):
            has = sel & valid[:, c]
            if has.sum() >= 2:
                m, lo_c, hi_c = paired_difference(adv[has, c].tolist(), [0.0] * int(has.sum()), maps[has].tolist())
                per_slot.append({"slot": c, "decisions": int(has.sum()), "mean_advantage": m, "lo": lo_c, "hi": hi_c})
        out["phases"].append({
            "phase": name, "decisions": int(sel.sum()), "branch_steps": sorted(set(step[sel].tolist())),
            "mean_advantage_of_other_slots": float(others.mean()), "sd_of_advantage": float(others.std()),
            "share_of_branches_changed": float((others != 0).mean()),
            "median_change_when_changed": float(np.median(np.abs(others[others != 0]))) if (others != 0).any() else 0.0,
            "per_slot": per_slot,
            "share_where_some_slot_beats_slot_0": float((best < 0).mean()),
            "hindsight_best_mean": float(np.minimum(best, 0).mean()),
            "predicted_policy": {"share_off_slot_0": float((picked[sel] != 0).mean()),
                                 "mean_realised_advantage": d, "lo": lo, "hi": hi}})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="beta", choices=["alpha", "beta"])
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--maps", default="../shared/maps/dungeon_train.npz:5100:5200",
                    help="map source (default: maps 5100-5199 of the training file)")
    ap.add_argument("--episodes", type=int, default=100, help="maps played, episode i on map i")
    ap.add_argument("--branch-steps", default="5,20,35,50,65,80,95",
                    help="comma-separated steps at which every running episode is branched")
    ap.add_argument("--seeds", type=int, default=1, help="repeat with env seeds 0, 1, ...")
    ap.add_argument("--ridge", type=float, default=10.0, help="the regression's ridge penalty")
    ap.add_argument("--data", type=Path, help="also write the branches' raw arrays here (npz)")
    ap.add_argument("--from-data", type=Path, help="analyse the raw arrays a run wrote with --data instead of playing")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        steps = [int(s) for s in args.branch_steps.split(",")]
    except ValueError:
        raise SystemExit(f"--branch-steps {args.branch_steps!r}: expected comma-separated integers")
    cfg = load_config(CONFIG_DIR / "eval.yaml", [f"eval.episodes={args.episodes}"])
    cfg = run_config(cfg, args.scenario, args.agents)
    if not steps or min(steps) < 0 or max(steps) >= int(cfg.env.max_steps):
        raise SystemExit(f"--branch-steps {args.branch_steps!r}: expected steps in 0..{int(cfg.env.max_steps) - 1}")
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: expected 1 or more")
    maps = load_episode_maps(args.maps, cfg.env.map_size, args.episodes)
    t0 = time.perf_counter()
    data = []
    if args.from_data is not None:
        data = read_data(args.from_data)
    for seed in range(args.seeds if args.from_data is None else 0):
        data += collect(cfg, maps, args.episodes, steps, seed)
        print(f"seed {seed}: {sum(len(d['map']) for d in data)} branched states, {time.perf_counter() - t0:.0f} s")
    result = analyse(data, args.ridge)
    for p in result["phases"]:
        q = p["predicted_policy"]
        print(f"{p['phase']}: {p['decisions']} decisions; other slots {p['mean_advantage_of_other_slots']:+.2f} steps; "
              f"some slot faster in {100 * p['share_where_some_slot_beats_slot_0']:.1f} % "
              f"(hindsight best {p['hindsight_best_mean']:+.2f}); predicted policy off slot 0 in "
              f"{100 * q['share_off_slot_0']:.1f} %, realised {q['mean_realised_advantage']:+.3f} "
              f"[{q['lo']:+.3f}, {q['hi']:+.3f}] per decision")
    if args.data is not None:
        np.savez_compressed(args.data, **{f"{k}_{i}": v for i, d in enumerate(data) for k, v in d.items()})
    atomic_write_text(args.out, json.dumps({
        "argv": sys.argv[1:] if argv is None else list(argv), "scenario": args.scenario, "agents": args.agents,
        "maps": args.maps, "episodes": args.episodes, "seeds": args.seeds, "branch_steps": steps,
        "candidates": candidate_count(cfg), "wall_s": time.perf_counter() - t0 if args.from_data is None else None,
        **result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
