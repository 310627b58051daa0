"""Checkpoints: atomic save/load, the config they were trained with, mismatch errors, and the
learned-policy loader that `evaluate.py --policy NAME --checkpoint PATH` goes through.

A checkpoint is one `torch.save`d dict:

    format      "hmasar_ti-checkpoint", version 1
    kind        "train" (full state: resumes a run) or "model" (actor weights only: evaluation, models/)
    algo        the algorithm's registered name (hct, happo, happo_nc, mappo, masac)
    config      the merged config it was trained with (plain dict)
    policy      {"shared": bool, "actors": [state_dict, ...]}: what evaluation needs
    meta        iteration, env_steps, curriculum E, wall time, ...
    algo_state, curriculum, trainer   (kind "train" only)

Files are written to `PATH.tmp` and renamed over PATH (os.replace), so a kill leaves either the
old or the new file, never a broken one.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import torch

from .config import REPO_ROOT, lookup
from .network import NUM_ACTIONS, Actor

FORMAT = "hmasar_ti-checkpoint"
VERSION = 1
MODELS_DIR = REPO_ROOT / "models"
LEARNED_POLICIES = ("hct", "happo", "happo_nc", "mappo", "masac", "imitate")
# the paper's regime (issue 10's second one): each algorithm trained from scratch. Policy `<algo>_scratch` is
# `<algo>`'s network read from models/<algo>_scratch_<scenario>, so both regimes sit side by side in the tables
SCRATCH_SUFFIX = "_scratch"
SCRATCH_POLICIES = tuple(n + SCRATCH_SUFFIX for n in LEARNED_POLICIES if n != "imitate")


def trained_algo(name: str) -> str:
    """The algorithm that trains policy `name` (`hct_scratch` -> `hct`)."""
    return name[:-len(SCRATCH_SUFFIX)] if name in SCRATCH_POLICIES else name

# what a policy must agree on with the environment it is evaluated in
MATCH_KEYS = ("env.num_agents", "env.map_size")


class CheckpointError(ValueError):
    """A checkpoint file is missing, not ours, or does not fit the config it is used with."""


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save({"format": FORMAT, "version": VERSION, **payload}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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
    return ckpt


_get = lookup


def check_compatible(ckpt: dict, cfg: dict, keys=MATCH_KEYS) -> None:
    """Raise CheckpointError naming every key in `keys` where the checkpoint's config and `cfg` differ."""
    trained = ckpt["config"]
    problems = []
    for key in keys:
        a, b = _get(trained, key), _get(cfg, key)
        if a != b:
            what = {"env.num_agents": "agent count", "env.map_size": "observation size (env.map_size)"}.get(key, key)
            problems.append(f"{what}: trained with {key}={a}, asked for {key}={b}")
    if problems:
        raise CheckpointError(f"checkpoint {ckpt.get('path', '?')} does not fit this config: " + "; ".join(problems)
                              + ". Use a checkpoint trained for this setting or change the config to match.")


def export_model(ckpt: dict, path: str | os.PathLike) -> None:
    """Write the evaluation part of a checkpoint (actors, config, meta) to `path`, atomically."""
    save_checkpoint(path, {"kind": "model", "algo": ckpt["algo"], "config": ckpt["config"],
                           "policy": ckpt["policy"], "meta": ckpt.get("meta", {})})


def model_candidates(name: str, cfg: dict, models_dir: Path | None = None) -> list[Path]:
    """Where the shipped model for the config's scenario and team size may lie, in order:
    models/<name>_<scenario>_<N>a/model.pt, and for 2 agents also models/<name>_<scenario>/model.pt."""
    root = MODELS_DIR if models_dir is None else Path(models_dir)
    scenario, agents = _get(cfg, "env.scenario"), int(_get(cfg, "env.num_agents"))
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
    return (f"no shipped model for policy {name!r} in scenario {_get(cfg, 'env.scenario')} with "
            f"{_get(cfg, 'env.num_agents')} agents (looked for {looked}); train one (models/README.md) "
            f"or pass --checkpoint PATH")


# ---------------------------------------------------------------------------- evaluation policy
def actors_from_checkpoint(ckpt: dict) -> tuple[list[Actor], bool]:
    """The trained actor(s) of a checkpoint (on the CPU, eval mode) and whether they are shared."""
    actors = []
    for sd in ckpt["policy"]["actors"]:
        actor = Actor.from_config(ckpt["config"])
        actor.load_state_dict(sd)
        actors.append(actor.eval())
    return actors, bool(ckpt["policy"]["shared"])


def logits_function(actors: list[Actor], shared: bool) -> Callable[[torch.Tensor], torch.Tensor]:
    """obs (E, N, S, S) -> logits (E, N, 4) of the actor(s); moves them to the observation's device."""
    placed = {"device": None}

    def logits(obs: torch.Tensor) -> torch.Tensor:
        E, N = obs.shape[:2]
        with torch.no_grad():
            if placed["device"] != obs.device:   # once, not every step
                for a in actors:
                    a.to(obs.device)
                placed["device"] = obs.device
            if shared:
                return actors[0](obs.flatten(0, 1)).view(E, N, NUM_ACTIONS)       # (E, N, 4)
            return torch.stack([actors[i](obs[:, i]) for i in range(N)], 1)       # (E, N, 4)
    return logits


def load_learned(name: str, path: str | os.PathLike | None, cfg: dict, greedy: bool = False):
    """The evaluation policy of checkpoint `path` (a train or model checkpoint, or a run folder) for `cfg`.

    Returns a `hmasar_ti.policies.LearnedPolicy` (reset(env), act(env) -> (E, N) actions drawn by
    roulette-wheel selection with the counter-based sampler of kernels/sampling.py, so results do not
    depend on the batch size), at cfg.eval.temperature (`greedy`: the arg-max). `path` None takes the
    shipped model `models/<name>_<scenario>/model.pt`.
    Raises CheckpointError when the checkpoint was trained by another algorithm, or for another agent
    count or map size than `cfg` asks for."""
    from .policies import LearnedPolicy  # noqa: PLC0415 - policies imports this module lazily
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
    agents = _get(ckpt["config"], "env.num_agents")
    if not shared and len(actors) != agents:
        raise CheckpointError(f"checkpoint {ckpt['path']} holds {len(actors)} actors for {agents} agents")
    policy = LearnedPolicy(cfg, logits_function(actors, shared), agents, name=name, source=ckpt["path"],
                           greedy=greedy, temperature=float(_get(cfg, "eval.temperature")))
    policy.meta = ckpt.get("meta", {})
    return policy


def _register() -> None:
    """Hook the loader into hmasar_ti.policies (its load_learned calls it)."""
    try:
        from . import policies  # noqa: PLC0415
    except ImportError:
        return
    hook = getattr(policies, "register_learned_loader", None)
    if hook is not None:
        hook(load_learned)


_register()
