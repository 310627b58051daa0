"""Policies: one interface, `reset(env)` then `act(env) -> (E, N) int32 actions`, for planners and learned nets.

A policy reads the environment's tensors in place (`env.known`, `env.last_seen`, `env.agent_pos`,
`env.history`, `env.obs`, ...) and writes its actions with one Taichi kernel launch per step; it
never loops in Python over environments or agents and never copies state to the host. Every
per-environment choice depends on that environment's state and on (seed, episode, step, agent)
alone, so results do not depend on the batch size.

The package: `base` (the interface, the registry), `planners`, `bounds` (privileged planners),
`learned`, `goal` (the goal-level policy); this module imports them and holds `make_policy`.

Registered planners (`POLICIES`, `make_policy(name, cfg)`):

* `random`: uniformly random actions (counter-based, kernels/sampling.py).
* `frontier`: the paper's baseline [28] as docs/rules.md §Planners states it: each agent, every step, walks the
  shortest path to its nearest frontier cell, without coordination; uniformly random actions once
  no frontier is reachable. Ties between equally near frontier cells go to the first in BFS order
  (neighbours up, down, left, right).
* `rescue`: the rescue algorithm of docs/rules.md §Planners / paper §IV-C as the whole policy (kernels/rescue.py):
  nearest frontier, else the nearest cell of largest tau, re-planned on arrival and when another
  agent's view makes the goal known or refreshes it (`planner.rescue_replan: others`, the rules' (docs/rules.md)
  rule; `any` lets the agent's own view trigger it too).
* `coordinated`: Burgard-style coordinated exploration and re-search (kernels/coordination.py),
  re-planned every step: Burgard's greedy assignment gives each agent in turn (the one with the
  best remaining utility first) a goal of utility = information gain in a window around the goal
  (unknown frontier-side cells at frontier goals; stale cells by tau), minus the part already
  covered by assigned teammates' goals, minus a path-length cost, minus a MinPos-style cost per
  teammate nearer to the goal, plus a hysteresis bonus for the previous goal. Frontiers first;
  once the map is explored the team spreads over the stalest regions. Paths avoid teammates'
  cells. Parameters under `planner.*`.
* `belief`: search guided by the target belief of docs/rules.md §Belief (kernels/belief.py, one launch per step:
  diffusion by the targets' random walk, the team's negative observations, the scenario's prior),
  with a greedy coordinated assignment of goals by expected targets found per step of travel
  (kernels/belief_search.py): belief mass in view of the goal, plus at frontier cells the mass of
  the unknown area behind them, over path length + `planner.belief_offset`, minus what teammates'
  goals cover. Re-planned every step, since the belief moves every step. Parameters
  `planner.belief_*`.
* `belief_lookahead`: `belief` whose agents re-score their `planner.lookahead_k` goals of largest
  utility by a rollout of `planner.lookahead_steps` steps along each one's path (kernels/lookahead.py):
  the belief mass the agent would see on the way (line of sight on the known map, the belief held
  fixed) joins the goal's gain in the utility. k = 1 or 0 steps is `belief` exactly.
* `oracle_bound` (policies/bounds.py): a privileged bound, not a policy a team could run
  (`privileged = True`): it reads every active target's true position and the true map
  (kernels/oracle.py), pairs agents greedily with targets by true path length and walks them
  there; agents without a target act as `belief` (all of them before beta's spawn).

`Hybrid(policy, cfg)` is the hybrid decision mechanism of docs/rules.md §Planners around any policy: an agent whose
cell occurs `hybrid.repeat_count` times in its last `hybrid.window` positions hands over to the
rescue algorithm until it reaches the rescue goal. `make_policy(..., hybrid=None)` wraps learned
policies by default and planners only on request.

Learned policies: `load_learned(name, path, cfg)` is a `LearnedPolicy` around the actors that
`hmasar_ti.checkpoint.load_trained_actors` reads from a checkpoint; `make_policy(name, cfg, path)`
goes through it for every name that is not a planner. For `hct_goal` it is a `GoalPolicy`
(policies/goal.py): each agent picks one of a few candidate goals, scored by the `belief` planner's
utility plus a learned correction, and walks the shortest path there (docs/goal-policy.md).
"""
from __future__ import annotations

from pathlib import Path

from ..checkpoint import LEARNED_POLICIES, SCRATCH_POLICIES, default_model_path, missing_model_message
from ..config import Config
from .base import POLICIES, Policy, PolicyError, register_policy
from .bounds import OraclePolicy
from .learned import LearnedPolicy, load_learned, logits_function
from .planners import (BeliefLookaheadPolicy, BeliefPolicy, CoordinatedPolicy, FrontierPolicy, Hybrid,
                       RandomPolicy, RescuePolicy, TargetBelief)

__all__ = ["POLICIES", "BeliefLookaheadPolicy", "BeliefPolicy", "CoordinatedPolicy", "FrontierPolicy", "Hybrid",
           "LearnedPolicy", "OraclePolicy", "Policy", "PolicyError", "RandomPolicy", "RescuePolicy", "TargetBelief",
           "load_learned", "logits_function", "make_policy", "policy_checkpoint", "register_policy"]


def make_policy(name: str, cfg: Config, checkpoint: str | Path | None = None, hybrid: bool | None = None):
    """The policy `name`: a registered planner, or a learned one loaded from `checkpoint`.

    hybrid: True / False wrap it (or not) in the hybrid decision mechanism; None wraps learned
    policies only (the paper uses the mechanism around its networks in evaluation)."""
    if name in POLICIES:
        if checkpoint is not None:
            raise PolicyError(f"policy {name!r} is a planner and takes no checkpoint (got {str(checkpoint)!r})")
        policy = POLICIES[name](cfg)
    elif checkpoint is not None:
        path = Path(checkpoint)
        if not path.exists():
            raise PolicyError(f"checkpoint {str(path)!r} for policy {name!r} does not exist")
        policy = load_learned(name, path, cfg)
    else:
        raise PolicyError(f"unknown policy {name!r}; expected a planner ({', '.join(sorted(POLICIES))}), a learned "
                          f"policy with a shipped model ({', '.join(LEARNED_POLICIES + SCRATCH_POLICIES)}) or a "
                          f"learned name with --checkpoint PATH")
    if hybrid is None:
        hybrid = bool(getattr(policy, "learned", False))
    return Hybrid(policy, cfg) if hybrid else policy


def policy_checkpoint(name: str, cfg: Config, checkpoint: str | Path | None = None) -> str | None:
    """What make_policy takes for `name` where the user named no checkpoint: `checkpoint` as given;
    for a learned name without one, its shipped model in models/ for cfg's scenario and team size (a
    PolicyError that says which model is missing where it has none); None for a planner or an
    unknown name (make_policy then says what exists)."""
    if checkpoint is not None or name in POLICIES:
        return None if checkpoint is None else str(checkpoint)
    shipped = default_model_path(name, cfg)
    if shipped.is_file():
        return str(shipped)
    if name in LEARNED_POLICIES + SCRATCH_POLICIES:
        raise PolicyError(missing_model_message(name, cfg))
    return None
