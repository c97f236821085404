"""BARN-style worlds from a cellular automaton (after Perille et al. 2020).

The pipeline, one function per step, mirrors the BARN generator (``jackal-map-creation``):

1. ``random_fill``: rows 0 and 29 are walls, every other cell an obstacle with
   probability ``fill_percent`` (BARN used 0.15-0.30).
2. ``smooth`` (2-4 passes): a cell with >= 5 of its 8 neighbours filled becomes filled,
   one with <= 1 becomes free; off-map neighbours count as filled beyond rows 0/29 (the
   field's sides, world x) and as free beyond columns 0/29 (the open start and exit ends,
   world y).
3. ``dilate_to_cspace``: the grid dilated by a 5x5 block, cells the robot centre must avoid.
4. ``is_connected``: the world is kept only if free c-space joins column 0 to column 29
   (4-connected flood fill, as BARN's).
5. ``plan_reference_path``: A* on the c-space between a random start cell in column 0 and a
   random goal cell in column 29 of the same free region, with BARN's rules (8 moves, no
   squeezing between two diagonal obstacles, turns of at most 45 degrees, a clearance
   penalty 0.25 / distance-to-obstacle per cell). Stored with the first cell duplicated.
6. ``difficulty_metrics`` (all five of BARN's, reproducing its ``difficulty_quant``) and
   ``barn_challenge_optimal_time``.
7. ``world_cylinders_xy``: the 96-cylinder start box, then one cylinder per occupied cell
   whose 8 neighbours are not all occupied (BARN leaves solid interiors hollow; off-map
   counts as free, so edge cells always get one).

``generate_world_grid`` draws blocks of worlds over several (fill, smoothing) settings, as
BARN's 300 worlds are 12 blocks of 25. The bundled tuning set, on which deployment and
training settings are chosen (BARN's worlds are for reporting only), is its output for
BARN's 12 settings, 8 worlds each; ``TUNING_COMMAND`` regenerates it.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.worlds.barn import (
    BUNDLED_WORLD_SETS,
    CELL_SIZE,
    CHALLENGE_GOAL_TOLERANCE,
    CHALLENGE_GOAL_XY,
    CHALLENGE_START_POSE,
    GRID_SHAPE,
    WorldSet,
    barn_challenge_optimal_time,
    cell_to_world,
    concatenate_world_sets,
)

CSPACE_BLOCK = 5  # cells; the Jackal's inflated footprint in BARN's c-space
CLEARANCE_WEIGHT = 0.25  # BARN's A* adds this / distance-to-obstacle for each cell entered
DISPERSION_RADIUS = 3  # cells, as BARN's metrics
# The start box: a back wall across all 30 rows at c = -34 (y = 0.075 m) and side walls
# along rows 0 and 29 for c = -33..-1, in BARN's cylinder order.
_START_BOX_BACK_COLUMN = -34

# The 8 moves in order around the circle, so a turn of <= 45 degrees is a step of +-1.
_MOVES = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
_AT_START = len(_MOVES)  # heading of the start state: any first move is allowed
# BARN's dispersion rays: 4 cardinal, 4 diagonal and one between each pair (16 in order).
_DISPERSION_RAYS = (
    (0, 1), (1, 2), (1, 1), (2, 1), (1, 0), (2, -1), (1, -1), (1, -2),
    (0, -1), (-2, -1), (-1, -1), (-1, -2), (-1, 0), (-2, 1), (-1, 1), (-1, 2),
)  # fmt: skip
_WIDTH_AXES = ((0, 1), (1, 1), (1, 0), (1, -1))

# The tuning set: BARN's four fill levels x its three smoothing counts, 8 worlds each (96).
TUNING_FILL_PERCENTS = (0.15, 0.20, 0.25, 0.30)
TUNING_SMOOTHING_PASSES = (2, 3, 4)
TUNING_WORLDS_PER_SETTING = 8
TUNING_SEED = 8
TUNING_COMMAND = (
    f"lflh worlds generate --n {TUNING_WORLDS_PER_SETTING} "
    f"--fill {','.join(f'{f:.2f}' for f in TUNING_FILL_PERCENTS)} "
    f"--smoothing {','.join(str(s) for s in TUNING_SMOOTHING_PASSES)} --seed {TUNING_SEED} "
    f"--out lflh_drake/worlds/data/{BUNDLED_WORLD_SETS['tuning']}"
)


# --------------------------------------------------------------------------- the automaton


def random_fill(rng: np.random.Generator, fill_percent: float) -> np.ndarray:
    """A (30, 30) uint8 grid: rows 0 and 29 walls, other cells filled with ``fill_percent``."""
    _check_fill_percent(fill_percent)
    grid = (rng.random(GRID_SHAPE) < fill_percent).astype(np.uint8)
    grid[[0, -1], :] = 1
    return grid


def _check_fill_percent(fill_percent: float) -> None:
    if not 0.0 <= fill_percent <= 1.0:
        raise ValueError(
            f"fill_percent is a fraction in [0, 1] (BARN: 0.15-0.30), got {fill_percent}"
        )


def filled_neighbour_counts(grid: ArrayLike) -> np.ndarray:
    """Filled cells among the 8 neighbours of each cell, with BARN's off-map rule.

    Beyond the first/last row (the field's sides) counts as filled, beyond the first/last
    column (the open ends) as free.
    """
    grid = np.asarray(grid, dtype=np.int64)
    padded = np.pad(grid, ((0, 0), (1, 1)), constant_values=0)
    # Padding rows after columns makes the corners filled, as BARN counts any row off-map.
    padded = np.pad(padded, ((1, 1), (0, 0)), constant_values=1)
    rows, cols = grid.shape
    counts = np.zeros_like(grid)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                counts += padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
    return counts


def smooth(grid: ArrayLike) -> np.ndarray:
    """One smoothing pass: >= 5 filled neighbours -> filled, <= 1 -> free, else unchanged."""
    counts = filled_neighbour_counts(grid)
    smoothed = np.array(grid, dtype=np.uint8)
    smoothed[counts >= 5] = 1
    smoothed[counts <= 1] = 0
    return smoothed


def dilate_to_cspace(grid: ArrayLike, block: int = CSPACE_BLOCK) -> np.ndarray:
    """Configuration space: a cell is blocked if any cell of the centred block is filled."""
    grid = np.asarray(grid) != 0
    half = block // 2
    padded = np.pad(grid, half, constant_values=False)
    rows, cols = grid.shape
    cspace = np.zeros_like(grid)
    for dr in range(block):
        for dc in range(block):
            cspace |= padded[dr : dr + rows, dc : dc + cols]
    return cspace.astype(np.uint8)


# --------------------------------------------------------------------------- connectivity


def free_regions(cspace: ArrayLike) -> np.ndarray:
    """Labels of the 4-connected free regions (0 = blocked, 1.. = region), shape of input."""
    free = np.asarray(cspace) == 0
    labels = np.zeros(free.shape, dtype=np.int64)
    rows, cols = free.shape
    next_label = 0
    for seed in zip(*np.nonzero(free), strict=True):
        if labels[seed]:
            continue
        next_label += 1
        labels[seed] = next_label
        frontier = deque([seed])
        while frontier:
            r, c = frontier.popleft()
            for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nr < rows and 0 <= nc < cols and free[nr, nc] and not labels[nr, nc]:
                    labels[nr, nc] = next_label
                    frontier.append((nr, nc))
    return labels


def _bridging_regions(labels: np.ndarray) -> set[int]:
    """Regions touching both the start column (0) and the goal column (last)."""
    return (set(labels[:, 0].tolist()) & set(labels[:, -1].tolist())) - {0}


def is_connected(cspace: ArrayLike) -> bool:
    """True if free c-space joins the start column (c = 0) to the goal column (c = last)."""
    return bool(_bridging_regions(free_regions(cspace)))


# --------------------------------------------------------------------------- the path


def obstacle_clearance(cspace: ArrayLike) -> np.ndarray:
    """Euclidean distance (cells) from each cell to the nearest blocked cell; inf if none."""
    blocked = np.argwhere(np.asarray(cspace) != 0)
    rows, cols = np.asarray(cspace).shape
    if blocked.size == 0:
        return np.full((rows, cols), np.inf)
    cells = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"), axis=-1)
    offsets = cells[:, :, None, :] - blocked[None, None, :, :]
    return np.sqrt((offsets**2).sum(axis=-1).min(axis=-1))


def plan_reference_path(
    cspace: ArrayLike,
    start_cell: tuple[int, int],
    goal_cell: tuple[int, int],
    clearance_weight: float = CLEARANCE_WEIGHT,
) -> np.ndarray | None:
    """A* through free c-space with BARN's move rules; (L, 2) int64 cells or None.

    Moves are the 8 neighbours (length 1 or sqrt 2), never between two obstacles that touch
    diagonally, and each move turns by at most 45 degrees from the previous one (the first
    move is free). Entering a cell also costs ``clearance_weight / clearance`` so paths keep
    off obstacles like BARN's. The search state is (cell, heading), so the path found is
    optimal for that cost; with ``clearance_weight = 0`` it is the shortest such path.
    """
    blocked = np.asarray(cspace) != 0
    rows, cols = blocked.shape
    for name, (r, c) in (("start_cell", start_cell), ("goal_cell", goal_cell)):
        if not (0 <= r < rows and 0 <= c < cols) or blocked[r, c]:
            raise ValueError(f"{name} {(r, c)} must be a free cell of the {rows} x {cols} c-space")
    clearance = obstacle_clearance(blocked)
    # Blocked cells (clearance 0) are never entered; no obstacle at all means no penalty.
    entry_penalty = np.divide(
        clearance_weight, clearance, out=np.zeros_like(clearance), where=clearance > 0
    )
    goal_r, goal_c = goal_cell

    def octile_distance(r: int, c: int) -> float:
        # Admissible and consistent: no 8-connected path between the cells is shorter.
        dr, dc = abs(r - goal_r), abs(c - goal_c)
        return max(dr, dc) + (math.sqrt(2.0) - 1.0) * min(dr, dc)

    start_state = (start_cell[0], start_cell[1], _AT_START)
    cost_to = {start_state: 0.0}
    parent: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    frontier = [(octile_distance(*start_cell), 0, start_state)]
    expanded = set()
    push_count = 0  # tie-breaker: equal priorities pop first-in first-out, deterministically
    while frontier:
        _, _, state = heapq.heappop(frontier)
        if state in expanded:
            continue
        expanded.add(state)
        r, c, heading = state
        if (r, c) == (goal_r, goal_c):
            cells = [(r, c)]
            while state in parent:
                state = parent[state]
                cells.append(state[:2])
            return np.array(cells[::-1], dtype=np.int64)
        headings = (
            range(len(_MOVES)) if heading == _AT_START else (heading - 1, heading, heading + 1)
        )
        for next_heading in headings:
            next_heading %= len(_MOVES)
            dr, dc = _MOVES[next_heading]
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or blocked[nr, nc]:
                continue
            if dr and dc and blocked[r + dr, c] and blocked[r, c + dc]:
                continue
            next_state = (nr, nc, next_heading)
            cost = cost_to[state] + math.hypot(dr, dc) + entry_penalty[nr, nc]
            if cost < cost_to.get(next_state, math.inf):
                cost_to[next_state] = cost
                parent[next_state] = state
                push_count += 1
                heapq.heappush(frontier, (cost + octile_distance(nr, nc), push_count, next_state))
    return None


# --------------------------------------------------------------------------- metrics


def difficulty_metrics(cspace: ArrayLike, path_cells: ArrayLike) -> np.ndarray:
    """BARN's five difficulty metrics for a path on a c-space, shape (5,), cell units.

    Order as ``barn.METRIC_NAMES``: closest-obstacle distance, average visibility,
    dispersion (radius 3) and characteristic dimension, each averaged over the path cells
    (duplicated first cell included, as BARN did), then tortuosity (arc / chord length).
    Reproduces the bundled ``metrics`` of all 300 BARN worlds.
    """
    blocked = np.asarray(cspace) != 0
    cells = np.asarray(path_cells, dtype=np.int64).reshape(-1, 2)
    clearance = obstacle_clearance(blocked)
    per_cell = np.array(
        [
            (
                clearance[r, c],
                _visibility(blocked, r, c),
                _dispersion(blocked, r, c),
                min(_free_width(blocked, r, c, axis) for axis in _WIDTH_AXES),
            )
            for r, c in cells
        ]
    )
    arc = np.linalg.norm(np.diff(cells, axis=0), axis=1).sum()
    chord = np.linalg.norm(cells[-1] - cells[0])
    return np.append(per_cell.mean(axis=0), arc / chord)


def _inside(blocked: np.ndarray, r: int, c: int) -> bool:
    return 0 <= r < blocked.shape[0] and 0 <= c < blocked.shape[1]


def _visibility(blocked: np.ndarray, r: int, c: int) -> int:
    """Mean free run (cells, the start cell counted) over the 8 rays that hit an obstacle."""
    runs = []
    for dr, dc in _MOVES:
        run, rr, cc = 0, r, c
        while _inside(blocked, rr, cc) and not blocked[rr, cc]:
            run, rr, cc = run + 1, rr + dr, cc + dc
        if _inside(blocked, rr, cc):  # rays leaving the map are not counted
            runs.append(run)
    if not runs:
        raise ValueError(f"cell {(r, c)} sees no obstacle along any of its 8 rays")
    return sum(runs) // len(runs)  # BARN's Python 2 integer division, kept so values match


def _dispersion(blocked: np.ndarray, r: int, c: int) -> int:
    """Number of hit/miss changes around the 16 rays of length DISPERSION_RADIUS."""
    hits = []
    for dr, dc in _DISPERSION_RAYS:
        steps, rr, cc, hit = 0, r, c, False
        while steps < DISPERSION_RADIUS and not hit:
            rr, cc = rr + dr, cc + dc
            if not _inside(blocked, rr, cc):
                break
            hit = bool(blocked[rr, cc])
            # In-between rays take two steps; BARN tests only for +2, kept so values match.
            steps += 2 if 2 in (dr, dc) else 1
        hits.append(hit)
    return sum(hits[i] != hits[i - 1] for i in range(len(hits)))


def _free_width(blocked: np.ndarray, r: int, c: int, axis: tuple[int, int]) -> float:
    """Length of the free run through (r, c) along ``axis`` both ways, the cell excluded."""
    width = 0.0
    for sign in (1, -1):
        dr, dc = sign * axis[0], sign * axis[1]
        rr, cc = r + dr, c + dc
        while _inside(blocked, rr, cc) and not blocked[rr, cc]:
            width += math.hypot(dr, dc)
            rr, cc = rr + dr, cc + dc
    return width


# --------------------------------------------------------------------------- cylinders


def start_box_cells() -> np.ndarray:
    """The 96 start-box cylinders as (r, c) cells behind the field (c < 0), BARN's order."""
    last_row = GRID_SHAPE[0] - 1
    back_wall = [(r, _START_BOX_BACK_COLUMN) for r in range(last_row, -1, -1)]
    side_walls = [(r, c) for c in range(_START_BOX_BACK_COLUMN + 1, 0) for r in (last_row, 0)]
    return np.array(back_wall + side_walls, dtype=np.int64)


def field_cylinder_cells(grid: ArrayLike) -> np.ndarray:
    """Occupied cells that get a cylinder, row-major: all but those with 8 occupied neighbours."""
    grid = np.asarray(grid) != 0
    padded = np.pad(grid, 1, constant_values=False)  # off-map is free: edges stay solid
    rows, cols = grid.shape
    surrounded = np.ones_like(grid)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                surrounded &= padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
    return np.argwhere(grid & ~surrounded)


def world_cylinders_xy(grid: ArrayLike) -> np.ndarray:
    """All cylinder centres (m) of a world in BARN's order: start box, then the field."""
    return cell_to_world(np.vstack([start_box_cells(), field_cylinder_cells(grid)]))


# --------------------------------------------------------------------------- world sets


class _GeneratedWorld(NamedTuple):
    grid: np.ndarray
    cspace: np.ndarray
    path_cells: np.ndarray  # BARN format: first cell duplicated
    metrics: np.ndarray
    optimal_time: float
    cylinders_xy: np.ndarray


def _generate_world(
    rng: np.random.Generator, fill_percent: float, smoothing_passes: int, max_attempts: int
) -> _GeneratedWorld:
    for _ in range(max_attempts):
        grid = random_fill(rng, fill_percent)
        for _ in range(smoothing_passes):
            grid = smooth(grid)
        cspace = dilate_to_cspace(grid)
        labels = free_regions(cspace)
        bridging = sorted(_bridging_regions(labels))
        if not bridging:
            continue
        start_rows = np.flatnonzero(np.isin(labels[:, 0], bridging))
        start_row = int(rng.choice(start_rows))
        goal_rows = np.flatnonzero(labels[:, -1] == labels[start_row, 0])
        goal_row = int(rng.choice(goal_rows))
        path = plan_reference_path(cspace, (start_row, 0), (goal_row, GRID_SHAPE[1] - 1))
        if path is None:  # connected, but only through a turn sharper than 45 degrees
            continue
        path = np.vstack([path[:1], path])  # BARN stores the first cell twice
        return _GeneratedWorld(
            grid=grid,
            cspace=cspace,
            path_cells=path,
            metrics=difficulty_metrics(cspace, path),
            optimal_time=barn_challenge_optimal_time(path),
            cylinders_xy=world_cylinders_xy(grid),
        )
    # A ValueError: the parameters, not the code, make connected worlds this rare.
    raise ValueError(
        f"no connected world in {max_attempts} attempts with fill_percent={fill_percent}, "
        f"smoothing_passes={smoothing_passes}; lower the fill"
    )


def generate_world_set(
    n: int,
    fill_percent: float,
    smoothing_passes: int,
    seed: int | Sequence[int],
    *,
    max_attempts_per_world: int = 100_000,
    on_world_done: Callable[[], object] | None = None,
) -> WorldSet:
    """``n`` connected BARN-style worlds, deterministic in ``seed``.

    Each world draws from its own stream spawned from ``seed`` (an int or a sequence of
    ints, as ``numpy.random.SeedSequence`` takes), so world i does not depend on ``n``.
    Rejected (disconnected) draws are retried, up to ``max_attempts_per_world`` (then
    ValueError).
    ``on_world_done`` is called after each world (e.g. a progress bar's ``update``).
    All five metrics are computed; start, goal and tolerance are the BARN Challenge's.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1 world, got {n}")
    if smoothing_passes < 0:
        raise ValueError(f"smoothing_passes must be >= 0 (BARN: 2-4), got {smoothing_passes}")
    _check_fill_percent(fill_percent)
    worlds = []
    for stream in np.random.SeedSequence(seed).spawn(n):
        rng = np.random.default_rng(stream)
        worlds.append(_generate_world(rng, fill_percent, smoothing_passes, max_attempts_per_world))
        if on_world_done is not None:
            on_world_done()

    path_rows = max(len(w.path_cells) for w in worlds)
    paths = np.full((n, path_rows, 2), -1, dtype=np.int64)
    for i, world in enumerate(worlds):
        paths[i, : len(world.path_cells)] = world.path_cells
    cylinder_counts = [len(w.cylinders_xy) for w in worlds]
    return WorldSet(
        grids=np.stack([w.grid for w in worlds]),
        cspace=np.stack([w.cspace for w in worlds]),
        paths=paths,
        path_lengths=np.array([len(w.path_cells) for w in worlds], dtype=np.int64),
        metrics=np.stack([w.metrics for w in worlds]),
        optimal_time=np.array([w.optimal_time for w in worlds]),
        cylinders_xy=np.vstack([w.cylinders_xy for w in worlds]),
        cylinder_offsets=np.concatenate([[0], np.cumsum(cylinder_counts)]).astype(np.int64),
        cylinder_radius=CELL_SIZE / 2,
        start=np.array(CHALLENGE_START_POSE),
        goal=np.array(CHALLENGE_GOAL_XY),
        goal_tolerance=CHALLENGE_GOAL_TOLERANCE,
        source=f"generated world set (seed {seed})",
    )


def generate_world_grid(
    n_per_setting: int,
    fill_percents: Sequence[float],
    smoothing_passes: Sequence[int],
    seed: int,
    *,
    max_attempts_per_world: int = 100_000,
    on_world_done: Callable[[], object] | None = None,
) -> WorldSet:
    """``n_per_setting`` worlds for every (fill, smoothing) pair, in blocks, fill-major.

    Block k (pairs in the order ``[(f, s) for f in fill_percents for s in
    smoothing_passes]``) is ``generate_world_set(n_per_setting, f, s, (seed, k))``, with
    block 0 drawn from ``seed`` itself, so one pair gives exactly ``generate_world_set``'s
    worlds. World ``i`` belongs to block ``i // n_per_setting``.
    """
    settings = [(fill, passes) for fill in fill_percents for passes in smoothing_passes]
    if not settings:
        raise ValueError("give at least one fill percent and one smoothing count")
    blocks = [
        generate_world_set(
            n_per_setting,
            fill,
            passes,
            seed if k == 0 else (seed, k),
            max_attempts_per_world=max_attempts_per_world,
            on_world_done=on_world_done,
        )
        for k, (fill, passes) in enumerate(settings)
    ]
    return concatenate_world_sets(blocks, source=f"generated world set (seed {seed})")
