"""Training algorithms (HCT, its goal-level form hct_goal, and the HAPPO/MAPPO baselines), each a small class behind a registry.

`@register("hct") class HCT: ...` makes `ALGORITHMS["hct"]` the class that `algo.name: hct` selects.
The loss terms they share live in `losses.py` as pure functions.
"""
from __future__ import annotations

from .registry import ALGORITHMS, get_algorithm, load_actors, register  # noqa: F401

# the built-in algorithms register themselves on import
from . import happo, hct_goal, imitate, mappo, masac  # noqa: F401
