"""One trial of the quadrotor's evaluation (LfLH Table III, the authors' ``ego_timer``).

A trial flies in its own forest (a preset generated with seed S + trial, or one forest
file) from the forest's clear start to random goals, each at least ``goal_separation``
(20 m) horizontally from the one before and reachable at the flight altitude, a goal
being reached within ``goal_tolerance`` (2 m), until the body sphere collides or the
cap (``max_minutes``, 20 simulated minutes) is hit::

    GoalSequence -goal-> [planner (+ its sensors)] -reference-> Se3Controller -> rotors
        ^ state              ^ state                                ^ state    quadrotor -+
        +--------------------+--------------------------------------+---------------------+

The planner comes from a :data:`~lflh_drake.diagrams.uav_collection.PlannerFactory`
(the one contract of the quadrotor's planners: it adds the planner and whatever sensors
it needs, such as Ego-Planner's depth camera, wires ``state`` and ``goal`` and returns
the ``reference`` output). A :class:`~lflh_drake.uav.monitor.FlightMonitor` checks the
swept body sphere against the true forest after every step and splits the flown
distance among the goals; afterwards each goal's shortest path l_i is found from where
it was issued to where it first comes within the goal tolerance, where a flight to it
ends (:func:`lflh_drake.uav.paths.shortest_path`), and the trial's SPL follows
(:func:`lflh_drake.metrics.success_weighted_path_length`) over the goals reached or
failed by the collision (the goal the cap cuts short is neither).

The first goal is drawn before the flight: the body starts at rest yawed toward it, so
a forward-looking camera sees the way.

Every random number comes from (seed, trial): the forest (seed + trial) and the goals
(``SeedSequence([seed + trial, 1])``), and the planner's own seed (seed + trial).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, OutputPort, System
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from lflh_drake.diagrams.uav_collection import PlannerFactory, PlannerWiring, ego_planner
from lflh_drake.forests import Forest, resolve_forest
from lflh_drake.io import replay_meshcat
from lflh_drake.metrics import success_weighted_path_length
from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.systems.depth_camera import DepthCamera
from lflh_drake.systems.goal_sequence import GoalSequence
from lflh_drake.systems.oracle_planner import OraclePlanner
from lflh_drake.systems.quadrotor import QuadrotorHandles, add_quadrotor
from lflh_drake.systems.se3_controller import Se3Controller
from lflh_drake.uav.monitor import FlightMonitor, FlightOutcome
from lflh_drake.uav.paths import (
    FlightPlane,
    ForestClearance,
    GoalDraws,
    SweptSphereCheck,
    flight_plane,
    shortest_path,
)
from lflh_drake.uav.safety import DEFAULT_FLIGHT_DEPLOYMENT, flight_deployment

GOAL_TOLERANCE = 2.0  # m, a goal counts as reached this close (3D)
GOAL_SEPARATION = 20.0  # m, horizontal, from the previous goal (the first from the start)
GOAL_CLEARANCE = 0.5  # m, from a goal to every obstacle (Ego-Planner's safety distance)
PATH_RESOLUTION = 0.05  # m, the grid of the shortest paths (its error: uav/paths.py)
GOAL_CHECK_PERIOD = 0.01  # s, how often arrival is checked
STATE_LOG_PERIOD = 0.04  # s, the logged trajectory (replays, plots)
_GOAL_STREAM = 1  # the goals' random stream, beside the forest's
DEFAULT_LFLH_WEIGHTS = "quadrotor-2.0"  # the shipped planner ``--planner lflh`` flies


def oracle_planner(wiring: PlannerWiring) -> OutputPort:
    """The oracle stand-in (:class:`OraclePlanner`): the true forest's shortest path."""
    planner = wiring.builder.AddNamedSystem(
        "planner", OraclePlanner(wiring.forest, wiring.quadrotor)
    )
    wiring.builder.Connect(wiring.state, planner.GetInputPort("state"))
    wiring.builder.Connect(wiring.goal, planner.GetInputPort("goal"))
    return planner.GetOutputPort("reference")


def lflh_planner(
    wiring: PlannerWiring,
    weights: str = DEFAULT_LFLH_WEIGHTS,
    deployment: str = DEFAULT_FLIGHT_DEPLOYMENT,
    deployment_overrides: Mapping | None = None,
) -> OutputPort:
    """The learned planner f_theta (:class:`DepthLfLHPlanner`, ``weights`` a file or a
    shipped name, deployed as the ``deployment`` preset of
    :data:`~lflh_drake.uav.safety.FLIGHT_DEPLOYMENT_PRESETS` with the
    ``deployment_overrides`` of its fields) on its own depth camera, of
    the preset its network was trained on, rendering the forest at the camera's rate;
    each frame is checked at the camera pose it was taken from."""
    from lflh_drake.systems.depth_lflh_planner import DepthLfLHPlanner  # torch: only here

    planner = wiring.builder.AddNamedSystem(
        "lflh_planner",
        DepthLfLHPlanner.from_weights(
            weights,
            robot=wiring.quadrotor,
            safety=flight_deployment(deployment, deployment_overrides or None),
        ),
    )
    camera = wiring.builder.AddNamedSystem(
        "depth_camera", DepthCamera(planner.camera, wiring.forest.obstacles, seed=wiring.seed)
    )
    wiring.builder.Connect(wiring.state, camera.GetInputPort("state"))
    wiring.builder.Connect(camera.GetOutputPort("depth_image"), planner.GetInputPort("depth_image"))
    wiring.builder.Connect(camera.GetOutputPort("X_WC"), planner.GetInputPort("X_WC"))
    wiring.builder.Connect(wiring.state, planner.GetInputPort("state"))
    wiring.builder.Connect(wiring.goal, planner.GetInputPort("goal"))
    return planner.GetOutputPort("reference")


# The planners of ``lflh uav evaluate --planner``.
EVALUATION_PLANNERS: dict[str, PlannerFactory] = {
    "ego": ego_planner,
    "lflh": lflh_planner,
    "oracle": oracle_planner,
}


def evaluation_planner(
    name: str,
    weights: str | None = None,
    deployment: str | None = None,
    deployment_overrides: Mapping | None = None,
) -> PlannerFactory:
    """The factory of ``--planner name`` (``weights``, ``deployment`` and its field
    overrides: the LfLH planner's, default :data:`DEFAULT_LFLH_WEIGHTS` and ``full``); a
    picklable module-level callable."""
    if name not in EVALUATION_PLANNERS:
        raise ValueError(f"unknown planner '{name}', expected one of {sorted(EVALUATION_PLANNERS)}")
    if name == "lflh":
        return functools.partial(
            lflh_planner,
            weights=weights or DEFAULT_LFLH_WEIGHTS,
            deployment=deployment or DEFAULT_FLIGHT_DEPLOYMENT,
            deployment_overrides=dict(deployment_overrides or {}),
        )
    return EVALUATION_PLANNERS[name]


@dataclass(frozen=True)
class TrialSettings:
    """Everything that determines one trial (SI units; ``max_minutes`` in minutes)."""

    trial: int = 0
    seed: int = 0
    forest: str = "lflh"  # a preset (generated with seed + trial) or a forest file
    planner: str = "ego"
    weights: str | None = None
    deployment: str | None = None  # the LfLH planner's preset (None: full)
    # (field, value) pairs overriding the preset's FlightSafetyConfig
    deployment_overrides: tuple = ()
    max_minutes: float = 20.0
    goal_tolerance: float = GOAL_TOLERANCE
    goal_separation: float = GOAL_SEPARATION
    goal_clearance: float = GOAL_CLEARANCE
    path_resolution: float = PATH_RESOLUTION
    quadrotor: QuadrotorConfig = QUADROTOR

    def __post_init__(self) -> None:
        if self.trial < 0 or self.seed < 0:
            raise ValueError(f"trial and seed must be >= 0, got {self.trial}, {self.seed}")
        if not self.max_minutes > 0.0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")
        for name in ("goal_tolerance", "goal_separation", "goal_clearance", "path_resolution"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.goal_separation <= self.goal_tolerance:
            raise ValueError("goal_separation must exceed goal_tolerance")

    @property
    def trial_seed(self) -> int:
        """seed + trial: the forest's seed (for a preset) and the root of the others."""
        return self.seed + self.trial

    @property
    def duration(self) -> float:
        """The cap (s of simulated time)."""
        return 60.0 * self.max_minutes

    def load_forest(self) -> Forest:
        return resolve_forest(self.forest, self.trial_seed)


@dataclass
class UavHandles:
    """The systems and logger of a built evaluation diagram."""

    quadrotor: QuadrotorHandles
    controller: Se3Controller
    goals: GoalSequence
    state_log: VectorLogSink
    planner: System | None  # the subsystem with a ``status`` output (Ego-Planner's), if any
    branch_log: VectorLogSink | None = None  # the planner's ``branch`` output, if it has one


def build_closed_loop_uav(
    forest: Forest,
    goals: GoalDraws | np.ndarray,
    planner: PlannerFactory,
    *,
    robot: QuadrotorConfig = QUADROTOR,
    seed: int = 0,
    goal_tolerance: float = GOAL_TOLERANCE,
    meshcat: Meshcat | None = None,
) -> tuple[Diagram, UavHandles]:
    """Wire the quadrotor, its SE(3) controller, a goal sequence and a planner.

    Args:
        forest: what the planner's sensors see (and what an oracle plans in).
        goals: the goal sequence (a :class:`GoalDraws` or a (K, 3) array).
        planner: adds the planner (and its sensors) and returns its ``reference``.
        robot: the quadrotor; seed: the planner's seed.
        meshcat: if given, the quadrotor is drawn (``run_trial`` draws the forest).

    The diagram exports ``state`` and ``goal``.
    """
    builder = DiagramBuilder()
    quadrotor = add_quadrotor(builder, robot, meshcat)
    controller = builder.AddNamedSystem("se3_controller", Se3Controller(robot))
    builder.Connect(quadrotor.state_output, controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("propeller_force"), quadrotor.propeller_force_input)
    sequence = builder.AddNamedSystem(
        "goal_sequence", GoalSequence(goals, goal_tolerance, GOAL_CHECK_PERIOD)
    )
    builder.Connect(quadrotor.state_output, sequence.GetInputPort("state"))
    reference = planner(
        PlannerWiring(
            builder, quadrotor.state_output, sequence.GetOutputPort("goal"), forest, robot, seed
        )
    )
    builder.Connect(reference, controller.GetInputPort("reference"))
    # A planner with a ``branch`` output (the LfLH planner's FlightBranch) is logged once
    # per planning step, as the Jackal's LfLHPlanner is.
    source = reference.get_system()
    branch_log = None
    if source.HasOutputPort("branch"):
        branch_log = LogVectorOutput(
            source.GetOutputPort("branch"), builder, getattr(source, "period", 0.1)
        )
    state_log = LogVectorOutput(quadrotor.state_output, builder, STATE_LOG_PERIOD)
    builder.ExportOutput(quadrotor.state_output, "state")
    builder.ExportOutput(sequence.GetOutputPort("goal"), "goal")
    diagram = builder.Build()
    handles = UavHandles(
        quadrotor=quadrotor,
        controller=controller,
        goals=sequence,
        state_log=state_log,
        planner=next((s for s in diagram.GetSystems() if s.HasOutputPort("status")), None),
        branch_log=branch_log,
    )
    return diagram, handles


@dataclass
class TrialResult:
    """One trial: its outcome, the goals' shortest paths, and the flown trajectory."""

    settings: TrialSettings
    outcome: FlightOutcome
    shortest: np.ndarray  # (G,) l_i (m) of outcome.attempts
    spl: float  # over the counted attempts; NaN without any
    wall_s: float
    planner_status: dict = field(default_factory=dict)
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 13)))  # t, 12-state
    # share_steps_<branch> / share_distance_<branch> of the FlightBranch values (the LfLH
    # planner's; empty for planners without branches)
    branch_shares: dict[str, float] = field(default_factory=dict)

    def to_row(self) -> dict:
        """The trial's ``results.csv`` row (see :mod:`lflh_drake.uav.evaluation`)."""
        outcome = self.outcome
        counted = [a for a in outcome.attempts if a.counted]
        return {
            "trial": self.settings.trial,
            "seed": self.settings.trial_seed,
            "survival_time_s": outcome.end_time,
            "survival_distance_m": outcome.distance,
            "goals_reached": outcome.goals_reached,
            "goals_attempted": len(outcome.attempts),
            "goals_counted": len(counted),
            "spl": self.spl,
            "end": outcome.end,
            "min_clearance_m": outcome.min_clearance,
            "collision_x": _coordinate(outcome.collision_point, 0),
            "collision_y": _coordinate(outcome.collision_point, 1),
            "collision_z": _coordinate(outcome.collision_point, 2),
            "wall_s": self.wall_s,
            "real_time_factor": outcome.end_time / max(self.wall_s, 1e-9),
            "steps": outcome.steps,
            "clearance_queries": outcome.clearance_queries,
            "planning_steps": self.planner_status.get("num_replans"),
            "planning_failures": self.planner_status.get("num_failures"),
            "emergency_stops": self.planner_status.get("num_emergency_stops"),
            "planning_ms_per_step": self.planner_status.get("planning_ms_per_step", math.nan),
            **self.branch_shares,
            "error": "",
        }

    def goal_rows(self) -> list[dict]:
        """One ``goals.csv`` row per goal attempted (the cap's cut goal included)."""
        return [
            {
                "trial": self.settings.trial,
                "goal": attempt.index,
                "success": attempt.success,
                "shortest_m": float(length),
                "flown_m": attempt.flown,
                "time_s": attempt.end_time - attempt.issued_time,
                "outcome": attempt.outcome,
                "counted": attempt.counted,
                "issued_time_s": attempt.issued_time,
                "from_x": attempt.issued_from[0],
                "from_y": attempt.issued_from[1],
                "from_z": attempt.issued_from[2],
                "goal_x": attempt.goal[0],
                "goal_y": attempt.goal[1],
                "goal_z": attempt.goal[2],
            }
            for attempt, length in zip(self.outcome.attempts, self.shortest, strict=True)
        ]


def _coordinate(point: np.ndarray | None, axis: int) -> float:
    return math.nan if point is None else float(point[axis])


def _planner_status(handles: UavHandles, context: Context) -> dict:
    """The planner's counters from its ``status`` output (Ego-Planner's, the LfLH
    planner's), if it has one, and ``planning_ms_per_step``: the planner's CPU time per
    10 Hz planning step (Ego-Planner: its depth fusion, checks and replans, over its
    replans; LfLH: image to points, f_theta and the check, over its steps)."""
    planner = handles.planner
    if planner is None:
        return {}
    planner_context = planner.GetMyContextFromRoot(context)
    status = planner.GetOutputPort("status").Eval(planner_context)
    names = ("num_replans", "num_failures", "num_emergency_stops")
    counters = {name: getattr(status, name) for name in names if hasattr(status, name)}
    seconds, steps = math.nan, 0
    if hasattr(status, "planning_time_s"):
        seconds, steps = status.planning_time_s, status.num_replans
    elif hasattr(planner, "flight") and planner.flight(planner_context) is not None:
        times = planner.flight(planner_context).times
        seconds, steps = times.fusion + times.check + times.replan, times.replans
    counters["planning_ms_per_step"] = 1000.0 * seconds / steps if steps else math.nan
    return counters


def _branch_shares(handles: UavHandles, context: Context, states: np.ndarray) -> dict:
    if handles.branch_log is None:
        return {}
    from lflh_drake.diagrams.closed_loop_ugv import branch_shares
    from lflh_drake.uav.safety import FlightBranch

    log = handles.branch_log.FindLog(context)
    return branch_shares(
        log.sample_times(), log.data()[0], states, FlightBranch, position_columns=slice(1, 4)
    )


def _initial_state(start: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """At rest at ``start``, yawed toward ``facing`` (so a forward camera sees the way)."""
    state = np.zeros(12)
    state[0:3] = start
    state[5] = math.atan2(facing[1] - start[1], facing[0] - start[0])
    return state


def shortest_paths(
    plane: FlightPlane, outcome: FlightOutcome, goals: GoalDraws, tolerance: float
) -> np.ndarray:
    """(G,) l_i (m) of each attempt: the shortest path from where it was issued to where
    it first comes within ``tolerance`` of its goal (where the flight to it ends)."""
    return np.array(
        [
            shortest_path(plane, a.issued_from, a.goal, goals.reachable, tolerance)[0]
            for a in outcome.attempts
        ]
    )


_REPLAY_MESHCAT: Meshcat | None = None


def _replay_meshcat() -> Meshcat:
    """One Meshcat per process, reused between trials (each holds a port)."""
    global _REPLAY_MESHCAT
    if _REPLAY_MESHCAT is None:
        _REPLAY_MESHCAT = replay_meshcat()
    return _REPLAY_MESHCAT


def run_trial(
    settings: TrialSettings,
    planner_factory: PlannerFactory | None = None,
    record_html: str | Path | None = None,
    progress: Callable[[float], None] | None = None,
) -> TrialResult:
    """Fly one trial of ``settings``; with ``record_html`` write a Meshcat replay there.

    ``planner_factory`` overrides the planner ``settings.planner`` names (tests, new
    planners). ``progress``, if given, is called with the simulated time every second.
    Raises ValueError for a start that is not clear of the forest.
    """
    started = time.perf_counter()
    robot = settings.quadrotor
    forest = settings.load_forest()
    start = np.array(forest.start, dtype=float)
    clearance = ForestClearance(forest)
    if clearance(start[None])[0] <= robot.collision_radius:
        raise ValueError(f"{forest.source}: the start {start.tolist()} is not clear of obstacles")
    plane = flight_plane(forest, start[2], robot.collision_radius, settings.path_resolution)
    goals = GoalDraws(
        forest,
        plane,
        start,
        np.random.SeedSequence([settings.trial_seed, _GOAL_STREAM]),
        settings.goal_separation,
        settings.goal_clearance,
    )
    if planner_factory is None:
        planner_factory = evaluation_planner(
            settings.planner,
            settings.weights,
            settings.deployment,
            dict(settings.deployment_overrides),
        )
    meshcat = None
    if record_html is not None:
        meshcat = _replay_meshcat()
        meshcat.Delete()
        meshcat.DeleteRecording()
    diagram, handles = build_closed_loop_uav(
        forest,
        goals,
        planner_factory,
        robot=robot,
        seed=settings.trial_seed,
        goal_tolerance=settings.goal_tolerance,
        meshcat=meshcat,
    )
    sweep = SweptSphereCheck(clearance, robot.collision_radius)
    monitor = FlightMonitor(handles.quadrotor.plant, handles.goals, sweep)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    handles.quadrotor.plant.GetMyMutableContextFromRoot(context).SetContinuousState(
        _initial_state(start, goals[0])
    )
    simulator.set_monitor(monitor)
    if meshcat is not None:
        from lflh_drake.forests.plotting import add_forest_to_meshcat

        add_forest_to_meshcat(meshcat, forest)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(1.0 / 0.04, False)
    if monitor.outcome.end is None:
        for end_time in [*np.arange(1.0, settings.duration, 1.0), settings.duration]:
            simulator.AdvanceTo(float(end_time))
            if progress is not None:
                progress(context.get_time())
            if monitor.outcome.end is not None:
                break
    outcome = monitor.finish(context.get_time())
    shortest = shortest_paths(plane, outcome, goals, settings.goal_tolerance)
    counted = [k for k, a in enumerate(outcome.attempts) if a.counted]
    spl = success_weighted_path_length(
        [outcome.attempts[k].success for k in counted],
        shortest[counted],
        [outcome.attempts[k].flown for k in counted],
    )
    log = handles.state_log.FindLog(context)
    states = np.column_stack([log.sample_times(), log.data().T])
    if meshcat is not None:
        meshcat.StopRecording()
        _draw_flight(meshcat, outcome, states)
        meshcat.PublishRecording()
        from lflh_drake.io import atomic_write_text

        atomic_write_text(record_html, meshcat.StaticHtml())
    return TrialResult(
        settings=settings,
        outcome=outcome,
        shortest=shortest,
        spl=spl,
        wall_s=time.perf_counter() - started,
        planner_status=_planner_status(handles, context),
        states=states,
        branch_shares=_branch_shares(handles, context, states),
    )


def _draw_flight(meshcat: Meshcat, outcome: FlightOutcome, states: np.ndarray) -> None:
    """The flown path, every goal attempted (green reached, red not) and the contact."""
    if len(states) >= 2:
        meshcat.SetLine("/lflh/path", states[:, 1:4].T.copy(), 2.0, Rgba(0.1, 0.4, 0.9, 1.0))
    for attempt in outcome.attempts:
        colour = Rgba(0.1, 0.8, 0.2, 0.5) if attempt.success else Rgba(0.9, 0.2, 0.1, 0.5)
        path = f"/lflh/goals/{attempt.index}"
        meshcat.SetObject(path, Sphere(0.3), colour)
        meshcat.SetTransform(path, RigidTransform(attempt.goal))
    if outcome.collision_point is not None:
        meshcat.SetObject("/lflh/collision", Sphere(0.25), Rgba(1.0, 0.0, 0.0, 0.8))
        meshcat.SetTransform("/lflh/collision", RigidTransform(outcome.collision_point))
