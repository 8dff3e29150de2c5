"""Builds the FastAPI application (and nothing else)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException

from stair_grasp.api import routes_grasp, routes_system
from stair_grasp.api.deps import ApiParts

DESCRIPTION = """Grasp jobs for a Barrett WAM + BarrettHand. `POST /grasp` starts one; its status
follows the ROS 2 action states. Mutating calls need `Authorization: Bearer <token>`."""

ROUTERS = (routes_grasp.router, routes_system.router)


def build_app(parts: ApiParts) -> FastAPI:
    """The HTTP API over the given store, executive, events and presence view."""
    app = FastAPI(title="STAIR Grasp", version="1", description=DESCRIPTION)
    app.state.parts = parts
    for router in ROUTERS:
        app.include_router(router)

    @app.exception_handler(HTTPException)
    async def allow_all_methods(request: Request, exc: HTTPException) -> Response:
        """405s list every method the path has (Starlette names only the first route's)."""
        if exc.status_code != 405:
            return await http_exception_handler(request, exc)
        methods = {
            m
            for router in ROUTERS
            for route in router.routes
            if isinstance(route, APIRoute) and route.path_regex.match(request.url.path)
            for m in route.methods or ()
        }
        return JSONResponse(
            {"detail": "Method Not Allowed"}, 405, headers={"Allow": ", ".join(sorted(methods))}
        )

    plain_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        """The OpenAPI document; an SSE response is described by its itemSchema alone."""
        doc = plain_openapi()
        for operations in doc["paths"].values():
            for op in operations.values():
                for response in op.get("responses", {}).values():
                    stream = response.get("content", {}).get("text/event-stream", {})
                    if "itemSchema" in stream:
                        stream.pop("schema", None)
        return doc

    app.openapi = openapi  # type: ignore[method-assign]
    return app
