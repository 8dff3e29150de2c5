"""The key-expression layout: `stair/<robot>/<service>/<topic>`, lower-case, no leading slash."""

from __future__ import annotations

import re

SERVICES = ("simulator", "perception", "grasp_planner", "arm_driver", "api")

TOF_DEPTH = "sensors/tof/depth"
TOF_INFO = "sensors/tof/info"
STEREO_IMAGES = "sensors/stereo/images"
STEREO_INFO = "sensors/stereo/info"
PERCEPTION_SCENE = "perception/scene"
PERCEPTION_CLOUD = "perception/cloud"
PLANNER_PLAN = "planner/plan"
PLANNER_MOTION = "planner/motion"
ARM_STATE = "arm/state"
ARM_TRAJECTORY = "arm/trajectory"
ARM_HAND = "arm/hand"
ARM_STATUS = "arm/status"
ARM_CANCEL = "arm/cancel"
ARM_ESTOP = "arm/estop"
EXECUTIVE_HEARTBEAT = "executive/heartbeat"
EXECUTIVE_JOB = "executive/job"
SIM_GROUND_TRUTH = "sim/ground_truth"
SIM_RESET = "sim/reset"

_NAME = re.compile(r"^[a-z0-9_\-]+$")
_TOPIC = re.compile(r"^[a-z0-9_\-*]+(/[a-z0-9_\-*]+)*$")


def key(robot: str, topic: str) -> str:
    """The full key expression of `topic` for `robot`, e.g. key("wam1", ARM_STATE)."""
    if not _NAME.match(robot):
        raise ValueError(f"robot name {robot!r} must be lower-case letters, digits, _ or -")
    if not _TOPIC.match(topic):
        raise ValueError(f"topic {topic!r} must be lower-case path segments with no leading slash")
    return f"stair/{robot}/{topic}"


def health(service: str) -> str:
    """The health topic of a service."""
    return f"{service}/health"


def alive(robot: str, service: str = "*") -> str:
    """The liveliness token key of a service (or the wildcard over all)."""
    return key(robot, f"alive/{service}")
