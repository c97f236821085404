"""Navigation without a map: the ground robot as the BARN evaluation runs it, and the
quadrotor's Ego-Planner on its own depth perception.

- :mod:`~lflh_drake.navigation.costmap`: an occupancy grid built from LiDAR scans as the
  robot drives, and an exact (capped) distance transform.
- :mod:`~lflh_drake.navigation.global_planner`: A* on that grid with a soft cost near
  obstacles, and path helpers (the local goal ahead on the path).
- :mod:`~lflh_drake.navigation.dwa`: the DWA baseline, presets ``"barn"`` (BARN's ROS
  DWA, 0.5 m/s) and ``"fast"`` (the paper's DWA 2.0).

The Drake systems around them are :class:`lflh_drake.systems.global_planner.GlobalPlanner`
and :class:`lflh_drake.systems.dwa_planner.DwaPlanner`.

Quadrotor (Ego-Planner, Zhou et al. 2020, as its code does it):

- :mod:`~lflh_drake.navigation.voxel_map`: a local 3D occupancy grid fused from depth
  images (log-odds hits and free space), inflated, scrolling with the robot.
- :mod:`~lflh_drake.navigation.astar3d`: 26-connected A* on the inflated grid.
- :mod:`~lflh_drake.navigation.ego_local_planner`: one replan (initial trajectory, {p, v}
  pairs from A*, the pair solve of :mod:`lflh_drake.ego_planner`, rebound, time
  re-allocation) and every Ego-Planner number in ``EgoLocalPlannerConfig``.
- :mod:`~lflh_drake.navigation.ego_replan`: the replanning state machine (fusion, 10 Hz
  replans, collision checks, emergency stop).

Its Drake system is :class:`lflh_drake.systems.ego_planner_system.EgoPlannerSystem`.
"""
