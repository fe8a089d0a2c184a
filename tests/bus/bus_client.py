"""A bus client in its own process, for the secured-router tests: connect with a credential (or none), put.

::

    python -m tests.bus.bus_client --connect tls/127.0.0.1:PORT (--credential DIR | --ca ca.pem)
        [--put KEY] [--count N] [--then KEY] [--every S] [--for S]

Puts ``--count`` samples (payload ``<n>``) on ``--put``, then one on
``--then`` (a sentinel the test can wait for: Zenoh keeps one session's
samples in order, so once the sentinel is seen every earlier put has been
judged by the router).  ``--every``/``--for`` keep putting on ``--put``
until the time is up.  Prints ``open`` once connected; exits 3 with
``refused: <why>`` when the router refuses the session.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import zenoh

from utm.settings import Settings
from utm.transport import TlsFiles, ZenohBus, build_config, tls_from_settings, wait_for_subscribers


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--credential", type=Path)
    p.add_argument("--ca", type=Path)
    p.add_argument("--put")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--then")
    p.add_argument("--every", type=float, default=0.0)
    p.add_argument("--for", dest="run_for", type=float, default=0.0)
    args = p.parse_args(argv)
    if args.credential is not None:
        tls = tls_from_settings(Settings(bus_credential=args.credential))
    elif args.ca is not None:
        tls = TlsFiles(ca=args.ca)
    else:
        tls = None
    conf = build_config(mode="client", connect=[args.connect], tls=tls)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"refused: {exc}", flush=True)
        return 3
    try:
        print("open", flush=True)
        n = 0
        bus = ZenohBus(session)
        if args.put:
            pub = bus.publisher(args.put)
            wait_for_subscribers(pub, timeout=10)  # a publisher sends nothing until it knows of a subscriber
            for _ in range(args.count):
                pub.put(str(n).encode())
                n += 1
            deadline = time.monotonic() + args.run_for
            while time.monotonic() < deadline:
                pub.put(str(n).encode())
                n += 1
                time.sleep(args.every)
        if args.then:
            sentinel = bus.publisher(args.then)
            wait_for_subscribers(sentinel, timeout=10)
            sentinel.put(b"sentinel")
        print(f"sent {n}", flush=True)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
