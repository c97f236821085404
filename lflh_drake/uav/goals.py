"""Random goals in a forest for a planner to fly to, as the LfLH authors collected data.

Their data-collection map (field notes, section 8) re-issued random goals "within 5 m":
read here as a new goal being issued once the quadrotor comes within
``reach_tolerance`` = 5 m of its current one, so that the planner never brakes for a goal
and the record is of flight through the forest at speed. New goals are drawn uniformly in
the forest's bounds (less a margin), at a height in ``height_range``, at least
``min_distance`` from the quadrotor horizontally (beyond the 5 m, so the next goal is not
reached at once) and farther than ``clearance`` from every obstacle. A goal not reached
within ``timeout`` s (a planner stuck behind obstacles) is replaced too.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lflh_drake.forests import Forest, distance_to_obstacles


@dataclass(frozen=True)
class GoalConfig:
    """How random goals are drawn and when the next one is issued (m, s)."""

    reach_tolerance: float = 5.0  # a goal this close (3D) counts as reached
    min_distance: float = 10.0  # horizontal, from the quadrotor to a new goal
    height_range: tuple[float, float] = (1.0, 2.0)
    clearance: float = 0.5  # from a new goal to the nearest obstacle or the ground
    margin: float = 2.0  # inside the forest's bounds
    timeout: float = 60.0  # s before an unreached goal is replaced
    rate_hz: float = 10.0  # checks per second
    candidates: int = 32  # draws per check; none free keeps the goal until the next check

    def __post_init__(self) -> None:
        for name in ("reach_tolerance", "min_distance", "clearance", "timeout", "rate_hz"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"GoalConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.margin < 0.0 or self.candidates < 1:
            raise ValueError("GoalConfig needs margin >= 0 and candidates >= 1")
        low, high = self.height_range
        if not 0.0 < low <= high:
            raise ValueError(f"GoalConfig.height_range must be 0 < low <= high, got {low}, {high}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def to_dict(self) -> dict:
        return asdict(self)


def candidate_goals(uniforms: np.ndarray, forest: Forest, config: GoalConfig) -> np.ndarray:
    """Map (K, 3) U[0, 1) samples to (K, 3) points in the forest's bounds less the margin,
    at a height in ``config.height_range``."""
    x_min, x_max, y_min, y_max, _ = forest.bounds
    low = np.array([x_min + config.margin, y_min + config.margin, config.height_range[0]])
    high = np.array([x_max - config.margin, y_max - config.margin, config.height_range[1]])
    if np.any(high[:2] <= low[:2]):
        raise ValueError(f"GoalConfig.margin {config.margin} m leaves no room in {forest}")
    return low + np.asarray(uniforms, dtype=float).reshape(-1, 3) * (high - low)


def choose_goal(
    p_W: np.ndarray, uniforms: np.ndarray, forest: Forest, config: GoalConfig
) -> np.ndarray | None:
    """The first candidate (see :func:`candidate_goals`) at least ``min_distance`` from
    p_W horizontally and ``clearance`` from every obstacle, or None if none is."""
    candidates = candidate_goals(uniforms, forest, config)
    far = np.hypot(candidates[:, 0] - p_W[0], candidates[:, 1] - p_W[1]) >= config.min_distance
    candidates = candidates[far]
    if len(candidates) == 0:
        return None
    free = distance_to_obstacles(forest, candidates) > config.clearance
    return candidates[np.argmax(free)].copy() if free.any() else None


def goal_is_done(
    p_W: np.ndarray, goal: np.ndarray, issued_at: float, now: float, config: GoalConfig
) -> bool:
    """Whether the goal is reached (within ``reach_tolerance``) or has timed out."""
    reached = float(np.linalg.norm(np.asarray(p_W) - goal)) < config.reach_tolerance
    return reached or now - issued_at >= config.timeout
