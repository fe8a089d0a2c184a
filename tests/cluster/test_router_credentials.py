"""Per-router credentials: each router of the cluster's mesh has its own certificate, revocable alone.

Two routers, each with its own ``router`` credential from the registry.  A publisher at router-1 reaches a
subscriber at router-2 (the mesh forwards: both common names are in the ACL's ``router`` subject).  Router-2's
credential is revoked: router-2 stops at its next registry check (status 2: not restarted by the cluster, and
it refuses to start again with it), and router-1 drops it from that subject and keeps serving its own
clients.  The cluster runs on a given PostgreSQL (a throw-away schema on the test server), the path of
``utm cluster up --database``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from tests.postgres import throwaway_schema
from utm.cluster import Cluster, ClusterSpec, NotReadyError
from utm.transport import ZenohBus
from utm.wire import keys

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.postgres]

KEY = keys.alert_key("default", "opA", "u1", "u2")


def _received(pub: Any, subs: list[Any], seconds: float) -> list[int]:
    """Put a numbered sample every 20 ms for ``seconds``; how many each subscription got."""
    got = [0] * len(subs)
    until = time.monotonic() + seconds
    n = 0
    while time.monotonic() < until:
        pub.put(str(n).encode())
        n += 1
        time.sleep(0.02)
        for k, sub in enumerate(subs):
            got[k] += len(sub.drain())
    return got


def _until_received(pub: Any, sub: Any, timeout: float) -> bool:
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        if _received(pub, [sub], 0.2)[0]:
            return True
    return False


def test_a_revoked_router_credential_is_cut_from_the_mesh(tmp_path: Path) -> None:
    with throwaway_schema("utm_cluster") as url:
        _revoke_one_router(tmp_path, url.render_as_string(hide_password=False))


def _revoke_one_router(tmp_path: Path, url: str) -> None:
    spec = ClusterSpec(workers=0, routers=2, api=False, database_url=url, ready_timeout_s=60.0)
    with Cluster(spec, tmp_path / "cluster") as c:
        assert c.postgres is None  # the given server, not a throw-away one
        names = [r.credential.common_name for r in c.routers]
        assert len(set(names)) == 2 and all(n.startswith("router.") for n in names)
        c.wait_acl(names[0])
        c.wait_acl(names[1])
        assert c.service is not None
        with (
            c.client(c.service, 0, only=True) as at1,
            c.client(c.service, 1, only=True) as at2,
            c.client(c.service, 0, only=True) as also_at1,
        ):
            pub = ZenohBus(at1).publisher(KEY)
            far, near = ZenohBus(at2).subscribe(KEY), ZenohBus(also_at1).subscribe(KEY)
            assert _until_received(pub, far, 20), "the mesh of two per-router credentials did not forward"
            assert _until_received(pub, near, 5)

            c.revoke(names[1])
            revoked = c.routers[1].child
            assert revoked is not None
            revoked.proc.wait(timeout=30)  # it stops at its next registry check, refusing to serve revoked
            assert revoked.proc.returncode == 2, revoked.tail()
            assert "not in force" in revoked.tail()
            c.wait_acl_without(names[1], timeout=30)
            time.sleep(1.0)  # the clients reconnect after router-1's reload
            assert _until_received(pub, near, 10), "router-1 stopped serving its own clients"
            time.sleep(1.5)  # three rounds of the cluster's supervisor: a refusal is not restarted
            assert c.routers[1].child is revoked and "router-2" not in c.router_restarts

        with pytest.raises(NotReadyError, match="not in force"):
            c.start_router(1)
