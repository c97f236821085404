"""Depth training data of the quadrotor: attitude, clearance, rendering, the whole command."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from lflh_drake.cli import main
from lflh_drake.datasets import PlanFileError
from lflh_drake.datasets.quadrotor import (
    QuadrotorPlanDataset,
    cut_quadrotor_plans,
    save_quadrotor_plans,
)
from lflh_drake.geometry3d import Obstacles3D, sphere_clearance
from lflh_drake.planner.depth_planner import DepthPlannerConfig
from lflh_drake.robots import QUADROTOR
from lflh_drake.uav.synthesis import (
    UavSynthesisConfig,
    body_attitude,
    camera_pose_in_plan_frame,
    future_positions,
    local_goals,
    plan_angular_velocity,
    synthesize_plan,
    within_clearance,
)

DT = 0.005
TIMES = np.arange(500) * DT


def straight_plan(velocity=(1.5, 0.0, 0.0), acceleration=(0.0, 0.0, 0.0)) -> np.ndarray:
    v, a = np.asarray(velocity, float), np.asarray(acceleration, float)
    t = TIMES[:, None]
    return np.hstack([v * t + 0.5 * a * t**2, v + a * t, np.broadcast_to(a, (500, 3))])


def ellipsoids(centers, semi_axes) -> np.ndarray:
    return np.column_stack([np.atleast_2d(centers), np.atleast_2d(semi_axes)])


def test_attitude_tilts_the_body_z_along_the_thrust_and_keeps_the_heading():
    a_x = 3.0
    R_PB = body_attitude(np.array([a_x, 0.0, 0.0]))
    np.testing.assert_allclose(R_PB.T @ R_PB, np.eye(3), atol=1e-12)
    pitch = np.arctan2(a_x, QUADROTOR.gravity)
    np.testing.assert_allclose(R_PB[:, 2], [np.sin(pitch), 0.0, np.cos(pitch)], atol=1e-12)
    np.testing.assert_allclose(R_PB[:, 0], [np.cos(pitch), 0.0, -np.sin(pitch)], atol=1e-12)
    # The camera looks along the body's x: accelerating forward pitches it down.
    X_PC = camera_pose_in_plan_frame(straight_plan(acceleration=(a_x, 0, 0)), DepthPlannerConfig())
    np.testing.assert_allclose(X_PC[:3, 2], R_PB[:, 0], atol=1e-12)


def test_angular_velocity_of_a_yawing_level_plan_is_the_yaw_rate():
    rate = 0.8  # rad/s
    omega = plan_angular_velocity(straight_plan(), DT, yaw=rate * TIMES, step=4)
    np.testing.assert_allclose(omega, [0.0, 0.0, rate], atol=1e-9)
    # A growing forward acceleration pitches the body down: a positive rate about y.
    plan = straight_plan()
    plan[:, 6] = 2.0 * TIMES  # jerk 2 m/s^3
    omega = plan_angular_velocity(plan, DT, step=4)
    expected = 2.0 / QUADROTOR.gravity  # d/dt atan(a_x / g) at a_x = 0
    assert omega[1] == pytest.approx(expected, rel=1e-3) and abs(omega[0]) < 1e-9


def test_a_mirrored_plan_has_the_mirrored_angular_velocity():
    """The training's flip negates y of vectors and maps omega to (-wx, wy, -wz)."""
    rng = np.random.default_rng(3)
    plan = straight_plan((1.0, 0.5, 0.2), (0.5, -0.7, 0.3))
    plan[:, 6:9] += np.cumsum(rng.normal(0, 0.05, (500, 3)), axis=0)
    yaw = 0.4 * TIMES
    mirrored = plan * np.tile([1.0, -1.0, 1.0], 3)
    np.testing.assert_allclose(
        plan_angular_velocity(mirrored, DT, yaw=-yaw),
        plan_angular_velocity(plan, DT, yaw=yaw) * [-1.0, 1.0, -1.0],
        atol=1e-9,
    )


def test_within_clearance_agrees_with_sphere_clearance():
    rng = np.random.default_rng(0)
    plan = straight_plan((1.5, 0.3, 0.1))
    disagree = 0
    for _ in range(200):
        solids = ellipsoids(
            rng.uniform([-1, -3, -2], [5, 3, 2], (3, 3)), rng.uniform(0.1, 1.2, (3, 3))
        )
        exact = sphere_clearance(plan[:, :3], Obstacles3D([], [], solids)).min() < 0.6
        disagree += within_clearance(plan[:, :3], solids, 0.6) != exact
    assert disagree == 0


def test_kept_sets_keep_their_clearance_and_the_image_sees_an_obstacle_ahead():
    config = UavSynthesisConfig(random_obstacles=5)
    plan = straight_plan((0.5, 0.0, 0.0))  # 1.25 m long
    ahead = ellipsoids([3.0, 0.0, 0.0], [0.5, 0.5, 0.5])  # surface 1.25 m past the plan's end
    touching = ellipsoids([0.8, 0.9, 0.0], [0.4, 0.4, 0.4])  # 0.5 m from the plan
    far = ellipsoids([0.0, 0.0, 20.0], [0.3, 0.3, 0.3])
    centers = np.stack([np.vstack([ahead, far])[:, :3], np.vstack([ahead, touching])[:, :3]])
    semi_axes = np.stack([np.vstack([ahead, far])[:, 3:], np.vstack([ahead, touching])[:, 3:]])
    samples = synthesize_plan(plan, centers, semi_axes, -1.5, config, np.random.default_rng(1))
    assert samples.dropped == 1 and len(samples.depth) == 1
    kept = samples.ellipsoids[0]
    assert len(kept) > 2  # random obstacles were added
    clearance = sphere_clearance(plan[:, :3], Obstacles3D([], [], kept))
    assert clearance.min() >= config.clearance

    image = samples.depth[0]  # 60 x 80 network input
    assert image.shape == DepthPlannerConfig().input_shape
    # The optical axis passes 2.5 m ahead of the camera on the sphere ahead.
    centre = image[28:32, 38:42]
    assert 2.5 - 1e-3 < centre.min() < 2.5 + 0.02
    # The bottom row sees the ground 1.5 m below (no obstacle can be nearer there: the
    # random ones are at least 1 m out and mostly beside); depth = 1.5 / v_bottom.
    camera = DepthPlannerConfig().camera
    v_bottom = (camera.height - 0.5 - camera.cy) / camera.fy
    assert image[-1].max() == pytest.approx(1.5 / v_bottom, rel=1e-3)


def test_local_goal_lies_toward_the_flight_goal_as_deployment_computes_it():
    # Two plans along a flight with yaw pi/2 (heading +y in W); the goal at (0, 20, 2).
    times = np.arange(700) * DT
    trajectory = np.zeros((700, 10))
    trajectory[:, 1] = 1.0 * times  # flying along +y at 1 m/s, 1.5 m up
    trajectory[:, 2] = 1.5
    trajectory[:, 4] = 1.0
    trajectory[:, 9] = np.pi / 2
    plans = np.stack([straight_plan((1.0, 0.0, 0.0))] * 2)
    plans[1, :, 1] += 0.3 * TIMES**2  # this plan veers left: its end is off the line
    dataset = QuadrotorPlanDataset(
        plans=plans,
        dt=DT,
        max_speed=2.0,
        seed=0,
        policy="ego",
        start_times=np.array([0.0, 0.5]),
        trajectory=trajectory,
        times=times,
        goals=np.array([[0.0, 0.0, 20.0, 2.0]]),
    )
    goals = local_goals(dataset, UavSynthesisConfig())
    # In P (x along +y of W, y along -x of W): the goal is 20 - 0.5 m ahead, 0.5 m up.
    for goal, ahead in zip(goals, (20.0, 19.5), strict=True):
        direction = np.array([ahead, 0.0, 0.5]) / np.hypot(ahead, 0.5)
        np.testing.assert_allclose(goal, 5.0 * direction, atol=1e-9)
    along_plan = local_goals(dataset, UavSynthesisConfig(local_goal="plan"))
    assert along_plan[1, 1] > 0.1  # the veering plan's own point
    no_goals = QuadrotorPlanDataset(plans=plans, dt=DT, max_speed=2.0, seed=0, policy="random")
    np.testing.assert_allclose(local_goals(no_goals, UavSynthesisConfig()), along_plan)


def yawed_flight(yaw: float = np.pi / 3) -> QuadrotorPlanDataset:
    """A random-policy flight (no goals) of 4 s in W: 1 m/s along +x for 2 s, then 2 m/s
    along +y, climbing 0.25 m/s throughout; plans start at 0.5 s and 1.5 s with the body
    yawed by ``yaw``."""
    times = np.arange(801) * DT
    trajectory = np.zeros((801, 10))
    trajectory[:, 0] = np.minimum(times, 2.0)
    trajectory[:, 1] = 2.0 * np.maximum(times - 2.0, 0.0)
    trajectory[:, 2] = 1.5 + 0.25 * times
    trajectory[:, 9] = yaw
    plans = np.stack([straight_plan((1.0, 0.0, 0.0))] * 2)
    return QuadrotorPlanDataset(
        plans=plans,
        dt=DT,
        max_speed=2.0,
        seed=0,
        policy="random",
        start_times=np.array([0.5, 1.5]),
        trajectory=trajectory,
        times=times,
        segments=np.array([[0, 801]]),
    )


def test_future_goal_points_where_the_flight_was_horizon_later_in_the_yawed_plan_frame():
    yaw = np.pi / 3
    dataset = yawed_flight(yaw)
    config = UavSynthesisConfig(local_goal="future", future_horizon=3.0)
    # By hand in W: from (0.5, 0, 1.625) at 0.5 s to (2, 3, 2.375) at 3.5 s, and from
    # (1.5, 0, 1.875) at 1.5 s to the flight's end (2, 4, 2.5) at 4 s (clipped, not 4.5 s).
    offsets_W = np.array([[1.5, 3.0, 0.75], [0.5, 4.0, 0.625]])
    # P is yawed by pi/3: x_P = cos x_W + sin y_W, y_P = -sin x_W + cos y_W.
    c, s = np.cos(yaw), np.sin(yaw)
    offsets_P = np.column_stack(
        [c * offsets_W[:, 0] + s * offsets_W[:, 1], -s * offsets_W[:, 0] + c * offsets_W[:, 1]]
    )
    offsets_P = np.column_stack([offsets_P, offsets_W[:, 2]])
    np.testing.assert_allclose(future_positions(dataset, 3.0), offsets_P, atol=1e-9)
    # The local goal lies 5 m along that line, or at the point itself where nearer (the
    # first: |offset| = 3.44 m), as for a flight's goal.
    goals = local_goals(dataset, config)
    np.testing.assert_allclose(goals[0], offsets_P[0], atol=1e-9)
    far = future_positions(dataset, 3.0) * 2.0
    trajectory = dataset.trajectory.copy()
    trajectory[:, :3] *= 2.0  # twice as far: now beyond 5 m
    goals = local_goals(replace(dataset, trajectory=trajectory), config)
    np.testing.assert_allclose(goals, 5.0 * far / np.linalg.norm(far, axis=1)[:, None], atol=1e-9)
    # "flight" and "plan" are untouched: without goals both lie along the plan.
    along_plan = local_goals(dataset, UavSynthesisConfig(local_goal="plan"))
    np.testing.assert_allclose(local_goals(dataset, UavSynthesisConfig()), along_plan)
    np.testing.assert_allclose(along_plan, [[2.495, 0.0, 0.0]] * 2, atol=1e-9)


def test_future_position_at_a_plans_own_length_is_its_last_point():
    """Plans cut from a curving, turning flight by the collector's cutter end where the
    flight was (N - 1) dt after their start: the same frame P."""
    times = np.arange(1500) * DT
    heading = 0.4 * times + 0.3  # the body turns 0.4 rad/s
    trajectory = np.zeros((1500, 10))
    trajectory[:, 0] = np.cumsum(1.5 * np.cos(heading)) * DT
    trajectory[:, 1] = np.cumsum(1.5 * np.sin(heading)) * DT
    trajectory[:, 2] = 1.0 + 0.3 * np.sin(times)
    trajectory[:, 9] = heading
    plans, starts = cut_quadrotor_plans(trajectory, stride=250)
    dataset = QuadrotorPlanDataset(
        plans=plans,
        dt=DT,
        max_speed=2.0,
        seed=0,
        policy="random",
        start_times=times[starts],
        trajectory=trajectory,
        times=times,
    )
    future = future_positions(dataset, (plans.shape[1] - 1) * DT)
    np.testing.assert_allclose(future, plans[:, -1, :3], atol=1e-9)
    assert np.abs(plans[:, -1, 1]).max() > 0.5  # the turn shows in P


def test_future_goal_is_clipped_at_the_end_of_the_plans_flight_segment():
    # A collision at 2.5 s (row 500) ends the first segment; the second starts at row 500.
    dataset = replace(
        yawed_flight(0.0),
        segments=np.array([[0, 500], [500, 801]]),
        start_times=np.array([0.5, 2.5]),
    )
    future = future_positions(dataset, 3.0)
    # 0.5 s -> the segment's last row, 2.495 s: (2, 0.99, 2.12375) - (0.5, 0, 1.625).
    np.testing.assert_allclose(future[0], [1.5, 0.99, 0.49875], atol=1e-9)
    # 2.5 s -> 4 s, the flight's end, in the second segment: (2, 4, 2.5) - (2, 1, 2.125).
    np.testing.assert_allclose(future[1], [0.0, 3.0, 0.375], atol=1e-9)
    # Without segments the whole trajectory is one flight.
    dataset = replace(dataset, segments=None)
    np.testing.assert_allclose(future_positions(dataset, 3.0)[0], [1.5, 3.0, 0.75], atol=1e-9)


def test_future_goal_without_a_trajectory_or_with_a_bad_horizon_is_refused():
    plans = np.stack([straight_plan()] * 2)
    bare = QuadrotorPlanDataset(plans=plans, dt=DT, max_speed=2.0, seed=0, policy="random")
    with pytest.raises(PlanFileError, match="bare.npz: local goal 'future' needs the whole"):
        local_goals(bare, UavSynthesisConfig(local_goal="future"), "bare.npz")
    for horizon in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="future_horizon must be > 0 s"):
            UavSynthesisConfig(local_goal="future", future_horizon=horizon)
    with pytest.raises(ValueError, match="local_goal must be one of flight, plan, future"):
        UavSynthesisConfig(local_goal="later")


@pytest.fixture(scope="module")
def tiny_inputs(tmp_path_factory):
    """A plans file of straight plans and an untrained 3D hallucinator."""
    from lflh_drake.hallucination.model import HallucinationEncoder
    from lflh_drake.hallucination.setups import QUADROTOR_DECODER, QUADROTOR_MODEL
    from lflh_drake.hallucination.training import save_hallucinator

    folder = tmp_path_factory.mktemp("uav_synthesis")
    rng = np.random.default_rng(4)
    plans = np.stack(
        [straight_plan(rng.uniform([0.5, -0.5, -0.2], [2.0, 0.5, 0.2])) for _ in range(6)]
    )
    dataset = QuadrotorPlanDataset(plans=plans, dt=DT, max_speed=2.0, seed=0, policy="ego")
    save_quadrotor_plans(folder / "plans.npz", dataset)
    torch.manual_seed(0)
    encoder = HallucinationEncoder(QUADROTOR_MODEL).double()
    save_hallucinator(folder / "hallucinator.pt", encoder, QUADROTOR_DECODER, {})
    return folder


def test_synthesize_command_writes_the_documented_training_set(tiny_inputs, capsys):
    out = tiny_inputs / "synthesized"
    argv = ["uav", "synthesize", "--plans", str(tiny_inputs / "plans.npz")]
    argv += ["--hallucinator", str(tiny_inputs / "hallucinator.pt"), "--out", str(out)]
    assert main([*argv, "--workers", "1", "--sets-per-plan", "6", "--quiet"]) == 0
    assert "training_set.npz" in capsys.readouterr().out
    assert (out / "examples.png").stat().st_size > 0
    with np.load(out / "training_set.npz") as archive:
        data = dict(archive)
    settings = json.loads(str(data["settings"]))
    count = settings["sets_kept"]
    assert count > 0 and count + settings["sets_dropped"] == 6 * 6
    assert data["depth"].shape == (count, 60, 80) and data["depth"].dtype == np.float16
    assert data["plan_positions"].shape == (6, 100, 3)
    np.testing.assert_allclose(data["velocities"], data["plan_velocities"][data["plan_index"], 0])
    assert np.all(data["depth"] > 0.0) and np.all(data["depth"] <= 5.0)
    # No kept ellipsoid comes within c of its plan (every stored point checked).
    plans_file = np.load(tiny_inputs / "plans.npz")["plans"]
    for row in range(count):
        used = ~np.isnan(data["obstacle_centers"][row, :, 0])
        solids = np.hstack(
            [data["obstacle_centers"][row, used], data["obstacle_semi_axes"][row, used]]
        )
        plan = plans_file[data["plan_index"][row], :, :3]
        assert sphere_clearance(plan, Obstacles3D([], [], solids)).min() >= 0.6 - 1e-5


def test_synthesize_command_refuses_future_goals_without_a_trajectory(tiny_inputs, capsys):
    plans = tiny_inputs / "plans.npz"  # straight plans only, no whole flight
    argv = ["uav", "synthesize", "--plans", str(plans), "--hallucinator"]
    argv += [str(tiny_inputs / "hallucinator.pt"), "--out", str(tiny_inputs / "future")]
    assert main([*argv, "--local-goal", "future", "--future-horizon", "2", "--quiet"]) == 2
    assert f"{plans}: local goal 'future' needs the whole flight" in capsys.readouterr().err
    assert not (tiny_inputs / "future").exists()


def test_jackal_plans_and_hallucinators_are_refused(tiny_inputs, tmp_path, capsys):
    from lflh_drake.datasets import PlanDataset, save_plans

    jackal = tmp_path / "jackal.npz"
    plans = PlanDataset(plans=np.zeros((2, 125, 5)), dt=0.02, max_speed=1.0, seed=0, settings={})
    save_plans(jackal, plans)
    argv = ["uav", "synthesize", "--plans", str(jackal), "--hallucinator"]
    argv += [str(tiny_inputs / "hallucinator.pt"), "--out", str(tmp_path / "x"), "--quiet"]
    assert main(argv) == 2
    assert "quadrotor plans file" in capsys.readouterr().err

    from lflh_drake.ego_planner import EgoPlannerConfig
    from lflh_drake.hallucination.model import HallucinationConfig, HallucinationEncoder
    from lflh_drake.hallucination.training import save_hallucinator

    flat = tmp_path / "jackal_hallucinator.pt"
    save_hallucinator(flat, HallucinationEncoder(HallucinationConfig()), EgoPlannerConfig(), {})
    argv = ["uav", "synthesize", "--plans", str(tiny_inputs / "plans.npz"), "--hallucinator"]
    assert main([*argv, str(flat), "--out", str(tmp_path / "y"), "--quiet"]) == 2
    assert "a 2D hallucinator; lflh uav synthesize needs a 3D" in capsys.readouterr().err
