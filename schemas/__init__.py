"""The wire contract between services: typed messages, their versioned codec and the key layout.

>>> from stair_grasp import schemas
>>> data = schemas.encode(schemas.Heartbeat(stamp=1.0, seq=1, source="api"))
>>> schemas.decode_as(data, schemas.Heartbeat).source
'api'
"""

from stair_grasp.schemas import keys
from stair_grasp.schemas.arm import (
    ARM_MODES,
    COMMAND_STATES,
    HAND_ACTIONS,
    ArmState,
    Cancel,
    CommandStatus,
    EStop,
    HandCommand,
    Heartbeat,
    JointTrajectory,
)
from stair_grasp.schemas.codec import (
    DecodeError,
    EncodeError,
    Message,
    SchemaError,
    Struct,
    decode,
    decode_as,
    encode,
    peek_schema,
    registry,
)
from stair_grasp.schemas.grasp import (
    Grasp,
    GraspList,
    MotionPlan,
    MotionRequest,
    PlanRequest,
    Pose,
    TrajectorySegment,
)
from stair_grasp.schemas.perception import CameraView, PointCloud, Scene
from stair_grasp.schemas.sensors import CameraInfo, DepthImage, Image, StereoImages
from stair_grasp.schemas.simulator import (
    GroundTruthRequest,
    ObjectPoses,
    ObjectState,
    SimReset,
    SimStatus,
)
from stair_grasp.schemas.system import (
    HEALTH_STATES,
    JOB_STAGES,
    JOB_STATUSES,
    GraspJob,
    Health,
)

__all__ = [
    "ARM_MODES",
    "COMMAND_STATES",
    "HAND_ACTIONS",
    "HEALTH_STATES",
    "JOB_STAGES",
    "JOB_STATUSES",
    "ArmState",
    "CameraInfo",
    "CameraView",
    "Cancel",
    "CommandStatus",
    "DecodeError",
    "DepthImage",
    "EStop",
    "EncodeError",
    "Grasp",
    "GraspJob",
    "GraspList",
    "GroundTruthRequest",
    "HandCommand",
    "Health",
    "Heartbeat",
    "Image",
    "JointTrajectory",
    "Message",
    "MotionPlan",
    "MotionRequest",
    "ObjectPoses",
    "ObjectState",
    "PlanRequest",
    "PointCloud",
    "Pose",
    "Scene",
    "SchemaError",
    "SimReset",
    "SimStatus",
    "StereoImages",
    "Struct",
    "TrajectorySegment",
    "decode",
    "decode_as",
    "encode",
    "keys",
    "peek_schema",
    "registry",
]
