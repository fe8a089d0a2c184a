"""The recorder as a part of the embedded service (``utm serve``).

:func:`audit_component` starts a :class:`~utm.audit.recorder.Recorder`
before the monitor and puts a :class:`~utm.audit.monitor_tap.MonitorTap`
on ``app.state.audit_tap``; the monitor's component then builds its
``Monitor`` with ``tap.clock(...)`` and ``tap.registry(...)`` and calls
``tap.attach(monitor)`` before starting it (see ``docs/audit.md``).  With
``record_truth`` the recorder also subscribes, on the service's Zenoh
session, to the truth keys a simulation publishes (the monitor never reads them).
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Iterator

import zenoh
from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from utm.api.app import Component
from utm.audit.feed import ZenohFeed
from utm.audit.monitor_tap import MonitorTap
from utm.audit.recorder import Recorder
from utm.audit.settings import AuditSettings
from utm.monitor.settings import MonitorSettings
from utm.settings import Settings
from utm.transport import open_session

__all__ = ["audit_component"]


@contextlib.contextmanager
def _running_recorder(
    settings: Settings, asettings: AuditSettings, msettings: MonitorSettings, session: zenoh.Session | None
) -> Iterator[MonitorTap]:
    tap = MonitorTap(settings.airspace)
    recorder = Recorder(
        asettings.recorder_config(settings),
        snapshot=tap.snapshot,
        metadata=tap.metadata(msettings.engine_config(), msettings.service_config(settings)),
    )
    tap.bind(recorder)
    with contextlib.ExitStack() as stack:
        stack.enter_context(recorder)
        if asettings.record_truth and session is not None:
            stack.enter_context(ZenohFeed(session, settings.airspace, recorder, kinds=("truth",)))
        yield tap


def audit_component(settings: Settings, asettings: AuditSettings | None = None) -> Component:
    """The recorder, started before the monitor and stopped after it (list it before the monitor)."""
    aset = asettings or AuditSettings()
    mset = MonitorSettings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        stack = contextlib.ExitStack()
        session = getattr(app.state, "zenoh_session", None)  # the service's one Zenoh peer
        if session is None and aset.record_truth:  # an app built without it: a session of its own
            session = await run_in_threadpool(stack.enter_context, open_session(settings))
        tap = await run_in_threadpool(stack.enter_context, _running_recorder(settings, aset, mset, session))
        app.state.audit_tap = tap
        services = app.state.services
        services.health_checks["audit"] = lambda: tap.recorder is not None and tap.recorder.stats().failed is None
        try:
            yield
        finally:
            app.state.audit_tap = None
            services.health_checks.pop("audit", None)
            await run_in_threadpool(stack.close)

    return Component(name="audit", lifespan=lifespan)
