"""The offline laboratory: training labels and evaluations made by driving the simulator,
perception and the planner in one process. Not a service: like `deploy/`, it may import every
service's Python API.

Its tools render headless, so MUJOCO_GL defaults to "egl" here, before any of them imports MuJoCo
(set it before importing anything to choose another).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
