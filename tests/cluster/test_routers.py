"""The cluster's routers: a changed ACL is loaded one router at a time, and a router that exits by itself is
started again.

Two routers with their own credentials, ``--reload-stagger-s 3``: a credential issued is loaded first by the
router whose common name sorts first, and by the other about 3 s later (its place, 1, times 3 s, less up to
one 2 s registry poll); a publisher and a subscriber that know both routers are told the largest gap in
delivery across it.  Then router-1 is SIGKILLed behind the cluster's back (not through
:meth:`Cluster.kill_router`, as a crash or ``utm router``'s own exit would be): the cluster starts it again,
with the same Zenoh id, and it forwards through the mesh again.  Meanwhile no router restarts itself: each
hears the other's probe (``utm.transport.probe``) through the secured mesh.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from utm.cluster import Cluster, ClusterSpec
from utm.transport import ZenohBus
from utm.wire import keys

pytestmark = [pytest.mark.integration, pytest.mark.slow]

KEY = keys.alert_key("default", "opA", "u1", "u2")


def _largest_gap(pub: Any, sub: Any, until: Any, timeout: float) -> float:
    """Put a sample every 20 ms until ``until()`` (or ``timeout`` s); the longest time without one arriving."""
    last = time.monotonic()
    gap = 0.0
    stop = last + timeout
    while not until() and time.monotonic() < stop:
        pub.put(b"x")
        time.sleep(0.02)
        now = time.monotonic()
        if sub.drain():
            gap, last = max(gap, now - last), now
    return max(gap, time.monotonic() - last)


def test_routers_reload_one_at_a_time_and_a_router_that_exits_is_started_again(tmp_path: Path) -> None:
    spec = ClusterSpec(workers=0, routers=2, api=False, router_args=("--reload-stagger-s", "3"), ready_timeout_s=60)
    with Cluster(spec, tmp_path / "cluster") as c:
        assert c.service is not None
        order = sorted(c.routers, key=lambda r: r.credential.common_name)  # the ACL's router subject is sorted
        status = {r.name: c.logs / f"{r.name}.json" for r in c.routers}
        with c.client(c.service, 0) as a, c.client(c.service, 1) as b:
            pub, sub = ZenohBus(a).publisher(KEY), ZenohBus(b).subscribe(KEY)
            assert _largest_gap(pub, sub, lambda: False, 3.0) < 3.0  # delivering before the change
            new = c.issue("service")

            def both_loaded() -> bool:
                try:
                    return all(new.common_name in json.loads(f.read_text())["common_names"] for f in status.values())
                except (OSError, ValueError, KeyError):
                    return False

            gap = _largest_gap(pub, sub, both_loaded, 30.0)
            assert both_loaded()
        opened = {name: dt.datetime.fromisoformat(json.loads(f.read_text())["opened_at"]) for name, f in status.items()}
        first, second = (opened[r.name] for r in order)
        apart = (second - first).total_seconds()
        print(f"reloads {apart:.2f} s apart; largest delivery gap across them {gap:.2f} s")
        assert apart >= 1.0, opened  # 3 s later, less at most one 2 s poll
        assert order[1].child is not None and "place 1 in the mesh's order" in order[1].child.tail(100_000)

        # they hear each other's probes through the secured mesh (the ACL forwards @utm/probe/**): none left
        assert not c.router_restarts, [r.child.tail() for r in c.routers if r.child is not None]

        zid = json.loads(status["router-1"].read_text())["zid"]  # the same at every reopen (its peers' probes)
        crashed = c.routers[0].child
        assert crashed is not None
        os.kill(crashed.pid, signal.SIGKILL)
        until = time.monotonic() + 30
        while not (c.routers[0].child is not crashed and status["router-1"].exists()) and time.monotonic() < until:
            time.sleep(0.1)
        assert c.routers[0].child is not crashed, "the cluster did not start router-1 again"
        assert len(c.router_restarts["router-1"]) == 1 and not c.exited()
        c.wait_acl(new.common_name, timeout=30)
        assert json.loads(status["router-1"].read_text())["zid"] == zid
        with c.client(c.service, 0, only=True) as at1, c.client(c.service, 1, only=True) as at2:
            pub, sub = ZenohBus(at1).publisher(KEY), ZenohBus(at2).subscribe(KEY)
            until = time.monotonic() + 20
            while not sub.drain() and time.monotonic() < until:
                pub.put(b"x")
                time.sleep(0.05)
            assert time.monotonic() < until, "the restarted router-1 does not forward to router-2"
        time.sleep(7.0)  # three more probe rounds (2 s): nobody restarts itself
        assert len(c.router_restarts["router-1"]) == 1 and list(c.router_restarts) == ["router-1"]
