"""Random forests for the quadrotor: Ego-Planner-style generator, presets, file schema."""

from lflh_drake.forests.forest import (
    Forest,
    ForestFileError,
    distance_to_obstacles,
    load_forest,
    random_free_point,
    save_forest,
)
from lflh_drake.forests.generator import (
    FOREST_PRESETS,
    ForestConfig,
    generate_forest,
    preset_config,
    resolve_forest,
)

__all__ = [
    "FOREST_PRESETS",
    "Forest",
    "ForestConfig",
    "ForestFileError",
    "distance_to_obstacles",
    "generate_forest",
    "load_forest",
    "preset_config",
    "random_free_point",
    "resolve_forest",
    "save_forest",
]
