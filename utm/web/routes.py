"""The page's routes: the static shell (no key), the live and replay WebSockets, the list of recordings.

- ``GET /`` and ``GET /ui/<file>``: the page itself (HTML, ES modules, CSS), from the package's ``static/``
  folder; open without a key (it holds no data), with a Content-Security-Policy that lets it talk to
  this origin only;
- ``WS /v1/live``: the monitor's traffic picture and alerts (:mod:`utm.web.session`);
- ``WS /v1/replay?recording=<name>&speed=<x>``: a recording through the same protocol;
- ``GET /v1/recordings``: the MCAP files under the data directory (admin, authority, auditor).
"""

from __future__ import annotations

import hashlib
import mimetypes
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Final

from fastapi import APIRouter, Query, Request, WebSocket
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from utm.api.deps import PrincipalDep
from utm.api.problems import PROBLEM_RESPONSES
from utm.api.state import Services
from utm.errors import NotFoundError
from utm.monitor.service import Monitor
from utm.web.access import Viewer, require_replay
from utm.web.protocol import FrameEncoder
from utm.web.replay import MAX_SPEED, RecordingOut, list_recordings, open_replay
from utm.web.session import SourceUnavailableError, run_session
from utm.web.sources import LiveSource, Source

__all__ = ["CSP", "build_page_router", "build_stream_router"]

CSP: Final = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
_HEADERS: Final = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}
_TYPES: Final = {".js": "text/javascript", ".mjs": "text/javascript", ".css": "text/css", ".html": "text/html"}


@dataclass(frozen=True)
class _Asset:
    body: bytes
    media_type: str
    etag: str


def _load_assets() -> dict[str, _Asset]:
    """Every file of ``utm/web/static`` by its relative path, read once when the router is built."""
    root = resources.files("utm.web") / "static"
    out: dict[str, _Asset] = {}

    def walk(node: resources.abc.Traversable, prefix: str) -> None:
        for child in node.iterdir():
            name = f"{prefix}{child.name}"
            if child.is_dir():
                walk(child, name + "/")
            elif child.is_file() and not child.name.startswith("."):
                body = child.read_bytes()
                suffix = Path(child.name).suffix
                media = _TYPES.get(suffix) or mimetypes.guess_type(child.name)[0] or "application/octet-stream"
                out[name] = _Asset(body, media, '"' + hashlib.sha256(body).hexdigest()[:20] + '"')

    walk(root, "")
    return out


def _asset_response(asset: _Asset, request: Request) -> Response:
    headers = {**_HEADERS, "ETag": asset.etag}
    if request.headers.get("if-none-match") == asset.etag:
        return Response(status_code=304, headers=headers)
    media = asset.media_type + ("; charset=utf-8" if asset.media_type.startswith("text/") else "")
    return Response(asset.body, media_type=media, headers=headers)


def build_page_router() -> APIRouter:
    """``/`` and ``/ui/<file>``: the page's static files (not in the OpenAPI document)."""
    assets = _load_assets()
    router = APIRouter(include_in_schema=False)

    @router.get("/")
    async def index(request: Request) -> Response:
        return _asset_response(assets["index.html"], request)

    @router.get("/ui/{name:path}")
    async def asset(name: str, request: Request) -> Response:
        found = assets.get(name)
        if found is None:
            raise NotFoundError("page file", name[:200])
        return _asset_response(found, request)

    return router


def _same_origin(ws: WebSocket) -> bool:
    """A browser always sends ``Origin``; refuse pages of other sites (cross-site WebSocket hijacking)."""
    origin = ws.headers.get("origin")
    if origin is None:
        return True  # not a browser (tools, tests): the key alone decides
    host = ws.headers.get("host", "")
    return origin.split("://", 1)[-1].rstrip("/") == host


def build_stream_router(data_dir: Path) -> APIRouter:
    """The live and replay WebSockets and ``GET /v1/recordings`` (recordings are searched under ``data_dir``)."""
    router = APIRouter(tags=["page"], responses=PROBLEM_RESPONSES)
    live_encoder = FrameEncoder()

    @router.get("/v1/recordings", summary="MCAP recordings that can be replayed (admin, authority, auditor)")
    async def recordings(principal: PrincipalDep) -> list[RecordingOut]:
        require_replay(principal)
        return await run_in_threadpool(list_recordings, data_dir)

    @router.websocket("/v1/live")
    async def live(ws: WebSocket) -> None:
        if not _same_origin(ws):
            await ws.close(code=4403, reason="cross-origin WebSocket refused")
            return
        services: Services = ws.app.state.services

        async def open_live(viewer: Viewer) -> Source:
            monitor: Monitor | None = getattr(ws.app.state, "monitor", None)
            if monitor is None:
                raise SourceUnavailableError("the conflict monitor is not running in this service")
            return LiveSource(monitor, viewer.principal.key_id)

        await run_session(ws, services, open_live, live_encoder)

    @router.websocket("/v1/replay")
    async def replay(
        ws: WebSocket,
        recording: Annotated[str, Query(min_length=1, max_length=512)],
        speed: Annotated[float, Query(gt=0, le=MAX_SPEED)] = 1.0,
    ) -> None:
        if not _same_origin(ws):
            await ws.close(code=4403, reason="cross-origin WebSocket refused")
            return
        services: Services = ws.app.state.services

        async def open_recording(viewer: Viewer) -> Source:
            require_replay(viewer.principal)
            return await run_in_threadpool(open_replay, data_dir, recording, speed)

        await run_session(ws, services, open_recording, FrameEncoder())

    return router
