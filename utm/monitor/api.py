"""REST and streaming endpoints of the monitor, and the :class:`utm.api.Component` that runs it in `utm serve`.

- ``GET /v1/conflicts``: open pair states now (advisory, violation, uncertified);
- ``GET /v1/alerts?after=<index>&limit=``: alert history, oldest first, paged by index;
- ``GET /v1/alerts/stream``: server-sent events, one ``alert`` event per alert as it is published;
  the stream ends with an ``error`` event once its key or token identity is revoked or its token
  expires (checked every :data:`SSE_RECHECK_S`, so within that of the revocation being seen);
- ``GET /metrics``: Prometheus text (OpenMetrics if the scraper asks for it) of the monitor, the audit
  recorder when it runs in the service, and the process; any valid key (Prometheus sends one with
  ``authorization: credentials``).

Operators see the alerts of pairs with one of their vehicles; read-all
roles (admin, authority, auditor) see every alert.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import AsyncIterator, Iterator
from typing import Annotated

import zenoh
from fastapi import APIRouter, Depends, FastAPI, Query, Request
from fastapi.responses import Response, StreamingResponse
from prometheus_client import ProcessCollector
from pydantic import BaseModel, Field
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from utm.api.app import Component
from utm.api.auth import READ_ALL_ROLES, STREAM_RECHECK_S, Principal
from utm.api.deps import PrincipalDep, ServicesDep, bearer_value, watch_principal
from utm.api.problems import problem_responses
from utm.api.state import Services
from utm.audit.monitor_tap import MonitorTap
from utm.errors import NotFoundError
from utm.monitor.engine import MonitorEngine
from utm.monitor.metrics import exposition
from utm.monitor.registry_source import SqlRegistry
from utm.monitor.rid_display import build_rid_router
from utm.monitor.service import Monitor
from utm.monitor.settings import MonitorSettings
from utm.registry.db import unit_of_work
from utm.registry.models import Vehicle
from utm.settings import Settings
from utm.transport import ZenohBus, open_session
from utm.wire import Alert
from utm.wire.messages import AlertKind

__all__ = ["build_router", "monitor_component"]

logger = logging.getLogger(__name__)

SSE_RECHECK_S = STREAM_RECHECK_S
"""How often (s) an alert stream checks that its caller is still valid."""
_SSE_POLL_S = 0.5


class AlertOut(BaseModel):
    """One alert (the wire ``Alert``; see ``schemas/alert.schema.json``), with its history index."""

    index: int | None = Field(None, description="Position in the alert history (for paging with `after`).")
    alert_id: str
    kind: AlertKind
    ownship_id: str
    obstacle_id: str | None
    e_o_norm: float | None = Field(description="||e_o|| (m).")
    radius: float | None = Field(description="r_s + r_o judged against (m).")
    r_s: float | None
    certificate_id: str | None
    ownship_data_age_s: float | None
    obstacle_data_age_s: float | None
    eval_time_ns: int
    detail: str = ""
    assumption: str | None = None
    measured: float | None = None
    certified: float | None = None


class AlertPage(BaseModel):
    items: list[AlertOut]
    next_after: int = Field(description="Pass as `after` to get the alerts that follow.")


def _out(a: Alert, index: int | None = None) -> AlertOut:
    return AlertOut(index=index, **{f: getattr(a, f) for f in Alert.__struct_fields__})


def get_monitor(request: Request) -> Monitor:
    monitor: Monitor | None = getattr(request.app.state, "monitor", None)
    if monitor is None:
        raise NotFoundError("monitor", "in this service (UTM_MONITOR_ENABLED=false?)")
    return monitor


MonitorDep = Annotated[Monitor, Depends(get_monitor)]


def _operator_vehicles(services: Services, principal: Principal) -> set[str] | None:
    """Vehicle ids the principal may see alerts of; ``None`` = all."""
    if principal.role in READ_ALL_ROLES:
        return None
    with unit_of_work(services.sessions) as s:
        return set(s.scalars(select(Vehicle.id).where(Vehicle.operator_id == principal.operator_id)))


def _visible(a: Alert, mine: set[str] | None) -> bool:
    return mine is None or a.ownship_id in mine or (a.obstacle_id is not None and a.obstacle_id in mine)


def build_router() -> APIRouter:
    """The monitor's routes (they need ``app.state.monitor``, set by :func:`monitor_component`)."""
    router = APIRouter(tags=["monitor"], responses=problem_responses(401, 404, 422))

    @router.get("/v1/conflicts", summary="Open conflicts now")
    async def conflicts(monitor: MonitorDep, services: ServicesDep, principal: PrincipalDep) -> list[AlertOut]:
        mine = await run_in_threadpool(_operator_vehicles, services, principal)
        return [_out(a) for a in monitor.open_conflicts() if _visible(a, mine)]

    @router.get("/v1/alerts", summary="Alert history, oldest first")
    async def alerts(
        monitor: MonitorDep,
        services: ServicesDep,
        principal: PrincipalDep,
        after: Annotated[int, Query(ge=-1, description="Only alerts with a larger index.")] = -1,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    ) -> AlertPage:
        mine = await run_in_threadpool(_operator_vehicles, services, principal)
        page, nxt = monitor.alert_page(after=after, limit=limit if mine is None else 1_000_000)
        items = [_out(a, i) for i, a in page if _visible(a, mine)][:limit]
        return AlertPage(items=items, next_after=items[-1].index if items and items[-1].index is not None else nxt - 1)

    @router.get(
        "/v1/alerts/stream",
        summary="Live alerts as server-sent events",
        response_model=None,
        responses={200: {"description": "`event: alert` per alert", "content": {"text/event-stream": {}}}},
    )
    async def stream(
        monitor: MonitorDep, services: ServicesDep, principal: PrincipalDep, request: Request
    ) -> StreamingResponse:
        mine = await run_in_threadpool(_operator_vehicles, services, principal)
        secret = bearer_value(request)
        feed = monitor.alerts.attach(f"sse:{principal.key_id}", capacity=10_000)

        async def events() -> AsyncIterator[bytes]:
            watcher = asyncio.create_task(watch_principal(services, secret, every=SSE_RECHECK_S))
            try:
                yield b": utm alert stream\n\n"
                while not await request.is_disconnected():
                    if watcher.done():  # revoked, or the token expired: say why, then end the response
                        detail = json.dumps(
                            {"error": "unauthenticated", "detail": f"{watcher.result()}: the stream stops"}
                        )
                        yield f"event: error\ndata: {detail}\n\n".encode()
                        return
                    items = await run_in_threadpool(feed.drain, 1000, _SSE_POLL_S)
                    for a in items:
                        if _visible(a, mine):
                            yield f"event: alert\nid: {a.alert_id}\ndata: {_out(a).model_dump_json()}\n\n".encode()
            finally:
                watcher.cancel()
                monitor.alerts.detach(feed)

        return StreamingResponse(events(), media_type="text/event-stream")

    @router.get(
        "/metrics",
        summary="Prometheus metrics (any valid key)",
        response_model=None,
        responses={
            200: {
                "description": "Prometheus text format 0.0.4, or OpenMetrics on request (Accept)",
                "content": {"text/plain": {}, "application/openmetrics-text": {}},
            }
        },
    )
    async def metrics(monitor: MonitorDep, principal: PrincipalDep, request: Request) -> Response:
        body, content_type = await run_in_threadpool(exposition, monitor.metrics, request.headers.get("accept"))
        return Response(body, media_type=content_type)

    return router


@contextlib.contextmanager
def _running_monitor(
    session: zenoh.Session,
    settings: Settings,
    msettings: MonitorSettings,
    services: Services,
    tap: MonitorTap | None,
) -> Iterator[Monitor]:
    # With the audit recorder in the service (``tap``), the monitor's clock reads, registry loads and feeds
    # are recorded so that ``utm audit replay`` can reproduce its decisions exactly (docs/audit.md).
    registry = SqlRegistry(services.sessions)
    monitor = Monitor(
        MonitorEngine(msettings.engine_config()),
        ZenohBus(session),
        tap.registry(registry) if tap else registry,
        msettings.service_config(settings),
        clock_ns=tap.clock(time.time_ns) if tap else time.time_ns,
    )
    if tap:
        tap.attach(monitor)
        if tap.recorder is not None:  # one /metrics for the service: the recorder's counters too
            monitor.metrics.register(tap.recorder.metrics_collector())
    ProcessCollector(registry=monitor.metrics)  # CPU, memory, open files of the service process
    monitor.start()
    try:
        yield monitor
    finally:
        monitor.stop()


def monitor_component(settings: Settings, msettings: MonitorSettings | None = None) -> Component:
    """The monitor as a part of the embedded service: the service's Zenoh session, the registry of the app."""
    ms = msettings or MonitorSettings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services: Services = app.state.services
        stack = contextlib.ExitStack()
        tap = getattr(app.state, "audit_tap", None)  # set by utm.audit.component when the recorder runs
        session: zenoh.Session | None = getattr(app.state, "zenoh_session", None)  # the service's (utm.api.service)
        if session is None:  # an app built without it (tests, other compositions): a session of its own
            session = await run_in_threadpool(stack.enter_context, open_session(settings))
        monitor = await run_in_threadpool(stack.enter_context, _running_monitor(session, settings, ms, services, tap))
        app.state.monitor = monitor
        services.health_checks["monitor"] = lambda: monitor._thread is not None and monitor._thread.is_alive()
        try:
            yield
        finally:
            app.state.monitor = None
            services.health_checks.pop("monitor", None)
            await run_in_threadpool(stack.close)

    return Component(name="monitor", lifespan=lifespan, routers=(build_router(), build_rid_router()))
