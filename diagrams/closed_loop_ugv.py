"""Closed-loop navigation of the Jackal in a BARN world (LfLH Sec. IV-A, BARN Challenge).

The diagram::

    RandomSource(gaussian) -> noise ----------------\\
    JackalPlant --pose--> Lidar2D(world cylinders) --scan--> GlobalPlanner --global_path--\\
         ^    \\--state-----------------------------------/---> local planner <-----------/
         |                                                            | command
         \\------------------ [ZeroOrderHold at 25 Hz] <---------------/
                         (only if the planner's command is direct feedthrough)

    + VectorLogSinks of the state (50 Hz) and the command (25 Hz), optional Meshcat.

That is the ``ideal`` loop. Under ``jackal`` realism (:mod:`lflh_drake.realism`) the plant
is the multibody Jackal (:class:`~lflh_drake.systems.jackal_multibody.JackalMultibody`,
same ports), a :class:`~lflh_drake.systems.sensor_sampler.SensorSampler` holds the state
and the LiDAR pose captured at the LiDAR's rate for both planners (the scan is cast from
the captured pose), and an
:class:`~lflh_drake.systems.actuation_delay.ActuationDelay` hands the command to the plant
``delay +- jitter`` after the capture it was computed from::

    plant --state--> OnlineOdometry --estimate--\\
      ^    \\--pose (true)----------------------> SensorSampler(50 Hz) --state----> planners
      |                  Lidar2D <--captured pose--/     \\--capture_time--\\   scan ^   |
      |                      \\--scan--------------------------------------+------/   |
      \\------------------------------------------ ActuationDelay <---- command -------/

The planners' state is the robot's own odometry
(:class:`~lflh_drake.systems.online_odometry.OnlineOdometry`: the plant's wheel rates and
its true yaw rate, read as encoders and a gyro with noise and fused by an EKF), so the
costmap is built at the drifting estimate; the LiDAR and the
monitors use the truth. Every input of the plant changes only at discrete events and the
plant steps in discrete time, so a run does not depend on the integrator's maximum step.

Any local planner with the contract below fits: input ports ``scan`` (720 ranges, m),
``state`` (x, y, yaw, v, omega), ``global_path`` (abstract (N, 2) ndarray, world frame),
output port ``command`` (v, omega). A planner whose command depends directly on its inputs
is sampled by a zero-order hold at the robot's control rate, so the LiDAR and the planner
run once per control period, not at every integrator stage; a discrete planner (command
from its state) is wired directly. A local planner with an optional ``costmap`` input (DWA)
gets the global planner's ``costmap`` output.

:func:`run_episode` simulates one run under a protocol, with an
:class:`~lflh_drake.navigation_monitors.EpisodeMonitor` given to ``Simulator.set_monitor``
that stops on collision, goal or timeout. Protocols (field notes, Sec. 2):

- ``"challenge"``: start (-2.25, 3.0, pi/2), goal (-2.25, 13.0), success within the world
  set's goal tolerance (1.0 m for BARN), 100 s limit, score
  ``OT / clip(T, 2 OT, 8 OT)``.
- ``"paper"``: start 1 m before the reference path's first cell, goal 0.3 m past its last
  (``World.paper_start_goal``), success within ``PAPER_GOAL_TOLERANCE`` (0.5 m), 50 s
  limit.

In both, the traversal clock starts when the robot has moved 0.1 m from its start, and
the time limit counts from there (a robot that does not move within the limit times out).
Any contact of the footprint box with a cylinder is a collision (under ``jackal``, as
SceneGraph finds the multibody robot's collision box penetrating a cylinder).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.geometry import Cylinder, Meshcat, Rgba
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, System
from pydrake.systems.primitives import LogVectorOutput, RandomSource, VectorLogSink, ZeroOrderHold

from lflh_drake.geometry import Obstacles2D
from lflh_drake.io import replay_meshcat
from lflh_drake.jackal_multibody import PhysicsError
from lflh_drake.metrics import barn_score, path_length
from lflh_drake.navigation_monitors import EpisodeMonitor, EpisodeOutcome
from lflh_drake.planner.safety import (
    DEFAULT_DEPLOYMENT,
    DEPLOYMENT_PRESETS,
    Branch,
    SafetyConfig,
    deployment_config,
)
from lflh_drake.realism import (
    DEFAULT_REALISM,
    REALISM_PRESETS,
    RealismConfig,
    realism_config,
    trial_realism,
    unit_scale_noise,
)
from lflh_drake.robots import FOOTPRINTS, JACKAL, JackalConfig
from lflh_drake.systems.actuation_delay import ActuationDelay
from lflh_drake.systems.jackal_meshcat_visualizer import JackalMeshcatVisualizer
from lflh_drake.systems.jackal_multibody import JackalMultibody, add_jackal_multibody
from lflh_drake.systems.jackal_plant import JackalPlant
from lflh_drake.systems.lidar import Lidar2D
from lflh_drake.systems.online_odometry import OnlineOdometry
from lflh_drake.systems.sensor_sampler import SensorSampler
from lflh_drake.wheel_odometry import MEASUREMENT_SIZE
from lflh_drake.worlds.barn import StartGoal, World, WorldSet

PROTOCOLS = ("challenge", "paper")
PROTOCOL_TIME_LIMITS = {"challenge": 100.0, "paper": 50.0}  # s
PLANNER_KINDS = ("dwa", "lflh")
DEFAULT_LFLH_WEIGHTS = "jackal-2.0"
# The shipped planner a run uses when none is named, by realism: under ``jackal`` the one
# trained for the delayed loop (labels 0.2 s along the plan; README, "Learning for the
# delayed loop"), which ``jackal-2.0`` does not survive.
REALISM_LFLH_WEIGHTS = {"ideal": DEFAULT_LFLH_WEIGHTS, "jackal": "jackal-2.1"}
LIDAR_NOISE_STD = 0.001  # m, Hokuyo UST-10 spec; makes trials of one world differ
STATE_LOG_PERIOD = 0.02  # s (50 Hz)
REPLAY_PUBLISH_PERIOD = 0.04  # s

LocalPlannerFactory = Callable[[], System]


GlobalPlannerFactory = Callable[[np.ndarray], System]


# --------------------------------------------------------------------------- planners


def make_local_planner(
    kind: str,
    weights: str | None = None,
    dwa_config: str = "fast",
    robot: JackalConfig = JACKAL,
    deployment: SafetyConfig | None = None,
) -> System:
    """A local planner system by kind: ``"dwa"`` (preset ``dwa_config``) or ``"lflh"``.

    ``weights`` names a shipped LfLH planner (``jackal-0.4``, ``jackal-1.0``,
    ``jackal-2.0``, the default) or a file; ``deployment`` is how it is deployed (default
    the ``full`` preset). Imports are lazy, so a worker pays only for the planner it runs.
    """
    if kind == "dwa":
        from lflh_drake.navigation.dwa import DWA_PRESETS
        from lflh_drake.systems.dwa_planner import DwaPlanner

        if dwa_config not in DWA_PRESETS:
            raise ValueError(
                f"unknown DWA config {dwa_config!r}; expected one of {sorted(DWA_PRESETS)}"
            )
        return DwaPlanner(DWA_PRESETS[dwa_config], robot)
    if kind == "lflh":
        from lflh_drake.systems.lflh_planner import LfLHPlanner

        return LfLHPlanner.from_weights(
            weights or DEFAULT_LFLH_WEIGHTS,
            robot=robot,
            safety=deployment or deployment_config(DEFAULT_DEPLOYMENT),
        )
    raise ValueError(f"unknown planner kind {kind!r}; expected one of {list(PLANNER_KINDS)}")


def make_global_planner(goal_xy: np.ndarray, robot: JackalConfig = JACKAL) -> System:
    """The default global planner (costmap from scans + A* to ``goal_xy``)."""
    from lflh_drake.systems.global_planner import GlobalPlanner

    return GlobalPlanner(np.asarray(goal_xy, dtype=float), lidar=robot.lidar)


def planner_period(planner: System, robot: JackalConfig = JACKAL) -> float:
    """The local planner's update period (s): a DWA planner's own rate (20 Hz by
    default), else the robot's control rate (LfLH: 25 Hz)."""
    config = getattr(planner, "config", None)
    return float(getattr(config, "control_period", 1.0 / robot.control_rate_hz))


def has_direct_command_feedthrough(planner: System) -> bool:
    """Whether ``planner``'s ``command`` depends directly on its ``scan`` or ``state``."""
    command = planner.GetOutputPort("command").get_index()
    return any(
        planner.HasDirectFeedthrough(planner.GetInputPort(name).get_index(), command)
        for name in ("scan", "state")
    )


# --------------------------------------------------------------------------- diagram


PAPER_GOAL_TOLERANCE = 0.5  # m


@dataclass
class ClosedLoopHandles:
    """The systems and loggers of a built closed-loop diagram."""

    plant: JackalPlant | JackalMultibody
    lidar: Lidar2D
    global_planner: System
    local_planner: System
    command_hold: ZeroOrderHold | None  # None when the planner is discrete itself
    state_log: VectorLogSink
    command_log: VectorLogSink
    branch_log: VectorLogSink | None  # None when the local planner has no branch output
    start_pose: np.ndarray  # (3,) X_WB at t = 0
    goal_xy: np.ndarray  # (2,)
    lidar_noise: RandomSource | None = None
    visualizer: JackalMeshcatVisualizer | None = None
    realism: RealismConfig = field(default_factory=RealismConfig)
    sampler: SensorSampler | None = None  # None in the ideal loop
    delay: ActuationDelay | None = None  # None in the ideal loop
    odometry: OnlineOdometry | None = None  # None where planners see the true state

    def initialize_context(self, diagram: Diagram, context: Context, seed: int = 0) -> None:
        """Seed the random sources and place the robot at rest at ``start_pose``."""
        diagram.SetRandomContext(context, RandomGenerator(int(seed) % 2**32))
        self.plant.set_initial_state(
            self.plant.GetMyMutableContextFromRoot(context),
            np.concatenate([self.start_pose, [0.0, 0.0]]),
        )
        if self.delay is not None:
            self.delay.set_seed(self.delay.GetMyMutableContextFromRoot(context), seed)
        if self.odometry is not None:
            self.odometry.set_unit_scale_noise(
                self.odometry.GetMyMutableContextFromRoot(context), unit_scale_noise(seed)
            )

    def state(self, context: Context) -> np.ndarray:
        """The plant's (x, y, yaw, v, omega) in the root ``context``."""
        return self.plant.GetOutputPort("state").Eval(self.plant.GetMyContextFromRoot(context))


def world_obstacles(world: World) -> Obstacles2D:
    """The world's cylinders (start box included) as discs."""
    return Obstacles2D.discs(np.asarray(world.cylinders_xy), world.cylinder_radius)


def build_closed_loop(
    world: World,
    start_pose: np.ndarray,
    goal_xy: np.ndarray,
    local_planner: System,
    *,
    global_planner: System | None = None,
    robot: JackalConfig = JACKAL,
    lidar_noise_std: float = 0.0,
    meshcat: Meshcat | None = None,
    goal_tolerance: float | None = None,
    realism: RealismConfig | None = None,
    control_period: float | None = None,
    collision_footprint: tuple[float, float] | None = None,
) -> tuple[Diagram, ClosedLoopHandles]:
    """Wire the Jackal, its LiDAR in ``world``, a global and a local planner.

    Args:
        world: the obstacles (cylinders) the LiDAR sees and Meshcat draws.
        start_pose: X_WB (x, y, yaw) at t = 0 (set by ``handles.initialize_context``).
        goal_xy: the goal (m), given to the default global planner.
        local_planner: any system with the port contract of this module; added as is.
        global_planner: a system with inputs ``scan``, ``state`` and output
            ``global_path``; default :func:`make_global_planner` (``goal_xy``).
        robot: limits, footprint and LiDAR.
        lidar_noise_std: Gaussian range noise (m); 0 gives exact scans.
        meshcat: if given, draws the robot, cylinders and goal (radius ``goal_tolerance``).
        realism: the plant and the timing (default ``ideal``).
        control_period: the local planner's update period (s), which the actuation delay
            samples at; default :func:`planner_period`.
        collision_footprint: the multibody robot's collision box (length, width) (m);
            default ``robot.collision_footprint``.

    The diagram exports ``state`` (the truth), ``scan`` and ``planner_state`` (what the
    planners see) and ``command`` (what the plant gets).
    """
    start_pose = np.asarray(start_pose, dtype=float).reshape(3)
    goal_xy = np.asarray(goal_xy, dtype=float).reshape(2)
    realism = RealismConfig() if realism is None else realism
    latency = realism.latency
    lidar_config = dataclasses.replace(robot.lidar, noise_std=float(lidar_noise_std))
    if latency is not None:
        lidar_config = dataclasses.replace(lidar_config, rate_hz=latency.lidar_rate_hz)
    if control_period is None:
        control_period = planner_period(local_planner, robot)
    log_period = 1.0 / robot.control_rate_hz
    builder = DiagramBuilder()
    if realism.plant == "multibody":
        plant = add_jackal_multibody(
            builder,
            robot,
            realism.multibody,
            np.asarray(world.cylinders_xy),
            world.cylinder_radius,
            collision_footprint or robot.collision_footprint,
        )
    else:
        plant = builder.AddNamedSystem("jackal", JackalPlant(robot, realism.multibody))
    lidar = builder.AddNamedSystem("lidar", Lidar2D(lidar_config, world_obstacles(world)))
    if global_planner is None:
        global_planner = make_global_planner(goal_xy, robot)
    builder.AddNamedSystem("global_planner", global_planner)
    builder.AddNamedSystem("local_planner", local_planner)

    noise = None
    if lidar_noise_std > 0.0:
        noise = builder.AddNamedSystem(
            "lidar_noise",
            RandomSource(
                RandomDistribution.kGaussian, lidar_config.num_beams, 1.0 / lidar_config.rate_hz
            ),
        )
        builder.Connect(noise.get_output_port(0), lidar.GetInputPort("noise"))
    state = plant.GetOutputPort("state")
    odometry = None
    if realism.odometry:
        odometry = builder.AddNamedSystem(
            "odometry", OnlineOdometry(robot.odometry, realism.multibody)
        )
        odometry_noise = builder.AddNamedSystem(
            "odometry_noise",
            RandomSource(RandomDistribution.kGaussian, MEASUREMENT_SIZE, odometry.period),
        )
        builder.Connect(odometry_noise.get_output_port(0), odometry.GetInputPort("noise"))
        builder.Connect(state, odometry.GetInputPort("state"))
        builder.Connect(plant.GetOutputPort("wheel_rates"), odometry.GetInputPort("wheel_rates"))
        state = odometry.GetOutputPort("state")
    sampler = None
    if latency is None:
        builder.Connect(plant.GetOutputPort("pose"), lidar.GetInputPort("pose"))
    else:
        sampler = builder.AddNamedSystem("sensor_sampler", SensorSampler(latency.scan_period))
        builder.Connect(state, sampler.GetInputPort("state"))
        builder.Connect(plant.GetOutputPort("pose"), sampler.GetInputPort("pose"))
        # each capture's scan, cast from the true pose of its instant
        builder.Connect(sampler.GetOutputPort("pose"), lidar.GetInputPort("pose"))
        state = sampler.GetOutputPort("state")
    scan = lidar.GetOutputPort("scan")
    for planner in (global_planner, local_planner):
        builder.Connect(scan, planner.GetInputPort("scan"))
        builder.Connect(state, planner.GetInputPort("state"))
    builder.Connect(
        global_planner.GetOutputPort("global_path"), local_planner.GetInputPort("global_path")
    )
    if local_planner.HasInputPort("costmap") and global_planner.HasOutputPort("costmap"):
        builder.Connect(
            global_planner.GetOutputPort("costmap"), local_planner.GetInputPort("costmap")
        )
    command = local_planner.GetOutputPort("command")
    hold = None
    if has_direct_command_feedthrough(local_planner):
        hold = builder.AddNamedSystem("command_hold", ZeroOrderHold(log_period, 2))
        builder.Connect(command, hold.get_input_port())
        command = hold.get_output_port()
    delay = None
    if latency is not None:
        delay = builder.AddNamedSystem("actuation_delay", ActuationDelay(latency, control_period))
        builder.Connect(command, delay.GetInputPort("command"))
        builder.Connect(sampler.GetOutputPort("capture_time"), delay.GetInputPort("capture_time"))
        command = delay.GetOutputPort("command")
    builder.Connect(command, plant.GetInputPort("command"))
    state_log = LogVectorOutput(plant.GetOutputPort("state"), builder, STATE_LOG_PERIOD)
    command_log = LogVectorOutput(command, builder, log_period)
    branch_log = None
    if local_planner.HasOutputPort("branch"):
        branch_log = LogVectorOutput(local_planner.GetOutputPort("branch"), builder, log_period)
    builder.ExportOutput(plant.GetOutputPort("state"), "state")
    builder.ExportOutput(scan, "scan")
    builder.ExportOutput(state, "planner_state")
    builder.ExportOutput(command, "command")

    visualizer = None
    if meshcat is not None:
        visualizer = builder.AddNamedSystem(
            "visualizer",
            JackalMeshcatVisualizer(
                meshcat,
                REPLAY_PUBLISH_PERIOD,
                robot,
                cylinders_xy=np.asarray(world.cylinders_xy),
                cylinder_radius=world.cylinder_radius,
            ),
        )
        builder.Connect(plant.GetOutputPort("pose"), visualizer.GetInputPort("pose"))
        radius = goal_tolerance if goal_tolerance is not None else world.goal_tolerance
        meshcat.SetObject("/lflh/goal", Cylinder(radius, 0.01), Rgba(0.1, 0.8, 0.2, 0.35))
        meshcat.SetTransform("/lflh/goal", RigidTransform([goal_xy[0], goal_xy[1], 0.005]))
    handles = ClosedLoopHandles(
        plant=plant,
        lidar=lidar,
        global_planner=global_planner,
        local_planner=local_planner,
        command_hold=hold,
        state_log=state_log,
        command_log=command_log,
        branch_log=branch_log,
        start_pose=start_pose,
        goal_xy=goal_xy,
        lidar_noise=noise,
        visualizer=visualizer,
        realism=realism,
        sampler=sampler,
        delay=delay,
        odometry=odometry,
    )
    return builder.Build(), handles


# --------------------------------------------------------------------------- episodes


def episode_seed(world_index: int, trial: int) -> int:
    """The default seed of a run: fixed by (world, trial), whatever runs before it."""
    return int(np.random.SeedSequence([int(world_index), int(trial)]).generate_state(1)[0])


@dataclass(frozen=True)
class EpisodeSettings:
    """Everything that determines one closed-loop run."""

    world_index: int = 0
    trial: int = 0
    protocol: str = "challenge"  # "challenge" | "paper"
    time_limit: float | None = None  # s; None: 100 (challenge) or 50 (paper)
    goal_tolerance: float | None = None  # m; None: the protocol's (see ``tolerance``)
    planner: str = "dwa"  # "dwa" | "lflh"
    weights: str | None = None  # LfLH planner: shipped name or file (default jackal-2.0)
    dwa_config: str = "fast"  # DWA preset
    deployment: str = DEFAULT_DEPLOYMENT  # LfLH: a key of DEPLOYMENT_PRESETS
    # LfLH: SafetyConfig fields overriding the preset, as sorted (field, value) pairs
    deployment_overrides: tuple[tuple[str, object], ...] = ()
    footprint: str = "barn"  # the monitor's collision box: a key of FOOTPRINTS
    lidar_noise_std: float = LIDAR_NOISE_STD  # m
    seed: int | None = None  # None: episode_seed(world_index, trial)
    max_step: float = STATE_LOG_PERIOD  # s, longest integrator step
    robot: JackalConfig = field(default_factory=JackalConfig)
    realism: str = DEFAULT_REALISM  # a key of REALISM_PRESETS
    # overrides of the realism preset (lflh_drake.realism.REALISM_OVERRIDES), as sorted
    # (field, value) pairs
    realism_overrides: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {list(PROTOCOLS)}, got {self.protocol!r}")
        if self.time_limit is not None and not self.time_limit > 0.0:
            raise ValueError(f"time_limit must be > 0, got {self.time_limit}")
        if self.goal_tolerance is not None and not self.goal_tolerance > 0.0:
            raise ValueError(f"goal_tolerance must be > 0, got {self.goal_tolerance}")
        if self.trial < 0:
            raise ValueError(f"trial must be >= 0, got {self.trial}")
        if not self.max_step > 0.0:
            raise ValueError(f"max_step must be > 0, got {self.max_step}")
        if self.deployment not in DEPLOYMENT_PRESETS:
            raise ValueError(
                f"deployment must be one of {list(DEPLOYMENT_PRESETS)}, got {self.deployment!r}"
            )
        if self.footprint not in FOOTPRINTS:
            raise ValueError(f"footprint must be one of {list(FOOTPRINTS)}, got {self.footprint!r}")
        if self.realism not in REALISM_PRESETS:
            raise ValueError(
                f"realism must be one of {list(REALISM_PRESETS)}, got {self.realism!r}"
            )
        latency = self.realism_config.latency  # checks the overrides
        if latency is not None:
            latency.check(self.control_period)

    @property
    def realism_config(self) -> RealismConfig:
        """The realism preset with the overrides applied."""
        return realism_config(self.realism, dict(self.realism_overrides))

    @property
    def control_period(self) -> float:
        """The local planner's update period (s): the DWA preset's, or the robot's."""
        if self.planner == "dwa":
            from lflh_drake.navigation.dwa import DWA_PRESETS

            if self.dwa_config in DWA_PRESETS:
                return DWA_PRESETS[self.dwa_config].control_period
        return 1.0 / self.robot.control_rate_hz

    @property
    def deployment_config(self) -> SafetyConfig:
        """The LfLH planner's deployment: the preset with the overrides applied."""
        return deployment_config(self.deployment, dict(self.deployment_overrides))

    @property
    def collision_footprint(self) -> tuple[float, float]:
        return FOOTPRINTS[self.footprint]

    @property
    def effective_time_limit(self) -> float:
        if self.time_limit is not None:
            return float(self.time_limit)
        return PROTOCOL_TIME_LIMITS[self.protocol]

    @property
    def effective_seed(self) -> int:
        return episode_seed(self.world_index, self.trial) if self.seed is None else self.seed

    def task(self, world: World) -> StartGoal:
        """Start pose and goal of this protocol in ``world``."""
        if self.protocol == "challenge":
            return world.challenge_start_goal()
        return world.paper_start_goal()

    def tolerance(self, world: World) -> float:
        """The challenge uses the world set's 1.0 m; the paper's goal lies only 0.3 m past
        the last path cell, so a 1.0 m radius would end runs before the field's last rows
        of cylinders: the paper protocol uses ``PAPER_GOAL_TOLERANCE``."""
        if self.goal_tolerance is not None:
            return float(self.goal_tolerance)
        if self.protocol == "paper":
            return PAPER_GOAL_TOLERANCE
        return float(world.goal_tolerance)

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        data["robot"] = dataclasses.asdict(self.robot)
        data["realism_resolved"] = self.realism_config.to_dict()
        data["effective_time_limit"] = self.effective_time_limit
        data["effective_seed"] = self.effective_seed
        return data


@dataclass
class EpisodeResult:
    """The outcome of one run. Times in s (simulated unless named wall)."""

    world: int
    trial: int
    protocol: str
    success: bool
    collision: bool
    timeout: bool
    time_s: float  # traversal time: end - clock start (NaN if the robot never moved)
    score: float  # BARN Challenge score (0 unless success)
    optimal_time: float  # OT of the world
    path_length_m: float
    sim_time_s: float  # simulated time at the end (clock start included)
    wall_s: float  # wall-clock time of the whole run (build + simulate)
    planning_steps: int  # control periods simulated (local-planner commands applied)
    clock_start_s: float  # when the robot had moved 0.1 m
    goal_distance_m: float  # body origin to goal at the end
    min_clearance_m: float  # smallest footprint-cylinder distance during the run
    reason: str  # "goal", "collision" or "timeout"
    seed: int
    # share_steps_<branch> / share_distance_<branch>: fractions of the control steps and
    # of the distance driven in each Branch (empty for planners without branches)
    branch_shares: dict[str, float] = field(default_factory=dict)
    states: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 6)))
    # (T, 6): t, x, y, yaw, v, omega at 50 Hz plus the final state

    def to_row(self) -> dict:
        """The run as a ``results.csv`` row (no trajectory)."""
        row = dataclasses.asdict(self)
        del row["states"]
        row.update(row.pop("branch_shares"))
        return row


def _get_replay_meshcat() -> Meshcat:
    """One Meshcat per process, reused between runs (each holds a port)."""
    global _REPLAY_MESHCAT
    if _REPLAY_MESHCAT is None:
        _REPLAY_MESHCAT = replay_meshcat()
    return _REPLAY_MESHCAT


_REPLAY_MESHCAT: Meshcat | None = None


def run_episode(
    settings: EpisodeSettings,
    world_set: WorldSet,
    record_html: str | Path | None = None,
    *,
    planner_factory: LocalPlannerFactory | None = None,
    global_planner_factory: GlobalPlannerFactory | None = None,
) -> EpisodeResult:
    """Simulate one run of ``settings`` in ``world_set[settings.world_index]``.

    Args:
        record_html: if given, a self-contained Meshcat replay is written there.
        planner_factory: builds the local planner (default: ``make_local_planner`` with
            the settings' kind, weights and DWA preset).
        global_planner_factory: builds the global planner from the goal (default
            :func:`make_global_planner`).
    """
    started = time.perf_counter()
    world = world_set[settings.world_index]
    start_pose, goal_xy = settings.task(world)
    tolerance = settings.tolerance(world)
    robot = settings.robot
    if planner_factory is None:
        local_planner = make_local_planner(
            settings.planner,
            settings.weights,
            settings.dwa_config,
            robot,
            settings.deployment_config,
        )
    else:
        local_planner = planner_factory()
    global_planner = (
        make_global_planner(goal_xy, robot)
        if global_planner_factory is None
        else global_planner_factory(goal_xy)
    )
    meshcat = None
    if record_html is not None:
        meshcat = _get_replay_meshcat()
        meshcat.Delete()
        meshcat.DeleteRecording()
    diagram, handles = build_closed_loop(
        world,
        start_pose,
        goal_xy,
        local_planner,
        global_planner=global_planner,
        robot=robot,
        lidar_noise_std=settings.lidar_noise_std,
        meshcat=meshcat,
        goal_tolerance=tolerance,
        realism=trial_realism(settings.realism_config, settings.effective_seed),
        control_period=settings.control_period if planner_factory is None else None,
        collision_footprint=settings.collision_footprint,
    )
    plant = handles.plant
    multibody = isinstance(plant, JackalMultibody)
    monitor = EpisodeMonitor(
        plant,
        settings.collision_footprint,
        world.cylinders_xy,
        world.cylinder_radius,
        goal_xy,
        tolerance,
        settings.effective_time_limit,
        pose=plant.pose_in if multibody else None,
        contact=plant.contact_in if multibody else None,
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    handles.initialize_context(diagram, context, settings.effective_seed)
    simulator.get_mutable_integrator().set_maximum_step_size(settings.max_step)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(1.0 / REPLAY_PUBLISH_PERIOD, False)
    if monitor.outcome.reason is None:  # not already in collision at t = 0
        # The monitor ends every run: a robot starting at t_c times out at t_c + limit,
        # and t_c <= limit. The bound only guards against a monitor that never fires.
        simulator.AdvanceTo(2.0 * settings.effective_time_limit + 1.0)
    outcome = monitor.outcome
    states = _trajectory(handles, context)
    if not np.all(np.isfinite(states)):
        raise PhysicsError(
            f"world {settings.world_index} trial {settings.trial}: the plant's state became "
            f"non-finite by t = {context.get_time():.3f} s"
        )
    if meshcat is not None:
        meshcat.StopRecording()
        trail = np.vstack([states[:, 1:3].T, np.full(len(states), 0.02)])
        meshcat.SetLine("/lflh/path", trail, 2.0, Rgba(0.1, 0.4, 0.9, 1.0))
        meshcat.PublishRecording()
        from lflh_drake.io import atomic_write_text

        atomic_write_text(record_html, meshcat.StaticHtml())
    return _episode_result(settings, world, outcome, states, handles, context, started)


def _trajectory(handles: ClosedLoopHandles, context: Context) -> np.ndarray:
    log = handles.state_log.FindLog(context)
    final_time = context.get_time()
    samples = np.vstack([log.sample_times()[None, :], log.data()]).T
    samples = samples[samples[:, 0] < final_time]
    return np.vstack([samples, np.concatenate([[final_time], handles.state(context)])])


def _episode_result(
    settings: EpisodeSettings,
    world: World,
    outcome: EpisodeOutcome,
    states: np.ndarray,
    handles: ClosedLoopHandles,
    context: Context,
    started: float,
) -> EpisodeResult:
    success = outcome.success
    traversal = outcome.traversal_time
    return EpisodeResult(
        world=world.index,
        trial=settings.trial,
        protocol=settings.protocol,
        success=success,
        collision=outcome.reason == "collision",
        timeout=outcome.reason == "timeout",
        time_s=float(traversal),
        score=barn_score(success, traversal, world.optimal_time),
        optimal_time=world.optimal_time,
        path_length_m=path_length(states[:, 1:3]),
        sim_time_s=float(context.get_time()),
        wall_s=time.perf_counter() - started,
        planning_steps=int(handles.command_log.FindLog(context).num_samples()),
        clock_start_s=float(outcome.clock_start_time),
        goal_distance_m=float(outcome.goal_distance),
        min_clearance_m=float(outcome.min_clearance),
        reason=outcome.reason or "unfinished",
        seed=settings.effective_seed,
        states=states,
        branch_shares=_branch_shares(handles, context, states),
    )


def branch_shares(
    log_times: np.ndarray,
    logged_branches: np.ndarray,
    states: np.ndarray,
    branches: type[IntEnum] = Branch,
    position_columns: slice = slice(1, 3),
) -> dict[str, float]:
    """Fractions of control steps and of distance driven in each of ``branches`` (an
    IntEnum with a ``label``: the Jackal's :class:`Branch`, the quadrotor's
    ``FlightBranch``); the distance is that of ``states[:, position_columns]`` (x, y
    for the Jackal, x, y, z for the quadrotor).

    Args:
        log_times: (S,) s, the branch log's sample times (one per control period from 0).
        logged_branches: (S,) the logged Branch values. A periodic log samples before the
            planner's update at the same instant, so sample k (k >= 1) holds the branch
            in effect over [t_{k-1}, t_k) and sample 0 the initial state, not a step.
        states: (T, >= 3) rows t, x, y, ...: the trajectory; the stretch between two
            samples is credited to the branch in effect at its start.
    """
    log_times = np.asarray(log_times, dtype=float)
    logged = np.rint(np.asarray(logged_branches, dtype=float)).astype(int)[1:]
    shares = {}
    for branch in branches:
        shares[f"share_steps_{branch.label}"] = (
            float(np.mean(logged == branch)) if len(logged) else math.nan
        )
    segment_lengths = np.linalg.norm(np.diff(states[:, position_columns], axis=0), axis=1)
    total = float(segment_lengths.sum())
    if len(logged):
        # The step in effect at time t is the first sample after t (the last one past
        # the log's end).
        in_effect = np.searchsorted(log_times[1:], states[:-1, 0], side="right")
        credited = logged[np.minimum(in_effect, len(logged) - 1)]
    for branch in branches:
        driven = float(segment_lengths[credited == branch].sum()) if len(logged) else 0.0
        shares[f"share_distance_{branch.label}"] = driven / total if total > 0.0 else math.nan
    return shares


def _branch_shares(
    handles: ClosedLoopHandles, context: Context, states: np.ndarray
) -> dict[str, float]:
    if handles.branch_log is None:
        return {}
    log = handles.branch_log.FindLog(context)
    return branch_shares(log.sample_times(), log.data()[0], states)
