"""The learned quadrotor planner f_theta on its depth camera, as a Drake system."""

from __future__ import annotations

import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from lflh_drake.depth_rendering import camera_pose
from lflh_drake.models import resolve_model
from lflh_drake.navigation.ego_local_planner import LocalPlan
from lflh_drake.navigation.ego_replan import hold_plan
from lflh_drake.planner.depth_planner import (
    DepthImageSizeError,
    DepthPlanner,
    depth_network_input,
    load_depth_planner,
    quadrotor_local_goal,
)
from lflh_drake.robots import QUADROTOR, DepthCameraConfig, QuadrotorConfig
from lflh_drake.uav.safety import (
    DepthView,
    FlightBranch,
    FlightDeploymentState,
    FlightMode,
    FlightSafetyConfig,
    decide_flight,
    remember,
)

STATE_SIZE = 12  # QuadrotorPlant: x y z, roll pitch yaw, and their time derivatives
PLANNING_PERIOD = 0.1  # s: 10 Hz, Ego-Planner's replanning rate


@dataclass(frozen=True)
class DepthLfLHStatus:
    """What the planner has done so far (the ``status`` output).

    Attributes:
        num_replans: planning steps taken (one per period).
        num_failures: steps whose f_theta plan the check refused.
        num_emergency_stops: times a flown plan was stopped (DRIVE -> braking).
        planning_time_s: CPU time (s, this thread's) of all steps: image to points,
            f_theta, the check and the recoveries.
        branch: the latest step's :class:`~lflh_drake.uav.safety.FlightBranch`.
    """

    num_replans: int = 0
    num_failures: int = 0
    num_emergency_stops: int = 0
    planning_time_s: float = 0.0
    branch: FlightBranch = FlightBranch.NETWORK


@dataclass(frozen=True)
class DepthLfLHMemory:
    """The abstract state: the plan flown (None before the first step), the deployment
    state machine's memory and the counters. Immutable, so copies share it."""

    plan: LocalPlan | None = None
    deployment: FlightDeploymentState = field(default_factory=FlightDeploymentState)
    status: DepthLfLHStatus = field(default_factory=DepthLfLHStatus)
    # (3, M) points in W of earlier images the check remembers (uav.safety.remember)
    remembered: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))

    def __deepcopy__(self, memo: dict) -> DepthLfLHMemory:
        return self


def plan_frame(state: np.ndarray) -> RotationMatrix:
    """R_WP of the plan frame P: gravity-aligned, x along the body's yaw (the frame of
    ``plans.npz`` and of f_theta's inputs and outputs)."""
    return RotationMatrix.MakeZRotation(float(state[5]))


def network_inputs(
    state: np.ndarray, goal_W: np.ndarray, local_goal_distance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(local goal, v, omega) in P from the 12-state and the global goal in W.

    The local goal is :func:`~lflh_drake.planner.depth_planner.quadrotor_local_goal` on
    the straight line to the goal; omega is the body's angular velocity (from the
    roll-pitch-yaw rates) expressed in P.
    """
    R_PW = plan_frame(state).inverse().matrix()
    goal_P = R_PW @ (np.asarray(goal_W, dtype=float) - state[0:3])
    local_goal = quadrotor_local_goal(np.stack([np.zeros(3), goal_P]), local_goal_distance)
    omega_W = RollPitchYaw(state[3:6]).CalcAngularVelocityInParentFromRpyDt(state[9:12])
    return local_goal, R_PW @ state[6:9], R_PW @ omega_W


class DepthLfLHPlanner(LeafSystem):
    """Queries f_theta at 10 Hz on the latest depth image and guards its plan with the
    HLSD-style check (:func:`lflh_drake.uav.safety.decide_flight`).

    .. pydrake_system::

        name: DepthLfLHPlanner
        input_ports:
        - depth_image
        - X_WC (optional)
        - state
        - goal
        output_ports:
        - reference
        - branch
        - status

    Input ports:
        depth_image: (abstract) an (H, W) float32 np.ndarray of the network's camera
            (``network.config.camera``), depth along the optical axis (m), 0 where
            nothing returned (a :class:`~lflh_drake.systems.depth_camera.DepthCamera`).
        X_WC: (abstract ``RigidTransform``) the camera pose when that image was taken;
            unconnected: the current body pose times the camera's mounting X_BC.
        state: QuadrotorPlant's 12-state: x y z (m), roll pitch yaw (rad), their time
            derivatives (m/s, rad/s).
        goal: (3,) the global goal in W (m).

    Output ports:
        reference: (abstract) a ``pydrake.trajectories.BsplineTrajectory`` (3 rows,
            cubic, p_W against absolute simulation time) for the Se3Controller: the
            latest step's plan (f_theta's, or a braking or turning arc), held between
            steps; before the first step, a hold at the body's position.
        branch: 1-vector, the latest step's
            :class:`~lflh_drake.uav.safety.FlightBranch` as a float.
        status: (abstract) a :class:`DepthLfLHStatus`.

    Each step (a periodic unrestricted update every ``period`` s from t = 0) expresses
    the local goal, velocity and angular velocity in the plan frame P
    (:func:`network_inputs`), runs f_theta on
    :func:`~lflh_drake.planner.depth_planner.depth_network_input` of the image, maps the
    control points to W (p_W = p_WB + R_WP p_P), and hands the plan with the image's
    points (at X_WC) and the remembered points of earlier images now out of view
    (:func:`~lflh_drake.uav.safety.remember`) to the check.
    Abstract state: :class:`DepthLfLHMemory`.

    Parameters: ``network`` (a :class:`~lflh_drake.planner.depth_planner.DepthPlanner`,
    fixed), ``robot`` (the body sphere ``collision_radius`` [m] and the braking
    deceleration ``max_acceleration`` [m/s^2]), ``safety`` (a
    :class:`~lflh_drake.uav.safety.FlightSafetyConfig`), ``period`` (s).
    """

    def __init__(
        self,
        network: DepthPlanner,
        robot: QuadrotorConfig = QUADROTOR,
        safety: FlightSafetyConfig = FlightSafetyConfig(),  # noqa: B008
        period: float = PLANNING_PERIOD,
    ) -> None:
        super().__init__()
        if not isinstance(network, DepthPlanner):
            raise ValueError(f"network must be a DepthPlanner, got {type(network).__name__}")
        if not period > 0.0:
            raise ValueError(f"period must be > 0 s, got {period}")
        # A batch-1 query of a small CNN is fastest on one thread (and the closed loop
        # runs one trial per core).
        torch.set_num_threads(1)
        self._network = network.eval()
        self._camera = network.config.camera
        self._robot = robot
        self._safety = safety
        self._period = float(period)
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image",
            AbstractValue.Make(np.zeros((self._camera.height, self._camera.width), np.float32)),
        )
        self._camera_pose_port = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._goal_port = self.DeclareVectorInputPort("goal", 3)
        self._memory_index = self.DeclareAbstractState(AbstractValue.Make(DepthLfLHMemory()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)
        memory_ticket = {self.abstract_state_ticket(self._memory_index)}
        self.DeclareAbstractOutputPort(
            "reference",
            lambda: AbstractValue.Make(hold_plan(np.zeros(3), 0.0).to_bspline_trajectory()),
            self._calc_reference,
            prerequisites_of_calc=memory_ticket | {self._state_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "branch", 1, self._calc_branch, prerequisites_of_calc=memory_ticket
        )
        self.DeclareAbstractOutputPort(
            "status",
            lambda: AbstractValue.Make(DepthLfLHStatus()),
            self._calc_status,
            prerequisites_of_calc=memory_ticket,
        )

    @classmethod
    def from_weights(cls, name_or_path: str, **kwargs) -> DepthLfLHPlanner:
        """A planner from a file or a shipped name (``quadrotor-2.0``)."""
        network, _ = load_depth_planner(resolve_model(name_or_path, "planner"))
        return cls(network, **kwargs)

    @property
    def camera(self) -> DepthCameraConfig:
        """The camera the network's images come from (its config's preset)."""
        return self._camera

    @property
    def period(self) -> float:
        return self._period

    @property
    def safety(self) -> FlightSafetyConfig:
        return self._safety

    def memory(self, context: Context) -> DepthLfLHMemory:
        """The planner's :class:`DepthLfLHMemory` in ``context``."""
        self.ValidateContext(context)
        return context.get_abstract_state(self._memory_index).get_value()

    def set_memory(self, context: Context, memory: DepthLfLHMemory) -> None:
        """Replace the planner's memory in ``context`` (e.g. with :meth:`step`'s)."""
        self.ValidateContext(context)
        context.get_mutable_abstract_state(self._memory_index).set_value(memory)

    def propose(self, context: Context) -> LocalPlan:
        """f_theta's plan (W, absolute time) from ``context``'s inputs, unchecked."""
        return self.propose_turned(context, (0.0,))[0]

    def propose_turned(self, context: Context, angles: Sequence[float]) -> list[LocalPlan]:
        """f_theta's plans (W, absolute time, unchecked) to the local goal turned by each
        of ``angles`` (rad, about z in P), in one batched query."""
        state = np.asarray(self._state_port.Eval(context), dtype=float)
        config = self._network.config
        goal, velocity, omega = network_inputs(
            state, self._goal_port.Eval(context), config.local_goal_distance
        )
        angles = np.asarray(angles, dtype=float)
        cos, sin = np.cos(angles), np.sin(angles)
        goals = np.stack(
            [
                cos * goal[0] - sin * goal[1],
                sin * goal[0] + cos * goal[1],
                np.full_like(cos, goal[2]),
            ],
            axis=1,
        )
        count = len(angles)
        depth = depth_network_input(self._depth_image(context), config)
        with torch.inference_mode():
            control_P = self._network(
                depth.expand(count, *depth.shape[1:]),
                torch.as_tensor(goals, dtype=torch.float32),
                torch.as_tensor(np.repeat(velocity[None], count, axis=0), dtype=torch.float32),
                torch.as_tensor(np.repeat(omega[None], count, axis=0), dtype=torch.float32),
            ).numpy()
        R_WP = plan_frame(state).matrix()
        reasons = ["network" if angle == 0.0 else "detour" for angle in angles]
        return [
            LocalPlan(
                state[0:3] + control.astype(float) @ R_WP.T,
                config.knot_span,
                context.get_time(),
                True,
                reason,
            )
            for control, reason in zip(control_P, reasons, strict=True)
        ]

    def _depth_image(self, context: Context) -> np.ndarray:
        depth = self._depth_port.Eval(context)
        expected = (self._camera.height, self._camera.width)
        if np.shape(depth) != expected:
            raise DepthImageSizeError(
                f"DepthLfLHPlanner: depth_image of shape {np.shape(depth)}, expected "
                f"{expected} (camera preset {self._network.config.camera_preset!r})"
            )
        return depth

    def _view(self, context: Context, state: np.ndarray, remembered: np.ndarray) -> DepthView:
        if self._camera_pose_port.HasValue(context):
            X_WC = self._camera_pose_port.Eval(context)
        else:
            X_WC = camera_pose(RigidTransform(RollPitchYaw(state[3:6]), state[0:3]), self._camera)
        depth = self._depth_image(context)
        return DepthView(depth, self._camera, X_WC, remembered, self._safety.check_stride)

    def _update(self, context: Context, state: State) -> None:
        state.get_mutable_abstract_state(self._memory_index).set_value(self.step(context))

    def step(self, context: Context) -> DepthLfLHMemory:
        """One planning step on ``context``'s inputs and memory: the next memory (what
        the periodic update stores; benchmarks call it directly)."""
        started = _time.thread_time()
        previous = self.memory(context)
        x = np.asarray(self._state_port.Eval(context), dtype=float)
        view = self._view(context, x, previous.remembered)
        decision = decide_flight(
            previous.deployment,
            context.get_time(),
            x[0:3],
            x[6:9],
            float(x[5]),
            np.asarray(self._goal_port.Eval(context), dtype=float),
            view,
            lambda: self.propose(context),
            self._robot.collision_radius,
            self._robot.max_acceleration,
            self._safety,
            lambda angles: self.propose_turned(context, angles),
        )
        remembered = remember(previous.remembered, view, x[0:3], self._safety)
        counts = previous.status
        stopped = (
            previous.deployment.mode == FlightMode.DRIVE
            and decision.state.mode == FlightMode.STOPPING
        )
        status = DepthLfLHStatus(
            num_replans=counts.num_replans + 1,
            num_failures=counts.num_failures + (decision.collision_time < math.inf),
            num_emergency_stops=counts.num_emergency_stops + stopped,
            planning_time_s=counts.planning_time_s + _time.thread_time() - started,
            branch=decision.branch,
        )
        return DepthLfLHMemory(decision.plan, decision.state, status, remembered)

    def _calc_reference(self, context: Context, output: AbstractValue) -> None:
        plan = self.memory(context).plan
        if plan is None:
            plan = hold_plan(self._state_port.Eval(context)[0:3], 0.0)
        output.set_value(plan.trajectory)

    def _calc_branch(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, float(self.memory(context).status.branch))

    def _calc_status(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self.memory(context).status)
