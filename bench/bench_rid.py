"""Benchmark: the F3411 Remote ID bridge (``utm bridge rid``), decode rate and source-to-published latency.

- Decode rate: InterUSS's 30 Zurich states (``tests/bridge/data/interuss/zurich.json``) made into
  ``--flights`` flights of 30 states each (ids and time stamps shifted, nothing else changed), run
  through the whole bridge (``run_bridge``: twin decode, checks, ``VehicleState``, validated encode,
  put on the in-memory bus).  Baselines in the same run: ``uas_standards``' own parser
  (``ImplicitDict.parse``) alone on the same states (timed on a sample), and the bridge's decoder alone.
- Latency, source time stamp -> published: a USS on 127.0.0.1 (a thread, ``http.server``) answers
  ``GET /uss/flights`` with ``--flights`` flights whose ``timestamp`` is the time of the request; the
  bridge polls it every ``--interval`` s (``UssPoller``) and publishes onto a real Zenoh peer session;
  a second session in this process stamps each state on arrival.  Latency = arrival - ``timestamp``:
  the USS's answer, HTTP, decoding, publishing and Zenoh, once with one flight per answer and once with
  ``--flights``.  Not included: the age of a state when a
  real USS answers (up to its own ingest delay), and the wait for the next poll (up to ``--interval``).

    .venv/bin/python bench/bench_rid.py [--flights 1000] [--polls 10] [--interval 1.0]

Writes bench/results/rid.json.
"""

from __future__ import annotations

import argparse
import copy
import datetime as dt
import json
import os
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
from _common import machine, write_results
from implicitdict import ImplicitDict
from uas_standards.interuss.automated_testing.rid.v1.injection import RIDAircraftState

from utm.bridge.publish import StatePublisher
from utm.bridge.rid import decode_state
from utm.bridge.rid_source import RidItem, UssPoller, run_bridge
from utm.loopback import free_port
from utm.transport import InMemoryBus, ZenohBus, build_config, open_session
from utm.wire import decode_state as wire_decode
from utm.wire import keys

ROOT = Path(__file__).resolve().parents[1]
ZURICH = ROOT / "tests" / "bridge" / "data" / "interuss" / "zurich.json"
RESULTS = Path(__file__).parent / "results" / "rid.json"


def _states() -> list[dict[str, Any]]:
    return [s for f in json.loads(ZURICH.read_text())["flights"] for s in f["states"]]


def _stream(n_flights: int) -> list[RidItem]:
    """``n_flights`` copies of the 30 Zurich states, each flight's own 30 s, interleaved by time."""
    base = _states()
    t0 = dt.datetime.fromisoformat(base[0]["timestamp"])
    items = []
    for k, raw in enumerate(base):
        for f in range(n_flights):
            s = copy.deepcopy(raw)
            s["timestamp"] = (t0 + dt.timedelta(seconds=k, milliseconds=f % 1000)).isoformat()
            items.append(RidItem(f"flight-{f}", s, "injection"))
    return items


def _best(fn: Any, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_rate(n_flights: int, repeat: int) -> dict[str, Any]:
    items = _stream(n_flights)
    n = len(items)

    def bridge() -> None:
        pub = StatePublisher(InMemoryBus(), airspace="bench", operator_id="rid")
        run_bridge(items, pub, threading.Event())
        assert pub.published == n, pub.summary().text()

    def decoder_only() -> None:
        for it in items:
            decode_state(it.raw, "injection", "rid-x")

    sample = [it.raw for it in items[:300]]

    def library() -> None:
        for raw in sample:
            ImplicitDict.parse(raw, RIDAircraftState)

    t_bridge = _best(bridge, repeat)
    t_decode = _best(decoder_only, repeat)
    t_lib = _best(library, repeat) * n / len(sample)
    return {
        "states": n,
        "bridge_states_per_s": n / t_bridge,
        "bridge_decoder_only_states_per_s": n / t_decode,
        "baseline_uas_standards_implicitdict_parse_states_per_s": n / t_lib,
        "bridge_vs_library_parse": t_lib / t_bridge,
    }


def _uss(n_flights: int) -> ThreadingHTTPServer:
    base = _states()[5]

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            return

        def do_GET(self) -> None:
            now = dt.datetime.now(dt.UTC).isoformat().replace("+00:00", "Z")
            flights = []
            for f in range(n_flights):
                s = dict(base)
                s["timestamp"] = {"value": now, "format": "RFC3339"}
                flights.append({"id": f"flight-{f}", "aircraft_type": "Helicopter", "current_state": s})
            body = json.dumps({"timestamp": {"value": now, "format": "RFC3339"}, "flights": flights}).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def bench_latency(n_flights: int, polls: int, interval_s: float) -> dict[str, Any]:
    server = _uss(n_flights)
    url = f"http://127.0.0.1:{server.server_address[1]}/uss/flights"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    arrivals: list[tuple[int, bytes]] = []
    lock = threading.Lock()
    with open_session(build_config(listen=[endpoint])) as a, open_session(build_config(connect=[endpoint])) as b:

        def on_sample(sample: Any) -> None:
            t = time.time_ns()
            with lock:
                arrivals.append((t, sample.payload.to_bytes()))

        sub = a.declare_subscriber(keys.states_all("bench"), on_sample)
        time.sleep(0.5)  # let the two sessions connect and the subscription propagate
        poller = UssPoller(url, "47.36,8.48,47.38,8.51", interval_s=interval_s)
        stop = threading.Event()
        pub = StatePublisher(ZenohBus(b), airspace="bench", operator_id="rid")
        t = threading.Thread(target=run_bridge, args=(poller.items(stop), pub, stop), daemon=True)
        t.start()
        deadline = time.monotonic() + polls * interval_s + 30
        while time.monotonic() < deadline and poller.polls < polls:
            time.sleep(interval_s / 4)
        stop.set()
        t.join(timeout=30)
        time.sleep(0.5)
        pub.close()
        poller.close()
        sub.undeclare()
    server.shutdown()
    lat = np.array([(t - wire_decode(p).send_time_ns) / 1e6 for t, p in arrivals])
    return {
        "flights_per_poll": n_flights,
        "polls": poller.polls,
        "interval_s": interval_s,
        "states_received": int(lat.size),
        "latency_ms_p50": float(np.percentile(lat, 50)),
        "latency_ms_p99": float(np.percentile(lat, 99)),
        "latency_ms_max": float(lat.max()),
        "summary": pub.summary().text(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--polls", type=int, default=10)
    ap.add_argument("--interval", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    load = list(os.getloadavg())
    rate = bench_rate(args.flights, args.repeat)
    print(json.dumps(rate, indent=2))
    latency = [bench_latency(n, args.polls, args.interval) for n in (1, args.flights)]
    print(json.dumps(latency, indent=2))
    write_results(RESULTS, {"machine": machine(load), "args": vars(args), "rate": rate, "latency": latency})


if __name__ == "__main__":
    main()
