"""The local goal f_theta steers at: one definition for training and deployment.

Synthesis takes it from each recorded plan (the plan is the path, the robot at its start)
and deployment from the global path, so the network sees at run time the goal it was
trained with: the first path point 1.5 m or more along the path. (Trained instead on the
first point more than 1.5 m away in a straight line, the pipeline's planner drove about
half as fast on the tuning worlds; see the note of issue #8.)
"""

from __future__ import annotations

import numpy as np

from lflh_drake.footprint import to_body_frame

LOCAL_GOAL_DISTANCE = 1.5  # m, the authors' lookahead


def local_goal_on_path(
    path_W: np.ndarray,
    X_WB: np.ndarray,
    lookahead: float = LOCAL_GOAL_DISTANCE,
    scan_points_B: np.ndarray | None = None,
    sight_half_width: float | None = None,
) -> np.ndarray:
    """(2,) the local goal in the body frame B: the first path point at least
    ``lookahead`` (m) along the path from the robot (else the path's last). Along the path
    means the straight line from the robot to its nearest path point, then the path.

    With ``scan_points_B`` and a ``sight_half_width`` (m), a goal hidden behind obstacles
    is pulled back along the path to the farthest point up to it that the robot sees in
    a straight line: no hit point lies within ``sight_half_width`` of the segment to it.
    Where the path bends around a cylinder, the point ``lookahead`` ahead is often behind
    it. Without them (the default, and what training uses) nothing is pulled back.
    """
    path_W = np.asarray(path_W, dtype=float)[:, :2]
    X_WB = np.asarray(X_WB, dtype=float)
    distances = np.linalg.norm(path_W - X_WB[:2], axis=1)
    # Start from the path point nearest the robot so points behind it are skipped.
    nearest = int(np.argmin(distances))
    steps = np.linalg.norm(np.diff(path_W[nearest:], axis=0), axis=1)
    along = distances[nearest] + np.concatenate([[0.0], np.cumsum(steps)])
    beyond = np.nonzero(along >= lookahead)[0]
    last = nearest + beyond[0] if beyond.size else len(path_W) - 1
    goals_B = to_body_frame(path_W[nearest : last + 1], X_WB)
    if scan_points_B is None or sight_half_width is None or len(scan_points_B) == 0:
        return goals_B[-1]
    lengths = np.linalg.norm(goals_B, axis=1)
    directions = goals_B / np.maximum(lengths, 1e-9)[:, None]
    along = scan_points_B @ directions.T  # (M, C)
    across = np.abs(scan_points_B @ np.stack([-directions[:, 1], directions[:, 0]], axis=1).T)
    blocked = ((along > 0.0) & (along < lengths) & (across < sight_half_width)).any(axis=0)
    visible = np.flatnonzero(~blocked & (lengths > 1e-6))
    return goals_B[visible[-1]] if visible.size else goals_B[-1]
