"""Builds the FastAPI application (and nothing else)."""

from __future__ import annotations

from fastapi import FastAPI

from stair_grasp.api import routes_grasp, routes_system
from stair_grasp.api.deps import ApiParts

DESCRIPTION = """Grasp jobs for a Barrett WAM + BarrettHand. `POST /grasp` starts one; its status
follows the ROS 2 action states. Mutating calls need `Authorization: Bearer <token>`."""


def build_app(parts: ApiParts) -> FastAPI:
    """The HTTP API over the given store, executive, events and presence view."""
    app = FastAPI(title="STAIR Grasp", version="1", description=DESCRIPTION)
    app.state.parts = parts
    app.include_router(routes_grasp.router)
    app.include_router(routes_system.router)
    return app
