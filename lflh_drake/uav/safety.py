"""How the learned quadrotor planner is deployed: the HLSD-style check and the recoveries.

The paper checks f_theta's plans as HLSD does for the Jackal (section IV-B); the authors'
deployment stops and rotates when the depth image shows a collision within 1 s (field
notes sec. 3). Here, every 10 Hz planning step:

1. f_theta's plan (a cubic B-spline in W, absolute time) is sampled over its first
   ``horizon`` s (1 s) at most ``max_sample_spacing`` m apart, and the body sphere
   (``QuadrotorConfig.collision_radius`` + ``margin``) at each sample is tested against
   the points of the current depth image, the ground and the ceiling
   (:func:`first_collision_time`); samples away from the body over the first
   ``seen_horizon`` s must lie in the camera's view (:func:`in_view`): what the image
   does not show is not known to be free;
2. clear: the plan is flown (:attr:`FlightBranch.NETWORK`); else the body brakes to rest
   at the controller's acceleration limit (:func:`braking_plan`, ``STOP``);
3. at rest, it turns on small arcs (:func:`arc_plan`, ``TURN``: the SE(3) controller
   yaws toward the direction of flight, so an arc turns the camera; a quadrotor flown
   this way cannot turn in place), toward the goal's side first, each arc checked like
   a plan, until f_theta's plan on the new image is clear. When neither side's arc is
   clear, the body backs off on an arc behind it (``BACK``: out of the camera's view, so
   checked against the points without the view requirement; behind, only remembered
   points can be), and if that is not clear either, it hovers (``HOLD``) until
   something is.

The check tests the body against the current image and the points of earlier images
that are now out of view, within 2 m of the body (:func:`remember`): the camera sees
nothing beside the body.

f_theta is asked at every step, also while braking or turning, so the first clear plan
ends a recovery. :func:`decide_flight` is the whole state machine; the system that
calls it is :class:`lflh_drake.systems.depth_lflh_planner.DepthLfLHPlanner`.

:data:`FLIGHT_DEPLOYMENT_PRESETS` names three deployments (``lflh uav evaluate
--deployment``): ``network`` (f_theta alone), ``authors`` (the steps above) and ``full``,
which adds, where the ``authors`` flights hovered for good: f_theta's plans to turned
local goals before braking (``DETOUR``), the escape of a body already inside the checked
radius (:func:`plan_collision_time`), the back-off arc to both sides and vertical steps
(:func:`vertical_plan`, ``VERTICAL``) before ``HOLD``.

Units: m, s, rad; positions and points in W.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake import bspline
from lflh_drake.robots import DepthCameraConfig

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

    from lflh_drake.navigation.ego_local_planner import LocalPlan


_SAMPLES_PER_BOX = 8  # checked body positions per bounding box of the points tested
_RAY_TOLERANCE = 1e-9  # in normalised image coordinates


class FlightBranch(IntEnum):
    """What the deployed quadrotor planner flies after one planning step."""

    NETWORK = 0  # f_theta's plan, checked clear over the horizon
    STOP = 1  # braking to rest: f_theta's plan was predicted to collide within the horizon
    TURN = 2  # a small checked arc that turns the camera, until f_theta's plan clears
    BACK = 3  # no arc was clear: backing off on an arc behind (checked against memory)
    HOLD = 4  # nothing was clear: hovering in place
    DETOUR = 5  # f_theta's plan to a local goal turned off the goal's line, checked clear
    VERTICAL = 6  # no arc was clear: climbing or descending (checked against memory)

    @property
    def label(self) -> str:
        """The branch's name in results columns (``share_steps_<label>``)."""
        return self.name.lower()


FLIGHT_BRANCH_SHARE_COLUMNS = tuple(
    f"share_{kind}_{branch.label}" for kind in ("steps", "distance") for branch in FlightBranch
)
"""Results columns: the fraction of planning steps, then of distance, in each branch."""


class FlightMode(IntEnum):
    """What the state machine is committed to between planning steps."""

    DRIVE = 0
    STOPPING = 1
    TURNING = 2


@dataclass(frozen=True)
class FlightSafetyConfig:
    """Every number of the deployment around f_theta (m, s, rad)."""

    # False: f_theta's plan is flown as is, every step (no check, no recovery).
    check: bool = True
    horizon: float = 1.0  # s of plan checked: "a collision within 1 s" (the authors)
    # m between checked body centres: the union of the spheres then leaves at most
    # r - sqrt(r^2 - (spacing / 2)^2) (2 mm at r = 0.25 m) of the swept volume unchecked.
    max_sample_spacing: float = 0.05
    # m added to the body sphere: the SE(3) controller's tracking error (1.5 cm on
    # Ego-Planner's plans) plus the image's pixel spacing (5 cm at 5 m for 160 x 120).
    margin: float = 0.05
    # m: the ground and Ego-Planner's virtual ceiling, which its map holds as obstacles
    # (the image does not show the ground under the body); None: not checked.
    ground_height: float | None = 0.0
    ceiling_height: float | None = 2.9
    # True: a checked position farther than ``blind_reach`` from the body must lie in the
    # camera's view (the frustum of its pixel centres, within its range): what the image
    # does not show is not known to be free. The camera sits at the body's centre, the
    # view's apex, so only drift about where the body is now is exempt: a plan creeping
    # sideways at a few cm/s otherwise slid the body into a pillar beside it.
    require_seen: bool = True
    blind_reach: float = 0.05  # m
    # s of the plan that must be in view: later parts come into view before they are
    # flown (the plan is checked again on every image at 10 Hz, and the controller yaws
    # the camera toward the direction of flight), and a plan curving toward a goal off
    # to the side would otherwise never be clear.
    seen_horizon: float = 0.5
    # Points of earlier images within memory_reach (m; 0: none) of the body, at every
    # memory_stride-th pixel (8 cm apart at 2 m for 160 x 120), join the check while
    # they are out of view (remember).
    memory_reach: float = 2.0
    memory_stride: int = 4
    # The current image's pixels checked: every check_stride-th row and column (4 cm
    # apart at 2 m for 160 x 120, against a 0.25 m sphere).
    check_stride: int = 2
    stop_speed: float = 0.1  # m/s: below it the body counts as at rest (STOP ends)
    # An arc moves the body forward by r sin(angle) toward what stopped it, and turns the
    # camera by about angle / 2 (the controller yaws along the arc's chord); its end
    # lies angle / 2 off the camera's axis, which must stay inside the view (+-39 deg).
    arc_radius: float = 0.2  # m
    arc_angle: float = float(np.deg2rad(60.0))  # rad swept by one arc
    arc_speed: float = 0.5  # m/s, the peak speed on an arc
    knot_span: float = 0.1  # s of the braking and arc B-splines
    # Beyond the authors' deployment (the ``full`` preset; empty or None: off).
    # rad: when f_theta's plan to the goal is not clear, its plans to local goals turned
    # by these angles about z are checked in order and the first clear one is flown
    # (DETOUR): f_theta's own plans, one batched query.
    detour_angles: tuple[float, ...] = ()
    # m: a body already nearer a point (or the ground or ceiling) than the checked radius
    # (hover drift, a remembered point) finds no plan clear and holds for good; with an
    # escape tolerance, a plan that comes no nearer than the body is now, less this, and
    # is out of the checked radius by the horizon's end counts as clear.
    escape_tolerance: float | None = None
    back_both_sides: bool = False  # the back-off arc to the other side too
    # m climbed or descended (toward the goal's height first) from rest when no arc is
    # clear (VERTICAL): the yaw holds, the view changes. Out of view: checked on memory.
    vertical_step: float | None = None
    vertical_speed: float = 0.5  # m/s, the peak speed of a vertical step

    def __post_init__(self) -> None:
        positive = (
            "horizon",
            "max_sample_spacing",
            "seen_horizon",
            "stop_speed",
            "arc_radius",
            "arc_angle",
            "arc_speed",
            "knot_span",
            "vertical_speed",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(
                    f"FlightSafetyConfig.{name} must be > 0, got {getattr(self, name)}"
                )
        for name in ("margin", "memory_reach"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(
                    f"FlightSafetyConfig.{name} must be >= 0, got {getattr(self, name)}"
                )
        for name in ("escape_tolerance", "vertical_step"):
            value = getattr(self, name)
            if value is not None and not value > 0.0:
                raise ValueError(f"FlightSafetyConfig.{name} must be > 0 or None, got {value}")
        for angle in self.detour_angles:
            if not 0.0 < abs(angle) <= math.pi:
                raise ValueError(
                    f"FlightSafetyConfig.detour_angles must lie in [-pi, pi] without 0, "
                    f"got {self.detour_angles}"
                )
        for name in ("memory_stride", "check_stride"):
            stride = getattr(self, name)
            if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
                raise ValueError(
                    f"FlightSafetyConfig.{name} must be an integer >= 1, got {stride!r}"
                )


FLIGHT_DEPLOYMENT_PRESETS: dict[str, FlightSafetyConfig] = {
    "network": FlightSafetyConfig(check=False),
    # The paper's check with the authors' stop-and-turn (and our back-off arc, one side),
    # hovering when nothing is clear.
    "authors": FlightSafetyConfig(),
    # f_theta's detours to local goals 30 and 60 deg off, the escape from inside the
    # margin, both back-off arcs and 0.4 m vertical steps before hovering. Measured on
    # the lflh forests of seeds 100-107 (5 minutes each; never the reported 0-9). With
    # the check's blind_reach at 0.3 m it flew 17 % farther, but a blind zone is space
    # the check accepts unseen, and it came within 1 mm of a pillar (6 mm at 0.05 m):
    # blind_reach stays 0.05 m (README, "Deployment presets").
    "full": FlightSafetyConfig(
        detour_angles=tuple(float(np.deg2rad(a)) for a in (30.0, -30.0, 60.0, -60.0)),
        escape_tolerance=0.005,
        back_both_sides=True,
        vertical_step=0.4,
    ),
}
"""``lflh uav evaluate --deployment``: how f_theta is deployed."""
DEFAULT_FLIGHT_DEPLOYMENT = "full"


def flight_deployment(
    preset: str, overrides: Mapping | str | os.PathLike | None = None
) -> FlightSafetyConfig:
    """The :class:`FlightSafetyConfig` of a preset of :data:`FLIGHT_DEPLOYMENT_PRESETS`
    with ``overrides``: field -> value, or a ``.json`` / ``.toml`` file of them
    (``--deployment-config``). Bad input raises a ValueError naming the field."""
    from lflh_drake.planner.safety import coerce_overrides, read_deployment_overrides

    if preset not in FLIGHT_DEPLOYMENT_PRESETS:
        raise ValueError(
            f"unknown deployment {preset!r}; expected one of {', '.join(FLIGHT_DEPLOYMENT_PRESETS)}"
        )
    if overrides is None:
        return FLIGHT_DEPLOYMENT_PRESETS[preset]
    if isinstance(overrides, Mapping):
        source = "deployment_config"
        fields = coerce_overrides(overrides, source, FlightSafetyConfig)
    else:
        source = str(overrides)
        fields = read_deployment_overrides(overrides, FlightSafetyConfig)
    try:
        return dataclasses.replace(FLIGHT_DEPLOYMENT_PRESETS[preset], **fields)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None


@dataclass(frozen=True)
class FlightDeploymentState:
    """The state machine's memory between planning steps: the mode, the turn's side
    (+1 left, -1 right; kept while a recovery lasts so that a goal straight behind does
    not flip it) and the braking or arc plan being flown (None in DRIVE)."""

    mode: FlightMode = FlightMode.DRIVE
    turn_sign: float = 1.0
    recovery: LocalPlan | None = None


@dataclass(frozen=True)
class FlightDecision:
    """One planning step: what to fly, why, and the memory for the next step.
    ``collision_time`` is f_theta's plan's first predicted collision (s from now; inf
    when clear, NaN when the check is off)."""

    plan: LocalPlan
    branch: FlightBranch
    state: FlightDeploymentState
    collision_time: float


# --------------------------------------------------------------------------- the check


def check_times(plan: LocalPlan, time: float, horizon: float, max_spacing: float) -> np.ndarray:
    """Absolute times over [time, time + horizon] at which ``plan`` is checked: uniform,
    with consecutive positions at most ``max_spacing`` apart (from the plan's peak speed
    on its control polygon, which bounds the curve's)."""
    control = plan.control_points
    peak_speed = (
        float(np.linalg.norm(np.diff(control, axis=0), axis=1).max()) / plan.knot_span
        if len(control) > 1
        else 0.0
    )
    count = max(2, math.ceil(horizon * peak_speed / max_spacing) + 1)
    return time + np.linspace(0.0, horizon, count)


def first_collision_time(
    times: ArrayLike,
    positions: ArrayLike,
    points_W: ArrayLike,
    radius: float,
    height_range: tuple[float | None, float | None] = (None, None),
) -> float:
    """The first of ``times`` (T,) at which the sphere of ``radius`` about ``positions``
    (T, 3) contains a point of ``points_W`` (3, P), or reaches below ``height_range[0]``
    or above ``height_range[1]`` (m; None: no bound); inf if none does."""
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    points_W = np.asarray(points_W, dtype=float).reshape(3, -1)
    floor, ceiling = height_range
    hit = np.zeros(len(times), dtype=bool)
    if floor is not None:
        hit |= positions[:, 2] - radius < floor
    if ceiling is not None:
        hit |= positions[:, 2] + radius > ceiling
    first = int(np.argmax(hit)) if hit.any() else len(times)
    # Only points within the padded bounding box of a run of samples can be hit by them:
    # runs in time order, up to the first hit.
    low, high = positions.min(axis=0) - radius, positions.max(axis=0) + radius
    near = points_W[:, np.all((points_W >= low[:, None]) & (points_W <= high[:, None]), axis=0)]
    for start in range(0, first, _SAMPLES_PER_BOX):
        block = positions[start : min(start + _SAMPLES_PER_BOX, first)]
        low, high = block.min(axis=0) - radius, block.max(axis=0) + radius
        inside = np.all((near >= low[:, None]) & (near <= high[:, None]), axis=0)
        if not inside.any():
            continue
        squared = ((block[:, :, None] - near[None, :, inside]) ** 2).sum(axis=1)  # (B, P)
        touched = (squared < radius**2).any(axis=1)
        if touched.any():
            first = start + int(np.argmax(touched))
            break
    return float(times[first]) if first < len(times) else math.inf


class DepthView:
    """What one depth image ``depth`` (H, W, m along the optical axis, 0: no return) of
    ``camera`` taken from ``X_WC`` shows: its points in W, computed once per reach, and
    ``remembered`` (3, M) points in W of earlier images (:func:`remember`).

    A check needs only the points that a body sphere on the plan can touch, and a point
    at Euclidean distance <= d from the camera has a depth <= d, so only those pixels are
    back-projected (:meth:`points_within`): over a 1 s horizon at 2 m/s, the pixels
    nearer than about 2.5 m, not the whole image.
    """

    def __init__(
        self,
        depth: np.ndarray,
        camera: DepthCameraConfig,
        X_WC: RigidTransform | np.ndarray,
        remembered: np.ndarray | None = None,
        stride: int = 1,
    ) -> None:
        depth = np.asarray(depth)
        if depth.shape != (camera.height, camera.width):
            raise ValueError(
                f"DepthView: depth must have shape ({camera.height}, {camera.width}), "
                f"got {depth.shape}"
            )
        self.depth = depth
        self.camera = camera
        self.X_WC = X_WC.GetAsMatrix4() if hasattr(X_WC, "GetAsMatrix4") else np.asarray(X_WC)
        # What the camera sees now, the image shows (as it is now): only the remembered
        # points out of its view are kept.
        remembered = np.zeros((3, 0)) if remembered is None else np.asarray(remembered)
        self.remembered = remembered[:, ~in_view(remembered.T, self.X_WC, camera)]
        self._stride = stride
        self._reach = -math.inf
        self._points = np.zeros((3, 0))

    @property
    def points_W(self) -> np.ndarray:
        """(3, P) every returning pixel's point in W."""
        return self.points_within(math.inf)

    def points_within(self, reach: float) -> np.ndarray:
        """(3, P) the points in W of the pixels (every ``stride``-th row and column)
        whose depth is at most ``reach`` (m) (and more: the points of the largest reach
        asked so far)."""
        if reach > self._reach:
            self._points = self.sparse_points(reach, self._stride)
            self._reach = reach
        return self._points

    def sparse_points(self, reach: float, stride: int) -> np.ndarray:
        """(3, P) the points in W of every ``stride``-th row and column's pixels whose
        depth is at most ``reach`` (m)."""
        from lflh_drake.depth_rendering import pixel_rays

        depth = self.depth[::stride, ::stride]
        near = (depth > 0.0) & (depth <= reach)
        p_C = pixel_rays(self.camera)[::stride, ::stride][near] * depth[near][:, None]
        return self.X_WC[:3, :3] @ p_C.T.astype(float) + self.X_WC[:3, 3:4]

    def obstacle_points(self, reach: float) -> np.ndarray:
        """(3, P) what the check tests the body against: the image's points within
        ``reach`` (:meth:`points_within`) and the remembered ones."""
        if self.remembered.shape[1] == 0:
            return self.points_within(reach)
        return np.hstack([self.points_within(reach), self.remembered])


def remember(
    remembered: np.ndarray,
    view: DepthView,
    position: ArrayLike,
    config: FlightSafetyConfig,
) -> np.ndarray:
    """(3, M) the points the check remembers after this step: the remembered ones out of
    the current view, then this image's (every ``config.memory_stride``-th pixel), all
    within ``config.memory_reach`` of the body at ``position`` (m).

    The camera sees nothing beside the body (at 0.3 m ahead its view is 0.5 m wide), so
    an obstacle that a turn or a curve brings alongside is known only from the images
    taken before: without this memory a stand-in planner's turning arcs grazed a pillar
    they had stopped for, and with a memory of the last 1.5 s only, a body hovering by a
    pillar forgot it and turned into it. What the current view covers, its image shows
    as it is now, so remembered points there are dropped (which also keeps a hovering
    body's memory from filling with copies of one obstacle). ``memory_reach`` 0: none.
    """
    if config.memory_reach <= 0.0:
        return np.zeros((3, 0))
    position = np.asarray(position, dtype=float)
    kept = remembered[:, ~in_view(remembered.T, view.X_WC, view.camera)]
    points = np.hstack([kept, view.sparse_points(config.memory_reach, config.memory_stride)])
    near = np.linalg.norm(points - position[:, None], axis=0) <= config.memory_reach
    return points[:, near]


def in_view(positions: ArrayLike, X_WC: np.ndarray, camera: DepthCameraConfig) -> np.ndarray:
    """(T,) bool: whether each of ``positions`` (T, 3) in W lies in the camera's view:
    ahead of it, within ``range_max`` along the optical axis and inside the frustum of
    its pixel centres."""
    X_WC = np.asarray(X_WC, dtype=float)
    p_C = (np.asarray(positions, dtype=float) - X_WC[:3, 3]) @ X_WC[:3, :3]
    depth = p_C[:, 2]
    ahead = depth > 0.0
    safe_depth = np.where(ahead, depth, 1.0)
    u, v = p_C[:, 0] / safe_depth, p_C[:, 1] / safe_depth
    # The outermost pixel centres' rays count as inside (their points, rounded, too).
    u_low = (0.5 - camera.cx) / camera.fx - _RAY_TOLERANCE
    u_high = (camera.width - 0.5 - camera.cx) / camera.fx + _RAY_TOLERANCE
    v_low = (0.5 - camera.cy) / camera.fy - _RAY_TOLERANCE
    v_high = (camera.height - 0.5 - camera.cy) / camera.fy + _RAY_TOLERANCE
    return (
        ahead
        & (depth <= camera.range_max)
        & (u >= u_low)
        & (u <= u_high)
        & (v >= v_low)
        & (v <= v_high)
    )


def clearances(
    positions: ArrayLike,
    points_W: ArrayLike,
    radius: float,
    height_range: tuple[float | None, float | None] = (None, None),
) -> np.ndarray:
    """(T,) the distance (m) from each of ``positions`` (T, 3) to the nearest point of
    ``points_W`` (3, P), the floor or the ceiling of ``height_range`` (None: none),
    clipped at ``radius``: nearer than ``radius`` is all a check needs to know."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    points_W = np.asarray(points_W, dtype=float).reshape(3, -1)
    result = np.full(len(positions), float(radius))
    floor, ceiling = height_range
    if floor is not None:
        result = np.minimum(result, positions[:, 2] - floor)
    if ceiling is not None:
        result = np.minimum(result, ceiling - positions[:, 2])
    low, high = positions.min(axis=0) - radius, positions.max(axis=0) + radius
    near = points_W[:, np.all((points_W >= low[:, None]) & (points_W <= high[:, None]), axis=0)]
    if near.shape[1]:
        squared = ((positions[:, :, None] - near[None]) ** 2).sum(axis=1).min(axis=1)
        result = np.minimum(result, np.sqrt(squared))
    return result


def body_clearance(
    position: ArrayLike, view: DepthView, radius: float, config: FlightSafetyConfig
) -> float:
    """m from the body centre at ``position`` to the nearest point of ``view`` (the image's
    and the remembered), the ground or the ceiling, clipped at ``radius``."""
    position = np.asarray(position, dtype=float).reshape(1, 3)
    reach = float(np.linalg.norm(position[0] - view.X_WC[:3, 3])) + radius
    heights = (config.ground_height, config.ceiling_height)
    return float(clearances(position, view.obstacle_points(reach), radius, heights)[0])


def plan_collision_time(
    plan: LocalPlan,
    time: float,
    view: DepthView,
    radius: float,
    config: FlightSafetyConfig,
    clearance: float = math.inf,
) -> float:
    """s from ``time`` to ``plan``'s first predicted collision within the horizon (inf:
    clear): a point of ``view`` in the body sphere of ``radius``, the ground or the
    ceiling, or (``config.require_seen``) a position the view does not show.

    ``clearance`` (m): the body's now (:func:`body_clearance`). Below ``radius`` (and
    with ``config.escape_tolerance``) the plan escapes instead: it collides where it
    comes nearer than min(clearance, its start's) less the tolerance (but never nearer
    than the body's sphere, ``radius - config.margin``, plus half the margin, and from
    nearer than that no nearer at all), or at the horizon's end if it is still inside
    ``radius`` there."""
    times = check_times(plan, time, config.horizon, config.max_sample_spacing)
    positions = plan.sample(times)
    heights = (config.ground_height, config.ceiling_height)
    reach = float(np.linalg.norm(positions - view.X_WC[:3, 3], axis=1).max()) + radius
    points_W = view.obstacle_points(reach)
    if config.escape_tolerance is not None and clearance < radius:
        along = clearances(positions, points_W, radius, heights)
        # Never nearer than the body's own sphere (radius - margin) plus half the margin
        # (else replanning every step could ratchet the body in a tolerance at a time),
        # and from nearer than that, no nearer at all.
        start = min(clearance, along[0])
        floor = min(start, max(start - config.escape_tolerance, radius - 0.5 * config.margin))
        hit = along < floor
        hit[-1] |= along[-1] < radius
        collision = float(times[np.argmax(hit)]) if hit.any() else math.inf
    else:
        collision = first_collision_time(times, positions, points_W, radius, heights)
    if config.require_seen:
        far = np.linalg.norm(positions - positions[0], axis=1) > config.blind_reach
        soon = times <= time + config.seen_horizon
        unseen = far & soon & ~in_view(positions, view.X_WC, view.camera)
        if unseen.any():
            collision = min(collision, float(times[np.argmax(unseen)]))
    return collision - time


# --------------------------------------------------------------------------- recoveries


def _local_plan(control: np.ndarray, knot_span: float, time: float, reason: str) -> LocalPlan:
    # Imported here: the Ego-Planner module loads CasADi (2 s), and the results columns
    # below are read by every ``lflh`` command line.
    from lflh_drake.navigation.ego_local_planner import LocalPlan

    return LocalPlan(control, knot_span, float(time), True, reason)


def _plan_through(
    samples: Callable[[np.ndarray], np.ndarray], duration: float, time: float, knot_span: float
) -> LocalPlan:
    """The B-spline whose control point k is ``samples((k - 1) knot_span)`` clipped to
    [0, duration] (so the curve passes within knot_span^2 |a| / 6 of the samples and
    ends at rest, its last three points equal), starting at ``time``."""
    count = math.ceil(duration / knot_span) + 4
    local = np.clip((np.arange(count) - 1.0) * knot_span, 0.0, duration)
    return _local_plan(samples(local), knot_span, time, "recovery")


def braking_plan(
    position: ArrayLike,
    velocity: ArrayLike,
    time: float,
    deceleration: float,
    knot_span: float = 0.1,
) -> LocalPlan:
    """Straight-line braking from (``position``, ``velocity``) to rest at a constant
    ``deceleration`` (m/s^2): it stops |v|^2 / (2 a) ahead after |v| / a s."""
    p0 = np.asarray(position, dtype=float)
    v0 = np.asarray(velocity, dtype=float)
    speed = float(np.linalg.norm(v0))
    if not deceleration > 0.0:
        raise ValueError(f"deceleration must be > 0 m/s^2, got {deceleration}")
    stop_time = speed / deceleration
    direction = v0 / speed if speed > 0.0 else np.zeros(3)

    def along(t: np.ndarray) -> np.ndarray:
        travelled = speed * t - 0.5 * deceleration * t**2
        return p0 + travelled[:, None] * direction

    # The first three control points pin the start to (p0, v0, the braking), as
    # Ego-Planner's start: no jump in the reference.
    control = _plan_through(along, stop_time, time, knot_span).control_points.copy()
    control[:3] = bspline.start_matrix(knot_span) @ np.stack([p0, v0, -deceleration * direction])
    return _local_plan(control, knot_span, time, "stop")


def arc_plan(
    position: ArrayLike,
    heading: float,
    sign: float,
    time: float,
    config: FlightSafetyConfig,
) -> LocalPlan:
    """From rest at ``position``, a horizontal circular arc of ``config.arc_radius`` that
    leaves along ``heading`` (rad, from +Wx) and turns left (``sign`` +1) or right (-1)
    by ``config.arc_angle``, starting and ending at rest (arc length s(t) = L (1 -
    cos(pi t / T)) / 2, peak speed ``config.arc_speed``)."""
    p0 = np.asarray(position, dtype=float)
    radius, angle = config.arc_radius, config.arc_angle
    length = radius * angle
    duration = 0.5 * math.pi * length / config.arc_speed
    forward = np.array([math.cos(heading), math.sin(heading), 0.0])
    left = np.array([-math.sin(heading), math.cos(heading), 0.0]) * math.copysign(1.0, sign)

    def along(t: np.ndarray) -> np.ndarray:
        swept = angle * 0.5 * (1.0 - np.cos(math.pi * t / duration))
        return (
            p0
            + radius * np.sin(swept)[:, None] * forward
            + radius * (1.0 - np.cos(swept))[:, None] * left
        )

    # From rest exactly: the first three control points at the start (p0, v = a = 0).
    control = _plan_through(along, duration, time, config.knot_span).control_points
    control[:3] = p0
    return _local_plan(control, config.knot_span, time, "recovery")


def vertical_plan(
    position: ArrayLike, step: float, time: float, config: FlightSafetyConfig
) -> LocalPlan:
    """From rest at ``position``, straight up (``step`` > 0, m) or down, starting and
    ending at rest (s(t) = |step| (1 - cos(pi t / T)) / 2, peak speed
    ``config.vertical_speed``). The SE(3) controller holds the yaw (no horizontal
    motion)."""
    p0 = np.asarray(position, dtype=float)
    duration = 0.5 * math.pi * abs(step) / config.vertical_speed

    def along(t: np.ndarray) -> np.ndarray:
        rise = step * 0.5 * (1.0 - np.cos(math.pi * t / duration))
        return p0 + rise[:, None] * np.array([0.0, 0.0, 1.0])

    control = _plan_through(along, duration, time, config.knot_span).control_points
    control[:3] = p0
    return _local_plan(control, config.knot_span, time, "vertical")


# --------------------------------------------------------------------------- state machine


def goal_side(position: ArrayLike, yaw: float, goal: ArrayLike) -> float:
    """+1 if ``goal`` lies to the left of the heading ``yaw`` (or straight ahead or
    behind), -1 if to the right."""
    offset = np.asarray(goal, dtype=float)[:2] - np.asarray(position, dtype=float)[:2]
    cross = math.cos(yaw) * offset[1] - math.sin(yaw) * offset[0]
    return -1.0 if cross < 0.0 else 1.0


def decide_flight(
    previous: FlightDeploymentState,
    time: float,
    position: np.ndarray,
    velocity: np.ndarray,
    yaw: float,
    goal: np.ndarray,
    view: DepthView,
    propose: Callable[[], LocalPlan],
    radius: float,
    deceleration: float,
    config: FlightSafetyConfig = FlightSafetyConfig(),  # noqa: B008
    propose_detours: Callable[[Sequence[float]], Sequence[LocalPlan]] | None = None,
) -> FlightDecision:
    """One planning step at ``time``: f_theta's plan (``propose()``) if the check finds
    it clear, else the recovery the module docstring describes.

    Args:
        previous: the memory of the last step.
        position, velocity, yaw: the body's odometry (m, m/s, rad).
        goal: the global goal (m), whose side the first turn takes.
        view: the current depth image.
        radius: the body sphere (m); ``config.margin`` is added.
        deceleration: m/s^2 of the braking plan (the controller's acceleration limit).
        propose_detours: f_theta's plans to the local goal turned by each of the angles
            (rad, about z; ``config.detour_angles``); None: no detours.
    """
    proposal = propose()
    if not config.check:
        return FlightDecision(proposal, FlightBranch.NETWORK, FlightDeploymentState(), math.nan)
    checked_radius = radius + config.margin
    clearance = math.inf
    if config.escape_tolerance is not None:
        clearance = body_clearance(position, view, checked_radius, config)

    def clear(plan: LocalPlan, check_config: FlightSafetyConfig = config) -> bool:
        return math.isinf(
            plan_collision_time(plan, time, view, checked_radius, check_config, clearance)
        )

    collision = plan_collision_time(proposal, time, view, checked_radius, config, clearance)
    if math.isinf(collision):
        return FlightDecision(proposal, FlightBranch.NETWORK, FlightDeploymentState(), collision)
    if config.detour_angles and propose_detours is not None:
        for detour in propose_detours(config.detour_angles):
            if clear(detour):
                return FlightDecision(
                    detour, FlightBranch.DETOUR, FlightDeploymentState(), collision
                )

    def finish(plan: LocalPlan, branch: FlightBranch, mode: FlightMode, sign: float):
        return FlightDecision(plan, branch, FlightDeploymentState(mode, sign, plan), collision)

    mode, sign, recovery = previous.mode, previous.turn_sign, previous.recovery
    speed = float(np.linalg.norm(velocity))
    if mode == FlightMode.DRIVE:
        plan = braking_plan(position, velocity, time, deceleration, config.knot_span)
        return finish(plan, FlightBranch.STOP, FlightMode.STOPPING, goal_side(position, yaw, goal))
    if mode == FlightMode.STOPPING and speed > config.stop_speed:
        return finish(recovery, FlightBranch.STOP, mode, sign)
    if mode == FlightMode.TURNING and time < recovery.end_time:
        return finish(
            recovery, _RECOVERY_BRANCHES.get(recovery.reason, FlightBranch.TURN), mode, sign
        )
    # At rest (or an arc done): the next arc, toward the kept side first.
    for side in (sign, -sign):
        arc = arc_plan(position, yaw, side, time, config)
        if clear(arc):
            return finish(arc, FlightBranch.TURN, FlightMode.TURNING, side)
    # Behind the camera, above and below it only the remembered images tell what is there.
    unseen_ok = dataclasses.replace(config, require_seen=False)
    for side in (sign, -sign) if config.back_both_sides else (sign,):
        back = arc_plan(position, yaw + math.pi, side, time, config)
        back = _local_plan(back.control_points, back.knot_span, back.start_time, "back")
        if clear(back, unseen_ok):
            return finish(back, FlightBranch.BACK, FlightMode.TURNING, sign)
    if config.vertical_step is not None:
        toward_goal = 1.0 if goal[2] >= position[2] else -1.0
        for direction in (toward_goal, -toward_goal):
            step = vertical_plan(position, direction * config.vertical_step, time, config)
            if clear(step, unseen_ok):
                return finish(step, FlightBranch.VERTICAL, FlightMode.TURNING, sign)
    hold = _local_plan(np.repeat(position[None], 4, axis=0), config.knot_span, time, "hold")
    return finish(hold, FlightBranch.HOLD, FlightMode.STOPPING, sign)


# The branch a recovery plan being flown counts in, by its reason.
_RECOVERY_BRANCHES = {"back": FlightBranch.BACK, "vertical": FlightBranch.VERTICAL}
