"""What the routes depend on: the service's parts (set once on the app) and the token check.

Both are `async def`: they do no I/O, and FastAPI runs a plain `def` dependency in its thread
pool, a hop that costs more than the work itself.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Annotated, Protocol

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from stair_grasp.api.auth import token_matches
from stair_grasp.api.events import JobEvents
from stair_grasp.api.store import JobRow, JobStore


class Runner(Protocol):
    """What the routes ask of the executive."""

    def submit(self, job: JobRow) -> None: ...

    def cancel(self, job_id: str) -> JobRow: ...


class Services(Protocol):
    """What the routes ask of the presence view."""

    def missing(self, services: Iterable[str]) -> list[str]: ...

    @property
    def alive(self) -> frozenset[str]: ...


@dataclass(frozen=True)
class ApiParts:
    store: JobStore
    runner: Runner
    events: JobEvents
    presence: Services
    token: str
    required_services: tuple[str, ...]


async def parts(request: Request) -> ApiParts:
    p: ApiParts = request.app.state.parts
    return p


Parts = Annotated[ApiParts, Depends(parts)]
_bearer = HTTPBearer(auto_error=False, description="the token `stair-grasp token` prints")


async def require_token(
    api: Parts,
    request: Request,
    _credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 with WWW-Authenticate: Bearer unless the request carries the API's bearer token."""
    if not token_matches(api.token, request.headers.get("authorization")):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "missing or wrong bearer token (`stair-grasp token` prints it)",
            headers={"WWW-Authenticate": "Bearer"},
        )


Authorized = Depends(require_token)
