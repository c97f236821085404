"""Ego-Planner flying on its own depth perception, as a Drake system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from lflh_drake.navigation.ego_local_planner import EgoLocalPlanner, EgoLocalPlannerConfig
from lflh_drake.navigation.ego_replan import EgoReplanFsm, PlannerMode, hold_plan
from lflh_drake.navigation.voxel_map import CameraIntrinsics

STATE_SIZE = 12  # QuadrotorPlant: x y z, roll pitch yaw, and their time derivatives
# The camera looks along +Bx with Cx = -By, Cy = -Bz (DepthCameraConfig's default).
_DEFAULT_RPY_BC = (-np.pi / 2.0, 0.0, -np.pi / 2.0)


@dataclass(frozen=True)
class EgoPlannerStatus:
    """What the planner is doing (the ``status`` output).

    Attributes:
        mode: the FSM state.
        num_replans, num_failures: replans tried and failed so far.
        num_emergency_stops: emergency stops so far.
        last_reason: the last replan's outcome ("ok" or why it failed).
    """

    mode: PlannerMode
    num_replans: int
    num_failures: int
    num_emergency_stops: int
    last_reason: str


class _Memory:
    """The abstract state's value: one flight's :class:`EgoReplanFsm`.

    The voxel map is megabytes and Drake copies abstract state on every update event, so
    copies share the flight (``__deepcopy__`` returns the same object) and each
    simulation gets its own at initialization. A cloned context therefore shares the map
    with its original: simulate one context per system at a time.
    """

    def __init__(self, fsm: EgoReplanFsm | None = None) -> None:
        self.fsm = fsm

    def __deepcopy__(self, memo: dict) -> _Memory:
        return self


class EgoPlannerSystem(LeafSystem):
    """Ego-Planner (Zhou et al. 2020): depth images and the body state in, a B-spline out.

    .. pydrake_system::

        name: EgoPlannerSystem
        input_ports:
        - depth_image
        - X_WC (optional)
        - state
        - goal
        output_ports:
        - reference
        - emergency_stop
        - status

    Input ports:
        depth_image: (abstract) an (height, width) float32 np.ndarray, depth along the
            camera's optical axis (m), 0 where nothing returned.
        X_WC: (abstract ``RigidTransform``) the camera pose in W when ``depth_image`` was
            taken (a :class:`~lflh_drake.systems.depth_camera.DepthCamera`'s ``X_WC``).
            A camera holds each frame for a period (and a frame fused at a camera tick
            is the one before it: 7 cm old at 2 m/s), so fusing it at the current body
            pose would smear the map. Unconnected: the frame is taken to be from the
            current ``state`` with the mounting X_BC (a renderer fed by ``state``).
        state: QuadrotorPlant's 12-state: x y z (m), roll pitch yaw (rad), their time
            derivatives (m/s, rad/s). Position and velocity are the odometry.
        goal: (3,) the global goal in W (m); a change starts a new flight to it.

    Output ports:
        reference: (abstract) a ``pydrake.trajectories.BsplineTrajectory`` (3 rows,
            cubic, absolute simulation time): the plan being flown, or a point held
            before the first plan, after the goal and at the end of an emergency stop.
        emergency_stop: 1-vector, 1.0 while braking in an emergency stop, else 0.0.
        status: (abstract) an :class:`EgoPlannerStatus`.

    Abstract state: the flight (map, trajectory, FSM mode; see ``_Memory``), fresh at
    every ``Simulator.Initialize``, which also sets the goal and plans once. Periodic
    unrestricted updates from t = 0: every ``fusion_period`` s the depth image is fused
    and the trajectory checked (replanned at once, or stopped, if it collides); every
    ``config.replan_period`` s (10 Hz) a replan (after the fusion when both fall at the
    same time).

    Parameters: ``camera`` (intrinsics width, height, fx, fy, cx, cy; mounting p_BC [m],
    rpy_BC [rad] if it has them, e.g. a ``DepthCameraConfig``), ``config`` (every
    Ego-Planner number: limits, weights, clearance, horizon, map), ``fusion_period``
    (default 1 / camera.rate_hz, or 1/30 s; Ego-Planner's grid map updates on a 0.05 s
    timer, a third cheaper), ``seed`` (the random detours after failed replans).
    """

    def __init__(
        self,
        camera: object,
        config: EgoLocalPlannerConfig | None = None,
        fusion_period: float | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self._camera = CameraIntrinsics.of(camera)
        self._config = EgoLocalPlannerConfig() if config is None else config
        if not isinstance(self._config, EgoLocalPlannerConfig):
            raise ValueError(
                f"config must be an EgoLocalPlannerConfig, got {type(self._config).__name__}"
            )
        if fusion_period is None:
            fusion_period = 1.0 / float(getattr(camera, "rate_hz", 30.0))
        if not fusion_period > 0.0:
            raise ValueError(f"fusion_period must be > 0 s, got {fusion_period}")
        self._X_BC = RigidTransform(
            RollPitchYaw(getattr(camera, "rpy_BC", _DEFAULT_RPY_BC)),
            np.asarray(getattr(camera, "p_BC", (0.0, 0.0, 0.0)), dtype=np.float64),
        )
        self._seed = int(seed)
        self._planner = EgoLocalPlanner(self._config)
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image",
            AbstractValue.Make(np.zeros((self._camera.height, self._camera.width), np.float32)),
        )
        self._camera_pose_port = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._goal_port = self.DeclareVectorInputPort("goal", 3)
        self._memory_index = self.DeclareAbstractState(AbstractValue.Make(_Memory()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        # Declared in this order so that at a shared time the frame lands before the replan.
        self.DeclarePeriodicUnrestrictedUpdateEvent(fusion_period, 0.0, self._fuse)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._config.replan_period, 0.0, self._replan)
        state_ticket = {self.abstract_state_ticket(self._memory_index)}
        self.DeclareAbstractOutputPort(
            "reference",
            lambda: AbstractValue.Make(hold_plan(np.zeros(3), 0.0).to_bspline_trajectory()),
            self._calc_reference,
            prerequisites_of_calc=state_ticket | {self._state_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "emergency_stop", 1, self._calc_emergency, prerequisites_of_calc=state_ticket
        )
        self.DeclareAbstractOutputPort(
            "status",
            lambda: AbstractValue.Make(EgoPlannerStatus(PlannerMode.WAIT_GOAL, 0, 0, 0, "")),
            self._calc_status,
            prerequisites_of_calc=state_ticket,
        )

    @property
    def config(self) -> EgoLocalPlannerConfig:
        return self._config

    def flight(self, context: Context) -> EgoReplanFsm | None:
        """The flight in ``context`` (map, trajectory, counters, component times), or
        None before ``Simulator.Initialize``."""
        self.ValidateContext(context)
        return context.get_abstract_state(self._memory_index).get_value().fsm

    # -- events --------------------------------------------------------------------------

    def _odometry(self, context: Context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = self._state_port.Eval(context)
        return x[:3], x[6:9], x[3:6]

    def _memory(self, context: Context, state: State) -> EgoReplanFsm:
        memory = state.get_abstract_state(self._memory_index).get_value()
        if memory.fsm is None:
            # Events called on a context that was never initialized start its flight.
            self._start(context, memory)
        return memory.fsm

    def _start(self, context: Context, memory: _Memory) -> None:
        position, velocity, _ = self._odometry(context)
        memory.fsm = EgoReplanFsm.create(self._planner, position, context.get_time(), self._seed)
        self._follow_goal(context, memory.fsm)
        memory.fsm.replan(context.get_time(), position, velocity)

    def _follow_goal(self, context: Context, fsm: EgoReplanFsm) -> None:
        goal = np.asarray(self._goal_port.Eval(context), dtype=np.float64)
        if fsm.goal is None or not np.array_equal(goal, fsm.goal):
            fsm.set_goal(goal, self._odometry(context)[0])

    def _initialize(self, context: Context, state: State) -> EventStatus:
        memory = _Memory()
        self._start(context, memory)
        state.get_mutable_abstract_state(self._memory_index).set_value(memory)
        return EventStatus.Succeeded()

    def _fuse(self, context: Context, state: State) -> None:
        fsm = self._memory(context, state)
        position, velocity, rpy = self._odometry(context)
        if self._camera_pose_port.HasValue(context):
            X_WC = self._camera_pose_port.Eval(context)
        else:
            X_WC = RigidTransform(RollPitchYaw(rpy), position).multiply(self._X_BC)
        depth = self._depth_port.Eval(context)
        fsm.fuse(depth, X_WC.GetAsMatrix4(), self._camera, context.get_time(), position, velocity)

    def _replan(self, context: Context, state: State) -> None:
        fsm = self._memory(context, state)
        self._follow_goal(context, fsm)
        position, velocity, _ = self._odometry(context)
        fsm.replan(context.get_time(), position, velocity)

    # -- outputs -------------------------------------------------------------------------

    def _calc_reference(self, context: Context, output: AbstractValue) -> None:
        fsm = self.flight(context)
        if fsm is None:  # not initialized: hold where the body is
            output.set_value(hold_plan(self._odometry(context)[0], 0.0).trajectory)
        else:
            output.set_value(fsm.trajectory.trajectory)

    def _calc_emergency(self, context: Context, output: np.ndarray) -> None:
        fsm = self.flight(context)
        output.SetAtIndex(0, 1.0 if fsm is not None and fsm.emergency else 0.0)

    def _calc_status(self, context: Context, output: AbstractValue) -> None:
        fsm = self.flight(context)
        if fsm is None:
            output.set_value(EgoPlannerStatus(PlannerMode.WAIT_GOAL, 0, 0, 0, ""))
            return
        output.set_value(
            EgoPlannerStatus(
                fsm.mode,
                fsm.num_replans,
                fsm.num_failures,
                fsm.num_emergency_stops,
                fsm.last_reason,
            )
        )
