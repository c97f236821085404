"""The learned local planner f_theta: network, behaviour cloning, safety check."""
