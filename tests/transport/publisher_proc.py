"""A separate publisher process for the two-process test: a small fleet flying circles, as a fleet integrator would.

Run: ``python -m tests.transport.publisher_proc --listen tcp/127.0.0.1:PORT --airspace A --ticks N``.
It waits (bounded) until a subscriber matches, publishes every vehicle's
VehicleState on its state key and the whole fleet as one StateBatch per
tick, then prints one JSON line with what it sent and exits.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, encode, keys
from utm.wire.geodesy import EnuFrame


def main(listen: str, airspace: str, vehicles: int, ticks: int, wait_s: float) -> dict[str, int]:
    frame = EnuFrame(47.3977, 8.5456, 488.0)
    ids = [f"uav-{i}" for i in range(vehicles)]
    sent = {"states": 0, "batches": 0}
    with open_session(build_config(mode="peer", listen=[listen])) as session:
        bus = ZenohBus(session)
        pubs = [bus.publisher(keys.state_key(airspace, "op", v), Delivery.MONITORED) for v in ids]
        batch = bus.publisher(keys.batch_key(airspace, "op", "fleet-a"), Delivery.MONITORED)
        if not all(wait_for_subscribers(p, wait_s) for p in [*pubs, batch]):
            raise SystemExit("no subscriber matched in time")
        for tick in range(ticks):
            t = 0.1 * tick
            angle = np.array([0.3 * t + 2 * math.pi * i / vehicles for i in range(vehicles)])
            enu = np.column_stack((200 * np.cos(angle), 200 * np.sin(angle), np.full(vehicles, 60.0)))
            v_enu = np.column_stack((-60 * np.sin(angle), 60 * np.cos(angle), np.zeros(vehicles)))
            lat, lon, alt = frame.to_geodetic(enu)
            v = frame.velocity_from_enu(lat, lon, v_enu)
            now = time.time_ns()
            states = [
                VehicleState(ids[i], tick, now, float(lat[i]), float(lon[i]), float(alt[i]), *map(float, v[i]))
                for i in range(vehicles)
            ]
            for pub, s in zip(pubs, states, strict=True):
                pub.put(encode(s))
                sent["states"] += 1
            batch.put(encode(StateBatch(fleet="fleet-a", states=states)))
            sent["batches"] += 1
        time.sleep(0.2)  # let the last samples leave before the session closes
        for p in [*pubs, batch]:
            p.close()
    return sent


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", required=True)
    parser.add_argument("--airspace", required=True)
    parser.add_argument("--vehicles", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=60)
    parser.add_argument("--wait", type=float, default=15.0)
    a = parser.parse_args()
    sys.stdout.write(json.dumps(main(a.listen, a.airspace, a.vehicles, a.ticks, a.wait)) + "\n")
