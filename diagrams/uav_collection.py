"""Flight-data collection for the quadrotor (LfLH section IV-B): fly, record the motion.

Two policies write the same ``plans.npz`` (:mod:`lflh_drake.datasets.quadrotor`):

- ``ego`` (the paper's way): a planner flies to random goals in a forest, re-issued
  within 5 m (:class:`~lflh_drake.systems.random_goals.RandomGoals`)::

      RandomSource -> RandomGoals -goal-> [planner] -reference-> Se3Controller -> rotors
                          ^ state            ^ state (+ its own sensors)     quadrotor -+
                          +------------------+-----------------------------------------+

  The planner comes from a :data:`PlannerFactory`, which adds whatever it needs (Ego-
  Planner and its depth camera, or the obstacle-blind stand-in) and returns its
  ``reference`` output. A collision of the body sphere with the forest
  (:func:`lflh_drake.forests.distance_to_obstacles`) ends the flight segment: it is
  logged, and the flight restarts at rest from a random free point with every system
  reset (the simulation clock runs on).
- ``random`` (the paper's future work): the 3D pi_rand
  (:class:`~lflh_drake.systems.random_flight_exploration.RandomFlightExploration`) in
  open space, so the data needs no planner at all::

      RandomSource -> RandomFlightExploration -reference-> Se3Controller -> quadrotor

Only the motion is recorded: the plant's state at 200 Hz (dt = 0.005 s), from which the
acceleration is the central difference of the velocity. Every random number comes from
the seed: same settings, same file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.geometry import Meshcat, Rgba
from pydrake.systems.analysis import Simulator, SimulatorStatus
from pydrake.systems.framework import (
    Context,
    Diagram,
    DiagramBuilder,
    EventStatus,
    OutputPort,
)
from pydrake.systems.primitives import LogVectorOutput, RandomSource, VectorLogSink

from lflh_drake.datasets.quadrotor import (
    PLAN_DT,
    PLAN_LENGTH,
    QuadrotorPlanDataset,
    cut_quadrotor_plans,
)
from lflh_drake.forests import Forest, distance_to_obstacles, random_free_point, resolve_forest
from lflh_drake.navigation.ego_local_planner import EgoLocalPlannerConfig
from lflh_drake.navigation.voxel_map import VoxelMapConfig
from lflh_drake.robots import QUADROTOR, DepthCameraConfig, QuadrotorConfig
from lflh_drake.systems.depth_camera import DepthCamera
from lflh_drake.systems.ego_planner_system import EgoPlannerSystem
from lflh_drake.systems.quadrotor import QuadrotorHandles, add_quadrotor
from lflh_drake.systems.random_flight_exploration import RandomFlightExploration
from lflh_drake.systems.random_goals import RandomGoals
from lflh_drake.systems.se3_controller import Se3Controller
from lflh_drake.systems.straight_line_planner import StraightLinePlanner
from lflh_drake.uav import PLANNERS, POLICIES
from lflh_drake.uav.exploration import FlightExplorationConfig
from lflh_drake.uav.goals import GoalConfig

# Open space: the random policy starts here, at rest, facing +x.
OPEN_SPACE_START = (0.0, 0.0, 1.5)
# Ego-Planner's mapping reads every 4th pixel of its 640 x 480 camera in each direction
# (field notes sec. 10: pixel spacing 0.05 m at 5 m, half a voxel): render exactly those
# 160 x 120 rays of the 640 x 480 camera's geometry (DepthCameraConfig.strided) and fuse
# every one of them.
EGO_CAMERA = DepthCameraConfig().strided(4)
# The SE(3) controller's tracking error on Ego-Planner's plans (m, with room to spare:
# 1.5 cm at most in the tuning flights), covered by the map's inflation with the body.
TRACKING_MARGIN = 0.05
# The collision monitor checks the obstacles within this horizontal radius (m) of a
# centre and takes a new centre once the body is half of it away.
_MONITOR_RADIUS = 6.0


@dataclass(frozen=True)
class PlannerWiring:
    """What a :data:`PlannerFactory` gets: the builder's ports of the body ``state`` and
    the ``goal``, the forest (for the planner's sensors), the quadrotor and the seed."""

    builder: DiagramBuilder
    state: OutputPort
    goal: OutputPort
    forest: Forest
    quadrotor: QuadrotorConfig
    seed: int


# Adds a planner (and any sensors it needs) to wiring.builder, connects wiring.state and
# wiring.goal to it and returns its reference output: a Trajectory of p_W, 3 rows, in
# absolute time, as the Se3Controller's reference input takes it.
PlannerFactory = Callable[[PlannerWiring], OutputPort]


def straight_line_planner(wiring: PlannerWiring) -> OutputPort:
    """The obstacle-blind stand-in (:class:`StraightLinePlanner`)."""
    planner = wiring.builder.AddNamedSystem("planner", StraightLinePlanner(wiring.quadrotor))
    wiring.builder.Connect(wiring.state, planner.GetInputPort("state"))
    wiring.builder.Connect(wiring.goal, planner.GetInputPort("goal"))
    return planner.GetOutputPort("reference")


def ego_planner_config(quadrotor: QuadrotorConfig = QUADROTOR) -> EgoLocalPlannerConfig:
    """Ego-Planner as it flies here: its defaults but for three choices.

    - **Inflation** ``quadrotor.collision_radius + TRACKING_MARGIN`` (0.25 m, 3 voxels).
      A point outside the inflated map lies at least ``inflation_voxels * resolution``
      from every mapped surface point, so an accepted plan keeps the whole body sphere
      clear as flown. Ego-Planner's 0.099 m (one voxel) suits its smaller drone and a
      harness that called a collision only when >= 500 depth pixels of the central
      60 x 60 read under 0.25 m; here the 0.2 m sphere is checked against the true
      geometry, and with 0.099 m it grazed (0.17-0.24 m from obstacles' surfaces).
    - **Speed limit on the norm** (``feasibility_norm="speed"``): Ego-Planner bounds
      each axis, which let it fly 2.4-2.5 m/s on diagonals; the issue's v_max is 2.0 m/s,
      the speed the collected data claim.
    - **Pixels**: the image is :data:`EGO_CAMERA` (already every 4th pixel), so hits come
      from every pixel; free space from every 4th of those, as misses only clear voxels
      that a hit set (noise-free depth sets none falsely) and they erode thin ring tubes.
    """
    return EgoLocalPlannerConfig(
        max_velocity=quadrotor.max_velocity,
        max_acceleration=quadrotor.max_acceleration,
        feasibility_norm="speed",
        voxel_map=VoxelMapConfig(
            stride=1, free_stride=4, inflation=quadrotor.collision_radius + TRACKING_MARGIN
        ),
    )


def add_ego_planner(
    wiring: PlannerWiring,
    depth_image: OutputPort,
    camera: DepthCameraConfig = EGO_CAMERA,
    camera_pose: OutputPort | None = None,
    config: EgoLocalPlannerConfig | None = None,
) -> OutputPort:
    """An :class:`EgoPlannerSystem` fed by ``depth_image`` (an abstract (H, W) float32
    image of ``camera``) taken from ``camera_pose`` (an abstract X_WC; None: from the
    current state), with ``config`` (default :func:`ego_planner_config` of the
    quadrotor)."""
    config = ego_planner_config(wiring.quadrotor) if config is None else config
    planner = wiring.builder.AddNamedSystem(
        "ego_planner", EgoPlannerSystem(camera, config, seed=wiring.seed)
    )
    wiring.builder.Connect(depth_image, planner.GetInputPort("depth_image"))
    if camera_pose is not None:
        wiring.builder.Connect(camera_pose, planner.GetInputPort("X_WC"))
    wiring.builder.Connect(wiring.state, planner.GetInputPort("state"))
    wiring.builder.Connect(wiring.goal, planner.GetInputPort("goal"))
    return planner.GetOutputPort("reference")


def ego_planner(wiring: PlannerWiring) -> OutputPort:
    """Ego-Planner on its own depth camera (:data:`EGO_CAMERA`, rendering the forest at
    30 Hz): each frame is fused at the camera pose it was taken from."""
    camera = wiring.builder.AddNamedSystem(
        "depth_camera", DepthCamera(EGO_CAMERA, wiring.forest.obstacles, seed=wiring.seed)
    )
    wiring.builder.Connect(wiring.state, camera.GetInputPort("state"))
    return add_ego_planner(
        wiring, camera.GetOutputPort("depth_image"), EGO_CAMERA, camera.GetOutputPort("X_WC")
    )


FLIGHT_PLANNERS: dict[str, PlannerFactory] = dict(
    zip(PLANNERS, (ego_planner, straight_line_planner), strict=True)
)


@dataclass(frozen=True)
class UavCollectionSettings:
    """Everything that determines a flight-collection run (and so its ``plans.npz``).

    ``forest`` (a preset or a forest file) and ``planner`` (a :data:`FLIGHT_PLANNERS`
    name) are used by the ``ego`` policy only; the forest preset is generated with
    ``seed``. ``restart_clearance`` and ``restart_height`` place the body after a
    collision.
    """

    policy: str = "ego"
    minutes: float = 10.0
    seed: int = 0
    stride: int = 100  # odometry points between plan starts (0.5 s)
    plan_length: int = PLAN_LENGTH
    forest: str = "record"
    planner: str = "ego"
    quadrotor: QuadrotorConfig = QUADROTOR
    exploration: FlightExplorationConfig = field(default_factory=FlightExplorationConfig)
    goals: GoalConfig = field(default_factory=GoalConfig)
    restart_clearance: float = 1.0  # m from the nearest obstacle
    restart_height: tuple[float, float] = (1.0, 2.0)  # m

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"unknown policy '{self.policy}', expected one of {POLICIES}")
        if self.policy == "ego" and self.planner not in FLIGHT_PLANNERS:
            raise ValueError(
                f"unknown planner '{self.planner}', expected one of {sorted(FLIGHT_PLANNERS)}"
            )
        if not self.minutes > 0.0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        if self.seed < 0 or self.seed >= 2**32:
            raise ValueError(f"seed must be in [0, 2^32), got {self.seed}")
        if self.stride < 1 or self.plan_length < 2:
            raise ValueError(
                f"need stride >= 1 and plan_length >= 2, got {self.stride}, {self.plan_length}"
            )

    @property
    def duration(self) -> float:
        return 60.0 * self.minutes

    @property
    def max_speed(self) -> float:
        """The speed limit the data was flown under (m/s)."""
        if self.policy == "random":
            return self.exploration.max_speed
        return self.quadrotor.max_velocity

    def to_dict(self) -> dict:
        settings = dataclasses.asdict(self)
        if self.policy == "random":
            for key in ("forest", "planner", "goals", "restart_clearance", "restart_height"):
                settings.pop(key)
        else:
            settings.pop("exploration")
        settings["max_speed"] = self.max_speed
        settings["dt"] = PLAN_DT
        return settings


@dataclass
class UavCollectionHandles:
    """The systems and loggers of a built collection diagram (``goals`` and
    ``goal_log``/``issue_log`` only for the ``ego`` policy)."""

    quadrotor: QuadrotorHandles
    controller: Se3Controller
    state_log: VectorLogSink
    exploration: RandomFlightExploration | None = None
    goals: RandomGoals | None = None
    goal_log: VectorLogSink | None = None
    issue_log: VectorLogSink | None = None


def build_uav_collection(
    settings: UavCollectionSettings,
    forest: Forest | None = None,
    planner: PlannerFactory | None = None,
    meshcat: Meshcat | None = None,
) -> tuple[Diagram, UavCollectionHandles]:
    """Build the collection diagram of ``settings.policy``.

    The ``ego`` policy needs the ``forest``; ``planner`` overrides the factory that
    ``settings.planner`` names. With ``meshcat`` the quadrotor is drawn (and the forest
    is drawn by :func:`run_uav_collection`).
    """
    builder = DiagramBuilder()
    quadrotor = add_quadrotor(builder, settings.quadrotor, meshcat)
    controller = builder.AddNamedSystem("se3_controller", Se3Controller(settings.quadrotor))
    builder.Connect(quadrotor.state_output, controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("propeller_force"), quadrotor.propeller_force_input)
    handles = UavCollectionHandles(
        quadrotor=quadrotor,
        controller=controller,
        state_log=LogVectorOutput(quadrotor.state_output, builder, PLAN_DT),
    )
    if settings.policy == "random":
        exploration = builder.AddNamedSystem(
            "random_exploration",
            RandomFlightExploration(settings.exploration, settings.quadrotor),
        )
        uniforms = builder.AddNamedSystem(
            "exploration_uniforms",
            RandomSource(RandomDistribution.kUniform, 3, settings.exploration.period),
        )
        builder.Connect(uniforms.get_output_port(0), exploration.GetInputPort("uniform_samples"))
        builder.Connect(quadrotor.state_output, exploration.GetInputPort("state"))
        reference = exploration.GetOutputPort("reference")
        handles.exploration = exploration
    else:
        if forest is None:
            raise ValueError("the ego policy flies in a forest: pass one")
        goals = builder.AddNamedSystem("random_goals", RandomGoals(forest, settings.goals))
        uniforms = builder.AddNamedSystem(
            "goal_uniforms",
            RandomSource(
                RandomDistribution.kUniform, 3 * settings.goals.candidates, settings.goals.period
            ),
        )
        builder.Connect(uniforms.get_output_port(0), goals.GetInputPort("uniform_samples"))
        builder.Connect(quadrotor.state_output, goals.GetInputPort("state"))
        factory = FLIGHT_PLANNERS[settings.planner] if planner is None else planner
        reference = factory(
            PlannerWiring(
                builder,
                quadrotor.state_output,
                goals.GetOutputPort("goal"),
                forest,
                settings.quadrotor,
                settings.seed,
            )
        )
        handles.goals = goals
        handles.goal_log = LogVectorOutput(goals.GetOutputPort("goal"), builder, PLAN_DT)
        handles.issue_log = LogVectorOutput(goals.GetOutputPort("issue"), builder, PLAN_DT)
    builder.Connect(reference, controller.GetInputPort("reference"))
    return builder.Build(), handles


def flight_trajectory(times: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(T, 10) rows p_W, v_W, a_W, yaw of one segment's (T,) times and (T, 12) states.

    a_W is the central difference of v_W (one-sided at the ends, 0 for a single sample);
    the times must be evenly spaced. Yaw is unwrapped (continuous).
    """
    velocity = states[:, 6:9]
    if len(times) < 2:
        acceleration = np.zeros_like(velocity)
    else:
        acceleration = np.gradient(velocity, times[1] - times[0], axis=0)
    return np.column_stack([states[:, 0:3], velocity, acceleration, np.unwrap(states[:, 5])])


def forest_near(forest: Forest, center_W: np.ndarray, radius: float) -> Forest:
    """The pillars and rings of ``forest`` whose surface comes within ``radius`` (m,
    horizontally) of ``center_W``: for a point within radius / 2 of the centre, every
    obstacle nearer than radius / 2 to it is among them."""
    pillars, rings = forest.pillars, forest.rings
    pillar_gap = np.hypot(*(pillars[:, :2] - center_W[:2]).T) - pillars[:, 2]
    ring_reach = rings[:, 4:6].max(axis=1) + rings[:, 6]
    ring_gap = np.hypot(*(rings[:, :2] - center_W[:2]).T) - ring_reach
    return dataclasses.replace(
        forest, pillars=pillars[pillar_gap < radius], rings=rings[ring_gap < radius]
    )


def _at_rest(p_W: np.ndarray, yaw: float) -> np.ndarray:
    state = np.zeros(12)
    state[0:3] = p_W
    state[5] = yaw
    return state


class _Flight:
    """Runs the simulator over segments: resets, the collision monitor, the clock."""

    def __init__(
        self,
        diagram: Diagram,
        handles: UavCollectionHandles,
        settings: UavCollectionSettings,
        forest: Forest | None,
    ) -> None:
        self.diagram = diagram
        self.handles = handles
        self.settings = settings
        self.forest = forest
        self.simulator = Simulator(diagram)
        self.context = self.simulator.get_mutable_context()
        self.generator = RandomGenerator(settings.seed)
        self.restarts = np.random.default_rng(settings.seed)
        self.collisions: list[np.ndarray] = []
        # State-log samples at each collision: where one segment ends and the next begins
        # (a restart at a sample time logs that time again, for the new segment).
        self.segment_ends: list[int] = []
        self._plant_context = handles.quadrotor.plant.GetMyContextFromRoot(self.context)
        if forest is not None:
            self._near_center = np.full(3, np.inf)
            self._near = forest
            self.simulator.set_monitor(self._monitor)

    def body_position(self) -> np.ndarray:
        return self._plant_context.get_continuous_state_vector().CopyToVector()[0:3]

    def _monitor(self, context: Context) -> EventStatus:
        p_W = self.body_position()
        # The whole forest costs ~0.2 ms a check; the obstacles near the body ~20 us.
        if np.hypot(*(p_W[:2] - self._near_center[:2])) > 0.5 * _MONITOR_RADIUS:
            self._near_center = p_W
            self._near = forest_near(self.forest, p_W, _MONITOR_RADIUS)
        if distance_to_obstacles(self._near, p_W)[0] < self.settings.quadrotor.collision_radius:
            return EventStatus.ReachedTermination(self.handles.quadrotor.plant, "collision")
        return EventStatus.DidNothing()

    def start(self, p_W: np.ndarray, yaw: float = 0.0) -> None:
        """Every system to a fresh random state, the body at rest at p_W, initialized."""
        self.diagram.SetRandomContext(self.context, self.generator)
        self.handles.quadrotor.plant.GetMyMutableContextFromRoot(self.context).SetContinuousState(
            _at_rest(p_W, yaw)
        )
        self.simulator.Initialize()

    def restart_point(self) -> np.ndarray:
        return random_free_point(
            self.forest,
            self.restarts,
            self.settings.restart_clearance,
            self.settings.restart_height,
        )

    def advance_to(self, time: float) -> None:
        """Advance to ``time``, restarting after each collision on the way."""
        while self.context.get_time() < time:
            status = self.simulator.AdvanceTo(time)
            if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
                self.collisions.append(np.array([self.context.get_time(), *self.body_position()]))
                log = self.handles.state_log.FindLog(self.context)
                self.segment_ends.append(log.num_samples())
                self.start(self.restart_point())


def _segments(samples: int, segment_ends: list[int]) -> np.ndarray:
    """(S, 2) [first, end) rows of ``samples`` rows split at ``segment_ends``."""
    bounds = np.array([0, *segment_ends, samples], dtype=np.int64)
    return np.column_stack([bounds[:-1], bounds[1:]])


def _issued_goals(handles: UavCollectionHandles, context: Context) -> np.ndarray | None:
    """(G, 4) issue time and goal of every goal issued, from the goal loggers."""
    if handles.goal_log is None:
        return None
    issue = handles.issue_log.FindLog(context).data().T
    goal = handles.goal_log.FindLog(context).data().T
    changed = np.concatenate([[True], np.any(np.diff(issue, axis=0) != 0.0, axis=1)])
    changed &= issue[:, 1] > 0.0  # none issued yet: the body's own position is held
    return np.column_stack([issue[changed, 0], goal[changed]])


def run_uav_collection(
    settings: UavCollectionSettings,
    progress: bool = False,
    meshcat: Meshcat | None = None,
    planner: PlannerFactory | None = None,
) -> QuadrotorPlanDataset:
    """Fly ``settings.minutes`` simulated minutes of ``settings.policy`` and cut the
    recorded motion into plans.

    ``planner`` overrides the factory ``settings.planner`` names (for tests and new
    planners). With ``meshcat`` the flight is recorded for a replay (the forest and the
    flown path are drawn too). Deterministic in ``settings``.
    """
    forest = resolve_forest(settings.forest, settings.seed) if settings.policy == "ego" else None
    diagram, handles = build_uav_collection(settings, forest, planner, meshcat)
    flight = _Flight(diagram, handles, settings, forest)
    if forest is not None:
        first = np.array([*forest.start[:2], np.mean(settings.restart_height)])
        if distance_to_obstacles(forest, first)[0] <= settings.restart_clearance:
            first = flight.restart_point()
    else:
        first = np.array(OPEN_SPACE_START)
    if meshcat is not None and forest is not None:
        from lflh_drake.forests.plotting import add_forest_to_meshcat

        add_forest_to_meshcat(meshcat, forest)
    flight.start(first)
    if meshcat is not None:
        meshcat.StartRecording(1.0 / 0.04, False)
    chunks = np.arange(1.0, settings.duration, 1.0).tolist() + [settings.duration]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(chunks), desc=f"uav collect {settings.policy}", unit="sim s")
    for end_time in chunks:
        flight.advance_to(end_time)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(collisions=len(flight.collisions), refresh=False)
    if bar is not None:
        bar.close()

    log = handles.state_log.FindLog(flight.context)
    times, states = log.sample_times().copy(), log.data().T.copy()
    collisions = np.array(flight.collisions).reshape(-1, 4)
    segments = _segments(len(times), flight.segment_ends)
    trajectory = np.vstack(
        [flight_trajectory(times[a:b], states[a:b]) for a, b in segments if b > a]
        + [np.zeros((0, 10))]
    )
    if meshcat is not None:
        meshcat.StopRecording()
        # Animations cannot add geometry over time, so each segment's path is drawn once.
        for k, (a, b) in enumerate(segments):
            if b - a >= 2:
                meshcat.SetLine(
                    f"/lflh/path/{k}", trajectory[a:b, 0:3].T, 2.0, Rgba(0.1, 0.4, 0.9, 1.0)
                )
        meshcat.PublishRecording()
    plans, starts = cut_quadrotor_plans(trajectory, settings.plan_length, settings.stride, segments)
    run_settings = settings.to_dict()
    run_settings["collisions"] = len(collisions)
    if forest is not None:
        run_settings["forest_description"] = repr(forest)
    return QuadrotorPlanDataset(
        plans=plans,
        dt=PLAN_DT,
        max_speed=settings.max_speed,
        seed=settings.seed,
        policy=settings.policy,
        settings=run_settings,
        start_times=times[starts],
        trajectory=trajectory,
        times=times,
        segments=segments,
        collisions=collisions,
        goals=_issued_goals(handles, flight.context),
    )
