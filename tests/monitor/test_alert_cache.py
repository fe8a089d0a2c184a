"""The monitor's alert publishers keep a cache (Zenoh's advanced publisher) and an open pair's is never evicted.

What a subscriber gets from the caches after a reconnect is tested with real routers in
``tests/bus/test_mesh.py``; here, over the in-memory bus, which publisher the monitor declares and keeps.
"""

from __future__ import annotations

from pathlib import Path

import msgspec

from utm.monitor import MonitorConfig, MonitorEngine
from utm.monitor.registry_source import StaticRegistry
from utm.monitor.service import Monitor, ServiceConfig
from utm.monitor.snapshot import RegistrySnapshot
from utm.transport import Delivery, InMemoryBus, PayloadPublisher
from utm.wire import Alert, keys
from utm.wire.geodesy import EnuFrame

AIR = "test-air"


class RecordingBus(InMemoryBus):
    def __init__(self) -> None:
        super().__init__()
        self.declared: list[tuple[str, int]] = []
        self.closed: list[str] = []

    def publisher(self, key: str, delivery: Delivery = Delivery.MONITORED, *, cache: int = 0) -> PayloadPublisher:
        self.declared.append((key, cache))
        pub = super().publisher(key, delivery, cache=cache)
        closed = self.closed

        class Tracked:
            def __init__(self) -> None:
                self.key = key

            def put(self, payload: bytes, attachment: bytes | None = None) -> None:
                pub.put(payload, attachment)

            def has_subscribers(self) -> bool:
                return pub.has_subscribers()

            def close(self) -> None:
                closed.append(key)

        return Tracked()


def alert(kind: str, obstacle: str) -> Alert:
    return Alert(f"{kind}-{obstacle}", kind, "own", obstacle, 1.0, 2.0, 2.0, None, 0.0, 0.0, 1)  # type: ignore[arg-type]


def monitor(bus: RecordingBus, tmp_path: Path, **cfg: object) -> Monitor:
    config = ServiceConfig(AIR, EnuFrame(47.0, 8.0, 500.0), **cfg)  # type: ignore[arg-type]
    mon = Monitor(MonitorEngine(MonitorConfig()), bus, StaticRegistry(RegistrySnapshot()), config)
    mon.engine.operator_of = lambda vid: "op1"  # type: ignore[method-assign]
    return mon


def key(obstacle: str) -> str:
    return keys.alert_key(AIR, "op1", "own", obstacle)


def test_alert_keys_get_cached_publishers_and_open_pairs_are_never_evicted(tmp_path: Path) -> None:
    bus = RecordingBus()
    mon = monitor(bus, tmp_path, max_publishers=2)
    mon._publish_alerts([alert("violation", "a"), alert("advisory", "b")])
    assert bus.declared == [(key("a"), 4), (key("b"), 4)]
    mon._publish_alerts([alert("clear", "b"), alert("assumption_violated", "c")])
    # Over the limit: b (cleared) goes, a (open) stays although it is the least recently used.
    assert bus.closed == [key("b")]
    mon._publish_alerts([alert("uncertified", "d")])
    # c's assumption_violated left no open conflict: it goes; a and d are open and stay (over the limit).
    assert bus.closed == [key("b"), key("c")]
    mon._publish_alerts([alert("clear", "a"), alert("advisory", "e")])
    assert bus.closed == [key("b"), key("c"), key("a")]


def test_alert_cache_zero_declares_plain_publishers(tmp_path: Path) -> None:
    bus = RecordingBus()
    mon = monitor(bus, tmp_path, alert_cache=0)
    mon._publish_alerts([alert("violation", "a")])
    assert bus.declared == [(key("a"), 0)]


def test_a_started_outbox_declares_off_the_cycle_and_an_existing_keys_alert_does_not_wait(tmp_path: Path) -> None:
    import time

    class SlowBus(InMemoryBus):
        """Declaring takes 20 ms (what thousands of Zenoh declarations cost each)."""

        def publisher(self, key: str, delivery: Delivery = Delivery.MONITORED, *, cache: int = 0) -> PayloadPublisher:
            time.sleep(0.02)
            return super().publisher(key, delivery, cache=cache)

    bus = SlowBus()
    sub = bus.subscribe(keys.alerts_all(AIR))
    mon = Monitor(
        MonitorEngine(MonitorConfig()),
        bus,
        StaticRegistry(RegistrySnapshot()),
        ServiceConfig(AIR, EnuFrame(47.0, 8.0, 500.0)),
    )
    mon.engine.operator_of = lambda vid: "op1"  # type: ignore[method-assign]
    mon._publish_alerts([alert("advisory", "open")])  # declared at once: the outbox has no thread yet
    mon.outbox.start()
    t = time.monotonic()
    mon._publish_alerts([alert("uncertified", f"n{i}") for i in range(20)])  # 20 new keys: 0.4 s to declare
    mon._publish_alerts([alert("violation", "open"), alert("clear", "n3")])
    assert time.monotonic() - t < 0.2  # the cycle did not wait for the declarations
    first = sub.get(1.0)
    assert first is not None and first.key == key("open")
    got = [sub.get(5.0) for _ in range(22)]
    mon.stop()
    order = [(r.key, msgspec.json.decode(r.payload, type=Alert).kind) for r in got if r is not None]
    assert order[0] == (key("open"), "violation")  # the escalation on a declared key went ahead of the queue
    assert [k for k, _ in order[1:]] == [key(f"n{i}") for i in range(20)] + [key("n3")]
    assert order[-1] == (key("n3"), "clear")  # after its own key's first alert
    assert mon.outbox.pending() == 0 and mon.outbox.errors == 0


def test_the_outbox_spreads_its_publishers_over_its_sessions_one_key_always_on_the_same(tmp_path: Path) -> None:
    buses = [RecordingBus() for _ in range(3)]
    config = ServiceConfig(AIR, EnuFrame(47.0, 8.0, 500.0))
    mon = Monitor(
        MonitorEngine(MonitorConfig()), buses[0], StaticRegistry(RegistrySnapshot()), config, alert_buses=buses[1:]
    )
    mon.engine.operator_of = lambda vid: "op1"  # type: ignore[method-assign]
    for _ in range(2):
        mon._publish_alerts([alert("advisory", f"o{i}") for i in range(30)])
    declared = [[k for k, _ in b.declared] for b in buses]
    assert all(declared)  # every session got some
    assert sorted(k for d in declared for k in d) == sorted(key(f"o{i}") for i in range(30))  # each key once
