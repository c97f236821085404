"""Navigation without a map, as the BARN evaluation runs it.

- :mod:`~lflh_drake.navigation.costmap`: an occupancy grid built from LiDAR scans as the
  robot drives, and an exact (capped) distance transform.
- :mod:`~lflh_drake.navigation.global_planner`: A* on that grid with a soft cost near
  obstacles, and path helpers (the local goal ahead on the path).
- :mod:`~lflh_drake.navigation.dwa`: the DWA baseline, presets ``"barn"`` (BARN's ROS
  DWA, 0.5 m/s) and ``"fast"`` (the paper's DWA 2.0).

The Drake systems around them are :class:`lflh_drake.systems.global_planner.GlobalPlanner`
and :class:`lflh_drake.systems.dwa_planner.DwaPlanner`.
"""
