"""Configuration: `configs/default.yaml` is the single source of keys and defaults.

`load_config(path, overrides)` starts from the defaults, merges one or more YAML
files on top, then `dotted.key=value` overrides (values parsed as YAML). Every
key must exist in the defaults and every value must have the default's type and
lie in its range; anything else is a `ConfigError` naming the key and value.
"""
from __future__ import annotations

import copy
import difflib
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterable

import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent   # the checkout: configs/, models/, runs/ and the scripts
CONFIG_DIR = REPO_ROOT / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"

MAX_MAP_SIZE = 256      # kernels keep per-agent scratch of H*W cells; larger grids are refused
MAX_AGENTS = 8
MAX_TARGETS = 32
MAX_VIEW_RADIUS = 15


class ConfigError(ValueError):
    """A config file, key or value is not what the defaults allow."""


class Config(dict):
    """A nested dict whose keys also read as attributes (`cfg.env.num_agents`)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(f"config has no key {name!r}") from exc

    def get_path(self, dotted: str) -> Any:
        return lookup(self, dotted)

    def to_dict(self) -> dict:
        return _plain(self)


_REQUIRED = object()


def lookup(tree: dict, dotted: str, default: Any = _REQUIRED) -> Any:
    """tree["a"]["b"]["c"] for "a.b.c". A missing key raises KeyError unless a default is given."""
    node: Any = tree
    for part in dotted.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif default is _REQUIRED:
            raise KeyError(dotted)
        else:
            return default
    return node


def resolve_path(path: str | os.PathLike) -> Path:
    """A relative path as given where it exists from the working directory, else from the repo root
    where it exists there; otherwise as given (so that the error that follows names it)."""
    path = Path(path).expanduser()
    if path.is_absolute() or path.exists():
        return path
    rooted = REPO_ROOT / path
    return rooted if rooted.exists() else path


def _plain(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _plain(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_plain(v) for v in node]
    return node


def as_config(node: Any) -> Any:
    """A plain nested dict (a checkpoint's config) as a Config whose dicts read by attribute."""
    if isinstance(node, dict):
        return Config({k: as_config(v) for k, v in node.items()})
    if isinstance(node, list):
        return [as_config(v) for v in node]
    return node


# ---------------------------------------------------------------- validators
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
    "algo.clip": _float_range(0.0, 1.0, open_lo=True),
    "algo.gamma": _probability,
    "algo.gae_lambda": _probability,
    "algo.huber_delta": _float_range(0.0, open_lo=True),
    "algo.value_clip": _float_range(0.0, open_lo=True),
    "algo.entropy_coef": _float_range(0.0),
    "algo.finish_bonus": _float_range(0.0),
    "algo.max_grad_norm": _float_range(0.0, open_lo=True),
    "algo.lr": _float_range(0.0, 1.0, open_lo=True),
    "algo.critic_lr": _float_range(0.0, 1.0, open_lo=True),
    "algo.adam_eps": _float_range(0.0, 1.0, open_lo=True),
    "algo.ppo_epochs": _int_range(1, 1000),
    "algo.minibatch_size": _int_range(0),
    "algo.micro_batch": _int_range(0),
    "algo.critic_input": _choice("agent", "team"),
    "algo.batched_act": _choice("auto", "stacked", "loop"),
    "algo.init_from": lambda v: None if isinstance(v, str) else "a checkpoint path ('' = none)",
    "algo.init_team_size": _choice("same", "any"),
    "algo.teacher": _string,
    "algo.teacher_decay": _int_range(0),
    "algo.teacher_floor": _probability,
    "algo.imitation_target": _choice("action", "path"),
    "algo.imitation_epochs": _int_range(1, 1000),
    "algo.imitation_augment": _choice("none", "d4"),
    "algo.imitation_buffer": _int_range(0),
    "algo.critic_warmup_iterations": _int_range(0),
    "algo.prior_kl_coef": _float_range(0.0),
    "algo.prior_kl_iterations": _int_range(0),
    "algo.goal_imitation_iterations": _int_range(0),
    "goal.candidates": _int_range(1, 16),
    "goal.separation": _int_range(0, MAX_MAP_SIZE),
    "goal.temperature": _float_range(0.0, open_lo=True),
    "goal.hidden": _int_range(1, 4096),
    "goal.heads": _int_range(1, 64),
    "algo.probe_envs": _int_range(0),
    "algo.value_epochs": _int_range(0, 1000),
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
    "algo.buffer_size": _int_range(1),
    "algo.batch_size": _int_range(1),
    "algo.updates_per_iteration": _int_range(0),
    "algo.learning_starts": _int_range(0),
    "algo.tau": _float_range(0.0, 1.0, open_lo=True),
    "algo.alpha_lr": _float_range(0.0, 1.0),
    "algo.init_alpha": _float_range(0.0, open_lo=True),
    "algo.target_entropy_ratio": _float_range(0.0, 1.0),
    "algo.critic_warmup_steps": _int_range(0),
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


# Keys that no longer exist. A source may still hold one at a value that had no effect (a run's
# config.yaml or a checkpoint's config from before): it is dropped. Any other value is an error that
# names what replaced the key. (no_effect(value, source tree), what to use instead)
_RETIRED_NOTE = ("kickstarting, a term toward the teacher planner in every actor's loss, was retired: no shipped "
                 "model used it (git log -S kickstart_coef finds it)")
RETIRED_KEYS: dict[str, tuple[Callable[[Any, dict], bool], str]] = {
    "algo.num_minibatches": (lambda v, tree: v == 1 or (lookup(tree, "algo.minibatch_size", 0) or 0) > 0,
                             "it was folded into algo.minibatch_size: set algo.minibatch_size to the samples of "
                             "one gradient step (algo.rollout_steps x train.num_envs / num_minibatches, rounded up), "
                             "0 = the whole rollout at once"),
    "algo.kickstart_coef": (lambda v, tree: v == 0, _RETIRED_NOTE),
    "algo.kickstart_decay": (lambda v, tree: True, _RETIRED_NOTE),
}


def drop_retired(tree: dict, where: str) -> dict:
    """A copy of `tree` (a config mapping) without the retired keys that hold a value of no effect;
    ConfigError naming the replacement for one that holds any other."""
    out = copy.deepcopy(tree)
    for key, (no_effect, instead) in RETIRED_KEYS.items():
        parent, _, leaf = key.rpartition(".")
        node = lookup(out, parent, None)
        if isinstance(node, dict) and leaf in node:
            if not no_effect(node[leaf], out):
                raise ConfigError(f"config key {key!r} = {node[leaf]!r} in {where} no longer exists: {instead}")
            del node[leaf]
    return out


# ---------------------------------------------------------------- loading
def _read_yaml(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of keys, got {type(data).__name__}")
    return data


def _all_keys(node: dict, prefix: str = "") -> list[str]:
    keys = []
    for k, v in node.items():
        full = f"{prefix}{k}"
        keys.append(full)
        if isinstance(v, dict):
            keys.extend(_all_keys(v, full + "."))
    return keys


def _unknown_key(key: str, defaults: dict, where: str) -> ConfigError:
    near = difflib.get_close_matches(key, _all_keys(defaults), n=1, cutoff=0.0)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return ConfigError(f"unknown config key {key!r} in {where}{hint}")


def _type_ok(default: Any, value: Any) -> bool:
    if default is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, list):
        # list keys also take a scalar of the element type (e.g. view_radius: 4, agents: 2)
        return True
    return isinstance(value, type(default))


def _merge(base: dict, update: dict, defaults: dict, where: str, root: dict, prefix: str = "") -> None:
    for key, value in update.items():
        full = f"{prefix}{key}"
        if key not in defaults:
            raise _unknown_key(full, root, where)
        default = defaults[key]
        if isinstance(default, dict):
            if not isinstance(value, dict):
                raise ConfigError(f"config key {full!r} in {where} must be a mapping of sub-keys, got {value!r}")
            _merge(base[key], value, default, where, root, full + ".")
            continue
        if not _type_ok(default, value):
            raise ConfigError(
                f"config key {full!r} in {where} has value {value!r} of type {type(value).__name__}; "
                f"expected {type(default).__name__} like the default {default!r}")
        base[key] = float(value) if isinstance(default, float) else value


def _validate(cfg: dict, where: str) -> None:
    for key, check in VALIDATORS.items():
        try:
            value = Config.get_path(cfg, key)  # type: ignore[arg-type]
        except KeyError:
            continue
        problem = check(value)
        if problem:
            raise ConfigError(f"config key {key!r} has value {value!r} ({where}); expected {problem}")


def parse_override(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"override {text!r} has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"override {text!r}: value is not valid YAML: {exc}") from exc
    return key, value


def _nest(key: str, value: Any) -> dict:
    out: dict = {}
    node = out
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return out


def load_config(path: str | os.PathLike | Iterable[str | os.PathLike] | None = None,
                overrides: Iterable[str] = ()) -> Config:
    """Defaults, then each YAML file in `path` (one path or a list), then overrides."""
    defaults = _read_yaml(DEFAULT_CONFIG)
    cfg = copy.deepcopy(defaults)
    paths: list = [] if path is None else ([path] if isinstance(path, (str, os.PathLike)) else list(path))
    sources = []
    for p in paths:
        p = Path(p)
        if p.resolve() == DEFAULT_CONFIG.resolve():
            continue
        _merge(cfg, drop_retired(_read_yaml(p), str(p)), defaults, str(p), defaults)
        sources.append(str(p))
    for text in overrides:
        key, value = parse_override(text)
        if key in RETIRED_KEYS:
            raise ConfigError(f"override {text!r}: config key {key!r} no longer exists: {RETIRED_KEYS[key][1]}")
        _merge(cfg, _nest(key, value), defaults, f"override {text!r}", defaults)
        sources.append(text)
    _validate(cfg, "after merging " + (", ".join(sources) if sources else "defaults"))
    return as_config(cfg)


def save_config(cfg: dict, path: str | os.PathLike) -> None:
    """Write the merged config atomically (write, then rename)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(yaml.safe_dump(_plain(cfg), sort_keys=False))
    os.replace(tmp, path)
