"""Liveness and readiness: /livez (the process answers), /readyz (every service is on the bus)."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from stair_grasp.api.deps import Parts
from stair_grasp.api.models import Liveness, Readiness

router = APIRouter(tags=["system"])


@router.get("/livez")
def livez() -> Liveness:
    """200 while the API process serves requests."""
    return Liveness()


@router.get("/readyz", responses={503: {"model": Readiness, "description": "services missing"}})
def readyz(parts: Parts, response: Response) -> Readiness:
    """200 once every required service has announced itself on the bus; 503 until then."""
    missing = parts.presence.missing(parts.required_services)
    if missing:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return Readiness(ready=not missing, alive=sorted(parts.presence.alive), missing=missing)
