"""What both adapters share: the config and map set they are built from, and the observation's bounds."""
from __future__ import annotations

import os

from ..config import Config, load_config, resolve_path
from ..maps import load_maps

# docs/rules.md §Observation: every observation value lies in [-6.5, 5.5]: own marks -4.5/-5.5/-6.5, tau in [0, 0.3],
# unknown 0.5, wall 1.0, a teammate 5.5
OBS_LOW, OBS_HIGH = -6.5, 5.5


def _existing(path: str) -> str:
    return str(resolve_path(path))


def build_config(config, overrides=()) -> Config:
    """A Config as given, or load_config(config file, overrides)."""
    if isinstance(overrides, str):
        raise TypeError(f"overrides must be a sequence of 'dotted.key=value' strings, got the string {overrides!r}")
    if isinstance(config, Config):
        if overrides:
            raise TypeError(f"overrides {list(overrides)!r} go with a config file; a Config object is used as it is")
        return config
    if config is not None:
        config = _existing(os.fspath(config))
    return load_config(config, list(overrides))


def build_maps(cfg: Config, maps):
    """`maps`: a map set (anything with .walls), a load_maps source string, or None for cfg.maps.source."""
    if maps is None:
        maps = cfg.maps.source
    if isinstance(maps, (str, os.PathLike)):
        src = os.fspath(maps)
        if not src.startswith("generated:"):
            path = src.split(":")[0]
            src = _existing(path) + src[len(path):]
        return load_maps(src, cfg.env.map_size, cfg.maps.largest_region)
    if not hasattr(maps, "walls"):
        raise TypeError(f"maps must be a map set (with .walls), a load_maps source string or None, "
                        f"got {type(maps).__name__}")
    return maps
