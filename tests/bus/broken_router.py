"""``python tests/bus/broken_router.py probe N <utm router arguments>``: ``utm router`` whose routing probe passes
its first N-1 checks for real and reports a failure from the N-th on, as after a panic inside Zenoh that
poisoned its routing tables.

``python tests/bus/broken_router.py panic S <utm router arguments>``: ``utm router`` in which, S seconds after
the start, a thread writes to descriptor 2 what Rust's panic hook wrote when Zenoh panicked inside a router
(``docs/results/router-panic-after-reload.log``).

The failure is injected (a real panic cannot be caused at will); what runs after it is the real router's: the
log line, the status 3, no session close.
"""

from __future__ import annotations

import os
import sys
import threading

from utm.cli import main
from utm.transport.probe import RoutingProbe

MODE, AFTER = sys.argv[1], float(sys.argv[2])
PANIC = (
    b"\nthread 'rx-1' (8739) panicked at /root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/cc83980/zenoh/src/net/"
    b"routing/dispatcher/resource.rs:486:27:\ncalled `Option::unwrap()` on a `None` value\nstack backtrace:\n"
    b"   0: __rustc::rust_begin_unwind\n"
)
_real = RoutingProbe.check
_checks = 0


def _check(self: RoutingProbe) -> str | None:
    global _checks
    _checks += 1
    reason = _real(self)
    if reason is not None:
        return f"the real check failed before the injected failure: {reason}"
    return f"injected failure at check {_checks}" if _checks >= AFTER else None


def _panic() -> None:
    half = len(PANIC) // 2  # in two writes, as a panic message may reach the pipe
    os.write(2, PANIC[:half])
    os.write(2, PANIC[half:])


if MODE == "probe":
    RoutingProbe.check = _check  # type: ignore[method-assign]
elif MODE == "panic":
    threading.Timer(AFTER, _panic).start()
else:
    raise SystemExit(f"unknown mode {MODE!r}")
sys.argv = ["utm", "router", *sys.argv[3:]]
main()
