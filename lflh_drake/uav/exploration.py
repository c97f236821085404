"""Random exploration of the quadrotor in open space: the 3D analogue of pi_rand.

pi_rand ramps the Jackal's (v, omega) toward random targets by constant increments. Here
the command is (h, omega, v_z): horizontal speed h (m/s), the turn rate omega (rad/s) of
the horizontal velocity's heading psi, and the vertical speed v_z (m/s). Each component
ramps toward its target at a constant rate; when all three have arrived, the next targets
are drawn uniformly within the limits. The reference velocity is

    v_W = (h_e cos psi, h_e sin psi, v_z),   d psi / dt = omega_e,

with h_e = min(h, sqrt(max_speed^2 - v_z^2)) (so |v_W| <= max_speed) and omega_e the
turn rate clipped so that the centripetal h_e omega_e stays within the lateral share of
the acceleration budget. The SE(3) controller yaws the body toward the flight direction,
so omega is the body's yaw rate once it flies. Altitude stays in ``altitude_range``: when
the climb (or descent) could not be stopped before the band's edge, the vertical target
flips toward the band.

The policy is open loop: it integrates its own reference position (the controller tracks
it within millimetres), so its whole future until the next target draw is known. Each tick
(``rate_hz``) advances the state and yields the reference ``horizon`` s ahead, sampled
every ``knot_period`` s and integrated by the trapezoid rule, which makes the Hermite
spline through it piecewise parabolic: its speed and acceleration never exceed those at
the knots (:func:`lflh_drake.uav.references.hermite_reference`).

State vector (10,): p_W (3, m), psi (rad), command (h, omega, v_z), target (h, omega, v_z).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

POSITION = slice(0, 3)
HEADING = 3
COMMAND = slice(4, 7)
TARGET = slice(7, 10)
CLIMB_TARGET = 9
STATE_SIZE = 10


@dataclass(frozen=True)
class FlightExplorationConfig:
    """Limits, ramps and timing of the random flight policy (SI units).

    Each ramp time is how long a full-range change of its component takes: the speed
    ramps at max_speed / speed_ramp_time, the vertical speed at 2 max_vertical_speed /
    vertical_ramp_time, the turn rate at 2 max_turn_rate / turn_ramp_time. The reference's
    acceleration stays within ``acceleration_budget``: what the speed and vertical ramps
    leave of it is the lateral (centripetal) share.
    """

    max_speed: float = 2.0  # m/s, |v_W|
    max_vertical_speed: float = 0.5  # m/s
    max_turn_rate: float = 1.2  # rad/s
    speed_ramp_time: float = 2.0  # s
    vertical_ramp_time: float = 2.0  # s
    turn_ramp_time: float = 1.5  # s
    altitude_range: tuple[float, float] = (0.5, 2.5)  # m
    acceleration_budget: float = 2.7  # m/s^2; a_max 3.0 leaves room for tracking
    rate_hz: float = 10.0  # ticks: target draws and new references
    horizon: float = 2.0  # s of reference ahead of each tick (the controller looks 1 s)
    knot_period: float = 0.02  # s between the reference's samples

    def __post_init__(self) -> None:
        positive = (
            "max_speed",
            "max_vertical_speed",
            "max_turn_rate",
            "speed_ramp_time",
            "vertical_ramp_time",
            "turn_ramp_time",
            "acceleration_budget",
            "rate_hz",
            "horizon",
            "knot_period",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(
                    f"FlightExplorationConfig.{name} must be > 0, got {getattr(self, name)}"
                )
        if not self.max_vertical_speed < self.max_speed:
            raise ValueError("FlightExplorationConfig needs max_vertical_speed < max_speed")
        low, high = self.altitude_range
        if not 0.0 < low < high:
            raise ValueError(
                f"FlightExplorationConfig.altitude_range must be 0 < low < high, got "
                f"{self.altitude_range}"
            )
        ratio = self.period / self.knot_period
        if abs(ratio - round(ratio)) > 1e-9 or self.horizon < self.period:
            raise ValueError(
                "FlightExplorationConfig: the tick period must be a whole number of knot "
                "periods and at most the horizon"
            )
        if not self.lateral_acceleration > 0.0:
            raise ValueError(
                "FlightExplorationConfig: the speed and vertical ramps exceed the "
                f"acceleration budget {self.acceleration_budget} m/s^2"
            )

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def ramp_rates(self) -> np.ndarray:
        """How fast (h, omega, v_z) move toward their targets: m/s^2, rad/s^2, m/s^2."""
        return np.array(
            [
                self.max_speed / self.speed_ramp_time,
                2.0 * self.max_turn_rate / self.turn_ramp_time,
                2.0 * self.max_vertical_speed / self.vertical_ramp_time,
            ]
        )

    @property
    def tangential_acceleration(self) -> float:
        """The most |dh_e/dt|: the speed ramp plus the rate at which the speed cap
        sqrt(max_speed^2 - v_z^2) moves as v_z ramps."""
        vertical = self.ramp_rates[2]
        cap_rate = (
            self.max_vertical_speed
            * vertical
            / np.sqrt(self.max_speed**2 - self.max_vertical_speed**2)
        )
        return float(self.ramp_rates[0] + cap_rate)

    @property
    def lateral_acceleration(self) -> float:
        """The centripetal share h_e omega_e may take (m/s^2), NaN if none is left."""
        rest = (
            self.acceleration_budget**2 - self.tangential_acceleration**2 - self.ramp_rates[2] ** 2
        )
        return float(np.sqrt(rest)) if rest > 0.0 else float("nan")

    def to_dict(self) -> dict:
        return asdict(self)


def sample_flight_target(uniforms: np.ndarray, config: FlightExplorationConfig) -> np.ndarray:
    """Map three U[0, 1) samples to a target (h, omega, v_z) within the limits."""
    low = np.array([0.0, -config.max_turn_rate, -config.max_vertical_speed])
    high = np.array([config.max_speed, config.max_turn_rate, config.max_vertical_speed])
    return low + np.asarray(uniforms, dtype=float) * (high - low)


def initial_exploration_state(
    p_W: np.ndarray, yaw: float, uniforms: np.ndarray, config: FlightExplorationConfig
) -> np.ndarray:
    """At rest at p_W, heading along the body's yaw, with a first target drawn."""
    state = np.zeros(STATE_SIZE)
    state[POSITION] = p_W
    state[HEADING] = yaw
    state[TARGET] = sample_flight_target(uniforms, config)
    return state


def command_profile(
    command: np.ndarray, target: np.ndarray, rates: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """(K, 3) commands tau (K,) s after ``command``, each ramping toward ``target`` at
    ``rates`` and holding once there."""
    delta = np.asarray(target) - np.asarray(command)
    step = np.minimum(np.abs(delta)[None, :], rates[None, :] * np.asarray(tau)[:, None])
    return command[None, :] + np.sign(delta)[None, :] * step


def rollout_exploration(
    state: np.ndarray, tau: np.ndarray, config: FlightExplorationConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference tau (K,) s ahead of ``state`` (tau[0] = 0, increasing), with the
    targets held: p_W (K, 3), v_W (K, 3) and the heading psi (K,)."""
    tau = np.asarray(tau, dtype=float)
    commands = command_profile(state[COMMAND], state[TARGET], config.ramp_rates, tau)
    speed, turn, climb = commands.T
    speed = np.minimum(speed, np.sqrt(config.max_speed**2 - climb**2))
    lateral = config.lateral_acceleration
    turn = np.clip(turn, -lateral / np.maximum(speed, 1e-9), lateral / np.maximum(speed, 1e-9))
    step = np.diff(tau)
    heading = state[HEADING] + _cumulative_trapezoid(turn[:, None], step)[:, 0]
    v_W = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), climb])
    return state[POSITION] + _cumulative_trapezoid(v_W, step), v_W, heading


def _cumulative_trapezoid(values: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(K, D) integrals from the first sample of (K, D) ``values`` spaced by ``step``."""
    increments = 0.5 * step[:, None] * (values[1:] + values[:-1])
    return np.vstack([np.zeros((1, values.shape[1])), np.cumsum(increments, axis=0)])


def _guard_altitude(state: np.ndarray, config: FlightExplorationConfig) -> np.ndarray:
    """Flip the vertical target toward the altitude band where the climb (descent) could
    not be stopped before its edge if the target turned at the next tick."""
    low, high = config.altitude_range
    z, climb, target = state[2], state[COMMAND][2], state[TARGET][2]
    rate, period = config.ramp_rates[2], config.period
    # Speed toward the edge one tick from now at most, and the height it then still needs.
    for sign, room in ((1.0, high - z), (-1.0, z - low)):
        speed = max(sign * climb, 0.0) + rate * period
        needed = speed**2 / (2.0 * rate) + speed * period
        if sign * target > 0.0 and needed >= room:
            state[CLIMB_TARGET] = -target
    return state


def exploration_tick(
    state: np.ndarray,
    elapsed: float,
    uniforms: np.ndarray,
    config: FlightExplorationConfig,
) -> np.ndarray:
    """One tick: advance ``state`` by ``elapsed`` s (a whole number of knot periods, 0 at
    the first tick), draw new targets from ``uniforms`` (three U[0, 1) samples) if every
    command has arrived, and keep the climb inside the altitude band."""
    knots = int(round(elapsed / config.knot_period))
    state = np.array(state, dtype=float)
    if knots > 0:
        tau = np.arange(knots + 1) * config.knot_period
        p_W, _, heading = rollout_exploration(state, tau, config)
        state[POSITION] = p_W[-1]
        state[HEADING] = heading[-1]
        state[COMMAND] = command_profile(
            state[COMMAND], state[TARGET], config.ramp_rates, tau[-1:]
        )[0]
    if np.allclose(state[COMMAND], state[TARGET], rtol=0.0, atol=1e-12):
        state[TARGET] = sample_flight_target(uniforms, config)
    return _guard_altitude(state, config)
