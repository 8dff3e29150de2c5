"""The grasp job resource: POST /grasp, GET /grasp, GET /grasp/{id}, cancel, SSE events."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Header, HTTPException, Path, Query, Response, status
from fastapi.responses import StreamingResponse

from stair_grasp.api.deps import Authorized, Parts
from stair_grasp.api.errors import IdempotencyConflictError, JobNotFoundError, JobStateError
from stair_grasp.api.models import ErrorOut, GraspRequest, JobList, JobOut, Status
from stair_grasp.api.store import JobRow

router = APIRouter(tags=["grasp"])
Responses = dict[int | str, dict[str, Any]]

JobId = Annotated[str, Path(description="the job id", max_length=64)]
NOT_FOUND: Responses = {404: {"model": ErrorOut, "description": "no such job"}}
UNAUTHORIZED: Responses = {401: {"model": ErrorOut, "description": "missing or wrong bearer token"}}
KEEPALIVE = 15.0


def existing_job(parts: Parts, job_id: JobId) -> JobRow:
    """The job named in the path, or 404 (before any response, streams included)."""
    try:
        return parts.store.get(job_id)
    except JobNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None


Job = Annotated[JobRow, Depends(existing_job)]


@router.post(
    "/grasp",
    operation_id="create_grasp",
    status_code=status.HTTP_202_ACCEPTED,
    dependencies=[Authorized],
    responses={
        **UNAUTHORIZED,
        400: {"model": ErrorOut, "description": "the body is not valid JSON"},
        409: {"model": ErrorOut, "description": "Idempotency-Key reused with another body"},
        202: {
            "links": {
                op: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
                for op in ("get_grasp", "cancel_grasp", "grasp_events")
            },
            "headers": {"Location": {"description": "/grasp/<id>", "schema": {"type": "string"}}},
        },
    },
)
async def create_grasp(
    parts: Parts,
    response: Response,
    body: Annotated[GraspRequest | None, Body()] = None,
    idempotency_key: Annotated[
        str | None,
        Header(max_length=200, description="a retried request with this key returns the first job"),
    ] = None,
) -> JobOut:
    """Start a grasp job. The job runs after those before it; follow it at its Location."""
    # On the event loop, not the thread pool: one short SQLite insert (WAL, no fsync per commit)
    # and a queue hand-off cost less than the hop; the bus announcement runs on another thread.
    request = (body or GraspRequest()).model_dump()
    try:
        job, new = parts.store.create(request, idempotency_key or None)
    except IdempotencyConflictError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    if new:
        parts.runner.submit(job)
    response.headers["Location"] = f"/grasp/{job.id}"
    return JobOut.of(job)


@router.get("/grasp", operation_id="list_grasps")
def list_grasps(
    parts: Parts,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    status_: Annotated[Status | None, Query(alias="status")] = None,
) -> JobList:
    """The newest jobs first."""
    return JobList(jobs=[JobOut.of(j) for j in parts.store.recent(limit, status_)])


@router.get("/grasp/{job_id}", operation_id="get_grasp", responses=NOT_FOUND)
def get_grasp(job: Job) -> JobOut:
    """One job: status, stage, chosen grasp, per-stage timings and, if it ended badly, why."""
    return JobOut.of(job)


@router.post(
    "/grasp/{job_id}/cancel",
    operation_id="cancel_grasp",
    dependencies=[Authorized],
    responses={
        **NOT_FOUND,
        **UNAUTHORIZED,
        409: {"model": ErrorOut, "description": "the job has already finished"},
    },
)
def cancel_grasp(parts: Parts, job: Job) -> JobOut:
    """Cancel a job: a queued one at once; a running one stops the arm (status canceling)."""
    try:
        return JobOut.of(parts.runner.cancel(job.id))
    except JobStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    except JobNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None


SSE_EVENT = {
    "type": "object",
    "required": ["event", "data"],
    "properties": {
        "event": {"type": "string", "enum": ["job"]},
        "id": {"type": "string"},
        "data": {
            "type": "string",
            "contentMediaType": "application/json",
            "contentSchema": {"$ref": "#/components/schemas/JobOut"},
        },
    },
}


class EventStream(StreamingResponse):
    media_type = "text/event-stream"


def _event(job: JobRow) -> bytes:
    data = JobOut.of(job).model_dump_json()
    return f"event: job\nid: {job.updated:.6f}\ndata: {data}\n\n".encode()


@router.get(
    "/grasp/{job_id}/events",
    operation_id="grasp_events",
    response_class=EventStream,
    responses={
        200: {
            "description": "Server-Sent Events: `event: job`, `data:` the job as JSON (JobOut)",
            "content": {"text/event-stream": {"itemSchema": SSE_EVENT}},
        },
        404: {
            "description": "no such job",
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}},
        },
    },
)
async def grasp_events(parts: Parts, job: Job) -> EventStream:
    """The job as an `event: job` on every change, until it ends (then the stream closes)."""
    queue = parts.events.listen(job.id)
    return EventStream(_stream(parts, job.id, queue))


async def _stream(parts: Parts, job_id: str, queue: asyncio.Queue[JobRow]) -> AsyncIterator[bytes]:
    try:
        job = await asyncio.to_thread(parts.store.get, job_id)  # no change missed since listen
        yield _event(job)
        while not job.finished:
            try:
                changed = await asyncio.wait_for(queue.get(), KEEPALIVE)
            except TimeoutError:
                yield b": keep-alive\n\n"
                continue
            if changed.updated >= job.updated:
                job = changed
                yield _event(job)
    finally:
        parts.events.unlisten(job_id, queue)
