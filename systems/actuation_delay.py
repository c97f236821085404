"""The sensor-to-wheel delay: commands released a configured time after their scan."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from lflh_drake.realism import RELEASE_TOLERANCE, LatencyConfig, jitter_draw, release_time


@dataclass(frozen=True)
class DelayLine:
    """The delay's abstract state: commands in flight and the one in effect."""

    in_flight: tuple[tuple[float, float, float], ...] = ()  # (release s, v, omega)
    current: tuple[float, float] = (0.0, 0.0)  # the latest released (v, omega)
    last_release: float = -math.inf  # s
    captured: float = math.nan  # s, capture time the planner read at the previous tick
    count: int = 0  # commands handed on so far (indexes the jitter draws)
    seed: int = 0


class ActuationDelay(LeafSystem):
    """Hands the local planner's commands to the wheels ``delay +- jitter`` after the
    capture of the scan each was computed from (:mod:`lflh_drake.realism`).

    .. pydrake_system::

        name: ActuationDelay
        input_ports:
        - command
        - capture_time
        output_ports:
        - command

    Inputs: ``command`` (v [m/s], omega [rad/s]) of the local planner, which updates
    every ``control_period`` s from offset 0; ``capture_time`` (s) of the capture the
    planner reads (a :class:`~lflh_drake.systems.sensor_sampler.SensorSampler`'s).

    Abstract state (:class:`DelayLine`), updated every ``control_period`` s at the
    planner's ticks: at tick k it reads the command decided at tick k - 1 and the
    capture that decision used (remembered from tick k - 1), and schedules its release.
    Output ``command``: the latest command whose release time has come (0 before the
    first), a function of time, so a discrete plant picks it up at its first step at or
    after the release.
    """

    def __init__(self, latency: LatencyConfig, control_period: float) -> None:
        super().__init__()
        latency.check(control_period)
        self._latency = latency
        self._command_port = self.DeclareVectorInputPort("command", 2)
        self._capture_port = self.DeclareVectorInputPort("capture_time", 1)
        self._index = self.DeclareAbstractState(AbstractValue.Make(DelayLine()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "command",
            2,
            self._calc_command,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._index)},
        )

    @property
    def latency(self) -> LatencyConfig:
        return self._latency

    def set_seed(self, context: Context, seed: int) -> None:
        """Empty the line and seed its jitter draws (this system's context)."""
        context.get_mutable_abstract_state(self._index).set_value(DelayLine(seed=int(seed)))

    def line(self, context: Context) -> DelayLine:
        return context.get_abstract_state(self._index).get_value()

    def _update(self, context: Context, state: State) -> None:
        line = self.line(context)
        now = context.get_time()
        in_flight, last_release, count = list(line.in_flight), line.last_release, line.count
        if not math.isnan(line.captured):
            latency = self._latency
            last_release = release_time(
                line.captured,
                last_release,
                latency.delay,
                jitter_draw(line.seed, count, latency.jitter),
            )
            in_flight.append((last_release, *self._command_port.Eval(context)))
            count += 1
        current = line.current
        while in_flight and in_flight[0][0] <= now + RELEASE_TOLERANCE:
            current = tuple(in_flight.pop(0)[1:])
        state.get_mutable_abstract_state(self._index).set_value(
            DelayLine(
                in_flight=tuple(in_flight),
                current=current,
                last_release=last_release,
                captured=float(self._capture_port.Eval(context)[0]),
                count=count,
                seed=line.seed,
            )
        )

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        line = self.line(context)
        now = context.get_time() + RELEASE_TOLERANCE
        command = line.current
        for release, v, omega in line.in_flight:
            if release > now:
                break
            command = (v, omega)
        output.SetFromVector(np.asarray(command))
