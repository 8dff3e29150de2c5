"""Request and response bodies of the HTTP API (storage rows live in store.py)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from stair_grasp.api.store import JobRow

#: Tries per job unless the request says otherwise, and the most it may ask (GraspRequest.attempts).
DEFAULT_ATTEMPTS = 3
MAX_ATTEMPTS = 5

#: schemas.JOB_STATUSES and JOB_STAGES spelled out: mypy needs a Literal's values written here
#: (a test holds them equal).
Status = Literal["accepted", "executing", "canceling", "succeeded", "canceled", "aborted"]
Stage = Literal["perceive", "plan", "move", "grasp", "lift", "verify", "place", "recover", "done"]


class GraspRequest(BaseModel):
    """The optional body of POST /grasp."""

    model_config = ConfigDict(extra="forbid")

    after: Literal["place", "hold"] = Field(
        default="place",
        description="after a verified lift: set the object back down and retreat, or hold it",
    )
    planner: Literal["prm", "rrtconnect"] = Field(
        default="prm", description="the OMPL motion planner"
    )
    scene: Literal["latest"] = Field(
        default="latest",
        description=(
            "plan on the newest scene: on the first try one captured at most scene_max_age"
            " (0.5 s) before the request with the arm still since, else the first perception"
            " publishes after the try starts"
        ),
    )
    attempts: int = Field(
        default=DEFAULT_ATTEMPTS,
        ge=1,
        le=MAX_ATTEMPTS,
        description=(
            "grasps tried in turn: when the hand closes on nothing or the object slips out,"
            " it is set down, the hand opens and backs off, and the next try perceives anew"
        ),
    )


class PoseOut(BaseModel):
    position: list[float] = Field(min_length=3, max_length=3)
    quaternion: list[float] = Field(min_length=4, max_length=4, description="[x, y, z, w]")


class GraspOut(BaseModel):
    """A grasp as conventions.md's JSON, in the job's `frame_id` (version 2 for a pinch: with
    its `descent`)."""

    rank: int
    score: float
    palm_pose: PoseOut
    spread: float
    preshape: float
    joints: list[float] | None
    features: dict[str, float]
    descent: float | None = Field(
        None,
        description="m the palm moves on along its approach while the fingers close "
        "(grasp JSON version 2: a pinch); absent for the contract's held grasp",
    )

    @model_serializer(mode="wrap")
    def _without_absent_descent(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """A held grasp is written as version 1's JSON, without `descent`."""
        out: dict[str, Any] = handler(self)
        if out.get("descent") is None:
            out.pop("descent", None)
        return out


class AttemptOut(BaseModel):
    """A try of the job that missed, before the one the job reports."""

    rank: int = Field(description="the grasp's rank in that try's plan")
    pinch: bool = Field(False, description="the grasp was a pinch (its palm moved on as it closed)")
    stage: Stage = Field(description="where it missed: grasp or verify")
    reason: str
    timings: dict[str, float] = Field(description="seconds spent in each stage of that try")


class JobOut(BaseModel):
    """A grasp job: its status (ROS 2 action states), stage, chosen grasp, timings, reason."""

    id: str
    status: Status
    stage: Stage | None = Field(description="the current (or last) stage; null before it starts")
    reason: str = Field(description="why it ended badly, in words a person can act on")
    request: GraspRequest
    frame_id: Literal["base"] = "base"
    grasp: GraspOut | None
    timings: dict[str, float] = Field(description="seconds spent in each stage")
    rejections: list[str] = Field(
        description="grasps the motion planner dropped, and why (a later try's marked `try <n>:`)"
    )
    attempts: list[AttemptOut] = Field(description="earlier tries that missed, in order")
    created: float = Field(description="Unix time")
    updated: float = Field(description="Unix time")

    @classmethod
    def of(cls, job: JobRow) -> JobOut:
        return cls(
            id=job.id,
            status=job.status,  # type: ignore[arg-type]
            stage=job.stage or None,  # type: ignore[arg-type]
            reason=job.reason,
            request=GraspRequest(**job.request),
            grasp=GraspOut(**job.grasp) if job.grasp is not None else None,
            timings=job.timings,
            rejections=job.rejections,
            attempts=[AttemptOut(**a) for a in job.attempts],
            created=job.created,
            updated=job.updated,
        )


class JobList(BaseModel):
    jobs: list[JobOut]


class ErrorOut(BaseModel):
    detail: Any


class Readiness(BaseModel):
    ready: bool
    alive: list[str] = Field(description="services whose liveliness tokens are on the bus")
    missing: list[str] = Field(description="required services not on the bus")


class Liveness(BaseModel):
    status: Literal["ok"] = "ok"
