"""The Lidar2D system: ports, parameter and input obstacles, noise, wiring in a diagram."""

import numpy as np
import pytest
from pydrake.common import RandomDistribution
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import ConstantVectorSource, RandomSource

from lflh_drake.geometry import Obstacles2D, add_range_noise, cast_rays
from lflh_drake.robots import JACKAL, LidarConfig
from lflh_drake.systems.lidar import Lidar2D

WORLD = Obstacles2D.concatenate(
    [
        Obstacles2D.discs([[3.0, 1.0], [-1.0, 4.0], [0.5, -2.0]], [0.5, 0.3, 0.2]),
        Obstacles2D.ellipses([[6.0, -3.0]], [[2.0, 0.4]], [0.6]),
    ]
)
X_WB = np.array([0.4, -0.3, 0.25])


def expected_scan(lidar, obstacles, X_WB):
    """The scan by hand: sensor at p_WB + R(yaw) p_BS, looking along the body's x."""
    x, y, yaw = X_WB
    p_BS = np.array(lidar.p_BS)
    R_WB = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    return cast_rays(
        np.array([x, y]) + R_WB @ p_BS,
        yaw,
        lidar.beam_angles,
        obstacles.centers,
        obstacles.semi_axes,
        obstacles.rotations,
        range_min=lidar.range_min,
        range_max=lidar.range_max,
    )


def test_ports_names_and_sizes():
    dut = Lidar2D()
    assert dut.num_input_ports() == 3 and dut.num_output_ports() == 1
    assert dut.get_input_port(0).get_name() == "pose"
    assert dut.get_input_port(0).size() == 3
    assert dut.get_input_port(1).get_name() == "obstacles"
    assert dut.get_input_port(1).get_data_type() == PortDataType.kAbstractValued
    assert dut.get_input_port(2).get_name() == "noise"
    assert dut.get_input_port(2).size() == JACKAL.lidar.num_beams
    assert dut.get_output_port(0).get_name() == "scan"
    assert dut.get_output_port(0).size() == JACKAL.lidar.num_beams
    assert dut.lidar == JACKAL.lidar


def test_scan_from_parameter_obstacles_matches_cast_rays():
    dut = Lidar2D(obstacles=WORLD)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("pose").FixValue(context, X_WB)
    scan = dut.GetOutputPort("scan").Eval(context)
    np.testing.assert_array_equal(scan, expected_scan(JACKAL.lidar, WORLD, X_WB))
    assert scan.min() < JACKAL.lidar.range_max  # the scene is actually seen


def test_without_obstacles_every_beam_reads_range_max():
    dut = Lidar2D()
    context = dut.CreateDefaultContext()
    dut.GetInputPort("pose").FixValue(context, X_WB)
    assert np.all(dut.GetOutputPort("scan").Eval(context) == JACKAL.lidar.range_max)


def test_obstacles_input_overrides_parameter():
    dut = Lidar2D(obstacles=WORLD)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("pose").FixValue(context, X_WB)
    other = Obstacles2D.discs([[2.0, 0.0]], 0.4)
    dut.GetInputPort("obstacles").FixValue(context, AbstractValue.Make(other))
    np.testing.assert_array_equal(
        dut.GetOutputPort("scan").Eval(context), expected_scan(JACKAL.lidar, other, X_WB)
    )


def test_set_obstacles_changes_only_that_context():
    dut = Lidar2D(obstacles=WORLD)
    context, untouched = dut.CreateDefaultContext(), dut.CreateDefaultContext()
    for c in (context, untouched):
        dut.GetInputPort("pose").FixValue(c, X_WB)
    other = Obstacles2D.discs([[2.0, 0.0]], 0.4)
    dut.SetObstacles(context, other)
    np.testing.assert_array_equal(
        dut.GetOutputPort("scan").Eval(context), expected_scan(JACKAL.lidar, other, X_WB)
    )
    np.testing.assert_array_equal(
        dut.GetOutputPort("scan").Eval(untouched), expected_scan(JACKAL.lidar, WORLD, X_WB)
    )


def test_noise_port_scales_unit_samples_by_noise_std():
    lidar = LidarConfig(noise_std=0.01)
    dut = Lidar2D(lidar, WORLD)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("pose").FixValue(context, X_WB)
    exact = expected_scan(lidar, WORLD, X_WB)
    samples = np.linspace(-2.0, 2.0, lidar.num_beams)
    dut.GetInputPort("noise").FixValue(context, samples)
    scan = dut.GetOutputPort("scan").Eval(context)
    returns = exact < lidar.range_max
    np.testing.assert_allclose(scan[returns], exact[returns] + 0.01 * samples[returns], rtol=1e-12)
    assert np.all(scan[~returns] == lidar.range_max)
    np.testing.assert_array_equal(scan, add_range_noise(exact, samples, lidar))


def test_random_source_noise_in_a_diagram():
    lidar = LidarConfig(noise_std=0.01)
    builder = DiagramBuilder()
    # A wall-like disc ahead fills ~110 deg of the view with returns.
    dut = builder.AddSystem(Lidar2D(lidar, Obstacles2D.discs([[12.0, 0.0]], 10.0)))
    pose = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    noise = builder.AddSystem(
        RandomSource(RandomDistribution.kGaussian, lidar.num_beams, 1.0 / lidar.rate_hz)
    )
    builder.Connect(pose.get_output_port(), dut.GetInputPort("pose"))
    builder.Connect(noise.get_output_port(), dut.GetInputPort("noise"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = dut.GetMyContextFromRoot(simulator.get_context())
    scan = dut.GetOutputPort("scan").Eval(context)
    exact = expected_scan(lidar, Obstacles2D.discs([[12.0, 0.0]], 10.0), np.zeros(3))
    returns = exact < lidar.range_max
    assert returns.sum() > 250
    normalised = (scan[returns] - exact[returns]) / lidar.noise_std
    # ~290 unit Gaussian samples: their spread is 1 within a few percent, not 0.
    assert 0.8 < normalised.std() < 1.2
    assert abs(normalised.mean()) < 0.25


def test_bad_constructor_arguments_raise_value_error():
    with pytest.raises(ValueError, match="lidar"):
        Lidar2D(lidar=JACKAL)
    with pytest.raises(ValueError, match="obstacles"):
        Lidar2D(obstacles=np.zeros((3, 2)))
    dut = Lidar2D()
    with pytest.raises(ValueError, match="obstacles"):
        dut.SetObstacles(dut.CreateDefaultContext(), np.zeros((3, 2)))
