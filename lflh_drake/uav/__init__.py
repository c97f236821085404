"""The quadrotor's own user surface: flight-data policies (random exploration in open
space, random goals for a planner in a forest), reference trajectories, figures and the
``lflh uav`` verbs. Plain functions; the systems that wrap them are in ``systems/``."""

# Who flies a collection: the policies of ``lflh uav collect --policy`` and the planners
# of ``--planner`` (the factories are in ``lflh_drake.diagrams.uav_collection``).
POLICIES = ("ego", "random")
PLANNERS = ("ego", "straight-line")
