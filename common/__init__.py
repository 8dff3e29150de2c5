"""What every STAIR Grasp service shares: the bus helpers, the robot description, settings."""
