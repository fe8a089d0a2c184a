"""Benchmark: what measuring the link at the bridge costs a bridge (utm.bridge.linkstats).

- Publishing states through a ``StatePublisher`` onto the in-memory bus with a
  ``LinkMeter`` attached (``link_meter=``, with ``received_ns``, as the MAVLink
  bridge does), against the baseline in the same run: the same publisher and
  states without a meter.
- ``LinkMeter.observe_packet`` per packet (MAVLink feeds every frame's seq).
- ``LinkMeter.reports()`` over 1,000 vehicles with a full 30 s window at 2 Hz
  (what the registry feed computes every 10 s).

Rounds alternate between meter and no meter; medians are reported.  The
budget: a bridge at 20,000 messages/s has 50 us per message.

    .venv/bin/python bench/bench_linkstats.py [--n 50000] [--rounds 5]

Writes bench/results/linkstats.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from _common import machine, write_results  # bench/ is on sys.path when a script runs

from utm.bridge.linkstats import LinkMeter
from utm.bridge.publish import StatePublisher
from utm.transport.bus import InMemoryBus
from utm.wire import VehicleState

RESULTS = Path(__file__).parent / "results" / "linkstats.json"
T0 = 1_800_000_000_000_000_000


def _states(n: int, vehicles: int) -> list[VehicleState]:
    return [
        VehicleState(f"mav-{k % vehicles}", 0, T0 + k * 1_000_000, 47.4, 8.5, 500.0, 1.0, 2.0, 0.0) for k in range(n)
    ]


def _publish_us(states: list[VehicleState], meter: LinkMeter | None) -> float:
    pub = StatePublisher(InMemoryBus(), airspace="bench", operator_id="op1", link_meter=meter)
    t = time.perf_counter()
    for s in states:
        pub.publish(s, assign_seq=True, received_ns=s.send_time_ns + 20_000_000)
    dt = time.perf_counter() - t
    pub.close()
    return dt / len(states) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50_000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    load = list(os.getloadavg())
    states = _states(args.n, 100)
    with_meter, without = [], []
    for _ in range(args.rounds):
        without.append(_publish_us(states, None))
        with_meter.append(_publish_us(states, LinkMeter()))
    meter = LinkMeter()
    t = time.perf_counter()
    for k in range(args.n):
        meter.observe_packet(f"mav-{k % 100}", (k // 100) % 256, arrival_ns=T0 + k)
    packet_us = (time.perf_counter() - t) / args.n * 1e6
    big = LinkMeter()
    for k in range(60):  # 30 s at 2 Hz
        for v in range(1000):
            big.observe_state(f"icao-{v:06x}", T0 + k * 500_000_000)
    t = time.perf_counter()
    reports = big.reports()
    reports_ms = (time.perf_counter() - t) * 1e3
    med_with, med_without = statistics.median(with_meter), statistics.median(without)
    doc = {
        "publish_us_per_state": {
            "with_meter": med_with,
            "baseline_without_meter": med_without,
            "ratio": med_with / med_without,
            "rounds_with": with_meter,
            "rounds_without": without,
        },
        "observe_packet_us": packet_us,
        "reports_1000_vehicles_60_states_ms": reports_ms,
        "reports": len(reports),
        "n": args.n,
        "machine": machine(load),
    }
    print(
        f"publish: {med_with:.2f} us/state with the meter, {med_without:.2f} without ({med_with / med_without:.2f}x); "
        f"observe_packet {packet_us:.2f} us; reports of 1,000 vehicles {reports_ms:.1f} ms"
    )
    write_results(RESULTS, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
