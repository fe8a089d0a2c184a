"""MAVLink over real TCP on loopback (the bridge as client, as to ArduPilot SITL's port 5760); fleet batches; retime."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from tests.bridge import mavlink_frames as mf
from utm.bridge.mavlink import TcpSource, open_source, run_bridge
from utm.bridge.publish import StatePublisher
from utm.loopback import free_port
from utm.transport.bus import InMemoryBus
from utm.wire import decode_batch, decode_state


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.005)
    return predicate()


def test_tcp_stream_with_garbage_and_a_reconnect():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    server.settimeout(10)
    enc = mf.encoder(sysid=4)
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**", capacity=1000)
    pub = StatePublisher(bus, airspace="zurich", operator_id="op-1")
    stop = threading.Event()
    source = open_source(f"tcp:127.0.0.1:{port}")
    assert isinstance(source, TcpSource)
    worker = threading.Thread(target=run_bridge, args=(source, pub, stop))
    worker.start()
    try:
        conn, _ = server.accept()
        with conn:
            # one frame split across two writes, then bytes that are no frame, then a good pair
            first = bytes(mf.gps(mf.T0_US).pack(enc))
            conn.sendall(first[:10])
            time.sleep(0.05)  # let the first half arrive alone (framing must span reads)
            conn.sendall(first[10:] + bytes(mf.gpi(1000).pack(enc)))
            conn.sendall(b"\x00" * 300 + bytes(mf.gps(mf.T0_US + 100_000).pack(enc)))
            conn.sendall(bytes(mf.gpi(1100).pack(enc)))
            assert _wait(lambda: pub.published >= 2)
        conn, _ = server.accept()  # the bridge reconnects after the peer closed
        with conn:
            conn.sendall(bytes(mf.gps(mf.T0_US + 200_000).pack(enc)) + bytes(mf.gpi(1200).pack(enc)))
            assert _wait(lambda: pub.published >= 3)
    finally:
        stop.set()
        worker.join(timeout=10)
        source.close()
        server.close()
        pub.close()
    states = [decode_state(r.payload) for r in sub.drain()]
    assert [s.seq for s in states] == [0, 1, 2]
    assert all(s.vehicle_id == "mav-4" and s.alt == pytest.approx(548.1) for s in states)
    summary = pub.summary()
    assert summary.counters["disconnects"] >= 1
    assert set(summary.dropped) == {"bad_data"}  # the zeros (no frame start), counted; nothing else lost


def test_tcp_connection_refused_is_a_clear_error():
    with pytest.raises(OSError):
        open_source(f"tcp:127.0.0.1:{free_port()}")


def test_fleet_batches_two_vehicles_per_tick_and_retime_shifts_to_now(tmp_path):
    a, b = mf.flight(5, sysid=1), mf.flight(5, sysid=2)
    frames = sorted(a + b, key=lambda f: f[0])  # interleaved, as one GCS link carries them
    path = mf.write_tlog(tmp_path / "two.tlog", frames)
    bus = InMemoryBus()
    sub = bus.subscribe("utm/v2/**", capacity=1000)
    source = open_source(str(path))
    before = time.time_ns()
    with StatePublisher(bus, airspace="zurich", operator_id="op-1", fleet="gcs-1") as pub:
        run_bridge(source, pub, threading.Event(), retime=True)
    source.close()
    samples = sub.drain()
    assert {s.key for s in samples} == {"utm/v2/zurich/batch/op-1/gcs-1"}
    batches = [decode_batch(s.payload).states for s in samples]
    # 10 Hz ticks, 50 ms window: one batch per tick, holding both vehicles
    assert [sorted(s.vehicle_id for s in batch) for batch in batches] == [["mav-1", "mav-2"]] * 5
    states = [s for batch in batches for s in batch]
    assert before <= min(s.send_time_ns for s in states) <= time.time_ns()
    t0 = min(s.send_time_ns for s in states)
    assert sorted({s.send_time_ns - t0 for s in states}) == [i * 100_000_000 for i in range(5)]


def test_registry_gets_the_measured_link_of_a_registered_vehicle(tmp_path):
    """``utm bridge mavlink FILE --registry URL``: loss from the frame numbers, delay from the vehicle clock."""
    from typer.testing import CliRunner

    from tests.registry.data import T0
    from utm.cli.bridge import app  # the bridge commands alone (utm.cli.main imports every command's modules)
    from utm.registry import links, operators, vehicles
    from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="op-1", name="drones", now=T0)
        vehicles.create_vehicle(s, id="drone-a", operator_id="op-1", kind="uav", now=T0)
    frames = mf.flight(20)
    del frames[11:15]  # 4 frames lost on the link
    path = mf.write_tlog(tmp_path / "lossy.tlog", [(t + 2_000, buf) for t, buf in frames])
    args = ["mavlink", str(path), "--operator", "op-1", "--vehicle", "7=drone-a", "--registry", url]
    result = CliRunner().invoke(app, [*args, "--dev", "--no-progress"])
    assert result.exit_code == 0, result.stderr
    assert "registry: 1 measured links recorded" in result.stderr
    assert "link drone-a: interval 0.112 s, loss 9.8 % (source_seq), delay p50 2.0 ms" in result.stderr
    with session_factory(engine)() as s:
        rows, total = links.list_links(s, vehicle_id="drone-a", origin="measured")
    engine.dispose()
    assert total == 1
    row = rows[0]
    assert (row.measured_by, row.delay_basis, row.loss_basis) == ("bridge", "source_time", "source_seq")
