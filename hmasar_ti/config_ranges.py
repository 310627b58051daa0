"""The range checks of the config keys beyond their default's type (config.load_config applies them).

Each check takes a value and returns None where it is allowed, else what was expected."""
from __future__ import annotations

import math
import sys
from typing import Any, Callable

MAX_MAP_SIZE = 256      # kernels keep per-agent scratch of H*W cells; larger grids are refused
MAX_AGENTS = 8
MAX_TARGETS = 32
MAX_VIEW_RADIUS = 15


def _int_range(lo: int | None = None, hi: int | None = None) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if isinstance(v, bool) or not isinstance(v, int):
            return "an integer"
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            return f"an integer in [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        return None
    return check


def _float_range(lo: float | None = None, hi: float | None = None, open_lo: bool = False) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return "a number"
        if not math.isfinite(v):          # YAML's .nan / .inf: every comparison below would let a NaN through
            return "a finite number" + (f" >= {lo}" if lo is not None else "") + (f" and <= {hi}" if hi is not None else "")
        if lo is not None and (v < lo or (open_lo and v == lo)):
            return f"a number {'>' if open_lo else '>='} {lo}" + (f" and <= {hi}" if hi is not None else "")
        if hi is not None and v > hi:
            return f"a number <= {hi}" + (f" and {'>' if open_lo else '>='} {lo}" if lo is not None else "")
        return None
    return check


def _choice(*options: str) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return None if v in options else "one of " + ", ".join(options)
    return check


def _device(v: Any) -> str | None:
    # metal is Apple's GPU API: Taichi offers it on macOS only
    options = ("auto", "cpu", "cuda", "vulkan") + (("metal",) if sys.platform == "darwin" else ())
    if v in options:
        return None
    return "one of " + ", ".join(options) + ("" if v != "metal" else " (metal exists on macOS only)")


def _probability(v: Any) -> str | None:
    return _float_range(0.0, 1.0)(v) and "a probability in [0, 1]"


def _view_radius(v: Any) -> str | None:
    values = v if isinstance(v, list) else [v]
    if not values or any(isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= MAX_VIEW_RADIUS for x in values):
        return f"an integer or a non-empty list of integers in [1, {MAX_VIEW_RADIUS}]"
    return None


def _true_only(v: Any) -> str | None:
    return None if v is True else "true (a per-agent known map is not implemented)"


def _string(v: Any) -> str | None:
    return None if isinstance(v, str) and v else "a non-empty string"


# Range checks beyond the type of the default. Keys absent here are checked by type alone.
VALIDATORS: dict[str, Callable[[Any], str | None]] = {
    "device": _device,
    "seed": _int_range(0, 2**32 - 1),
    "env.map_size": _int_range(4, MAX_MAP_SIZE),
    "env.num_agents": _int_range(1, MAX_AGENTS),
    "env.num_targets": _int_range(1, MAX_TARGETS),
    "env.max_steps": _int_range(1, 1_000_000),
    "env.view_radius": _view_radius,
    "env.start_radius": _float_range(0.0),
    "env.collision": _choice("forbid", "reset"),
    "env.scenario": _choice("alpha", "beta"),
    "env.shared_map": _true_only,
    "env.stale_steps": _int_range(1),
    "env.beta_spawn": _probability,
    "env.beta_min_explored": _int_range(0, MAX_TARGETS),
    "env.target_exclusion_radius": _int_range(0, MAX_VIEW_RADIUS),
    "maps.source": _string,
    "robot.profile": _string,
    "robot.cell_size_m": _float_range(0.0, 100.0, open_lo=True),
    "robot.step_period_s": _float_range(0.0, 3600.0, open_lo=True),
    "robot.control_dt_s": _float_range(0.0, 1.0, open_lo=True),
    "reward.repeat_count": _int_range(1),
    "reward.repeat_window": _int_range(1, 64),
    "reward.repeat_sign": _choice("toward", "literal"),
    "algo.name": _string,
    "algo.ppo.clip": _float_range(0.0, 1.0, open_lo=True),
    "algo.gamma": _probability,
    "algo.ppo.gae_lambda": _probability,
    "algo.ppo.huber_delta": _float_range(0.0, open_lo=True),
    "algo.ppo.value_clip": _float_range(0.0, open_lo=True),
    "algo.entropy_coef": _float_range(0.0),
    "algo.finish_bonus": _float_range(0.0),
    "algo.max_grad_norm": _float_range(0.0, open_lo=True),
    "algo.lr": _float_range(0.0, 1.0, open_lo=True),
    "algo.critic_lr": _float_range(0.0, 1.0, open_lo=True),
    "algo.adam_eps": _float_range(0.0, 1.0, open_lo=True),
    "algo.ppo.epochs": _int_range(1, 1000),
    "algo.minibatch_size": _int_range(0),
    "algo.micro_batch": _int_range(0),
    "algo.critic_input": _choice("agent", "team"),
    "algo.batched_act": _choice("auto", "stacked", "loop"),
    "algo.warm_start.init_from": lambda v: None if isinstance(v, str) else "a checkpoint path ('' = none)",
    "algo.warm_start.team_size": _choice("same", "any"),
    "algo.imitation.teacher": _string,
    "algo.imitation.teacher_decay": _int_range(0),
    "algo.imitation.teacher_floor": _probability,
    "algo.imitation.target": _choice("action", "path"),
    "algo.imitation.epochs": _int_range(1, 1000),
    "algo.imitation.augment": _choice("none", "d4"),
    "algo.imitation.buffer": _int_range(0),
    "algo.goal.critic_warmup_iterations": _int_range(0),
    "algo.goal.prior_kl_coef": _float_range(0.0),
    "algo.goal.prior_kl_iterations": _int_range(0),
    "algo.goal.imitation_iterations": _int_range(0),
    "goal.candidates": _int_range(1, 16),
    "goal.separation": _int_range(0, MAX_MAP_SIZE),
    "goal.temperature": _float_range(0.0, open_lo=True),
    "goal.hidden": _int_range(1, 4096),
    "goal.heads": _int_range(1, 64),
    "algo.imitation.probe_envs": _int_range(0),
    "algo.imitation.value_epochs": _int_range(0, 1000),
    "curriculum.window": _int_range(0),
    "curriculum.e_start": _int_range(0, 1_000_000),
    "train.precision": _choice("auto", "bf16", "fp32"),
    "algo.rollout_steps": _int_range(1),
    "network.conv_channels": lambda v: None if (
        isinstance(v, list) and len(v) == 3
        and all(isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= 1024 for x in v)) else (
        "a list of 3 integers in [1, 1024] (channels of the 3x3, 2x2 and 5x5 convolutions)"),
    "network.channel_hidden": _int_range(1, 4096),
    "network.token_hidden": _int_range(1, 4096),
    "network.head_hidden": _int_range(1, 4096),
    "network.mixer_blocks": _int_range(1, 16),
    "curriculum.e_min": _int_range(1, 1_000_000),
    "curriculum.e_max": _int_range(1, 1_000_000),
    "curriculum.patience": _int_range(1),
    "train.name": lambda v: _string(v) or (
        None if "/" not in v and "\\" not in v and v not in (".", "..") else "a folder name without / or \\"),
    "train.total_steps": _int_range(1),
    "train.max_wall_s": _float_range(0.0),
    "train.num_envs": _int_range(1, 1_000_000),
    "train.seed": _int_range(0, 2**32 - 1),
    "train.log_every": _int_range(1),
    "train.checkpoint_every": _int_range(1),
    "algo.sac.buffer_size": _int_range(1),
    "algo.sac.batch_size": _int_range(1),
    "algo.sac.updates_per_iteration": _int_range(0),
    "algo.sac.learning_starts": _int_range(0),
    "algo.sac.tau": _float_range(0.0, 1.0, open_lo=True),
    "algo.sac.alpha_lr": _float_range(0.0, 1.0),
    "algo.sac.init_alpha": _float_range(0.0, open_lo=True),
    "algo.sac.target_entropy_ratio": _float_range(0.0, 1.0),
    "algo.sac.critic_warmup_steps": _int_range(0),
    "train.torch_threads": _int_range(0, 1024),
    "train.plot_every": _int_range(1),
    "eval.maps": _string,
    "eval.fallback_maps": lambda v: None if isinstance(v, str) else "a map source string ('' = no fall-back)",
    "eval.episodes": _int_range(1, 10_000_000),
    "eval.scenarios": lambda v: None if (
        (v if isinstance(v, list) else [v]) and all(x in ("alpha", "beta") for x in (v if isinstance(v, list) else [v]))
        and len(set(v if isinstance(v, list) else [v])) == len(v if isinstance(v, list) else [v])) else (
        "alpha, beta or a list of distinct ones such as [alpha, beta]"),
    "eval.agents": lambda v: None if (
        (v if isinstance(v, list) else [v])
        and all(isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= MAX_AGENTS
                for x in (v if isinstance(v, list) else [v]))
        and len(set(v if isinstance(v, list) else [v])) == len(v if isinstance(v, list) else [v])) else (
        f"an agent count in [1, {MAX_AGENTS}] or a list of distinct ones such as [2, 3, 4, 5]"),
    "eval.max_steps": _int_range(1, 1_000_000),
    "eval.seed": _int_range(0, 2**32 - 1),
    "eval.num_envs": _int_range(1, 1_000_000),
    "eval.temperature": _float_range(0.0, 100.0),
    "hybrid.repeat_count": _int_range(1, 64),
    "hybrid.window": _int_range(1, 64),
    "planner.rescue_replan": _choice("others", "any"),
    "planner.gain_radius": _int_range(0, MAX_VIEW_RADIUS),
    "planner.stale_weight": _float_range(0.0, 1000.0),
    "planner.distance_cost": _float_range(0.0, 1000.0),
    "planner.hysteresis": _float_range(0.0, 1000.0),
    "planner.stale_distance_cost": _float_range(0.0, 1000.0),
    "planner.rank_cost": _float_range(0.0, 1000.0),
    "planner.belief_radius": _int_range(0, MAX_VIEW_RADIUS),
    "planner.belief_offset": _int_range(1, 10_000),
    "planner.belief_unknown_weight": _float_range(0.0, 10.0),
    "planner.belief_explore": _float_range(0.0, 0.1),
    "planner.belief_hysteresis": _float_range(0.0, 1.0),
    "planner.belief_rank_cost": _float_range(0.0, 1.0),
    "planner.lookahead_k": _int_range(1, 8),
    "planner.lookahead_steps": _int_range(0, 10_000),
    **{f"ros.{key}": _float_range(0.0, open_lo=True)
       for key in ("control_hz", "reach_tolerance_m", "master_timeout_s", "map_timeout_s", "odom_timeout_s",
                   "startup_timeout_s", "command_timeout_s", "trajectory_hz")},
    "ros.late_wait_s": _float_range(0.0),
    "ros.wheel_ramp": _choice("gazebo", "profile", "none"),
    "ros.torch_threads": _int_range(0, 1024),
}
