"""The service's alert publishing in its own process, for the mesh and router-restart tests.

::

    python -m tests.bus.alert_publisher --connect tls/127.0.0.1:P1 [--connect tls/...:P2] --credential DIR

Connects as a client of the routers (several endpoints: Zenoh fails over
between them), then reads lines from stdin: ``<kind> <ownship> <obstacle>``
puts one real wire :class:`~utm.wire.Alert` of that kind on
``utm/v2/zrh/alerts/opA/<ownship>/<obstacle>`` through the same call the
monitor uses (:meth:`ZenohBus.publisher` with ``cache=1``: Zenoh's advanced
publisher) and prints ``put <alert_id>``.  ``routers`` prints the routers
the session is connected to now.  Ends at EOF.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import zenoh

from utm.settings import Settings
from utm.transport import PayloadPublisher, ZenohBus, build_config, tls_from_settings
from utm.wire import Alert, encode, keys

AIRSPACE = "zrh"
OPERATOR = "opA"


def alert(kind: str, ownship: str, obstacle: str, n: int) -> Alert:
    extra: dict[str, object] = {}
    if kind == "assumption_violated":
        extra = {"assumption": "loss", "measured": 0.4, "certified": 0.1}
    return Alert(
        alert_id=f"a-{ownship}-{obstacle}-{n}",
        kind=kind,  # type: ignore[arg-type]
        ownship_id=ownship,
        obstacle_id=obstacle,
        e_o_norm=50.0,
        radius=100.0,
        r_s=80.0,
        certificate_id="cert-1",
        ownship_data_age_s=0.1,
        obstacle_data_age_s=0.2,
        eval_time_ns=time.time_ns(),
        detail="published by tests.bus.alert_publisher",
        **extra,  # type: ignore[arg-type]
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", action="append", required=True)
    p.add_argument("--credential", type=Path, required=True)
    args = p.parse_args(argv)
    tls = tls_from_settings(Settings(bus_credential=args.credential))
    session = zenoh.open(build_config(mode="client", connect=args.connect, tls=tls))
    try:
        bus = ZenohBus(session)
        pubs: dict[str, PayloadPublisher] = {}
        print("open", flush=True)
        for n, line in enumerate(sys.stdin):
            words = line.split()
            if words == ["routers"]:
                print("routers", " ".join(str(z) for z in session.info.routers_zid()), flush=True)
                continue
            kind, ownship, obstacle = words
            key = keys.alert_key(AIRSPACE, OPERATOR, ownship, obstacle)
            pub = pubs.get(key) or pubs.setdefault(key, bus.publisher(key, cache=1))
            a = alert(kind, ownship, obstacle, n)
            pub.put(encode(a))
            print("put", a.alert_id, flush=True)
        for pub in pubs.values():
            pub.close()
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
