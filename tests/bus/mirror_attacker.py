"""The issue's mirror attack, as a bus client in its own process with a credential of another operator.

::

    python -m tests.bus.mirror_attacker --connect tls/127.0.0.1:PORT --credential DIR --airspace A
        --victim-operator OP --vehicle V --own-operator MINE --lat0 .. --lon0 .. --alt0 .. [--for S]

What it tries, all at once, until ``--for`` seconds pass or SIGTERM:

- **mirror**: subscribe to the victim's state keys and answer every real
  broadcast with the next sequence numbers and a position 3 km away, on the
  victim's key (the attack of issue 13) and on its own operator's key;
- **blind lock-out**: every 10 ms, a state of the victim's vehicle with a
  sequence number from 1,000,000 up (ahead of anything real) and the same
  3 km offset, on both keys.

Every forged state has ``seq >= FORGED_SEQ`` or is 3 km off, so a test can
find any that got through.  On exit it prints one JSON line: what it saw of
the real broadcasts and how many states it put on each key.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import threading
import time
from pathlib import Path
from types import FrameType

import zenoh

from utm.settings import Settings
from utm.transport import Delivery, ZenohBus, build_config, open_session, tls_from_settings
from utm.wire import VehicleState, decode_state, encode, keys
from utm.wire.geodesy import EnuFrame

FORGED_SEQ = 1_000_000
OFFSET_M = 3000.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--credential", type=Path, required=True)
    p.add_argument("--airspace", required=True)
    p.add_argument("--victim-operator", required=True)
    p.add_argument("--vehicle", required=True)
    p.add_argument("--own-operator", required=True)
    p.add_argument("--lat0", type=float, required=True)
    p.add_argument("--lon0", type=float, required=True)
    p.add_argument("--alt0", type=float, required=True)
    p.add_argument("--for", dest="run_for", type=float, default=60.0)
    args = p.parse_args(argv)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    frame = EnuFrame(args.lat0, args.lon0, args.alt0)
    far = frame.to_geodetic([[OFFSET_M, 0.0, 50.0]])
    lat, lon, alt = (float(far[0][0]), float(far[1][0]), float(far[2][0]))
    counts = {"real_seen": 0, "victim_key": 0, "own_key": 0}
    tls = tls_from_settings(Settings(bus_credential=args.credential))
    conf = build_config(mode="client", connect=[args.connect], tls=tls)
    stack = contextlib.ExitStack()
    try:
        # Two sessions: one reads, one writes, so the reader never gets the writer's own puts (Zenoh delivers a
        # session's puts to that session's subscribers without the router).
        reader = stack.enter_context(open_session(conf))
        session = stack.enter_context(open_session(conf))
    except zenoh.ZError as exc:
        stack.close()
        print(json.dumps({"refused": str(exc)}), flush=True)
        return 3
    try:
        bus = ZenohBus(session)
        victim = bus.publisher(keys.state_key(args.airspace, args.victim_operator, args.vehicle), Delivery.MONITORED)
        own = bus.publisher(keys.state_key(args.airspace, args.own_operator, args.vehicle), Delivery.MONITORED)
        lock = threading.Lock()

        def forge(seq: int) -> None:
            st = VehicleState(args.vehicle, seq, time.time_ns(), lat, lon, alt, 0.0, 0.0, 0.0)
            payload = encode(st, validate=False)
            with lock:
                victim.put(payload)
                own.put(payload)
                counts["victim_key"] += 1
                counts["own_key"] += 1

        # A secured router drops this declaration (an operator may read only its own alerts and links): the
        # mirror then sees nothing, and only the blind lock-out is left to try.
        real = ZenohBus(reader).subscribe(keys.states_for_operator(args.airspace, args.victim_operator))
        print("attacking", flush=True)
        blind = FORGED_SEQ
        deadline = time.monotonic() + args.run_for
        while not stop.is_set() and time.monotonic() < deadline:
            if real is not None:
                for got in real.drain():
                    try:
                        st = decode_state(got.payload)
                    except Exception:
                        continue
                    counts["real_seen"] += 1
                    if st.vehicle_id == args.vehicle:
                        forge(st.seq + 1)  # the next sequence number, before the real one arrives
            forge(blind)
            blind += 1
            stop.wait(0.01)
    finally:
        stack.close()
    print(json.dumps(counts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
