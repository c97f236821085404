"""BARN worlds: loader, validation, cellular-automaton generator and plots."""

from lflh_drake.worlds.barn import (
    StartGoal,
    World,
    WorldFileError,
    WorldSet,
    cell_to_world,
    load_world_set,
    save_world_set,
    world_to_cell,
)
from lflh_drake.worlds.generator import generate_world_set, is_connected

__all__ = [
    "StartGoal",
    "World",
    "WorldFileError",
    "WorldSet",
    "cell_to_world",
    "generate_world_set",
    "is_connected",
    "load_world_set",
    "save_world_set",
    "world_to_cell",
]
