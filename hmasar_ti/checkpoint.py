"""Checkpoint files: atomic save and load, the trained actors with their metadata, and the checks that
a checkpoint fits the config it is used with (evaluation, a warm start, a resume).

A checkpoint is one `torch.save`d dict:

    format      "hmasar_ti-checkpoint", version 1
    kind        "train" (full state: resumes a run) or "model" (actor weights only: evaluation, models/)
    algo        the algorithm's registered name (hct, happo, happo_nc, mappo, masac)
    config      the merged config it was trained with (plain dict)
    policy      {"shared": bool, "actors": [state_dict, ...]}: what evaluation needs
    meta        iteration, env_steps, curriculum E, wall time, ...
    algo_state, curriculum, trainer   (kind "train" only)

Files are written through hmasar_ti/atomic.py (a temporary file beside the target, fsync'd, then
renamed over it), so a kill leaves either the old or the new file, never a broken one.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from .atomic import atomic_write
from .config import REPO_ROOT, drop_retired, load_config, lookup, move_renamed
from .network import Actor, GoalActor

FORMAT = "hmasar_ti-checkpoint"
VERSION = 1
MODELS_DIR = REPO_ROOT / "models"
LEARNED_POLICIES = ("hct", "happo", "happo_nc", "mappo", "masac", "imitate", "hct_goal")
# algorithms whose actors choose goals among candidates (network.GoalActor), not moves from the observation
GOAL_ALGOS = ("hct_goal",)
# the paper's regime: each algorithm trained from scratch. Policy `<algo>_scratch` is `<algo>`'s network
# read from models/<algo>_scratch_<scenario>, so both regimes sit side by side in the tables
SCRATCH_SUFFIX = "_scratch"
SCRATCH_POLICIES = tuple(n + SCRATCH_SUFFIX for n in LEARNED_POLICIES if n not in ("imitate",) + GOAL_ALGOS)


def trained_algo(name: str) -> str:
    """The algorithm that trains policy `name` (`hct_scratch` -> `hct`)."""
    return name[:-len(SCRATCH_SUFFIX)] if name in SCRATCH_POLICIES else name

# what a policy must agree on with the environment it is evaluated in
MATCH_KEYS = ("env.num_agents", "env.map_size")
# the config sections a resumed run must share with the run that wrote its last.pt
RESUME_SECTIONS = ("algo", "env", "network", "curriculum", "goal", "planner")


class CheckpointError(ValueError):
    """A checkpoint file is missing, not ours, or does not fit the config it is used with."""


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(f) -> None:
        torch.save({"format": FORMAT, "version": VERSION, **payload}, f)
        f.flush()
        os.fsync(f.fileno())   # a resume state must survive a power cut, not only a kill
    atomic_write(path, write)


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict:
    path = Path(path)
    if path.is_dir():
        for name in ("model.pt", "last.pt"):
            if (path / name).is_file():
                path = path / name
                break
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds on a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {exc})") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a hmasar_ti checkpoint")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {ckpt.get('version')}, this code reads {VERSION}")
    ckpt["path"] = str(path)
    if isinstance(ckpt.get("config"), dict):
        ckpt["config"] = move_renamed(ckpt["config"], str(path))   # a config saved with the flat algo keys
    return ckpt


def export_model(ckpt: dict, path: str | os.PathLike) -> None:
    """Write the evaluation part of a checkpoint (actors, config, meta) to `path`, atomically."""
    save_checkpoint(path, {"kind": "model", "algo": ckpt["algo"], "config": ckpt["config"],
                           "policy": ckpt["policy"], "meta": ckpt.get("meta", {})})


def model_candidates(name: str, cfg: dict, models_dir: Path | None = None) -> list[Path]:
    """Where the shipped model for the config's scenario and team size may lie, in order:
    models/<name>_<scenario>_<N>a/model.pt, and for 2 agents also models/<name>_<scenario>/model.pt."""
    root = MODELS_DIR if models_dir is None else Path(models_dir)
    scenario, agents = lookup(cfg, "env.scenario"), int(lookup(cfg, "env.num_agents"))
    out = [root / f"{name}_{scenario}_{agents}a" / "model.pt"]
    if agents == 2:
        out.append(root / f"{name}_{scenario}" / "model.pt")
    return out


def default_model_path(name: str, cfg: dict, models_dir: Path | None = None) -> Path:
    """The shipped model for the config's scenario and team size: the first of `model_candidates`
    that exists, or the first candidate (which does not) when none does."""
    candidates = model_candidates(name, cfg, models_dir)
    return next((p for p in candidates if p.is_file()), candidates[0])


def missing_model_message(name: str, cfg: dict, models_dir: Path | None = None) -> str:
    looked = " or ".join(str(p.relative_to(p.parents[2])) if len(p.parents) > 2 else str(p)
                         for p in model_candidates(name, cfg, models_dir))
    return (f"no shipped model for policy {name!r} in scenario {lookup(cfg, 'env.scenario')} with "
            f"{lookup(cfg, 'env.num_agents')} agents (looked for {looked}); train one (models/README.md) "
            f"or pass --checkpoint PATH")


# ---------------------------------------------------------------------------- trained actors
def actors_from_checkpoint(ckpt: dict) -> tuple[list[Actor], bool]:
    """The trained actor(s) of a checkpoint (on the CPU, eval mode) and whether they are shared."""
    actors = []
    cls = GoalActor if ckpt["algo"] in GOAL_ALGOS else Actor
    for sd in ckpt["policy"]["actors"]:
        actor = cls.from_config(ckpt["config"])
        actor.load_state_dict(sd)
        actors.append(actor.eval())
    return actors, bool(ckpt["policy"]["shared"])


@dataclass
class TrainedActors:
    """The actors of a checkpoint, ready for evaluation: one per agent, or one `shared` by all
    `num_agents` agents it was trained for; `path` is the file they came from, `meta` its meta, `config`
    the config it was trained with."""
    actors: list[Actor]
    shared: bool
    num_agents: int
    path: str
    meta: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)


def load_trained_actors(name: str, path: str | os.PathLike | None, cfg: dict) -> TrainedActors:
    """The actors that policy `name` takes from checkpoint `path` (a train or model checkpoint, or a run
    folder) for `cfg`; `path` None takes the shipped model `models/<name>_<scenario>/model.pt`.
    Raises CheckpointError when the checkpoint was trained by another algorithm, or for another agent
    count or map size than `cfg` asks for."""
    if path is None:
        path = default_model_path(name, cfg)
        if not path.is_file():
            raise CheckpointError(f"{missing_model_message(name, cfg)} (e.g. `python train.py --config "
                                  f"configs/{trained_algo(name)}.yaml`, then --checkpoint runs/<name>/last.pt)")
    ckpt = load_checkpoint(path)
    if ckpt["algo"] != trained_algo(name):
        raise CheckpointError(f"checkpoint {ckpt['path']} was trained with algo {ckpt['algo']!r}, "
                              f"not {trained_algo(name)!r}; pass --policy {ckpt['algo']}")
    check_compatible(ckpt, cfg)
    actors, shared = actors_from_checkpoint(ckpt)
    agents = lookup(ckpt["config"], "env.num_agents")
    if not shared and len(actors) != agents:
        raise CheckpointError(f"checkpoint {ckpt['path']} holds {len(actors)} actors for {agents} agents")
    return TrainedActors(actors, shared, agents, ckpt["path"], ckpt.get("meta", {}), ckpt["config"])


# ---------------------------------------------------------------------------- fit to a config
def check_compatible(ckpt: dict, cfg: dict, keys=MATCH_KEYS) -> None:
    """Raise CheckpointError naming every key in `keys` where the checkpoint's config and `cfg` differ."""
    trained = ckpt["config"]
    problems = []
    for key in keys:
        a, b = lookup(trained, key), lookup(cfg, key)
        if a != b:
            what = {"env.num_agents": "agent count", "env.map_size": "observation size (env.map_size)"}.get(key, key)
            problems.append(f"{what}: trained with {key}={a}, asked for {key}={b}")
    if problems:
        raise CheckpointError(f"checkpoint {ckpt.get('path', '?')} does not fit this config: " + "; ".join(problems)
                              + ". Use a checkpoint trained for this setting or change the config to match.")


def warm_start_state(ckpt: dict, cfg: dict) -> dict:
    """What `algo.warm_start.init_from` takes from checkpoint `ckpt` into a run of config `cfg` (plain dict): its
    algo_state, or {"actors": [...]} of a model checkpoint. Raises CheckpointError when it was trained
    for another agent count, map size or network; `algo.warm_start.team_size: any` accepts another agent
    count from a checkpoint with one shared actor."""
    trained = ckpt["config"]
    # the observation (docs/rules.md §Observation) and the team critic's input have the same shape for every team size, so
    # a deliberate transfer (algo.warm_start.team_size: any) may start N agents from one shared actor
    other_size = lookup(cfg, "algo.warm_start.team_size", None) == "any"
    keys = ("env.map_size", "network") if other_size else ("env.num_agents", "env.map_size", "network")
    problems = [f"{key}: checkpoint {lookup(trained, key, None)!r}, this run {lookup(cfg, key, None)!r}"
                for key in keys if lookup(trained, key, None) != lookup(cfg, key, None)]
    if problems:
        raise CheckpointError(f"algo.warm_start.init_from {ckpt['path']} does not fit this run: " + "; ".join(problems)
                              + (" (algo.warm_start.team_size=any starts another team size from a shared actor)"
                                 if any(p.startswith("env.num_agents") for p in problems) else ""))
    state = ckpt.get("algo_state") or {"actors": ckpt["policy"]["actors"]}
    same_size = lookup(trained, "env.num_agents", None) == lookup(cfg, "env.num_agents", None)
    if not same_size and len(state["actors"]) != 1:
        raise CheckpointError(f"algo.warm_start.init_from {ckpt['path']}: algo.warm_start.team_size=any starts "
                              f"{lookup(cfg, 'env.num_agents', None)} agents from one shared actor, and this "
                              f"checkpoint holds {len(state['actors'])} (one per agent of its team)")
    return state


def _flat(section: dict, prefix: str = "") -> dict:
    """{"ppo.clip": 0.2, ...} of a config section with sub-sections."""
    out = {}
    for k, v in section.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_resumable(ckpt: dict, cfg: dict, run_dir: str | os.PathLike, world_size: int) -> None:
    """Raise ValueError unless `ckpt` (a run's last.pt) can resume the run in `run_dir` with config `cfg`
    (plain dict) in `world_size` processes: a train checkpoint, the same algo, env, network and
    curriculum sections, the same world size."""
    if ckpt["kind"] != "train":
        raise ValueError(f"{ckpt['path']} is a {ckpt['kind']} checkpoint; --resume needs a run's last.pt")
    saved = drop_retired(ckpt["config"], ckpt["path"])
    defaults = load_config(None).to_dict()
    for key in RESUME_SECTIONS:
        # a key added to configs/default.yaml after the run started is no difference while it keeps its
        # default (the code's behaviour before the key existed); any other change is
        section = _flat(saved.get(key, {}))   # a section added since keeps its defaults
        mine, default = _flat(cfg[key]), _flat(defaults[key])
        changed = [k for k in set(section) | set(mine) if section.get(k, default.get(k)) != mine.get(k)]
        if changed:
            raise ValueError(f"cannot resume {run_dir}: its config section {key!r} differs from this one "
                             f"in {', '.join(f'{key}.{k}' for k in sorted(changed))}")
    saved_world = int(ckpt["trainer"].get("world_size", 1))
    if saved_world != world_size:
        raise ValueError(f"cannot resume {run_dir}: it was trained with world_size {saved_world} "
                         f"({'a plain python train.py' if saved_world == 1 else f'torchrun --nproc_per_node {saved_world}'}), "
                         f"this run has world_size {world_size}")
