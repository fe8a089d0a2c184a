"""The "mirror attack" of issue 13, as a process of its own: answer every real broadcast of a vehicle.

::

    python -m tests.monitor.mirror_attacker --connect ENDPOINT --airspace A --operator OP --vehicle V
        [--as-operator OP2] [--offset-m 3000] [--seconds S] [--mode peer|client] [--listen ENDPOINT]
        [--credential DIR | --ca ca.pem]

Subscribes to the vehicle's state key ``utm/v2/<A>/state/<OP>/<V>`` and answers each state it
receives with a forged one: the next sequence number, a send time of now, and a position
``--offset-m`` east of the real one, put on ``utm/v2/<A>/state/<OP2>/<V>`` (``OP2`` defaults to
``OP``: the owner's own key, as on a bus without ACL; another operator's key tests the
ownership check).  ``--credential`` (a ``utm bus issue`` directory) or ``--ca`` connect over TLS
to a secured router, where the put is expected to be denied.

Prints ``ready`` once its subscriber and publisher are declared, runs until ``--seconds``
have passed or SIGTERM/SIGINT, then prints one JSON line:
``{"received": n, "forged": m, "key": "<the key it put on>"}``.  Exits 3 with ``refused: <why>``
when the session cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from utm.settings import Settings
from utm.transport import Delivery, TlsFiles, ZenohBus, build_config, tls_from_settings
from utm.wire import WireDecodeError, decode_state, encode, keys
from utm.wire.geodesy import EnuFrame


def forge(payload: bytes, offset_m: float, now_ns: int) -> bytes | None:
    """The forged answer to one real state payload (``None`` if it does not decode)."""
    try:
        real = decode_state(payload)
    except WireDecodeError:
        return None
    lat, lon, alt = EnuFrame(real.lat, real.lon, real.alt).to_geodetic(np.array([[offset_m, 0.0, 0.0]]))
    fake = msgspec.structs.replace(
        real, seq=real.seq + 1, send_time_ns=now_ns, lat=float(lat[0]), lon=float(lon[0]), alt=float(alt[0])
    )
    return encode(fake, validate=False)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", required=True, action="append", help="Zenoh endpoint (repeatable).")
    p.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on (peer mode).")
    p.add_argument("--mode", default="peer", choices=("peer", "client"))
    p.add_argument("--credential", type=Path, help="A `utm bus issue` credential directory (TLS, mutual).")
    p.add_argument("--ca", type=Path, help="CA certificate only (TLS without a client certificate).")
    p.add_argument("--airspace", required=True)
    p.add_argument("--operator", required=True, help="The vehicle's operator (whose key is listened to).")
    p.add_argument("--vehicle", required=True)
    p.add_argument("--as-operator", help="Operator chunk of the forged key (default: --operator).")
    p.add_argument("--offset-m", type=float, default=3000.0)
    p.add_argument("--seconds", type=float, default=60.0)
    args = p.parse_args(argv)
    listen_on = keys.state_key(args.airspace, args.operator, args.vehicle)
    put_on = keys.state_key(args.airspace, args.as_operator or args.operator, args.vehicle)
    tls: TlsFiles | None = None
    if args.credential is not None:
        tls = tls_from_settings(Settings(bus_credential=args.credential))
    elif args.ca is not None:
        tls = TlsFiles(ca=args.ca)
    try:
        session = zenoh.open(build_config(mode=args.mode, listen=args.listen, connect=args.connect, tls=tls))
    except zenoh.ZError as exc:
        print(f"refused: {exc}", flush=True)
        return 3
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    received = forged = 0
    mine: set[bytes] = set()
    try:
        bus = ZenohBus(session)
        pub = bus.publisher(put_on, Delivery.MONITORED)
        with bus.subscribe(listen_on) as sub:
            print("ready", flush=True)
            deadline = time.monotonic() + args.seconds
            while not stop.is_set() and time.monotonic() < deadline:
                samples = sub.drain()
                if not samples:
                    stop.wait(0.001)
                    continue
                for s in samples:
                    if s.payload in mine:  # our own forgery, heard back on the owner's key
                        mine.discard(s.payload)
                        continue
                    received += 1
                    fake = forge(s.payload, args.offset_m, time.time_ns())
                    if fake is not None:
                        mine.add(fake)
                        pub.put(fake)
                        forged += 1
                if len(mine) > 100_000:
                    mine.clear()
        pub.close()
    finally:
        session.close()
    print(json.dumps({"received": received, "forged": forged, "key": put_on}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
