"""grasp_planner."""
