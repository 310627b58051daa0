"""A random-action rollout of SearchEnv whose every step's output is kept, to compare Taichi backends.

Taichi runs on one arch per process, so a test runs the rollout on the CPU in its own process and
on the other backend as a script in a subprocess:

    python tests/backend_rollout.py --device vulkan --case beta:3 --case alpha:2:off --fast-math off --out rollout.npz

which saves the arrays of `rollout` (obs, reward, done, final_obs and episode stats of every step) of
each case (scenario:agents[:gpu layout on|off|default[:rules small|paper]]) under keys `<case index>__<name>`.
Rules `small` (the default) are short episodes with 3 targets on --size maps; `paper` are the
configs' own rules (6 targets, exclusion radius 5) on 60 x 60 maps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

# the small rules: few targets and short episodes on small maps, so that many environments restart
BASE = ("env.num_targets=3", "env.max_steps=25", "env.view_radius=[2, 3, 4]", "env.stale_steps=7",
        "env.target_exclusion_radius=3")


def rollout(device: str, scenario: str, agents: int, envs: int = 4, steps: int = 40, size: int = 14,
            collision: str = "forbid", gpu_layout: bool | None = None, seed: int = 11,
            fast_math: bool = True, rules: str = "small") -> dict:
    """Arrays (steps, ...) of what SearchEnv.step returned at each step of a random-action rollout,
    short episodes (step limits 8..25) so that many environments finish and restart."""
    import torch

    from conftest import random_maps
    from hmasar_ti import load_config
    from hmasar_ti.env import SearchEnv

    base = BASE if rules == "small" else ()
    size = size if rules == "small" else 60
    cfg = load_config(None, [f"device={device}", *base, f"env.map_size={size}", f"env.num_agents={agents}",
                             f"env.scenario={scenario}", f"env.collision={collision}", f"fast_math={fast_math}"])
    env = SearchEnv(cfg, random_maps(5, size, seed=3), envs, seed=seed)
    if gpu_layout is not None:
        env._bind_step(gpu_layout=gpu_layout)
    env.set_step_limits(8, 25)
    out = {k: [] for k in ("obs", "reward", "done", "final_obs", "episode_steps", "episode_found", "episode_index",
                           "success", "truncated", "collided", "known", "last_seen", "agent_pos", "target_pos", "repeat_term",
                           "new_cells", "freshness", "found_by", "repeating", "view_r")}
    out["first_obs"] = env.reset().numpy().copy()
    out["start_targets"] = env.target_pos.numpy().copy()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        actions = torch.as_tensor(rng.integers(0, 4, size=(envs, agents)), dtype=torch.int32)
        obs, reward, done, info = env.step(actions)
        d = done.numpy()
        out["obs"].append(obs.numpy().copy())
        out["reward"].append(reward.numpy().copy())
        out["done"].append(d.copy())
        # documented as valid where done
        out["final_obs"].append(np.where(d[:, None, None, None], info.final_obs.numpy(), 0))
        for key in ("episode_steps", "episode_found", "episode_index"):
            out[key].append(np.where(d, getattr(info, key).numpy(), -1))
        out["success"].append(info.episode_success.numpy().copy())
        out["truncated"].append(info.truncated.numpy().copy())
        out["collided"].append(info.collided.numpy().copy())
        for key in ("known", "last_seen", "agent_pos", "target_pos", "repeat_term", "new_cells", "freshness",
                    "found_by", "repeating", "view_r"):
            out[key].append(getattr(env, key).numpy().copy())
    arrays = {k: np.stack(v) if isinstance(v, list) else v for k, v in out.items()}
    arrays["taichi_arch"] = np.array(env.taichi_arch)
    arrays["gpu_layout"] = np.array(bool(env._step_static[-1]))
    return arrays


LAYOUTS = {"default": None, "on": True, "off": False}


RULES = ("small", "paper")


def parse_case(text: str) -> tuple[str, int, bool | None, str]:
    parts = text.split(":")
    if len(parts) not in (2, 3, 4) or parts[0] not in ("alpha", "beta") or not parts[1].isdigit():
        raise SystemExit(f"error: --case {text!r}: expected SCENARIO:AGENTS[:LAYOUT[:RULES]], e.g. beta:3 or "
                         "alpha:2:off or alpha:2:default:paper")
    layout = parts[2] if len(parts) >= 3 else "default"
    rules = parts[3] if len(parts) == 4 else "small"
    if layout not in LAYOUTS:
        raise SystemExit(f"error: --case {text!r}: layout must be one of {', '.join(LAYOUTS)}")
    if rules not in RULES:
        raise SystemExit(f"error: --case {text!r}: rules must be one of {', '.join(RULES)}")
    return parts[0], int(parts[1]), LAYOUTS[layout], rules


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", required=True)
    parser.add_argument("--case", action="append", required=True,
                        help="SCENARIO:AGENTS[:LAYOUT[:RULES]], repeatable")
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--size", type=int, default=14)
    parser.add_argument("--fast-math", choices=("on", "off"), default="on")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    arrays = {}
    for i, text in enumerate(args.case):
        scenario, agents, layout, rules = parse_case(text)
        out = rollout(args.device, scenario, agents, args.envs, args.steps, args.size, gpu_layout=layout,
                      fast_math=args.fast_math == "on", rules=rules)
        arrays.update({f"{i}__{k}": v for k, v in out.items()})
    np.savez(args.out, **arrays)


if __name__ == "__main__":
    main()
