"""hmasar_ti: batched Taichi simulator and trainer for multi-agent search and rescue (HMA-SAR)."""
from .config import Config, ConfigError, load_config
from .maps import MapError, MapSet, generate_maps, load_maps, save_maps, save_ros_map

__all__ = ["Config", "ConfigError", "load_config",
           "MapSet", "MapError", "load_maps", "save_maps", "save_ros_map", "generate_maps"]
