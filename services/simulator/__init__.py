"""The simulated world: MuJoCo physics of the WAM, hand, table and objects; virtual CAN; sensors.

MuJoCo picks its OpenGL backend when it is first imported; the simulator renders headless, so
MUJOCO_GL defaults to "egl" here (set it before importing anything to choose another).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
