"""f_theta, its safety check and the LfLHPlanner system."""

import numpy as np
import pytest
import torch

from lflh_drake.planner.model import (
    PlannerConfig,
    PlannerFileError,
    PlannerNetwork,
    load_planner,
    mirror,
    planner_inputs,
    save_planner,
)
from lflh_drake.planner.safety import (
    BACK_UP,
    DRIVE,
    FACE_GOAL,
    SafetyConfig,
    blind_points_body,
    command_is_safe,
    decide,
    footprint_hits,
    local_goal_on_path,
    pure_pursuit,
    scan_points_body,
)
from lflh_drake.robots import JACKAL
from lflh_drake.systems.lflh_planner import LfLHPlanner


def _wall_scan(distance):
    """A scan of a wall across the robot's path, ``distance`` m ahead of the sensor."""
    angles = JACKAL.lidar.beam_angles
    with np.errstate(divide="ignore"):
        ranges = distance / np.cos(angles)
    return np.where((np.cos(angles) > 0.05) & (ranges < 30.0), ranges, 30.0)


def test_inputs_normalise_and_treat_inf_as_max_range():
    config = PlannerConfig()
    scan = np.full(720, np.inf)
    scan[0], scan[1] = 1.25, np.nan
    inputs = planner_inputs(scan[None], [[3.0, 4.0]], [[1.0, -2.0]], config)
    assert inputs.shape == (1, 724)
    np.testing.assert_allclose(inputs[0, 0].item(), 0.5)
    np.testing.assert_allclose(inputs[0, 1:720].numpy(), 1.0)
    np.testing.assert_allclose(inputs[0, 720:].numpy(), [0.6, 0.8, 0.5, -0.5], rtol=1e-6)


def test_mirror_flips_scan_goal_and_omega():
    scans = torch.arange(720.0)[None]
    out = mirror(
        scans, torch.tensor([[1.0, 2.0]]), torch.tensor([[0.5, 1.0]]), torch.tensor([[0.4, -0.3]])
    )
    assert out[0][0, 0].item() == 719.0
    np.testing.assert_allclose(out[1].numpy(), [[1.0, -2.0]])
    np.testing.assert_allclose(out[2].numpy(), [[0.5, -1.0]])
    np.testing.assert_allclose(out[3].numpy(), [[0.4, 0.3]])


def test_network_output_is_bounded_and_files_round_trip(tmp_path):
    network = PlannerNetwork()
    actions = network(torch.randn(64, 724) * 100)
    assert torch.all(actions.abs() <= network.limits + 1e-6)
    save_planner(tmp_path / "p.pt", network, {"note": 1})
    loaded, provenance = load_planner(tmp_path / "p.pt")
    assert provenance == {"note": 1}
    x = torch.randn(3, 724)
    torch.testing.assert_close(loaded(x), network(x))


def test_wrong_architecture_is_a_clear_error(tmp_path):
    save_planner(tmp_path / "p.pt", PlannerNetwork(PlannerConfig(hidden=(64, 64))), {})
    payload = torch.load(tmp_path / "p.pt", weights_only=False)
    payload["config"]["hidden"] = [256, 256]
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(PlannerFileError, match="architecture"):
        load_planner(tmp_path / "bad.pt")
    torch.save({"format": "lflh-hallucinator-v1"}, tmp_path / "h.pt")
    with pytest.raises(PlannerFileError, match="not an lflh planner"):
        load_planner(tmp_path / "h.pt")


def test_scan_points_in_body_frame():
    scan = np.full(720, 30.0)
    scan[359] = 1.0  # the beam just right of straight ahead
    points = scan_points_body(scan)
    assert points.shape == (1, 2)
    angle = JACKAL.lidar.beam_angles[359]
    np.testing.assert_allclose(points[0], [0.055 + np.cos(angle), np.sin(angle)])


def test_footprint_hits_by_hand():
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]])
    point = np.array([[0.27, 0.0]])  # just beyond the 0.254 m half length
    np.testing.assert_array_equal(footprint_hits(point, poses, JACKAL, 0.0), [False, False])
    np.testing.assert_array_equal(footprint_hits(point, poses, JACKAL, 0.05), [True, False])


def _decide(mode, scan, goal_B, proposal, X_WB=(0.0, 0.0, 0.0), velocity=(0.0, 0.0), origin=None):
    return decide(
        mode,
        np.zeros(2) if origin is None else origin,
        np.asarray(X_WB, dtype=float),
        np.asarray(velocity, dtype=float),
        scan_points_body(scan),
        np.asarray(goal_B, dtype=float),
        lambda: np.asarray(proposal, dtype=float),
    )


def test_safety_check_stops_a_command_that_would_collide():
    scan = _wall_scan(0.6)  # wall 0.655 m ahead of the centre: 0.4 m beyond the bumper
    points = scan_points_body(scan)
    assert not command_is_safe(np.array([2.0, 0.0]), np.array([2.0, 0.0]), points)
    assert command_is_safe(np.array([0.0, 0.0]), np.array([0.0, 0.0]), points)
    # Slowing down is tried first: half speed still hits, a quarter keeps clear.
    decision = _decide(DRIVE, scan, [2.0, 0.5], [2.0, 0.4])
    assert decision.reason == "slow" and decision.mode == DRIVE
    np.testing.assert_allclose(decision.command, [0.5, 0.4])
    # 0.15 m beyond the bumper no speed is safe: turn in place toward the goal's side.
    decision = _decide(DRIVE, _wall_scan(0.35), [2.0, 0.5], [2.0, 0.0])
    assert decision.reason == "turn" and decision.mode == FACE_GOAL
    assert decision.command[0] == 0.0 and decision.command[1] > 0.0
    # Boxed in tightly: turning in place sweeps the corners into the wall, so the turn
    # toward the goal is made on an arc backward ...
    decision = _decide(DRIVE, _wall_scan(0.25), [2.0, 0.5], [1.0, 0.0])
    assert decision.reason == "turn" and decision.mode == FACE_GOAL
    assert decision.command[0] < 0.0 and decision.command[1] > 0.0
    # ... and with the goal straight ahead it backs up.
    decision = _decide(DRIVE, _wall_scan(0.25), [2.0, 0.0], [1.0, 0.0], X_WB=np.array([1, 2, 0]))
    assert decision.reason == "backup" and decision.mode == BACK_UP
    assert decision.command[0] < 0.0 and decision.command[1] == 0.0
    np.testing.assert_allclose(decision.backup_origin, [1.0, 2.0])


def test_a_back_up_is_committed_to_then_faces_the_goal():
    config = SafetyConfig()
    free = np.full(720, 30.0)
    # Backed up 0.1 m of 0.25: keeps backing up although f_theta's command is safe now.
    decision = _decide(BACK_UP, free, [2.0, 1.0], [1.0, 0.0], X_WB=np.array([-0.1, 0, 0]))
    assert decision.reason == "backup" and decision.command[0] == config.backup_speed
    # Far enough: turns to face the goal (it is 27 deg to the left) ...
    decision = _decide(BACK_UP, free, [2.0, 1.0], [1.0, 0.0], X_WB=np.array([-0.3, 0, 0]))
    assert decision.reason == "turn" and decision.mode == FACE_GOAL and decision.command[1] > 0
    # ... and once facing it, f_theta drives again.
    decision = _decide(FACE_GOAL, free, [2.0, 0.1], [1.0, 0.0])
    assert decision.reason == "planner" and decision.mode == DRIVE
    np.testing.assert_allclose(decision.command, [1.0, 0.0])


def test_goal_far_off_the_heading_turns_in_place_first():
    decision = _decide(DRIVE, np.full(720, 30.0), [-1.0, -0.5], [1.0, 0.0])
    assert decision.mode == FACE_GOAL and decision.command[0] == 0.0 and decision.command[1] < 0


def test_local_goal_on_path_in_body_frame():
    path = np.stack([np.zeros(31), np.linspace(0.0, 3.0, 31)], axis=1)  # along +y
    goal = local_goal_on_path(path, np.array([0.0, 0.5, np.pi / 2]), 1.5)
    np.testing.assert_allclose(goal, [1.6, 0.0], atol=1e-9)  # first point beyond 1.5 m


def test_local_goal_hidden_behind_an_obstacle_is_pulled_back_into_sight():
    # The path runs 1 m ahead, then turns left; the goal 1.5 m away is at (1, 1.12).
    ahead = np.stack([np.linspace(0.0, 1.0, 11), np.zeros(11)], axis=1)
    left = np.stack([np.ones(15), np.linspace(0.1, 1.5, 15)], axis=1)
    path = np.vstack([ahead, left])
    X_WB = np.zeros(3)
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.5), [1.0, 1.2], atol=1e-9)
    # Hit points near (0.6, 0.5) block the lines to (1, 0.6) and beyond (the point
    # (0.62, 0.45) is 0.067 m off the line to (1, 0.6)); the line to (1, 0.5) passes
    # 0.125 m from it, outside the 0.1 m half width.
    points = np.array([[0.6, 0.5], [0.62, 0.45], [0.58, 0.55]])
    goal = local_goal_on_path(path, X_WB, 1.5, points, sight_half_width=0.1)
    np.testing.assert_allclose(goal, [1.0, 0.5], atol=1e-9)
    # A wall across the path at x = 0.25: the farthest point before it.
    wall = np.stack([np.full(50, 0.25), np.linspace(-1.0, 1.0, 50)], axis=1)
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.5, wall), [0.2, 0.0])
    # Nothing in sight at all: the first point past the lookahead is kept.
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.5, wall - [0.2, 0.0]), [1.0, 1.2])


def test_system_ports_and_a_safe_forward_command():
    network = PlannerNetwork()
    torch.nn.init.zeros_(network.layers[-1].weight)
    with torch.no_grad():
        network.layers[-1].bias.copy_(torch.tensor([0.5, 0.0]))  # tanh(0.5) * limits
    dut = LfLHPlanner(network)
    assert dut.GetInputPort("scan").size() == 720
    assert dut.GetInputPort("state").size() == 5
    assert dut.GetOutputPort("command").size() == 2
    context = dut.CreateDefaultContext()
    dut.GetInputPort("scan").FixValue(context, np.full(720, 30.0))
    dut.GetInputPort("state").FixValue(context, np.zeros(5))
    path = np.stack([np.linspace(0, 5, 51), np.zeros(51)], axis=1)
    dut.GetInputPort("global_path").FixValue(context, path)
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    np.testing.assert_allclose(updated[:2], np.tanh([0.5, 0.0]) * [2.0, 4.0], rtol=1e-5)
    # A wall just ahead: the safety check overrides f_theta.
    dut.GetInputPort("scan").FixValue(context, _wall_scan(0.35))
    dut.GetInputPort("state").FixValue(context, np.array([0, 0, 0, 0.9, 0.0]))
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    assert updated[0] <= 0.0
    # The goal behind the robot: turn in place toward it.
    dut.GetInputPort("scan").FixValue(context, np.full(720, 30.0))
    dut.GetInputPort("global_path").FixValue(context, -path + [0.0, 0.1])
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    assert updated[0] == 0.0 and updated[1] > 0.0 and updated[2] == FACE_GOAL


def test_creeping_into_an_obstacle_is_not_safe():
    # 0.1 m/s for 0.5 s covers 5 cm, short of a wall 0.2 m beyond the bumper; the check
    # still looks min_travel (0.3 m) ahead, so the creep is refused.
    points = scan_points_body(_wall_scan(0.4))
    assert not command_is_safe(np.array([0.1, 0.0]), np.zeros(2), points)
    assert command_is_safe(np.array([0.1, 0.0]), np.zeros(2), points, SafetyConfig(min_travel=0.0))


def test_costmap_cells_behind_the_lidar_stop_a_back_up():
    from lflh_drake.navigation.costmap import OccupancyGrid

    network = PlannerNetwork()
    torch.nn.init.zeros_(network.layers[-1].weight)
    with torch.no_grad():
        network.layers[-1].bias.copy_(torch.tensor([0.5, 0.0]))  # f_theta drives ahead
    dut = LfLHPlanner(network)
    context = dut.CreateDefaultContext()
    # Boxed in by a wall 0.25 m ahead, the goal straight ahead: the only way out is back.
    dut.GetInputPort("scan").FixValue(context, _wall_scan(0.25))
    dut.GetInputPort("state").FixValue(context, np.zeros(5))
    path = np.stack([np.linspace(0, 5, 51), np.zeros(51)], axis=1)
    dut.GetInputPort("global_path").FixValue(context, path)
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    assert updated[0] < 0.0 and updated[2] == BACK_UP
    # A cylinder 0.35 m behind the centre, out of the LiDAR's sight but in the costmap.
    costmap = OccupancyGrid()
    costmap.mark_occupied(np.array([[-0.35, 0.0]]))
    dut.GetInputPort("costmap").FixValue(context, costmap)
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    np.testing.assert_array_equal(updated[:2], [0.0, 0.0])
    # The same cell ahead of the robot is the scan's business: the costmap adds nothing.
    ahead = OccupancyGrid()
    ahead.mark_occupied(np.array([[1.0, 0.0]]))
    dut.GetInputPort("costmap").FixValue(context, ahead)
    updated = dut.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    assert updated[0] < 0.0


def test_blind_points_are_those_behind_the_field_of_view():
    X_WB = np.array([1.0, 2.0, np.pi / 2])  # facing +y
    points_W = np.array([[1.0, 1.6], [1.0, 2.5], [1.5, 2.0]])  # behind, ahead, to the right
    blind = blind_points_body(points_W, X_WB)
    np.testing.assert_allclose(blind, [[-0.4, 0.0]], atol=1e-12)


def test_pure_pursuit_by_hand():
    # Goal (1, 1): the arc tangent to the heading through it has radius 1.
    np.testing.assert_allclose(
        pure_pursuit(np.array([1.0, 1.0]), [0.5, 0.25]), [[0.5, 0.5], [0.25, 0.25]]
    )
    np.testing.assert_allclose(pure_pursuit(np.array([2.0, 0.0]), [0.5]), [[0.5, 0.0]])


def test_unsafe_f_theta_command_falls_back_to_tracking_the_path():
    # A wall along the left side, 0.35 m off: f_theta's sharp left turn hits it at any
    # speed; following the path straight ahead does not.
    wall_left = np.stack([np.linspace(-0.5, 2.0, 60), np.full(60, 0.35)], axis=1)
    decision = decide(
        DRIVE,
        np.zeros(2),
        np.zeros(3),
        np.zeros(2),
        wall_left,
        np.array([1.5, 0.0]),
        lambda: np.array([1.0, 2.0]),
        tracking_goal_B=np.array([0.5, 0.0]),
    )
    assert decision.reason == "track" and decision.mode == DRIVE
    np.testing.assert_allclose(decision.command, [0.5, 0.0])
    # Without a tracking goal the robot has to recover instead.
    decision = decide(
        DRIVE,
        np.zeros(2),
        np.zeros(3),
        np.zeros(2),
        wall_left,
        np.array([1.5, 0.0]),
        lambda: np.array([1.0, 2.0]),
    )
    assert decision.reason in ("backup", "turn")


def test_a_standstill_from_f_theta_hands_over_to_path_tracking():
    # (0, 0) stands still and is replaced by tracking the path; turning in place is not
    # standing still, so f_theta's command is kept.
    for proposal, reason, command in (
        ([0.0, 0.0], "track", [0.5, 0.0]),
        ([0.0, 1.0], "planner", [0.0, 1.0]),
    ):
        decision = decide(
            DRIVE,
            np.zeros(2),
            np.zeros(3),
            np.zeros(2),
            np.zeros((0, 2)),
            np.array([1.5, 0.0]),
            lambda proposal=proposal: np.array(proposal),
            tracking_goal_B=np.array([0.5, 0.0]),
        )
        assert decision.reason == reason
        np.testing.assert_allclose(decision.command, command)
