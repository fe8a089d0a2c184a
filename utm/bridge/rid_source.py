"""Where F3411 states come from: recordings, and a live USS polled on ``GET /uss/flights``; the run loop.

Recordings (detected from the content):

- an InterUSS flight record, as uss_qualifier's ``flight_data`` resources and
  ``monitoring/uss_qualifier/test_data/*.json`` are:
  ``{"flights": [{"flight_details": {"id": ...}, "states": [RIDAircraftState, ...]}]}``
  (injection flavour: RFC 3339 string time stamps);
- an InterUSS injection request (``CreateTestParameters``):
  ``{"requested_flights": [{"injection_id": ..., "telemetry": [...]}]}``;
- JSON Lines of F3411 ``GetFlightsResponse`` documents, one per poll, as
  ``utm bridge rid URL --record FILE`` writes them (F3411 flavour).

The states of a recording are replayed in time-stamp order across flights.

Live: :class:`UssPoller` polls an F3411-22a flights URL
(``<uss_base_url>/uss/flights``) with ``view=lat1,lng1,lat2,lng2`` every
``interval_s``, with an optional bearer token (scope
``rid.display_provider``).  A failed poll is a drop of the response
(``response_http``, ``response_network``, ``response_malformed``) and the
poller carries on; a flight that fails its model is dropped alone, never the
response with it.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import httpx
from uas_standards.astm.f3411.v22a import constants as f3411c

from utm.bridge.linkstats import LinkMeter
from utm.bridge.publish import StatePublisher
from utm.bridge.rid import Flavour, RidDecoder, RidDrop
from utm.wire.geodesy import EnuFrame
from utm.wire.uncertainty import CONTAINMENT_95, POLICY

__all__ = [
    "POLL_END",
    "RidItem",
    "UssPoller",
    "link_summary",
    "parse_view",
    "policy_line",
    "read_recording",
    "run_bridge",
    "states_of_flights_response",
]

logger = logging.getLogger(__name__)

POLL_END = "polls"
"""Counter yielded after each poll's states (the run loop flushes a batch there)."""


@dataclass(frozen=True)
class RidItem:
    """One state of a source: its flight id, the parsed JSON, its flavour, and its time (s) for pacing."""

    flight_id: object
    raw: object
    flavour: Flavour
    t_s: float | None = None
    received_ns: int | None = None
    """The bridge's receive time (live polls only): the link meter measures the source's delay against it."""


def _time_s(x: object) -> float | None:
    """Seconds since the epoch of an RFC 3339 string or F3411 ``Time`` object, for ordering only."""
    if isinstance(x, dict):
        x = x.get("value")
    if not isinstance(x, str):
        return None
    try:
        when = dt.datetime.fromisoformat(x.replace("Z", "+00:00"))
    except ValueError:
        return None
    return when.timestamp() if when.tzinfo is not None else None


def states_of_flights_response(doc: object, received_ns: int | None = None) -> Iterator[RidItem | RidDrop | str]:
    """The current states of one F3411 ``GetFlightsResponse``; ``str`` items are counters.

    ``received_ns``: when the bridge received the response (live), else ``None``.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("flights", []), list):
        yield RidDrop("response_malformed", "not a GetFlightsResponse")
        return
    t_s = _time_s(doc.get("timestamp"))
    for flight in doc.get("flights") or []:
        if not isinstance(flight, dict):
            yield RidDrop("malformed", "flight is not an object")
            continue
        if flight.get("simulated") is True:
            yield "simulated_flights"
        state = flight.get("current_state")
        if state is None:
            yield "no_current_state"
            continue
        t = _time_s(state.get("timestamp")) if isinstance(state, dict) else t_s
        yield RidItem(flight.get("id"), state, "f3411", t, received_ns)


def _flight_record_items(doc: dict[str, Any]) -> Iterator[RidItem | RidDrop]:
    if "requested_flights" in doc:
        flights, states_key = doc["requested_flights"], "telemetry"
    else:
        flights, states_key = doc["flights"], "states"
    if not isinstance(flights, list):
        yield RidDrop("malformed", "flights is not a list")
        return
    items: list[RidItem] = []
    for flight in flights:
        if not isinstance(flight, dict) or not isinstance(flight.get(states_key), list):
            yield RidDrop("malformed", "flight without a list of states")
            continue
        details = flight.get("flight_details")
        fid = details.get("id") if isinstance(details, dict) else flight.get("injection_id")
        for state in flight[states_key]:
            t = _time_s(state.get("timestamp")) if isinstance(state, dict) else None
            items.append(RidItem(fid, state, "injection", t))
    # time order across flights; states without a readable time stay first (and are refused by the decoder)
    items.sort(key=lambda it: -float("inf") if it.t_s is None else it.t_s)
    yield from items


def read_recording(path: Path) -> Iterator[RidItem | RidDrop | str]:
    """Every state of a recording (module docstring), in time order; drops for what is not readable.

    JSON Lines are streamed line by line (hours of polls need not fit in
    memory); a flight record or a single document is read whole.
    """
    with path.open(encoding="utf-8", errors="replace") as f:
        first = f.readline()
        try:
            doc = json.loads(first)
        except ValueError:
            doc = None
        if isinstance(doc, dict) and not ("requested_flights" in doc or _is_flight_record(doc)):
            yield from states_of_flights_response(doc)  # JSON Lines of GetFlightsResponse
            yield from _lines(f)
            return
        if doc is None:
            text = first + f.read()
            try:
                doc = json.loads(text)
            except ValueError:  # not one document: lines, the first of them broken
                yield from _lines([first, *text[len(first) :].splitlines()])
                return
    if isinstance(doc, dict):
        if "requested_flights" in doc or _is_flight_record(doc):
            yield from _flight_record_items(doc)
        else:  # a single GetFlightsResponse, pretty-printed
            yield from states_of_flights_response(doc)
    else:
        yield RidDrop("response_malformed", f"a recording of a JSON {type(doc).__name__}")


def _lines(lines: Iterable[str]) -> Iterator[RidItem | RidDrop | str]:
    for line in lines:
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except ValueError:
            yield RidDrop("response_malformed", "line is not JSON")
            continue
        yield from states_of_flights_response(doc)


def _is_flight_record(doc: dict[str, Any]) -> bool:
    flights = doc.get("flights")
    return isinstance(flights, list) and any(isinstance(f, dict) and "states" in f for f in flights)


def parse_view(view: str) -> tuple[float, float, float, float]:
    """``lat1,lng1,lat2,lng2`` -> the four floats; ``ValueError`` naming what is wrong."""
    parts = view.split(",")
    if len(parts) != 4:
        raise ValueError(f"view must be lat1,lng1,lat2,lng2, got {view!r}")
    lat1, lng1, lat2, lng2 = (float(p) for p in parts)
    for lat in (lat1, lat2):
        if not -90.0 <= lat <= 90.0:
            raise ValueError(f"latitude {lat} outside [-90, 90]")
    for lng in (lng1, lng2):
        if not -180.0 <= lng <= 180.0:
            raise ValueError(f"longitude {lng} outside [-180, 180]")
    corner = EnuFrame(min(lat1, lat2), min(lng1, lng2), 0.0)
    east, north, _ = corner.to_enu([max(lat1, lat2)], [max(lng1, lng2)], [0.0])[0]
    diagonal_km = math.hypot(east, north) / 1000
    if diagonal_km > f3411c.NetMaxDisplayAreaDiagonalKm:
        raise ValueError(
            f"view diagonal {diagonal_km:.1f} km is over F3411's {f3411c.NetMaxDisplayAreaDiagonalKm} km: "
            "a USS answers such a view with 413"
        )
    return lat1, lng1, lat2, lng2


class UssPoller:
    """Polls an F3411-22a ``/uss/flights`` URL; yields the states of each response (and drops)."""

    def __init__(
        self,
        flights_url: str,
        view: str,
        *,
        token: str | None = None,
        interval_s: float = 1.0,
        timeout_s: float = 5.0,
        record: IO[str] | None = None,
        client: httpx.Client | None = None,
    ) -> None:
        parse_view(view)
        if not interval_s > 0:
            raise ValueError("interval_s must be > 0")
        self.flights_url = flights_url
        self.params = {"view": view}
        self.interval_s = interval_s
        self.record = record
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._client = client or httpx.Client(timeout=timeout_s, headers=headers)
        self._own_client = client is None
        self.polls = 0

    def poll_once(self) -> list[RidItem | RidDrop | str]:
        """One ``GET``: the items of its response, or the drop of the response."""
        self.polls += 1
        try:
            r = self._client.get(self.flights_url, params=self.params)
            received_ns = time.time_ns()
        except httpx.HTTPError as exc:
            return [RidDrop("response_network", str(exc)[:200]), POLL_END]
        if r.status_code != 200:
            return [RidDrop("response_http", f"HTTP {r.status_code}"), POLL_END]
        try:
            doc = r.json()
        except ValueError:
            return [RidDrop("response_malformed", "body is not JSON"), POLL_END]
        if self.record is not None:
            self.record.write(json.dumps(doc, separators=(",", ":")) + "\n")
            self.record.flush()
        return [*states_of_flights_response(doc, received_ns), POLL_END]

    def items(self, stop: threading.Event) -> Iterator[RidItem | RidDrop | str]:
        """Poll every ``interval_s`` until ``stop``."""
        due = time.monotonic()
        while not stop.is_set():
            yield from self.poll_once()
            due += self.interval_s
            if stop.wait(max(0.0, due - time.monotonic())):
                return

    def close(self) -> None:
        if self._own_client:
            self._client.close()


def run_bridge(
    items: Iterable[RidItem | RidDrop | str],
    publisher: StatePublisher,
    stop: threading.Event,
    *,
    decoder: RidDecoder | None = None,
    speed: float | None = None,
    on_item: Callable[[], None] | None = None,
) -> RidDecoder:
    """Decode ``items`` into ``publisher`` until their end or ``stop``; ``speed`` paces a recording.

    Every state read is counted ``states``; refusals are publisher drops by
    reason, repeated states are counted ``repeated``.
    """
    dec = decoder or RidDecoder()
    t0: tuple[float, float] | None = None
    for item in items:
        if stop.is_set():
            break
        if on_item is not None:
            on_item()
        if isinstance(item, str):
            publisher.count(item)
            if item == POLL_END:
                publisher.flush()  # one batch per poll with --fleet
            continue
        if isinstance(item, RidDrop):
            publisher.drop(item.reason)
            continue
        publisher.count("states")
        if speed is not None and item.t_s is not None:
            if t0 is None:
                t0 = (item.t_s, time.monotonic())
            due = t0[1] + (item.t_s - t0[0]) / speed
            while (wait := due - time.monotonic()) > 0:
                if stop.wait(min(wait, 0.5)):
                    break
            if stop.is_set():
                break
        out = dec.decode(item.flight_id, item.raw, item.flavour)
        if out is None:
            publisher.count("repeated")
        elif isinstance(out, RidDrop):
            logger.debug("state of flight %r refused: %s %s", item.flight_id, out.reason, out.detail)
            publisher.drop(out.reason)
        else:
            publisher.publish(out, assign_seq=True, received_ns=item.received_ns if dec.shift_ns == 0 else None)
            if speed is not None:
                publisher.flush()
    return dec


def policy_line() -> str:
    """What the accuracy categories of this source are, under the project's uncertainty policy."""
    f = POLICY.source("f3411")
    kind = "95 % containment figures" if f.kind == CONTAINMENT_95 else f.kind
    return f"uncertainty: {POLICY.id}: F3411 {'/'.join(f.fields)} are {kind}, carried as they are"


def link_summary(meter: LinkMeter) -> str:
    """One line: the source's delay (receive - F3411 ``timestamp``) measured over the meter's window."""
    reports = meter.reports()
    timed = [r for r in reports if r.delay_p50_s is not None]
    if not timed:
        return f"measured link: {len(reports)} vehicles, no source-timed states (delay not measured)"
    p50 = sorted(r.delay_p50_s for r in timed if r.delay_p50_s is not None)[len(timed) // 2]
    worst = max(r.delay_max_s for r in timed if r.delay_max_s is not None)
    return (
        f"measured link ({timed[0].delay_basis}, last {meter.window_s:.0f} s): {len(timed)} vehicles, "
        f"delay from the F3411 timestamp to the bridge: median of p50 {p50:.3f} s, max {worst:.3f} s"
    )
