"""The Clearpath Jackal as a Drake MultibodyPlant: four wheels on the ground, skid steering.

:class:`JackalMultibody` is a Diagram with the same ``command`` input and ``state`` /
``pose`` outputs as :class:`~lflh_drake.systems.jackal_plant.JackalPlant`, so a closed
loop can swap one for the other. Inside it::

    command -> JackalDiffDriveController -> wheel velocity servos -> MultibodyPlant
                         ^                                                 |
                         \\--------------- plant state <-------------------/

The plant steps in discrete time with the configuration that a prototype here found to
work in pydrake 1.51 (field notes, Sec. 9): point contact, the "lagged" discrete contact
approximation (SAP loses wheel contact while turning), the plant's own PD actuators as
velocity servos (TAMSI would ignore their gains), a large Box as the ground (a HalfSpace
with hundreds of cylinders crashed) and a low friction on the obstacles. BARN cylinders
are SceneGraph collision geometry; :meth:`JackalMultibody.touches_obstacle` asks
SceneGraph whether the robot's collision box penetrates one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    Cylinder,
    GeometryId,
    GeometrySet,
    QueryObject,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    RevoluteJoint,
    RigidBody,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.framework import (
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    DiscreteValues,
    LeafSystem,
)

from lflh_drake.dynamics import COMMAND_SIZE, STATE_SIZE
from lflh_drake.jackal_multibody import (
    FLOATING_POSITIONS,
    PhysicsError,
    limit_speeds,
    planar_state,
    wheel_speeds,
)
from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY, JackalConfig, JackalMultibodyConfig

# (name, x sign, y sign): front/rear, left (+y) / right (-y)
WHEELS = (
    ("front_left", 1.0, 1.0),
    ("front_right", 1.0, -1.0),
    ("rear_left", -1.0, 1.0),
    ("rear_right", -1.0, -1.0),
)
GROUND_SIZE = (400.0, 400.0, 1.0)  # m, a Box whose top face is z = 0
# m: the box's top (0.25 m up) leaves the 2D footprint by 0.25 sin(tilt), 2 cm at 5 deg
CONTACT_QUERY_MARGIN = 0.05


class JackalDiffDriveController(LeafSystem):
    """The Jackal's ``diff_drive_controller``: speed ramps and wheel rates, plus the
    planar state read back from the plant.

    .. pydrake_system::

        name: JackalDiffDriveController
        input_ports:
        - command
        - plant_state
        output_ports:
        - wheel_desired_state
        - state
        - pose
        - wheel_rates

    Input ``command``: (v [m/s], omega [rad/s]). Input ``plant_state``: the Jackal model
    instance's positions and velocities (floating chassis, then the four wheel joints).

    Discrete state: the ramped (v [m/s], omega [rad/s]), updated every
    ``multibody.time_step``: the command is clipped to the robot's velocity limits and
    approached at its acceleration limits (:func:`~lflh_drake.jackal_multibody.limit_speeds`);
    and, updated with it, output ``wheel_desired_state``: (q_d, v_d) of the wheel joints in
    :data:`WHEELS` order for the plant's PD servos (rad, rad/s; position gains are zero, so
    q_d is unused), v_d from :func:`~lflh_drake.jackal_multibody.wheel_speeds`.
    Output ``state``: (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]) of the chassis
    frame C in W (:func:`~lflh_drake.jackal_multibody.planar_state`); ``pose``: its
    first three entries, X_WC. Output ``wheel_rates``: the wheel joints' rates relative
    to the chassis in :data:`WHEELS` order (rad/s), what the encoders count; entries
    ``wheel_velocity_indices`` of the instance's velocities.
    """

    def __init__(
        self,
        num_positions: int,
        num_velocities: int,
        robot: JackalConfig = JACKAL,
        multibody: JackalMultibodyConfig = JACKAL_MULTIBODY,
        wheel_velocity_indices: tuple[int, ...] = (6, 7, 8, 9),
    ) -> None:
        super().__init__()
        self._wheel_rate_indices = num_positions + np.asarray(wheel_velocity_indices, dtype=int)
        self._robot = robot
        self._multibody = multibody
        self._num_positions = num_positions
        self._command_port = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self._plant_state_port = self.DeclareVectorInputPort(
            "plant_state", num_positions + num_velocities
        )
        self._velocity_limits = robot.velocity_limits
        self._acceleration_limits = robot.acceleration_limits
        self._left = np.array([side > 0.0 for _, _, side in WHEELS])
        self._ramp_index = self.DeclareDiscreteState(COMMAND_SIZE)
        # Held in state, so that the plant reads it without a Python call per step.
        self._wheel_index = self.DeclareDiscreteState(2 * len(WHEELS))
        self.DeclarePeriodicDiscreteUpdateEvent(multibody.time_step, 0.0, self._update_ramp)
        self.DeclareStateOutputPort("wheel_desired_state", self._wheel_index)
        self._state_output = self.DeclareVectorOutputPort(
            "state",
            STATE_SIZE,
            self._calc_state,
            prerequisites_of_calc={self._plant_state_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "pose", 3, self._calc_pose, prerequisites_of_calc={self._plant_state_port.ticket()}
        )
        self.DeclareVectorOutputPort(
            "wheel_rates",
            len(WHEELS),
            self._calc_wheel_rates,
            prerequisites_of_calc={self._plant_state_port.ticket()},
        )

    def _update_ramp(self, context: Context, discrete_state: DiscreteValues) -> None:
        ramp = limit_speeds(
            context.get_discrete_state(self._ramp_index).value(),
            self._command_port.Eval(context),
            self._multibody.time_step,
            self._velocity_limits,
            self._acceleration_limits,
        )
        self._set(discrete_state, ramp)

    def _set(self, discrete_state: DiscreteValues, ramp: np.ndarray) -> None:
        config = self._multibody
        left, right = wheel_speeds(ramp, config.wheel_radius, config.wheel_separation)
        rates = np.where(self._left, left, right)
        discrete_state.get_mutable_vector(self._ramp_index).SetFromVector(ramp)
        discrete_state.get_mutable_vector(self._wheel_index).SetFromVector(
            np.concatenate([np.zeros(len(WHEELS)), rates])
        )

    def _calc_state(self, context: Context, output: BasicVector) -> None:
        x = self._plant_state_port.Eval(context)
        output.SetFromVector(planar_state(x[:FLOATING_POSITIONS], x[self._num_positions :]))

    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        # from the state output's cache: one reduction per plant step for both ports
        output.SetFromVector(self._state_output.Eval(context)[:3])

    def _calc_wheel_rates(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._plant_state_port.Eval(context)[self._wheel_rate_indices])

    def set_ramp(self, context: Context, velocity: ArrayLike) -> None:
        """Set the ramped (v, omega) in this system's context (e.g. a start in motion)."""
        self._set(context.get_mutable_discrete_state(), np.asarray(velocity, dtype=float))


def _add_robot(
    plant: MultibodyPlant,
    config: JackalMultibodyConfig,
    collision_footprint: tuple[float, float],
) -> tuple[RigidBody, GeometryId]:
    """The chassis (free), four wheels on revolute joints with PD velocity servos, and the
    collision box; returns the chassis and the box's geometry id."""
    instance = plant.AddModelInstance("jackal")
    chassis = plant.AddRigidBody(
        "chassis",
        instance,
        SpatialInertia.MakeFromCentralInertia(
            config.chassis_mass, np.array(config.p_CCcm), RotationalInertia(*config.chassis_inertia)
        ),
    )
    wheel_inertia = SpatialInertia.MakeFromCentralInertia(
        config.wheel_mass, np.zeros(3), RotationalInertia(*config.wheel_inertia)
    )
    friction = CoulombFriction(config.ground_friction, config.ground_friction)
    X_WheelCylinder = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), np.zeros(3))
    for name, along, side in WHEELS:
        wheel = plant.AddRigidBody(f"wheel_{name}", instance, wheel_inertia)
        p_CWo = [
            along * config.wheelbase / 2,
            side * config.track / 2,
            config.wheel_vertical_offset,
        ]
        mount = plant.AddFrame(
            FixedOffsetFrame(f"wheel_{name}_mount", chassis.body_frame(), RigidTransform(p_CWo))
        )
        joint = plant.AddJoint(
            RevoluteJoint(f"wheel_{name}_joint", mount, wheel.body_frame(), [0.0, 1.0, 0.0])
        )
        motor = plant.AddJointActuator(f"wheel_{name}_motor", joint, config.wheel_torque_limit)
        motor.set_controller_gains(PdControllerGains(p=0.0, d=config.wheel_damping_gain))
        plant.RegisterCollisionGeometry(
            wheel,
            X_WheelCylinder,
            Cylinder(config.wheel_radius, config.wheel_width),
            f"wheel_{name}",
            friction,
        )
    # The footprint box, from collision_bottom above the ground (at rest) upwards.
    rest_height = config.wheel_radius - config.wheel_vertical_offset
    length, width = collision_footprint
    X_CBox = RigidTransform(
        [0.0, 0.0, config.collision_bottom + config.collision_height / 2 - rest_height]
    )
    box = plant.RegisterCollisionGeometry(
        chassis,
        X_CBox,
        Box(length, width, config.collision_height),
        "collision_box",
        CoulombFriction(config.obstacle_friction, config.obstacle_friction),
    )
    return chassis, box


def _add_world(
    plant: MultibodyPlant,
    config: JackalMultibodyConfig,
    cylinders_xy: np.ndarray,
    cylinder_radius: float,
) -> GeometryId:
    """The ground Box and the cylinders, welded to the world; returns the ground's id."""
    ground = plant.RegisterCollisionGeometry(
        plant.world_body(),
        RigidTransform([0.0, 0.0, -GROUND_SIZE[2] / 2]),
        Box(*GROUND_SIZE),
        "ground",
        CoulombFriction(config.ground_friction, config.ground_friction),
    )
    obstacle_friction = CoulombFriction(config.obstacle_friction, config.obstacle_friction)
    shape = Cylinder(cylinder_radius, config.obstacle_height)
    for i, (x, y) in enumerate(cylinders_xy):
        plant.RegisterCollisionGeometry(
            plant.world_body(),
            RigidTransform([x, y, config.obstacle_height / 2]),
            shape,
            f"cylinder_{i}",
            obstacle_friction,
        )
    return ground


class JackalMultibody(Diagram):
    """The Jackal as a rigid-body system among the world's cylinders.

    .. pydrake_system::

        name: JackalMultibody
        input_ports:
        - command
        output_ports:
        - state
        - pose
        - wheel_rates
        - query

    Input ``command``: (v_cmd [m/s], omega_cmd [rad/s]), through the diff-drive controller
    (:class:`JackalDiffDriveController`). Outputs ``state``: (x [m], y [m], yaw [rad],
    v [m/s], omega [rad/s]) of the chassis frame C in W, as JackalPlant's; ``pose``:
    X_WC as (x, y, yaw); ``wheel_rates``: the four wheel joints' rates (rad/s,
    :data:`WHEELS` order), what the encoders count; ``query``: the SceneGraph's
    QueryObject.

    State: the MultibodyPlant's discrete state (chassis pose and twist, wheel angles and
    rates, step ``multibody.time_step``) and the controller's ramped (v, omega).

    Args:
        robot: velocity and acceleration limits of the command path.
        multibody: masses, geometry, motors, friction and step.
        cylinders_xy: (N, 2) obstacle centres (m), none by default; ``cylinder_radius`` (m).
        collision_footprint: the collision box's (length, width) (m).
    """

    def __init__(
        self,
        robot: JackalConfig = JACKAL,
        multibody: JackalMultibodyConfig = JACKAL_MULTIBODY,
        cylinders_xy: ArrayLike | None = None,
        cylinder_radius: float = 0.075,
        collision_footprint: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(multibody, JackalMultibodyConfig):
            raise ValueError(
                f"multibody must be a JackalMultibodyConfig, got {type(multibody).__name__}"
            )
        cylinders_xy = np.asarray(
            np.zeros((0, 2)) if cylinders_xy is None else cylinders_xy, dtype=float
        ).reshape(-1, 2)
        if collision_footprint is None:
            collision_footprint = robot.collision_footprint
        self._multibody = multibody
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(
            MultibodyPlantConfig(
                time_step=multibody.time_step,
                discrete_contact_approximation="lagged",
                contact_model="point",
            ),
            builder,
        )
        chassis, box = _add_robot(plant, multibody, collision_footprint)
        ground = _add_world(plant, multibody, cylinders_xy, cylinder_radius)
        plant.Finalize()
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(GeometrySet(box), GeometrySet(ground))
        )
        instance = chassis.model_instance()
        instance_velocities = plant.GetVelocitiesFromArray(
            instance, np.arange(plant.num_velocities(), dtype=float)
        )
        wheel_velocity_indices = tuple(
            int(np.flatnonzero(instance_velocities == joint.velocity_start())[0])
            for joint in (plant.GetJointByName(f"wheel_{name}_joint") for name, _, _ in WHEELS)
        )
        controller = builder.AddNamedSystem(
            "diff_drive_controller",
            JackalDiffDriveController(
                plant.num_positions(instance),
                plant.num_velocities(instance),
                robot,
                multibody,
                wheel_velocity_indices,
            ),
        )
        builder.Connect(
            plant.get_state_output_port(instance), controller.GetInputPort("plant_state")
        )
        builder.Connect(
            controller.GetOutputPort("wheel_desired_state"),
            plant.get_desired_state_input_port(instance),
        )
        builder.ExportInput(controller.GetInputPort("command"), "command")
        builder.ExportOutput(controller.GetOutputPort("state"), "state")
        builder.ExportOutput(controller.GetOutputPort("pose"), "pose")
        builder.ExportOutput(controller.GetOutputPort("wheel_rates"), "wheel_rates")
        builder.ExportOutput(scene_graph.get_query_output_port(), "query")
        builder.BuildInto(self)
        self._plant = plant
        self._scene_graph = scene_graph
        self._controller = controller
        self._chassis = chassis
        self._box = box

    @property
    def plant(self) -> MultibodyPlant:
        return self._plant

    @property
    def scene_graph(self) -> SceneGraph:
        return self._scene_graph

    @property
    def multibody(self) -> JackalMultibodyConfig:
        return self._multibody

    @property
    def collision_box(self) -> GeometryId:
        """The robot's collision box (the footprint) in SceneGraph."""
        return self._box

    def set_initial_state(self, context: Context, state: ArrayLike) -> None:
        """Set (x, y, yaw, v, omega) in this system's (sub)context: the chassis at rest
        height on level ground, wheels rolling without slip, the ramp at (v, omega)."""
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,):
            raise ValueError(f"JackalMultibody state must have shape (5,), got {state.shape}")
        config = self._multibody
        x, y, yaw, v, omega = state
        plant_context = self.GetMutableSubsystemContext(self._plant, context)
        X_WC = RigidTransform(
            RotationMatrix.MakeZRotation(yaw),
            [x, y, config.wheel_radius - config.wheel_vertical_offset],
        )
        self._plant.SetFreeBodyPose(plant_context, self._chassis, X_WC)
        self._plant.SetFreeBodySpatialVelocity(
            plant_context,
            self._chassis,
            SpatialVelocity([0.0, 0.0, omega], [v * np.cos(yaw), v * np.sin(yaw), 0.0]),
        )
        left, right = wheel_speeds([v, omega], config.wheel_radius, config.track)
        for name, _, side in WHEELS:
            joint = self._plant.GetJointByName(f"wheel_{name}_joint")
            joint.set_angular_rate(plant_context, left if side > 0.0 else right)
        self._controller.set_ramp(
            self.GetMutableSubsystemContext(self._controller, context), [v, omega]
        )

    def pose_in(self, root_context: Context) -> np.ndarray:
        """X_WC (x, y, yaw) from a root context (an EpisodeMonitor's ``pose``).

        Raises PhysicsError where the plant's state is no longer finite, so that a
        diverged run stops at once (before SceneGraph sees NaN poses)."""
        pose = self.GetOutputPort("pose").Eval(self.GetMyContextFromRoot(root_context))
        if not np.all(np.isfinite(pose)):
            raise PhysicsError(
                f"the multibody Jackal's state is not finite at t = {root_context.get_time()} s"
            )
        return pose

    def contact_in(self, root_context: Context, clearance: float) -> bool:
        """:meth:`touches_obstacle` from a root context (an EpisodeMonitor's ``contact``).

        SceneGraph is asked only where the exact 2D footprint clearance is below
        :data:`CONTACT_QUERY_MARGIN`: the 3D box leaves its footprint only by its tilt.
        """
        if clearance > CONTACT_QUERY_MARGIN:
            return False
        return self.touches_obstacle(self.GetMyContextFromRoot(root_context))

    def query_object(self, context: Context) -> QueryObject:
        """SceneGraph's QueryObject at this system's (sub)context."""
        return self.GetOutputPort("query").Eval(context)

    def touches_obstacle(self, context: Context) -> bool:
        """Whether SceneGraph finds the collision box penetrating any cylinder.

        The box is filtered against the ground and (as a body joined to them) the
        wheels, so every penetration pair that holds it is a cylinder.
        """
        box = self._box
        return any(
            pair.id_A == box or pair.id_B == box
            for pair in self.query_object(context).ComputePointPairPenetration()
        )


def add_jackal_multibody(
    builder: DiagramBuilder,
    robot: JackalConfig = JACKAL,
    multibody: JackalMultibodyConfig = JACKAL_MULTIBODY,
    cylinders_xy: ArrayLike | None = None,
    cylinder_radius: float = 0.075,
    collision_footprint: tuple[float, float] | None = None,
    name: str = "jackal",
) -> JackalMultibody:
    """Add a :class:`JackalMultibody` named ``name`` to ``builder`` and return it; wire
    its ``command`` input and ``state`` / ``pose`` outputs as JackalPlant's."""
    return builder.AddNamedSystem(
        name, JackalMultibody(robot, multibody, cylinders_xy, cylinder_radius, collision_footprint)
    )
