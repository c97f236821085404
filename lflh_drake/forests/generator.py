"""Seedable random forests after Ego-Planner's simulator map
(``map_generator/random_forest_sensing.cpp``, ``RandomMapGenerateCylinder``).

What is kept from Ego-Planner: the map spans ``[-size_x/2, size_x/2] x [-size_y/2,
size_y/2]``; pillar centres are uniform with at least ``min_distance`` between centres
(rejection sampling, first come first kept); a pillar's width is w ~ U(lower_rad,
upper_rad) times an inflation U(0.5, 1.5), so its radius is w * inf / 2; its top is
U(lower_hei, upper_hei) and it starts below the ground (Ego-Planner fills 30 cells of
0.1 m below z = 0); rings are ellipses in a vertical plane, horizontal semi-axis
U(radius_l, radius_h), vertical semi-axis U(radius_l, 1.2), centre height U(z_l, z_h),
yawed by theta ~ U(-theta, theta) about z (theta = 0: the ring faces along x, so its
horizontal semi-axis points along y, stored as yaw = theta + pi/2); rings are not spaced.

What differs, and why:

- Ego-Planner draws point clouds at 0.1 m resolution; here pillars are exact cylinders
  with one height each, and rings are tubes of radius ``ring_tube_radius`` = 0.05 m
  (a ring one 0.1 m voxel thick, as its point cloud fills the map) so that the depth
  camera and the collision check see the same solid geometry.
- Ego-Planner keeps centres 2 m from the start; here the whole obstacle (pillar surface,
  ring footprint and tube) stays ``start_clearance`` = 2 m away horizontally, so the
  start is clear for the body. Its fixed extra clear disc around (19, 0) and its cap of
  ``10 * size_x`` pillars are not reproduced (the presets give the counts outright).
- Rejection is bounded (``max_attempts_per_pillar``): a spacing that leaves no room gives
  fewer pillars with a warning, and the settings record how many were placed.
- Positions are not snapped to the 0.1 m grid.

Pillars and rings draw from independent streams of the seed, so a change in one does
not move the other.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lflh_drake.forests.forest import Forest, load_forest

GENERATOR_NAME = "Ego-Planner random_forest_sensing (RandomMapGenerateCylinder), analytic"


@dataclass(frozen=True)
class ForestConfig:
    """Parameters of the generator (Ego-Planner's ROS parameter in brackets); m, rad.

    - ``size``: (x, y, z) extent [map/x_size, y_size, z_size]; x and y centred on 0.
    - ``pillars``, ``rings``: counts [map/obs_num, map/circle_num].
    - ``min_distance``: least distance between pillar centres [min_distance].
    - ``pillar_width``: range of the width w [ObstacleShape/lower_rad, upper_rad].
    - ``pillar_inflation``: range of the factor on w (Ego-Planner: 0.5 to 1.5).
    - ``pillar_height``: range of a pillar's top [ObstacleShape/lower_hei, upper_hei].
    - ``pillar_base_z``: bottom of every pillar, below the ground.
    - ``ring_horizontal_semi_axis``: [ObstacleShape/radius_l, radius_h].
    - ``ring_vertical_semi_axis``: [ObstacleShape/radius_l, 1.2 (hard-coded)].
    - ``ring_height``: range of a ring centre's z [ObstacleShape/z_l, z_h].
    - ``ring_max_yaw``: rings are yawed by U(-ring_max_yaw, ring_max_yaw) [theta].
    - ``ring_tube_radius``: radius of the ring's tube (its thickness / 2).
    - ``start_xy``, ``start_z``: the start point [init_state_x, init_state_y]; z is
      Ego-Planner's flight height of 1 m.
    - ``start_clearance``: no obstacle within this horizontal distance of the start.
    - ``max_attempts_per_pillar``: rejection sampling stops after this many draws per
      requested pillar (rings likewise).
    """

    size: tuple[float, float, float]
    pillars: int
    rings: int
    min_distance: float = 1.0
    pillar_width: tuple[float, float] = (0.5, 0.8)
    pillar_inflation: tuple[float, float] = (0.5, 1.5)
    pillar_height: tuple[float, float] = (0.0, 3.0)
    pillar_base_z: float = -3.0
    ring_horizontal_semi_axis: tuple[float, float] = (0.8, 1.0)
    ring_vertical_semi_axis: tuple[float, float] = (0.8, 1.2)
    ring_height: tuple[float, float] = (0.7, 0.8)
    ring_max_yaw: float = 0.5
    ring_tube_radius: float = 0.05
    start_xy: tuple[float, float] = (0.0, 0.0)
    start_z: float = 1.0
    start_clearance: float = 2.0
    max_attempts_per_pillar: int = 100

    def __post_init__(self) -> None:
        for name in (
            "size",
            "pillar_width",
            "pillar_inflation",
            "pillar_height",
            "ring_horizontal_semi_axis",
            "ring_vertical_semi_axis",
            "ring_height",
            "start_xy",
        ):
            value = tuple(float(v) for v in getattr(self, name))
            object.__setattr__(self, name, value)
        if len(self.size) != 3 or min(self.size) <= 0.0:
            raise ValueError(f"ForestConfig.size: expected (x, y, z) > 0 m, got {self.size}")
        for name in (
            "pillar_width",
            "pillar_inflation",
            "pillar_height",
            "ring_horizontal_semi_axis",
            "ring_vertical_semi_axis",
            "ring_height",
        ):
            low, high = getattr(self, name)
            if not 0.0 <= low <= high:
                raise ValueError(
                    f"ForestConfig.{name}: expected a range (low, high) with 0 <= low <= high, "
                    f"got {(low, high)}"
                )
        if self.pillar_width[0] * self.pillar_inflation[0] <= 0.0:
            raise ValueError("ForestConfig.pillar_width, pillar_inflation: radii must be > 0")
        if min(self.ring_horizontal_semi_axis[0], self.ring_vertical_semi_axis[0]) <= 0.0:
            raise ValueError("ForestConfig ring semi-axes must be > 0")
        if self.pillar_base_z >= 0.0:
            raise ValueError(
                f"ForestConfig.pillar_base_z: expected below the ground (< 0), "
                f"got {self.pillar_base_z}"
            )
        for name in ("pillars", "rings", "max_attempts_per_pillar"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 0:
                raise ValueError(f"ForestConfig.{name}: expected an integer >= 0")
        for name in ("min_distance", "ring_max_yaw", "start_clearance"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"ForestConfig.{name}: expected >= 0, got {getattr(self, name)}")
        if self.ring_tube_radius <= 0.0:
            raise ValueError("ForestConfig.ring_tube_radius: expected > 0")
        half_x, half_y = self.size[0] / 2.0, self.size[1] / 2.0
        if abs(self.start_xy[0]) > half_x or abs(self.start_xy[1]) > half_y:
            raise ValueError(f"ForestConfig.start_xy {self.start_xy} lies outside the map")
        if not 0.0 < self.start_z < self.size[2]:
            raise ValueError(f"ForestConfig.start_z: expected in (0, {self.size[2]}) m")

    @property
    def bounds(self) -> np.ndarray:
        """(x_min, x_max, y_min, y_max, z_max) of the map."""
        half_x, half_y = self.size[0] / 2.0, self.size[1] / 2.0
        return np.array([-half_x, half_x, -half_y, half_y, self.size[2]])

    @classmethod
    def from_dict(cls, values: dict) -> ForestConfig:
        """The inverse of ``dataclasses.asdict`` (as stored in a forest's settings)."""
        return cls(**values)


FOREST_PRESETS: dict[str, ForestConfig] = {
    # Ego-Planner's simulator: a 26 x 20 x 3 m map, start 1 m inside the -x edge.
    "ego": ForestConfig(
        size=(26.0, 20.0, 3.0), pillars=200, rings=200, min_distance=1.0, start_xy=(-12.0, 0.0)
    ),
    # The LfLH authors' data-collection map.
    "record": ForestConfig(size=(60.0, 60.0, 3.0), pillars=900, rings=900, min_distance=1.2),
    # The LfLH authors' evaluation harness (its spacing assumed the same 1.2 m).
    "lflh": ForestConfig(size=(40.0, 40.0, 3.0), pillars=400, rings=400, min_distance=1.2),
}


class _SpacingGrid:
    """Accepted points hashed into square cells of side ``spacing``: a candidate only
    needs the 3 x 3 cells around its own."""

    def __init__(self, spacing: float) -> None:
        self._spacing = spacing
        self._cells: defaultdict[tuple[int, int], list[tuple[float, float]]] = defaultdict(list)

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        return math.floor(x / self._spacing), math.floor(y / self._spacing)

    def is_clear(self, x: float, y: float) -> bool:
        if self._spacing <= 0.0:
            return True
        i, j = self._cell(x, y)
        spacing_squared = self._spacing * self._spacing
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for px, py in self._cells.get((i + di, j + dj), ()):
                    if (x - px) ** 2 + (y - py) ** 2 < spacing_squared:
                        return False
        return True

    def add(self, x: float, y: float) -> None:
        if self._spacing > 0.0:
            self._cells[self._cell(x, y)].append((x, y))


def _place_pillars(config: ForestConfig, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """(N, 5) pillars and the number of draws used."""
    x_min, x_max, y_min, y_max, _ = config.bounds
    start = np.asarray(config.start_xy)
    max_attempts = config.max_attempts_per_pillar * config.pillars
    grid = _SpacingGrid(config.min_distance)
    rows: list[tuple[float, float, float, float]] = []
    attempts = 0
    while len(rows) < config.pillars and attempts < max_attempts:
        batch = min(2 * (config.pillars - len(rows)) + 16, max_attempts - attempts)
        x = rng.uniform(x_min, x_max, batch)
        y = rng.uniform(y_min, y_max, batch)
        radius = rng.uniform(*config.pillar_width, batch) * rng.uniform(
            *config.pillar_inflation, batch
        )
        radius /= 2.0
        top = rng.uniform(*config.pillar_height, batch)
        clear_of_start = np.hypot(x - start[0], y - start[1]) - radius >= config.start_clearance
        for k in range(batch):
            attempts += 1
            if clear_of_start[k] and grid.is_clear(x[k], y[k]):
                grid.add(x[k], y[k])
                rows.append((x[k], y[k], radius[k], top[k]))
                if len(rows) == config.pillars:
                    break
    pillars = np.zeros((len(rows), 5))
    if rows:
        table = np.array(rows)
        pillars[:, :3] = table[:, :3]
        pillars[:, 3] = config.pillar_base_z
        pillars[:, 4] = table[:, 3]
    return pillars, attempts


def _ring_footprint_distance(rings: np.ndarray, point_xy: np.ndarray) -> np.ndarray:
    """Horizontal distance from ``point_xy`` to each ring's tube (its footprint is the
    segment centre +- horizontal semi-axis along yaw, thickened by the tube)."""
    direction = np.column_stack([np.cos(rings[:, 3]), np.sin(rings[:, 3])])
    offset = point_xy - rings[:, :2]
    along = np.clip((offset * direction).sum(axis=1), -rings[:, 4], rings[:, 4])
    nearest = rings[:, :2] + along[:, None] * direction
    return np.linalg.norm(point_xy - nearest, axis=1) - rings[:, 6]


def _place_rings(config: ForestConfig, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """(M, 7) rings and the number of draws used."""
    x_min, x_max, y_min, y_max, _ = config.bounds
    max_attempts = config.max_attempts_per_pillar * config.rings
    kept: list[np.ndarray] = []
    placed = attempts = 0
    while placed < config.rings and attempts < max_attempts:
        batch = min(2 * (config.rings - placed) + 16, max_attempts - attempts)
        attempts += batch
        rings = np.column_stack(
            [
                rng.uniform(x_min, x_max, batch),
                rng.uniform(y_min, y_max, batch),
                rng.uniform(*config.ring_height, batch),
                np.pi / 2.0 + rng.uniform(-config.ring_max_yaw, config.ring_max_yaw, batch),
                rng.uniform(*config.ring_horizontal_semi_axis, batch),
                rng.uniform(*config.ring_vertical_semi_axis, batch),
                np.full(batch, config.ring_tube_radius),
            ]
        )
        clear = _ring_footprint_distance(rings, np.asarray(config.start_xy))
        rings = rings[clear >= config.start_clearance][: config.rings - placed]
        kept.append(rings)
        placed += len(rings)
    return np.vstack([np.zeros((0, 7)), *kept]), attempts


def generate_forest(config: ForestConfig | str, seed: int) -> Forest:
    """A forest drawn from ``config`` (or the preset of that name) with ``seed``.

    Same config and seed, same forest. When the spacing leaves no room for every pillar
    (or the start's clear disc for every ring) it warns and returns fewer; the forest's
    settings hold the requested and placed counts.
    """
    preset = "custom"
    if isinstance(config, str):
        preset = config
        config = preset_config(config)
    else:
        preset = next((name for name, c in FOREST_PRESETS.items() if c == config), "custom")
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"forest seed must be >= 0, got {seed}")
    pillar_stream, ring_stream = np.random.SeedSequence(seed).spawn(2)
    pillars, pillar_attempts = _place_pillars(config, np.random.default_rng(pillar_stream))
    rings, ring_attempts = _place_rings(config, np.random.default_rng(ring_stream))
    for kind, placed, requested, attempts in (
        ("pillars", len(pillars), config.pillars, pillar_attempts),
        ("rings", len(rings), config.rings, ring_attempts),
    ):
        if placed < requested:
            warnings.warn(
                f"forest (preset {preset}, seed {seed}): placed {placed} of {requested} "
                f"{kind} in {attempts} draws; min_distance {config.min_distance} m and "
                f"start_clearance {config.start_clearance} m leave no room for more",
                stacklevel=2,
            )
    settings = {
        "generator": GENERATOR_NAME,
        "config": dataclasses.asdict(config),
        "requested_pillars": config.pillars,
        "placed_pillars": len(pillars),
        "pillar_draws": pillar_attempts,
        "requested_rings": config.rings,
        "placed_rings": len(rings),
        "ring_draws": ring_attempts,
    }
    return Forest(
        pillars=pillars,
        rings=rings,
        bounds=config.bounds,
        start=np.array([*config.start_xy, config.start_z]),
        preset=preset,
        seed=seed,
        settings=settings,
        ground_z=0.0,
        source=f"forest {preset} seed {seed}",
    )


def preset_config(name: str) -> ForestConfig:
    """The :data:`FOREST_PRESETS` entry ``name``; ValueError lists the presets."""
    try:
        return FOREST_PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown forest preset '{name}', expected one of {sorted(FOREST_PRESETS)}"
        ) from None


def resolve_forest(preset_or_path: str | os.PathLike, seed: int = 0) -> Forest:
    """A preset name generates that forest with ``seed``; anything else is a forest file
    path, loaded as it is (``seed`` is then unused)."""
    if isinstance(preset_or_path, str) and preset_or_path in FOREST_PRESETS:
        return generate_forest(preset_or_path, seed)
    path = Path(preset_or_path)
    if not path.exists() and path.suffix != ".npz":
        raise ValueError(
            f"unknown forest '{preset_or_path}': expected a preset {sorted(FOREST_PRESETS)} "
            "or a forest .npz path"
        )
    return load_forest(path)
