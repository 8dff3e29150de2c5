"""What every STAIR Grasp service shares: bus (Zenoh helpers), health, robot/ (the one robot
description), barrett* (the Barrett CAN codec), scene_files (.npz bundles, .pcd/.ply clouds),
imaging (the ToF intensity image), process (stop signals, log format), settings (typed settings
from TOML and STAIR_* variables)."""
