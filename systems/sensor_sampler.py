"""The latest complete scan's capture: samples the state and the pose at the LiDAR's rate."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem


class SensorSampler(LeafSystem):
    """Holds the state and the LiDAR pose captured at the last sensor tick, and when.

    .. pydrake_system::

        name: SensorSampler
        input_ports:
        - state
        - pose
        output_ports:
        - state
        - pose
        - capture_time

    Inputs: ``state`` (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]) as the planners see
    it now (the truth or the robot's estimate) and ``pose``, the true X_WB (x, y, yaw) the
    LiDAR scans from. Outputs: both as captured at the latest tick ``k * period`` (s),
    ``pose`` for a ``Lidar2D`` that casts that capture's scan (on demand, so a capture
    nobody reads costs nothing), and ``capture_time``, that tick (s).

    Discrete state: (state, pose, capture time), captured at initialization and then every
    ``period`` s. A system that updates at a tick reads the capture from before it (Drake
    applies simultaneous updates together), so a planner at 25 Hz beside a 50 Hz sampler
    acts on a scan one scan period old, as on a robot where the scan has to arrive.
    """

    def __init__(self, period: float, state_size: int = 5) -> None:
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"SensorSampler period must be > 0 s, got {period}")
        size = int(state_size)
        self._state_port = self.DeclareVectorInputPort("state", size)
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._index = self.DeclareDiscreteState(size + 4)
        self.DeclareInitializationDiscreteUpdateEvent(self._capture)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._capture)
        ticket = {self.xd_ticket()}
        for name, start, stop in (
            ("state", 0, size),
            ("pose", size, size + 3),
            ("capture_time", size + 3, size + 4),
        ):
            self.DeclareVectorOutputPort(
                name,
                stop - start,
                lambda context, output, a=start, b=stop: self._copy(context, output, a, b),
                prerequisites_of_calc=ticket,
            )

    def _capture(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate(
                [
                    self._state_port.Eval(context),
                    self._pose_port.Eval(context),
                    [context.get_time()],
                ]
            )
        )

    def _copy(self, context: Context, output: BasicVector, start: int, stop: int) -> None:
        output.SetFromVector(context.get_discrete_state(self._index).value()[start:stop])
