"""The latest complete scan: samples the LiDAR and the state at the sensor's rate."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem


class SensorSampler(LeafSystem):
    """Holds the scan and the state captured at the last sensor tick, and when that was.

    .. pydrake_system::

        name: SensorSampler
        input_ports:
        - scan
        - state
        output_ports:
        - scan
        - state
        - capture_time

    Inputs: ``scan`` (``scan_size`` ranges, m) and ``state`` (x [m], y [m], yaw [rad],
    v [m/s], omega [rad/s]) now. Outputs: the same, as captured at the latest tick
    ``k * period`` (s), and ``capture_time`` that tick (s).

    Discrete state: (scan, state, capture time), captured at initialization and then
    every ``period`` s. A system that updates at a tick reads the capture from before it
    (Drake applies simultaneous updates together), so a planner at 25 Hz beside a 50 Hz
    sampler acts on a scan one scan period old, as on a robot where the scan has to arrive.
    """

    def __init__(self, scan_size: int, period: float, state_size: int = 5) -> None:
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"SensorSampler period must be > 0 s, got {period}")
        self._scan_size = int(scan_size)
        self._state_size = int(state_size)
        self._scan_port = self.DeclareVectorInputPort("scan", self._scan_size)
        self._state_port = self.DeclareVectorInputPort("state", self._state_size)
        self._index = self.DeclareDiscreteState(self._scan_size + self._state_size + 1)
        self.DeclareInitializationDiscreteUpdateEvent(self._capture)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._capture)
        ticket = {self.xd_ticket()}
        scan, state = self._scan_size, self._scan_size + self._state_size
        self.DeclareVectorOutputPort(
            "scan",
            self._scan_size,
            lambda c, o: self._copy(c, o, 0, scan),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "state",
            self._state_size,
            lambda c, o: self._copy(c, o, scan, state),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "capture_time",
            1,
            lambda c, o: self._copy(c, o, state, state + 1),
            prerequisites_of_calc=ticket,
        )

    def _capture(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate(
                [
                    self._scan_port.Eval(context),
                    self._state_port.Eval(context),
                    [context.get_time()],
                ]
            )
        )

    def _copy(self, context: Context, output: BasicVector, start: int, stop: int) -> None:
        output.SetFromVector(context.get_discrete_state(self._index).value()[start:stop])
