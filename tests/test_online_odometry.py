"""The robot's own odometry in the loop: wheel-encoder and gyro formulas by hand, the EKF
by hand, exact on a noise-free arc, drifting by its scale errors, the costmap following the
drift, the gyro beating the skidding wheels on a multibody turn; per-trial draws."""

import dataclasses

import numpy as np
import pytest
from navigation_test_systems import (
    PurePursuitPlanner,
    world_set_with_cylinders,
)
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, RandomSource

from lflh_drake.diagrams.closed_loop_ugv import build_closed_loop
from lflh_drake.jackal_multibody import wheel_speeds
from lflh_drake.odometry import wrap_angle
from lflh_drake.realism import realism_config, trial_realism, unit_scale_noise
from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY, OdometryNoiseConfig
from lflh_drake.systems.global_planner import GlobalPlanner
from lflh_drake.systems.jackal_multibody import WHEELS, JackalMultibody
from lflh_drake.systems.jackal_plant import JackalPlant
from lflh_drake.systems.online_odometry import OnlineOdometry
from lflh_drake.wheel_odometry import (
    INITIAL_VELOCITY_VARIANCE,
    dead_reckon,
    ekf_update,
    encoder_twist,
    initial_estimate,
    measure_odometry,
    run_ekf,
)

QUIET = OdometryNoiseConfig(
    encoder_v_std=0.0, encoder_omega_std=0.0, gyro_omega_std=0.0, encoder_scale_std=0.02
)
SILENT = dataclasses.replace(QUIET, encoder_scale_std=0.0, wheel_skid_std=0.0)
V, OMEGA = 1.0, 0.5  # m/s, rad/s
R, S = JACKAL_MULTIBODY.wheel_radius, JACKAL_MULTIBODY.wheel_separation  # 0.098 m, 0.564 m
LEFT = np.array([side > 0.0 for _, _, side in WHEELS])


class ArcTruth(LeafSystem):
    """The true state on a constant-twist arc from the origin, heading +x, and the
    no-skid wheel rates of that twist."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorOutputPort("state", 5, self._calc)
        left, right = wheel_speeds([V, OMEGA], R, S)
        self.DeclareVectorOutputPort(
            "wheel_rates",
            4,
            lambda context, output: output.SetFromVector(np.where(LEFT, left, right)),
        )

    def _calc(self, context, output: BasicVector) -> None:
        t = context.get_time()
        radius = V / OMEGA
        output.SetFromVector(
            [radius * np.sin(OMEGA * t), radius * (1 - np.cos(OMEGA * t)), OMEGA * t, V, OMEGA]
        )


def odometry_on_arc(unit_scale, duration=2.0, noise=QUIET):
    builder = DiagramBuilder()
    truth = builder.AddSystem(ArcTruth())
    dut = builder.AddSystem(OnlineOdometry(noise))
    zeros = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(truth.GetOutputPort("state"), dut.GetInputPort("state"))
    builder.Connect(truth.GetOutputPort("wheel_rates"), dut.GetInputPort("wheel_rates"))
    builder.Connect(zeros.get_output_port(), dut.GetInputPort("noise"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    dut.set_unit_scale_noise(dut.GetMyMutableContextFromRoot(context), unit_scale)
    # just past ``duration``, so that the update at ``duration`` has happened
    simulator.AdvanceTo(duration + 1e-10)
    estimate = dut.GetOutputPort("state").Eval(dut.GetMyContextFromRoot(context))
    return estimate, truth.GetOutputPort("state").Eval(truth.GetMyContextFromRoot(context))


def test_wheel_encoder_formulas_by_hand():
    # straight: all wheels at 10 rad/s -> v = 0.098 * 10 = 0.98 m/s, no turn
    np.testing.assert_allclose(encoder_twist([10.0, 10.0], [10.0, 10.0], R, S), [0.98, 0.0])
    # spin in place: left -5, right +5 -> v = 0, omega = 0.098 * 10 / 0.564 = 1.7376 rad/s
    np.testing.assert_allclose(
        encoder_twist([-5.0, -5.0], [5.0, 5.0], R, S), [0.0, 0.98 / 0.564], atol=1e-12
    )
    # a side's wheels are averaged: front 4 and rear 6 count as 5
    np.testing.assert_allclose(
        encoder_twist([4.0, 6.0], [5.0, 5.0], R, S), encoder_twist([5.0], [5.0], R, S)
    )
    # the inverse of the diff-drive controller's mapping
    left, right = wheel_speeds([1.3, -0.7], R, S)
    np.testing.assert_allclose(encoder_twist([left], [right], R, S), [1.3, -0.7])


def test_readings_by_hand():
    noise = OdometryNoiseConfig(encoder_v_std=0.1, encoder_omega_std=0.2, gyro_omega_std=0.3)
    # encoders 2 % fast (one sigma), gyro 4 % slow; one sigma of white noise each
    readings = measure_odometry([1.0, 0.5], 0.6, [1.0, 1.0, -1.0], [1.0, -2.0], noise)
    np.testing.assert_allclose(readings, [1.02 + 0.1, 0.51 + 0.2, 0.6 * 0.96 - 0.3])


def test_both_plants_give_the_wheel_rates_the_encoders_count():
    state = [0.0, 0.0, 0.3, 1.2, -0.8]
    plant = JackalPlant(JACKAL)
    context = plant.CreateDefaultContext()
    plant.set_initial_state(context, state)
    rates = plant.GetOutputPort("wheel_rates").Eval(context)
    # the kinematic plant has no skid: the encoders read its (v, omega)
    np.testing.assert_allclose(encoder_twist(rates[LEFT], rates[~LEFT], R, S), [1.2, -0.8])
    multibody = JackalMultibody(JACKAL, JACKAL_MULTIBODY)
    context = multibody.CreateDefaultContext()
    multibody.set_initial_state(context, [0.0, 0.0, 0.0, 0.0, 2.0])  # spin in place
    rates = multibody.GetOutputPort("wheel_rates").Eval(context)
    # set_initial_state rolls the wheels without slip on the true track: +-omega t / 2 r
    expected = 2.0 * JACKAL_MULTIBODY.track / 2 / R
    np.testing.assert_allclose(rates, np.where(LEFT, -expected, expected))


def test_ekf_update_by_hand():
    # equal yaw-rate variances sigma^2 and a prior omega ~ N(0, 100): the posterior is the
    # information-weighted mean, (0.4 + 0.6) / sigma^2 / (1 / 100 + 2 / sigma^2)
    sigma = 0.1
    noise = dataclasses.replace(SILENT, encoder_omega_std=sigma, gyro_omega_std=sigma)
    mean, covariance = ekf_update(*initial_estimate([1.0, 2.0, 3.0]), [1.5, 0.4, 0.6], noise)
    information = 1.0 / INITIAL_VELOCITY_VARIANCE + 2.0 / sigma**2
    assert mean[4] == pytest.approx(1.0 / sigma**2 / information, rel=1e-6)
    assert covariance[4, 4] == pytest.approx(1.0 / information, rel=1e-6)
    assert mean[3] == pytest.approx(1.5, abs=1e-6)  # v_enc alone, near noise-free
    np.testing.assert_array_equal(mean[:3], [1.0, 2.0, 3.0])  # the pose is known
    # held readings: the yaw rate settles at the mean of the two, whatever the prior
    readings = np.tile([1.0, 0.4, 0.6], (200, 1))
    assert run_ekf(readings, 0.02, np.zeros(3), noise)[-1, 4] == pytest.approx(0.5, abs=1e-9)
    # unequal: weights 1 / variance, the gyro's 4 x the wheels' (to the 1e-8 variance
    # floor each reading gets: a relative 1e-6 on the weights)
    unequal = dataclasses.replace(noise, encoder_omega_std=2.0 * sigma)
    assert run_ekf(readings, 0.02, np.zeros(3), unequal)[-1, 4] == pytest.approx(
        (0.4 + 4.0 * 0.6) / 5.0, abs=1e-7
    )


def test_noise_free_ekf_is_exact_on_an_arc():
    readings = np.tile([V, OMEGA, OMEGA], (101, 1))
    estimate = run_ekf(readings, 0.02, np.zeros(3), SILENT)[-1]
    radius, yaw = V / OMEGA, OMEGA * 2.0
    np.testing.assert_allclose(
        estimate, [radius * np.sin(yaw), radius * (1 - np.cos(yaw)), yaw, V, OMEGA], atol=1e-9
    )


def test_bad_odometry_config_is_a_clear_error():
    with pytest.raises(ValueError, match="noise.gyro_omega_std"):
        OnlineOdometry(OdometryNoiseConfig(gyro_omega_std=-0.1))
    with pytest.raises(ValueError, match="noise.encoder_v_std"):
        OnlineOdometry(OdometryNoiseConfig(encoder_v_std=float("nan")))
    with pytest.raises(ValueError, match="noise.ekf_acceleration_density"):
        OnlineOdometry(OdometryNoiseConfig(ekf_acceleration_density=0.0))


def test_noise_free_odometry_is_exact_on_an_arc():
    estimate, truth = odometry_on_arc([0.0, 0.0])
    np.testing.assert_allclose(estimate, truth, atol=1e-9)


def test_scale_errors_drift_as_computed_by_hand():
    # v measured 2 % fast (one sigma of encoder_scale_std): after 2 s on the arc the
    # estimate is the same arc scaled by 1.02 about the start, yaw unchanged.
    estimate, truth = odometry_on_arc([1.0, 0.0])
    np.testing.assert_allclose(estimate[:2], 1.02 * truth[:2], atol=1e-9)
    assert estimate[2] == pytest.approx(truth[2])
    # the gyro 2 % fast: yaw drifts by 0.02 * omega * t
    estimate, truth = odometry_on_arc([0.0, 1.0])
    assert estimate[2] - truth[2] == pytest.approx(0.02 * OMEGA * 2.0, abs=1e-9)


def test_gyro_beats_the_skidding_wheels_on_a_multibody_turn():
    """A 3 s arc (command 1 m/s, 1 rad/s) of the multibody Jackal, noise on, encoders and
    gyro both 2 % fast: the loop's estimate (encoder speed + gyro) and the EKF over the
    logged wheels end with a yaw error under half the wheel-only odometry's, whose yaw
    rate the skid makes wrong."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(JackalMultibody(JACKAL, JACKAL_MULTIBODY))
    command = builder.AddSystem(ConstantVectorSource([1.0, 1.0]))
    builder.Connect(command.get_output_port(), plant.GetInputPort("command"))
    state_log = LogVectorOutput(plant.GetOutputPort("state"), builder, 0.02)
    wheel_log = LogVectorOutput(plant.GetOutputPort("wheel_rates"), builder, 0.02)
    dut = builder.AddSystem(OnlineOdometry(JACKAL.odometry))
    noise = builder.AddSystem(RandomSource(RandomDistribution.kGaussian, 3, dut.period))
    builder.Connect(plant.GetOutputPort("state"), dut.GetInputPort("state"))
    builder.Connect(plant.GetOutputPort("wheel_rates"), dut.GetInputPort("wheel_rates"))
    builder.Connect(noise.get_output_port(), dut.GetInputPort("noise"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(3))
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(context), np.zeros(5))
    scales = np.array([1.0, 1.0])
    dut.set_unit_scale_noise(dut.GetMyMutableContextFromRoot(context), scales)
    simulator.AdvanceTo(3.0 + 1e-10)
    truth = state_log.FindLog(context).data().T[:151]
    rates = wheel_log.FindLog(context).data().T[:151]
    readings = measure_odometry(
        encoder_twist(rates[:, LEFT], rates[:, ~LEFT], R, S),
        truth[:, 4],
        np.random.default_rng(3).standard_normal((151, 3)),
        scales,
        JACKAL.odometry,
    )
    final_yaw = plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(context))[2]
    estimates = {
        "loop": dut.GetOutputPort("state").Eval(dut.GetMyContextFromRoot(context)),
        "ekf": run_ekf(readings, 0.02, np.zeros(3), JACKAL.odometry)[-1],
        "wheels": dead_reckon(readings[:, :2], 0.02, np.zeros(3))[-1],
    }
    yaw_error = {name: abs(wrap_angle(pose[2] - final_yaw)) for name, pose in estimates.items()}
    # the wheels under-read the 3.3 rad turned by more than 4 % (0.48 rad measured); the
    # gyro's error is its 2 % scale (0.07 rad) plus noise
    assert yaw_error["wheels"] > 0.15
    assert yaw_error["loop"] < 0.5 * yaw_error["wheels"]
    assert yaw_error["ekf"] < 0.5 * yaw_error["wheels"]


def _costmap_after_drive(encoder_scale_error: float):
    """A jackal-realism drive past one post with the encoder speed ``1 + error`` fast:
    (occupied cells around the post, estimate - truth at the end, distance driven)."""
    post = np.array([-1.25, 6.0])
    world = world_set_with_cylinders([post[None]])[0]
    odometry = dataclasses.replace(QUIET, encoder_scale_std=abs(encoder_scale_error) or 1.0)
    robot = dataclasses.replace(JACKAL, odometry=odometry)
    goal = np.array([-2.25, 13.0])
    diagram, handles = build_closed_loop(
        world,
        np.array([-2.25, 3.0, np.pi / 2]),
        goal,
        PurePursuitPlanner(speed=1.5),
        global_planner=GlobalPlanner(goal, lidar=robot.lidar),
        robot=robot,
        realism=realism_config("jackal", {"friction_spread": 0.0}),
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    handles.initialize_context(diagram, context, seed=0)
    sign = np.sign(encoder_scale_error)
    handles.odometry.set_unit_scale_noise(
        handles.odometry.GetMyMutableContextFromRoot(context), [sign, 0.0]
    )
    simulator.AdvanceTo(3.5)
    planner_state = diagram.GetOutputPort("planner_state").Eval(context)
    truth = diagram.GetOutputPort("state").Eval(context)
    grid = handles.global_planner.memory(handles.global_planner.GetMyContextFromRoot(context)).grid
    cells = grid.occupied_points(post - [0.6, 1.5], post + [0.6, 3.0])
    return cells, planner_state[:3] - truth[:3], truth[1] - 3.0


def test_the_costmap_follows_the_drifting_estimate():
    exact_cells, exact_error, _ = _costmap_after_drive(0.0)
    drift_cells, drift_error, driven = _costmap_after_drive(0.2)
    # no scale error: the estimate is the truth, as old as the 50 Hz chain makes it (the
    # odometry and the sampler each hold one 20 ms tick: 0.06 m at 1.5 m/s), and the post
    # is mapped where it stands
    assert np.abs(exact_error).max() < 0.07
    assert len(exact_cells) and abs(exact_cells[:, 1].mean() - 6.0) < 0.15
    # 20 % fast encoders: the estimate runs 0.2 x the distance driven ahead (less the
    # 0.06 m the estimate lags), and scans placed at the estimate map the post ahead of
    # where it is, smeared over the drift accumulated while it was in view
    assert drift_error[1] - exact_error[1] == pytest.approx(0.2 * driven, rel=0.05)
    assert abs(drift_error[0]) < 0.05
    assert drift_cells[:, 1].mean() > 6.0 + 0.25


def test_trials_draw_their_own_friction_and_scale_errors():
    jackal = realism_config("jackal")
    frictions = [trial_realism(jackal, seed).multibody.ground_friction for seed in range(200)]
    nominal = jackal.multibody.ground_friction
    assert min(frictions) >= 0.9 * nominal and max(frictions) <= 1.1 * nominal
    assert np.std(frictions) > 0.03 * nominal  # uniform over +-10 %: std 5.8 %
    assert trial_realism(jackal, 5) == trial_realism(jackal, 5) != trial_realism(jackal, 6)
    assert trial_realism(realism_config("ideal"), 5) == realism_config("ideal")
    fixed = realism_config("jackal", {"friction_spread": 0.0})
    assert trial_realism(fixed, 5).multibody.ground_friction == nominal
    scales = np.array([unit_scale_noise(seed) for seed in range(500)])
    assert abs(scales.mean()) < 0.15 and abs(scales.std() - 1.0) < 0.1
