"""Configuration: `configs/default.yaml` is the single source of keys and defaults.

`load_config(path, overrides)` starts from the defaults, merges one or more YAML
files on top, then `dotted.key=value` overrides (values parsed as YAML). Every
key must exist in the defaults and every value must have the default's type and
lie in its range; anything else is a `ConfigError` naming the key and value.
"""
from __future__ import annotations

import copy
import difflib
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterable

import yaml

from .config_ranges import VALIDATORS

REPO_ROOT = Path(__file__).resolve().parent.parent   # the checkout: configs/, models/, runs/ and the scripts
CONFIG_DIR = REPO_ROOT / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"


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


# The algorithm keys are grouped by family: the ones every algorithm reads at algo's top level, then
# algo.ppo (the PPO family's update), algo.imitation (imitate), algo.sac (masac), algo.warm_start and
# algo.goal (hct_goal's update). A config saved with the flat names (a run's config.yaml, a
# checkpoint's config) is read in this layout; an override that uses an old name is an error naming
# the new one. Old name -> new name, both under algo:
_FLAT_ALGO_KEYS = {
    # the PPO family's update (happo, hct, happo_nc, mappo, hct_goal; imitate's critic)
    "clip": "ppo.clip", "gae_lambda": "ppo.gae_lambda", "huber_delta": "ppo.huber_delta",
    "value_clip": "ppo.value_clip", "ppo_epochs": "ppo.epochs", "normalize_advantages": "ppo.normalize_advantages",
    "sequential": "ppo.sequential", "fixed_order": "ppo.fixed_order", "value_norm": "ppo.value_norm",
    "team_reward": "ppo.team_reward",
    # imitation (imitate)
    "teacher": "imitation.teacher", "teacher_decay": "imitation.teacher_decay",
    "teacher_floor": "imitation.teacher_floor", "imitation_target": "imitation.target",
    "imitation_epochs": "imitation.epochs", "imitation_augment": "imitation.augment",
    "imitation_buffer": "imitation.buffer", "probe_envs": "imitation.probe_envs",
    "value_epochs": "imitation.value_epochs",
    # soft actor-critic (masac)
    "buffer_size": "sac.buffer_size", "replay_in_checkpoint": "sac.replay_in_checkpoint",
    "replay_half": "sac.replay_half", "batch_size": "sac.batch_size",
    "updates_per_iteration": "sac.updates_per_iteration", "learning_starts": "sac.learning_starts",
    "tau": "sac.tau", "alpha_lr": "sac.alpha_lr", "init_alpha": "sac.init_alpha",
    "target_entropy_ratio": "sac.target_entropy_ratio", "critic_warmup_steps": "sac.critic_warmup_steps",
    # warm start (every algorithm that takes one)
    "init_from": "warm_start.init_from", "init_team_size": "warm_start.team_size",
    # the goal-level policy's update (hct_goal)
    "critic_warmup_iterations": "goal.critic_warmup_iterations", "prior_kl_coef": "goal.prior_kl_coef",
    "prior_kl_iterations": "goal.prior_kl_iterations", "goal_imitation_iterations": "goal.imitation_iterations",
}
MOVED_KEYS: dict[str, str] = {f"algo.{old}": f"algo.{new}" for old, new in _FLAT_ALGO_KEYS.items()}


def move_renamed(tree: dict, where: str, note: Callable[[str], None] | None = None) -> dict:
    """A copy of `tree` (a config mapping) with every key of MOVED_KEYS under its new name; `note` is
    told which moved. ConfigError where a source sets an old name and its new one to different values."""
    out = copy.deepcopy(tree)
    moved = []
    for old, new in MOVED_KEYS.items():
        parent, _, leaf = old.rpartition(".")
        node = lookup(out, parent, None)
        if not (isinstance(node, dict) and leaf in node):
            continue
        value = node.pop(leaf)
        new_parent, _, new_leaf = new.rpartition(".")
        target = out
        for part in new_parent.split("."):
            if not isinstance(target.get(part, {}), dict):
                raise ConfigError(f"config key {new_parent!r} in {where} must be a mapping of sub-keys, "
                                  f"got {target[part]!r}")
            target = target.setdefault(part, {})
        if new_leaf in target and target[new_leaf] != value:
            raise ConfigError(f"{where} sets {old!r} = {value!r} and its new name {new!r} = {target[new_leaf]!r}; "
                              f"keep {new!r} only")
        target[new_leaf] = value
        moved.append(f"{old} -> {new}")
    if moved and note is not None:
        note(f"{where} uses the flat algorithm keys; read as " + ", ".join(moved))
    return out


def _note(text: str) -> None:
    print(f"hmasar_ti.config: {text}", file=sys.stderr)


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
        tree = move_renamed(drop_retired(_read_yaml(p), str(p)), str(p), _note)
        _merge(cfg, tree, defaults, str(p), defaults)
        sources.append(str(p))
    for text in overrides:
        key, value = parse_override(text)
        if key in MOVED_KEYS:
            raise ConfigError(f"override {text!r}: config key {key!r} is now {MOVED_KEYS[key]!r}")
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
