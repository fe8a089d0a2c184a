"""One page's WebSocket session: authenticate, say hello, then stream ticks until either side stops.

Close codes (the WebSocket counterpart of the API's problem statuses):
4400 bad request, 4401 no or unknown key (or the key was revoked, or the
token expired, while streaming), 4403 role may not, 4404 unknown
recording, 4503 the monitor is not running here; 1008 (policy violation)
a first message that is not a text frame; 1000 a replay ended.

A client that leaves before authenticating costs one debug log line, no
more: anyone can open a socket.  An open stream checks its caller again
every :data:`AUTH_RECHECK_S` (``utm.api.deps.watch_principal``) and closes
with 4401 once the key or token identity is revoked or the token expires.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Awaitable, Callable
from typing import Any, Final

from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from utm.api.auth import STREAM_RECHECK_S
from utm.api.deps import watch_principal
from utm.api.state import Services
from utm.errors import AuthenticationError, DomainError, NotFoundError, PermissionDeniedError, UtmError
from utm.monitor.picture import pair_value
from utm.web.access import Viewer, authenticate, load_viewer
from utm.web.protocol import FrameEncoder, alert_items, link_message
from utm.web.sources import Source
from utm.wire import LinkReport

__all__ = ["CLOSE_CODES", "SessionState", "run_session"]

logger = logging.getLogger(__name__)

AUTH_TIMEOUT_S: Final = 10.0
MAX_RATE_HZ: Final = 10.0
MIN_RATE_HZ: Final = 0.5
VIEWER_REFRESH_S = 10.0
"""How often (s) an operator's fleet is read again (its newly registered vehicles)."""
AUTH_RECHECK_S = STREAM_RECHECK_S
"""How often (s) the caller is checked again (a revoked identity or an expired token stops the stream)."""
CLOSE_CODES: Final = {
    "policy_violation": 1008,
    "bad_request": 4400,
    "unauthenticated": 4401,
    "forbidden": 4403,
    "not_found": 4404,
    "unavailable": 4503,
}


class SourceUnavailableError(UtmError):
    """The stream's source (the monitor, a recording) cannot be opened here."""


SourceFactory = Callable[[Viewer], Awaitable[Source]]


class SessionState:
    """What the client asked for: rate, watched pair (track rows), selected vehicle."""

    def __init__(self) -> None:
        self.rate_hz = MAX_RATE_HZ
        self.watch: tuple[int, int] | None = None
        self.selected: str | None = None

    def apply(self, msg: dict[str, Any]) -> bool:
        """Apply a client message; ``False`` if it is not a session message."""
        kind = msg.get("type")
        if kind == "rate":
            hz = msg.get("hz")
            if isinstance(hz, int | float) and math.isfinite(hz):
                self.rate_hz = min(MAX_RATE_HZ, max(MIN_RATE_HZ, float(hz)))
            return True
        if kind == "watch":
            own, obs = msg.get("own"), msg.get("obs")
            ok = all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**31 for x in (own, obs))
            self.watch = (int(own), int(obs)) if ok else None  # type: ignore[arg-type]
            return True
        if kind == "select":
            vid = msg.get("vehicle_id")
            self.selected = vid if isinstance(vid, str) and 0 < len(vid) <= 64 else None
            return True
        return False


async def _close(ws: WebSocket, reason: str, detail: str) -> None:
    with contextlib.suppress(Exception):
        await ws.send_json({"type": "error", "error": reason, "detail": detail})
        await ws.close(code=CLOSE_CODES[reason], reason=detail[:120])


class _BinaryFrameError(Exception):
    """The client's message is a binary frame."""


async def _receive_text(ws: WebSocket) -> str | None:
    """The next client message as text; ``None`` once the client has gone; :class:`_BinaryFrameError` for bytes."""
    msg = await ws.receive()
    if msg["type"] == "websocket.disconnect":
        return None
    text = msg.get("text")
    if text is None:
        raise _BinaryFrameError
    return str(text)


async def _handshake(ws: WebSocket, services: Services) -> tuple[Viewer, str] | None:
    try:
        raw = await asyncio.wait_for(_receive_text(ws), timeout=AUTH_TIMEOUT_S)
    except TimeoutError:
        await _close(ws, "unauthenticated", "no API key within the time allowed")
        return None
    except _BinaryFrameError:
        await _close(ws, "policy_violation", 'the first message must be a text frame: {"type": "auth", "key": ...}')
        return None
    if raw is None:
        logger.debug("a client left before authenticating")
        return None
    try:
        msg = json.loads(raw)
        if not isinstance(msg, dict) or msg.get("type") != "auth":
            raise AuthenticationError('the first message must be {"type": "auth", "key": "<API key>"}')
        secret = msg.get("key")
        principal = await authenticate(services, secret)
    except (ValueError, AuthenticationError) as exc:
        await _close(ws, "unauthenticated", str(exc) or "no API key within the time allowed")
        return None
    except PermissionDeniedError as exc:
        await _close(ws, "forbidden", str(exc))
        return None
    return await load_viewer(services, principal), str(secret)


async def _receive(ws: WebSocket, state: SessionState, source: Source) -> None:
    """Read client messages until the client goes away; bad messages are ignored (and logged at debug)."""
    while True:
        try:
            raw = await _receive_text(ws)
        except _BinaryFrameError:
            logger.debug("ignoring a binary client message")
            continue
        if raw is None:
            return
        try:
            msg = json.loads(raw)
        except ValueError:
            logger.debug("ignoring a non-JSON client message")
            continue
        if isinstance(msg, dict) and not state.apply(msg):
            source.control(msg)


async def run_session(ws: WebSocket, services: Services, open_source: SourceFactory, encoder: FrameEncoder) -> None:
    """Serve one WebSocket until the client leaves, the source ends or the caller is no longer valid."""
    try:
        await ws.accept()
        shook = await _handshake(ws, services)
    except (WebSocketDisconnect, RuntimeError, OSError):
        logger.debug("a client left during the handshake")
        return
    if shook is None:
        return
    viewer, secret = shook
    try:
        source = await open_source(viewer)
    except PermissionDeniedError as exc:
        await _close(ws, "forbidden", str(exc))
        return
    except NotFoundError as exc:
        await _close(ws, "not_found", str(exc))
        return
    except SourceUnavailableError as exc:
        await _close(ws, "unavailable", str(exc))
        return
    except DomainError as exc:  # e.g. a recording without summary: `utm audit recover` it first
        await _close(ws, "bad_request", str(exc))
        return
    state = SessionState()
    receiver = asyncio.create_task(_receive(ws, state, source))
    watcher = asyncio.create_task(watch_principal(services, secret, every=AUTH_RECHECK_S))
    streamer = asyncio.create_task(_stream(ws, services, viewer, source, state, encoder, receiver))
    try:
        await asyncio.wait((streamer, watcher), return_when=asyncio.FIRST_COMPLETED)
        if streamer.done():
            streamer.result()  # the client left, or the replay ended; raises what the stream raised
        else:  # the caller is no longer valid: stop sending at once, then say why
            streamer.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await streamer
            await _close(ws, "unauthenticated", f"{watcher.result()}: the stream stops")
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass  # the client went away mid-send
    finally:
        for task in (watcher, streamer, receiver):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError, Exception):
                await task
        source.close()


async def _stream(
    ws: WebSocket,
    services: Services,
    viewer: Viewer,
    source: Source,
    state: SessionState,
    encoder: FrameEncoder,
    receiver: asyncio.Task[None],
) -> None:
    p = viewer.principal
    await ws.send_json(
        {
            "type": "hello",
            "role": p.role,
            "operator_id": p.operator_id,
            "own": sorted(viewer.own) if viewer.own is not None else None,
            "source": source.describe(),
            "max_rate_hz": MAX_RATE_HZ,
        }
    )
    loop = asyncio.get_running_loop()
    known_ids = 0
    seq = 0
    last_picture = None
    links: dict[str, LinkReport] = {}
    sent_link: LinkReport | None = None
    refresh_at = loop.time() + VIEWER_REFRESH_S
    while not receiver.done():
        tick = await source.tick(1.0 / state.rate_hz)
        if loop.time() >= refresh_at:
            refresh_at = loop.time() + VIEWER_REFRESH_S
            viewer = await load_viewer(services, viewer.principal)  # an operator's newly registered vehicles
        pic = tick.picture
        if pic is not None and pic is not last_picture:
            last_picture = pic
            if pic.n_ids > known_ids:
                await ws.send_json({"type": "ids", "from": known_ids, "ids": list(pic.ids[known_ids : pic.n_ids])})
                known_ids = pic.n_ids
            await ws.send_bytes(encoder.frame(pic, viewer, seq=seq, replay=source.replay))
            seq += 1
            watch = pair_value(pic, *state.watch) if state.watch is not None else None
            await ws.send_json(encoder.status(pic, viewer, watch))
        items = alert_items(tick.alerts, viewer)
        if items or tick.dropped:
            await ws.send_json({"type": "alerts", "items": items, "dropped": tick.dropped})
        for r in tick.links:
            links[r.vehicle_id] = r
        if len(links) > 200_000:
            links.clear()
        selected = links.get(state.selected) if state.selected is not None else None
        if selected is not None and selected is not sent_link and viewer.sees_pair(selected.vehicle_id, None):
            await ws.send_json(link_message(selected))
            sent_link = selected
        if tick.ended:
            await ws.send_json({"type": "end"})
            if ws.client_state == WebSocketState.CONNECTED:
                await ws.close(code=1000, reason="replay ended")
            return
