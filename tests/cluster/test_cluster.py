"""A local cluster (``utm.cluster``) end to end: each part its own process, a crash of a worker and a router.

Two meshed secured routers, two monitor workers, the API on a throw-away PostgreSQL.  The operator is
registered through the API (so the API writes the registry the routers and workers read), gets a bus
credential, and two pairs of its vehicles fly close together over the v3 tiled keys: each pair must raise its
``uncertified`` alerts (both directions) on the bus.  Between the two pairs the worker that owns their
region and the router that every client prefers are killed (SIGKILL): the second pair's alerts must still be
raised, by the surviving worker through the surviving router.  Then both are started again
(:meth:`Cluster.start_router`, :meth:`Cluster.start_worker`) and rejoin.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from utm.cluster import Cluster, ClusterSpec, NotReadyError
from utm.monitor.workers import rendezvous_owner
from utm.transport import ZenohBus
from utm.wire import VehicleState, decode_alert, encode, keys
from utm.wire.tiles import region_of, tile_of

pytestmark = [pytest.mark.integration, pytest.mark.slow]

OPERATOR = "opA"
SPEC = ClusterSpec(
    workers=2,
    routers=2,
    env={"UTM_MONITOR_AIRSPACE_RANGE_M": "10000"},
    worker_args=("--period", "0.1"),
    ready_timeout_s=60.0,
)


def _fly(op: Any, alerts: Any, pairs: list[tuple[str, str]], lat: float, lon: float, timeout: float) -> Flight:
    """Put the states of each pair of vehicles (0.1 s apart, ~11 m apart) until both directions' ``uncertified``
    alerts arrive (or ``timeout`` s pass); which workers (the alerts' attachments) published each."""
    tile = tile_of(lat, lon)
    bus = ZenohBus(op)
    vehicles = [v for pair in pairs for v in pair]
    pubs = {v: bus.publisher(keys.state_key_v3(SPEC.airspace, OPERATOR, tile, v)) for v in vehicles}
    flight = Flight({f"uncertified {a}->{b}" for x, y in pairs for a, b in ((x, y), (y, x))}, {})
    seq = 0
    until = time.monotonic() + timeout
    while time.monotonic() < until and flight.missing:
        now = time.time_ns()
        for k, v in enumerate(vehicles):
            pubs[v].put(encode(VehicleState(v, seq, now, lat + 0.0001 * (k % 2), lon, 300.0, 0, 0, 0)))
        seq += 1
        time.sleep(0.1)
        for s in alerts.drain():
            a = decode_alert(s.payload)
            flight.published_by.setdefault(f"{a.kind} {a.ownship_id}->{a.obstacle_id}", set()).add(
                (s.attachment or b"?").decode()
            )
    return flight


def _logs(c: Cluster) -> str:
    """The end of every worker's and router's log, and the workers' counters, for a failure's message."""
    children = [*c.workers.values(), *(r.child for r in c.routers if r.child is not None)]
    logs = [f"--- {child.name}:\n{child.tail(1500)}" for child in children]
    for wid, port in c.worker_metrics.items():
        try:
            text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=2).text
        except httpx.HTTPError as exc:
            logs.append(f"--- {wid} metrics: {exc!r}")
            continue
        wanted = ("utm_monitor_accepted", "utm_monitor_rejections", "utm_monitor_alerts", "utm_monitor_tracks",
                  "utm_monitor_open_conflicts", "utm_monitor_outbox", "utm_monitor_workers_live")  # fmt: skip
        lines = [line for line in text.splitlines() if line.startswith(wanted)]
        logs.append(f"--- {wid} metrics:\n" + "\n".join(lines))
    return "\n".join(logs)


@dataclass
class Flight:
    want: set[str]
    published_by: dict[str, set[str]]  # alert ("kind ownship->obstacle") -> the workers that published it

    @property
    def missing(self) -> set[str]:
        return self.want - set(self.published_by)

    def publishers(self) -> set[str]:
        """Who published the expected alerts."""
        return set().union(*(self.published_by[w] for w in self.want if w in self.published_by))


def test_cluster_raises_alerts_across_a_worker_and_a_router_crash(tmp_path: Path) -> None:
    with Cluster(SPEC, tmp_path / "cluster") as c:
        assert len(c.routers) == 2 and len(c.live_workers()) == 2
        auth = {"Authorization": f"Bearer {c.admin_key}"}
        made = httpx.post(f"{c.api_url}/v1/operators", json={"id": OPERATOR, "name": "Operator A"}, headers=auth)
        assert made.status_code == 201, made.text
        owner = c.issue("operator", OPERATOR)
        c.wait_acl(owner.common_name, timeout=30)
        # each router's reload closed its clients' sessions: the workers lost sight of each other for a moment
        # (each owning everything); wait until both see both again
        c.wait_workers(set(c.workers), timeout=30)
        assert c.service is not None
        lat, lon = SPEC.lat0 + 0.01, SPEC.lon0 + 0.01
        with c.client(c.service) as watch, c.client(owner) as op:
            alerts = ZenohBus(watch).subscribe(keys.alerts_all(SPEC.airspace))
            victim = rendezvous_owner(region_of(tile_of(lat, lon)), c.workers)
            assert victim is not None
            survivor = next(w for w in c.workers if w != victim)
            before = _fly(op, alerts, [("a", "b")], lat, lon, timeout=30)
            assert not before.missing, f"alerts not raised before the crash: {before}\n{_logs(c)}"
            assert before.publishers() == {victim}, before  # the region's owner, alone
            c.kill_worker(victim)
            c.kill_router(0)  # every client (the watcher, the operator, the API, worker w1) prefers router-1
            t_kill = time.monotonic()
            after = _fly(op, alerts, [("c", "d")], lat, lon, timeout=20)
            took = time.monotonic() - t_kill
            assert not after.missing, f"alerts not raised after killing {victim} and router-1: {after}\n{_logs(c)}"
            assert after.publishers() == {survivor}, after
            print(f"alerts of a new pair {took:.2f} s after killing worker {victim} and router-1")
        assert c.workers[survivor].running and c.routers[1].child is not None and c.routers[1].child.running
        until = time.monotonic() + 10  # the cluster's own session fails over from router-1 too
        while c.live_workers() != {survivor} and time.monotonic() < until:
            time.sleep(0.2)
        assert c.live_workers() == {survivor}
        c.start_router(0)  # both come back, as Restart=always would bring them
        c.start_worker(victim)
        assert c.live_workers() == {victim, survivor} and not c.exited()
        health = httpx.get(f"{c.api_url}/healthz", timeout=5)
        assert health.status_code == 200, health.text
    for log in (tmp_path / "cluster" / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name


@pytest.mark.parametrize("part", ["worker", "router"])
def test_a_part_that_cannot_start_stops_what_had_started(tmp_path: Path, part: str) -> None:
    bad = {f"{part}_args": ("--no-such-option",)}  # ClusterSpec.worker_args / router_args reach the command
    spec = ClusterSpec(workers=1, routers=1, api=False, ready_timeout_s=60.0, **bad)  # type: ignore[arg-type]
    c = Cluster(spec, tmp_path / "cluster")
    with pytest.raises(NotReadyError, match=rf"{part}-\w+ exited"):
        c.up()
    assert c.postgres is not None and c.postgres.child is not None and c.postgres.directory is not None
    children = [c.routers[0].child, *c.workers.values(), c.postgres.child]
    assert all(child is not None and not child.running for child in children)
    assert not c.postgres.directory.exists()  # the throw-away server's data went with it
