"""The registry of training algorithms: `@register("hct") class HCT: ...` makes `ALGORITHMS["hct"]`
the class that `algo.name: hct` selects."""
from __future__ import annotations

from typing import Callable, TypeVar

T = TypeVar("T")

ALGORITHMS: dict[str, type] = {}


def register(name: str) -> Callable[[T], T]:
    """Class decorator: add the class to ALGORITHMS under `name` (names are unique)."""
    def wrap(cls: T) -> T:
        if name in ALGORITHMS and ALGORITHMS[name] is not cls:
            raise ValueError(f"algorithm {name!r} is already registered as {ALGORITHMS[name].__name__}")
        ALGORITHMS[name] = cls  # type: ignore[assignment]
        return cls
    return wrap


def get_algorithm(name: str) -> type:
    """The class registered as `name`, or a KeyError listing the registered names."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise KeyError(f"unknown algorithm {name!r}; registered: {', '.join(sorted(ALGORITHMS)) or 'none'}") from None


def load_actors(actors, saved: list, source: str) -> None:
    """`algo.warm_start.init_from`'s actors: `saved` (state dicts) into `actors`, one each, or one saved actor into all."""
    if len(saved) not in (1, len(actors)):
        raise ValueError(f"algo.warm_start.init_from {source}: it holds {len(saved)} actors; this run has {len(actors)} "
                         f"(a checkpoint with one actor may initialise them all)")
    for i, actor in enumerate(actors):
        actor.load_state_dict(saved[i if len(saved) > 1 else 0])
