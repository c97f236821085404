"""pi_rand: limits, increments and coverage of its range."""

import numpy as np
import pytest
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, RandomSource

from lflh_drake.exploration import (
    EXPLORATION_PRESETS,
    exploration_preset,
    exploration_step,
    sample_target,
)
from lflh_drake.robots import JACKAL
from lflh_drake.systems.random_exploration import RandomExploration


def _simulate_commands(config, seconds, seed=3):
    builder = DiagramBuilder()
    dut = builder.AddSystem(RandomExploration(config))
    source = builder.AddSystem(RandomSource(RandomDistribution.kUniform, 2, config.period))
    builder.Connect(source.get_output_port(0), dut.GetInputPort("uniform_samples"))
    log = LogVectorOutput(dut.GetOutputPort("command"), builder, config.period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    diagram.SetRandomContext(simulator.get_mutable_context(), RandomGenerator(seed))
    simulator.AdvanceTo(seconds)
    return log.FindLog(simulator.get_context()).data().T


def test_ports():
    dut = RandomExploration(exploration_preset(1.0))
    assert dut.GetInputPort("uniform_samples").size() == 2
    assert dut.GetOutputPort("command").size() == 2


def test_step_moves_by_the_increment_then_samples():
    config = exploration_preset(2.0)
    increments = np.array([0.1, 0.2])
    command, target = exploration_step([0.0, 0.0], [1.0, -0.1], [0.5, 0.5], increments, config)
    np.testing.assert_allclose(command, [0.1, -0.1])
    np.testing.assert_allclose(target, [1.0, -0.1])
    command, target = exploration_step([0.95, -0.1], [1.0, -0.1], [0.25, 1.0], increments, config)
    np.testing.assert_allclose(command, [1.0, -0.1])
    np.testing.assert_allclose(target, [0.5, 3.0])  # U samples mapped to [0, 2] x [-3, 3]


def test_default_full_range_change_of_v_takes_a_second_or_more():
    for config in EXPLORATION_PRESETS.values():
        dv, domega = config.increments(JACKAL)
        assert config.max_linear_velocity / dv * config.period >= 1.0 - 1e-9
        assert domega / config.period <= JACKAL.max_angular_acceleration


@pytest.mark.parametrize("preset", sorted(EXPLORATION_PRESETS))
def test_commands_respect_limits_and_cover_the_range(preset):
    config = exploration_preset(preset)
    commands = _simulate_commands(config, 120.0)
    v, omega = commands[:, 0], commands[:, 1]
    tol = 1e-9
    assert v.min() >= -tol and v.max() <= config.max_linear_velocity + tol
    assert np.abs(omega).max() <= config.max_angular_velocity + tol
    steps = np.abs(np.diff(commands, axis=0))
    increments = config.increments(JACKAL)
    assert np.all(steps <= increments + 1e-9)
    # Coverage: omega fills its range; v fills it too except for the constant-v preset.
    w_max = config.max_angular_velocity
    assert omega.min() < -0.8 * w_max and omega.max() > 0.8 * w_max
    if config.min_linear_velocity < config.max_linear_velocity:
        assert v.min() < 0.15 * config.max_linear_velocity
        assert v.max() > 0.85 * config.max_linear_velocity
        hist, _ = np.histogram(v, bins=5, range=(0, config.max_linear_velocity))
        assert np.all(hist > 0.05 * len(v))
    else:
        # "Mostly constant 0.4 m/s": after the initial ramp v never leaves it.
        assert np.mean(np.isclose(v, 0.4)) > 0.98


def test_same_seed_same_commands_other_seed_differs():
    config = exploration_preset(1.0)
    a = _simulate_commands(config, 10.0, seed=5)
    b = _simulate_commands(config, 10.0, seed=5)
    c = _simulate_commands(config, 10.0, seed=6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_unknown_preset_is_a_clear_error():
    with pytest.raises(ValueError, match="0.4"):
        exploration_preset(3.0)


def test_sample_target_bounds():
    config = exploration_preset(2.0)
    np.testing.assert_allclose(sample_target([0.0, 0.0], config), [0.0, -3.0])
    np.testing.assert_allclose(sample_target([1.0, 1.0], config), [2.0, 3.0])
