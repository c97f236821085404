"""Ego-Planner as the quadrotor flies it (``diagrams/uav_collection.ego_planner``): each
frame fused at the pose it was taken from, an inflation that covers the body, and a
closed loop on the real camera past a pillar and a ring."""

import dataclasses

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.diagrams.closed_loop_uav import build_closed_loop_uav
from lflh_drake.diagrams.uav_collection import (
    EGO_CAMERA,
    TRACKING_MARGIN,
    PlannerWiring,
    add_ego_planner,
    ego_planner,
    ego_planner_config,
)
from lflh_drake.forests import Forest, distance_to_obstacles
from lflh_drake.navigation.voxel_map import VoxelMap
from lflh_drake.robots import QUADROTOR, DepthCameraConfig
from lflh_drake.systems.depth_camera import DepthCamera
from lflh_drake.uav.monitor import FlightMonitor
from lflh_drake.uav.paths import ForestClearance, SweptSphereCheck


def _spinning_map(fuse_at_capture_pose: bool) -> tuple[np.ndarray, int]:
    """A body spinning in place at 3 rad/s among pillars, seen by Ego-Planner's camera:
    the distance (m) from each occupied voxel's centre to the true forest, and the
    number of frames fused. With ``fuse_at_capture_pose`` the planner is wired by the
    ``ego_planner`` factory (each frame fused at its X_WC), else at the current state."""
    angles = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    pillars = np.column_stack(
        [
            3.0 * np.cos(angles),
            3.0 * np.sin(angles),
            np.full(8, 0.3),
            np.full(8, -3.0),
            np.full(8, 3.0),
        ]
    )
    forest = Forest(
        pillars=pillars, rings=np.zeros((0, 7)), bounds=(-6, 6, -6, 6, 3), start=(0, 0, 1)
    )
    duration, yaw_rate = 1.0, 3.0
    x0, x1 = np.zeros(12), np.zeros(12)
    x0[2] = x1[2] = 1.0
    x1[5] = yaw_rate * duration
    x0[11] = x1[11] = yaw_rate
    builder = DiagramBuilder()
    states = PiecewisePolynomial.FirstOrderHold([0.0, duration], np.column_stack([x0, x1]))
    state = builder.AddSystem(TrajectorySource(states))
    goal = builder.AddSystem(ConstantVectorSource([0.0, 0.0, 1.0]))  # here: no flight
    wiring = PlannerWiring(
        builder, state.get_output_port(), goal.get_output_port(), forest, QUADROTOR, 0
    )
    if fuse_at_capture_pose:
        ego_planner(wiring)
    else:
        camera = builder.AddSystem(DepthCamera(EGO_CAMERA, forest.obstacles))
        builder.Connect(state.get_output_port(), camera.GetInputPort("state"))
        add_ego_planner(wiring, camera.GetOutputPort("depth_image"), EGO_CAMERA)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    planner = diagram.GetSubsystemByName("ego_planner")
    flight = planner.flight(planner.GetMyContextFromRoot(simulator.get_context()))
    voxel_map = flight.map
    occupied = np.argwhere(voxel_map.occupied) + voxel_map.padding
    return distance_to_obstacles(forest, voxel_map.voxel_centers(occupied)), flight.times.fusions


def test_each_frame_is_fused_at_the_pose_it_was_taken_from():
    assert EGO_CAMERA == DepthCameraConfig().strided(4)  # 160 x 120 rays of the 640 x 480
    assert (EGO_CAMERA.width, EGO_CAMERA.height) == (160, 120)
    distances, fusions = _spinning_map(fuse_at_capture_pose=True)
    assert fusions == 30 and distances.size > 100  # 30 Hz over [0, 1)
    # Every occupied voxel holds a surface point: its centre is within half a diagonal.
    assert distances.max() <= 0.5 * np.sqrt(3.0) * 0.1 + 1e-6
    # Fused at the body's pose at fusion time instead, a frame a camera period old
    # (0.1 rad of yaw, 0.3 m at the pillars) lands beside the pillars.
    stale, _ = _spinning_map(fuse_at_capture_pose=False)
    assert stale.max() > 0.2


def _nearest(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N,) distance from each point to the nearest of ``targets``."""
    return np.concatenate(
        [
            np.linalg.norm(chunk[:, None] - targets[None], axis=2).min(axis=1)
            for chunk in np.array_split(points, max(1, len(points) // 5000))
        ]
    )


def test_inflation_covers_the_body_sphere_and_the_tracking_margin():
    config = ego_planner_config(QUADROTOR).voxel_map
    need = QUADROTOR.collision_radius + TRACKING_MARGIN
    assert config.inflation_voxels * config.resolution >= need
    # Mapped surface points; every point outside the inflated map keeps the body sphere
    # and the margin clear of all of them.
    rng = np.random.default_rng(0)
    surface = rng.uniform([-2.0, -2.0, 0.5], [2.0, 2.0, 2.0], (100, 3))
    voxel_map = VoxelMap(config, center=(0.0, 0.0))
    voxel_map.mark_occupied(surface)
    queries = rng.uniform([-3.0, -3.0, 0.3], [3.0, 3.0, 2.2], (40_000, 3))
    free = ~voxel_map.is_occupied(queries)
    distance = _nearest(queries[free], surface)
    assert free.sum() > 5_000 and distance.min() >= need
    # Ego-Planner's own 0.099 m inflation does not.
    small = VoxelMap(dataclasses.replace(config, inflation=0.099), center=(0.0, 0.0))
    small.mark_occupied(surface)
    free = ~small.is_occupied(queries)
    assert _nearest(queries[free], surface).min() < QUADROTOR.collision_radius


def test_flies_past_a_pillar_and_a_ring_it_sees_only_through_its_camera():
    # A pillar on the straight line, then a ring edge-on across it: the line runs
    # through the ring's 5 cm tube twice.
    pillars = np.array([[3.0, 0.1, 0.3, -3.0, 3.0]])
    rings = np.array([[6.5, 0.0, 0.8, 0.0, 0.9, 1.0, 0.05]])
    forest = Forest(pillars=pillars, rings=rings, bounds=(-2, 12, -6, 6, 3), start=(0, 0, 1))
    goal = np.array([10.0, 0.0, 1.0])
    diagram, handles = build_closed_loop_uav(forest, goal[None], ego_planner, seed=0)
    radius = QUADROTOR.collision_radius
    monitor = FlightMonitor(
        handles.quadrotor.plant, handles.goals, SweptSphereCheck(ForestClearance(forest), radius)
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    x0 = np.zeros(12)
    x0[:3] = forest.start
    handles.quadrotor.plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    simulator.set_monitor(monitor)
    simulator.AdvanceTo(8.0)
    outcome = monitor.finish(context.get_time())
    log = handles.state_log.FindLog(context)
    positions = log.data()[:3].T
    speeds = np.linalg.norm(log.data()[6:9].T, axis=1)
    planner = handles.planner
    flight = planner.flight(planner.GetMyContextFromRoot(context))
    assert outcome.end == "cap"  # no contact of the body sphere
    assert outcome.min_clearance > radius
    assert np.linalg.norm(positions[-1] - goal) < 0.5
    # The ring was seen and mapped, its tube included.
    tube = forest.obstacles.capsules[:, :3]
    assert flight.map.is_occupied(tube[(tube[:, 2] > 0.5) & (tube[:, 2] < 1.5)]).all()
    assert speeds.max() <= QUADROTOR.max_velocity * 1.05 + 0.05
