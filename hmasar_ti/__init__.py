"""hmasar_ti: batched Taichi simulator and trainer for multi-agent search and rescue (HMA-SAR)."""
from .config import Config, ConfigError, load_config
from .maps import MapError, MapSet, generate_maps, load_maps, save_maps, save_ros_map

__all__ = ["Config", "ConfigError", "load_config",
           "MapSet", "MapError", "load_maps", "save_maps", "save_ros_map", "generate_maps",
           "SearchEnv", "EnvError"]


def __getattr__(name):
    # the simulator imports Taichi; load it only when it is asked for
    if name in ("SearchEnv", "EnvError"):
        from . import env
        return getattr(env, name)
    raise AttributeError(f"module 'hmasar_ti' has no attribute {name!r}")
