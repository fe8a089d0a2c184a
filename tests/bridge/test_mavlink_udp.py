"""``utm bridge mavlink udpin:...`` in its own process: real UDP on loopback in, Zenoh out, schema-checked here.

pymavlink's own encoder sends the datagrams; this process listens on Zenoh
(plain ``zenoh``, no utm.transport) and validates every payload against
``schemas/vehicle_state.schema.json`` (the file, not the Python type).
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

import pytest
import zenoh

from tests.bridge import mavlink_frames as mf
from tests.bridge.processes import interrupt, listening_peer, running, schema_validator
from tests.transport.loopback import free_port

UTM = str(Path(sys.executable).parent / "utm")
KEY = "utm/v2/mav-udp/state/op-udp/mav-42"

pytestmark = pytest.mark.integration


def test_udp_loopback_states_reach_a_zenoh_subscriber_and_validate():
    validator = schema_validator("vehicle_state.schema.json")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    udp_port = free_port(socket.SOCK_DGRAM)
    enc = mf.encoder(sysid=42)
    garbage = bytes(range(256)) * 2
    with zenoh.open(listening_peer(endpoint)) as session, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        sub = session.declare_subscriber("utm/v2/mav-udp/**", zenoh.handlers.FifoChannel(10_000))
        cmd = [UTM, "bridge", "mavlink", f"udpin:127.0.0.1:{udp_port}", "--operator", "op-udp"]
        cmd += ["--airspace", "mav-udp", "--connect", endpoint, "--dev", "--for", "30"]
        received: list[dict] = []
        boot_ns = time.time_ns() - 1_000_000_000  # the "vehicle" booted 1 s ago
        with running(cmd) as proc:
            deadline = time.monotonic() + 25.0
            while time.monotonic() < deadline and len(received) < 50:
                now_ns = time.time_ns()
                t = now_ns // 1000
                udp.sendto(bytes(mf.system_time(t, (now_ns - boot_ns) // 1_000_000).pack(enc)), ("127.0.0.1", udp_port))
                udp.sendto(bytes(mf.gps(t).pack(enc)), ("127.0.0.1", udp_port))
                udp.sendto(garbage, ("127.0.0.1", udp_port))  # bad bytes between good ones
                boot_ms = (time.time_ns() - boot_ns) // 1_000_000
                udp.sendto(bytes(mf.gpi(boot_ms).pack(enc)), ("127.0.0.1", udp_port))
                stop_at = time.monotonic() + 0.02
                while time.monotonic() < stop_at:
                    sample = sub.try_recv()
                    if sample is None:
                        time.sleep(0.002)
                        continue
                    key = str(sample.key_expr)
                    doc = json.loads(sample.payload.to_bytes())
                    validator.validate(doc)
                    assert (
                        key
                        == "utm/v2/mav-udp/state/op-udp/mav-42"
                        == f"utm/v2/mav-udp/state/op-udp/{doc['vehicle_id']}"
                    )
                    received.append(doc)
            text = interrupt(proc)
        sub.undeclare()
    assert proc.returncode == 0, text
    assert len(received) >= 50, text
    seqs = [d["seq"] for d in received]
    assert seqs == sorted(seqs)
    assert all(d["alt"] == pytest.approx(548.1) for d in received)
    assert "published " in text and "states of 1 vehicles" in text, text
    assert "bad_data=" in text, text  # the garbage datagrams, counted and never published
    # send time is the vehicle clock through SYSTEM_TIME (latency: bench/bench_mavlink.py)
    assert all(abs(d["send_time_ns"] - time.time_ns()) < 60e9 for d in received)
