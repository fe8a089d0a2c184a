"""``python tests/bus/broken_router.py N <utm router arguments>``: ``utm router`` whose routing probe passes its
first N-1 checks for real and reports a failure from the N-th on, as it would after a panic inside Zenoh.

The failure is injected (a real panic cannot be caused at will); what runs after it is the real router's: the
log line, the status 3, no session close.
"""

from __future__ import annotations

import sys

from utm.cli import main
from utm.transport.probe import RoutingProbe

FAIL_FROM = int(sys.argv[1])
_real = RoutingProbe.check
_checks = 0


def _check(self: RoutingProbe) -> str | None:
    global _checks
    _checks += 1
    reason = _real(self)
    if reason is not None:
        return f"the real check failed before the injected failure: {reason}"
    return f"injected failure at check {_checks}" if _checks >= FAIL_FROM else None


RoutingProbe.check = _check  # type: ignore[method-assign]
sys.argv = ["utm", "router", *sys.argv[2:]]
main()
